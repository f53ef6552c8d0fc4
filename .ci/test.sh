#!/usr/bin/env bash
# The project's test command (README "Quick start"), what a contributor runs before a commit: lint,
# the Rust tests, build + install the wheel into a fresh virtual environment, pytest's fast tier.
# Run from the repository root. The long tier (`#[ignore]`d Rust tests, `pytest -m full`) is
# .ci/full.sh, which .ci/run runs after this (docs/performance.md §14).
#
# The wheel is built in the background from the start, while clippy, rustdoc and the Rust tests
# build and run: the wheel's release build ends in a long single-threaded link (fat LTO, one
# codegen unit), and the lint builds' last crate is single-threaded too, so the builds fill each
# other's idle core on a 2-core machine; the tests use the lighter profile `ci` (release without
# fat LTO, Cargo.toml), so that each test binary does not pay that link.
# The wheel builds in its own target directory (target/wheel) so that neither waits for the
# other's lock. Every check runs as before, in the same order; a failing one still fails the run
# (after the background install has ended, so that nothing is left running).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
echo "== cargo fmt";    cargo fmt --all --check
VENV=${PDNSM_VENV:-.venv-test}
echo "== install into $VENV (in the background)"
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
mkdir -p target
log=target/wheel-install.log
# the wheel with the cargo profile `ci` (no fat LTO; the same results, tests/test_bitwise*.py): the
# users' `pip install .` builds `release`
( CARGO_TARGET_DIR="$PWD/target/wheel" MATURIN_PEP517_ARGS="--profile ci" \
    "$VENV/bin/python" -m pip install -q ".[test]" >"$log" 2>&1 ) &
pip_pid=$!
rust_checks() {
    set -e
    # one clippy, with the bindings: no code is compiled only without them, and the build without
    # them (the core alone) is cargo test's below
    echo "== cargo clippy"; cargo clippy --workspace --all-targets --features python -- -D warnings
    echo "== cargo doc";    RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet
    echo "== cargo test"
    cargo test --workspace --profile ci
}
set +e
( rust_checks )
test_rc=$?
wait "$pip_pid"
pip_rc=$?
set -e
if [ "$pip_rc" -ne 0 ]; then cat "$log"; echo "install into $VENV failed"; exit "$pip_rc"; fi
if [ "$test_rc" -ne 0 ]; then exit "$test_rc"; fi
echo "== pytest (the fast tier: -m 'not slow and not full')"
set +e
"$VENV/bin/python" -m pytest -q -p no:cacheprovider -m "not slow and not full" --durations=25 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "pytest: no tests collected"; rc=0; fi
exit "$rc"
