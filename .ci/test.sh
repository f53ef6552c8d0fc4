#!/usr/bin/env bash
# The project's test command (README "Quick start"): lint, Rust tests, build + install the wheel
# into a fresh virtual environment, pytest. Run from the repository root.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
echo "== cargo fmt";    cargo fmt --all --check
echo "== cargo clippy"; cargo clippy --workspace --all-targets -- -D warnings
cargo clippy --workspace --all-targets --features python -- -D warnings
echo "== cargo test";   cargo test --workspace --release
VENV=${PDNSM_VENV:-.venv-test}
echo "== install into $VENV"
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q ".[test]"
echo "== pytest"
set +e
"$VENV/bin/python" -m pytest -q -p no:cacheprovider "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "pytest: no tests collected"; rc=0; fi
exit "$rc"
