#!/usr/bin/env bash
# The project's test command (README "Quick start"): lint, Rust tests, build + install the wheel
# into a fresh virtual environment, pytest. Run from the repository root.
#
# The wheel is built while the Rust tests build and run: the wheel's release build ends in a long
# single-threaded link (fat LTO, one codegen unit), so the two builds overlap on a 2-core machine;
# the tests use the lighter profile `ci` (release without fat LTO, Cargo.toml), so that each test
# binary does not pay that link.
# The wheel builds in its own target directory (target/wheel) so that neither waits for the
# other's lock.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
echo "== cargo fmt";    cargo fmt --all --check
echo "== cargo clippy"; cargo clippy --workspace --all-targets -- -D warnings
cargo clippy --workspace --all-targets --features python -- -D warnings
echo "== cargo doc";    RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet
VENV=${PDNSM_VENV:-.venv-test}
echo "== install into $VENV (in the background), cargo test"
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
mkdir -p target
log=target/wheel-install.log
( CARGO_TARGET_DIR="$PWD/target/wheel" "$VENV/bin/python" -m pip install -q ".[test]" >"$log" 2>&1 ) &
pip_pid=$!
set +e
cargo test --workspace --profile ci
test_rc=$?
wait "$pip_pid"
pip_rc=$?
set -e
if [ "$pip_rc" -ne 0 ]; then cat "$log"; echo "install into $VENV failed"; exit "$pip_rc"; fi
if [ "$test_rc" -ne 0 ]; then exit "$test_rc"; fi
echo "== pytest"
set +e
"$VENV/bin/python" -m pytest -q -p no:cacheprovider "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "pytest: no tests collected"; rc=0; fi
exit "$rc"
