#!/usr/bin/env bash
# The project's test command (README "Quick start"), what a contributor runs before a commit: lint,
# the Rust tests, build + install the wheel into a fresh virtual environment, pytest's fast tier.
# Run from the repository root. The long tier (`#[ignore]`d Rust tests, `pytest -m full`) is
# .ci/full.sh, which .ci/run runs after this (docs/performance.md §14).
#
# One target directory for every build: the Rust tests and the wheel both use the cargo profile
# `ci` (release without fat LTO, Cargo.toml) and the same features of every shared dependency
# (rust/Cargo.toml), so faer, gemm and nalgebra compile once; the wheel then adds only pyo3 and
# the crate. clippy and rustdoc build the `dev` profile (another lock of the same directory) in
# the background while the Rust tests build and run, so that the two fill both cores. pytest
# runs its tests in two processes (pytest-xdist, a file per worker: module fixtures are built
# once): a test's run seldom keeps both cores busy. Every check runs as before; a failing one
# still fails the run (after the background lint has ended, so that nothing is left running).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
export CARGO_TARGET_DIR="$PWD/target"
echo "== cargo fmt";    cargo fmt --all --check
VENV=${PDNSM_VENV:-.venv-test}
mkdir -p target
lint_log=target/lint.log
lint() {
    set -e
    # one clippy, with the bindings: no code is compiled only without them, and the build without
    # them (the core alone) is cargo test's below
    echo "== cargo clippy"; cargo clippy --workspace --all-targets --features python -- -D warnings
    echo "== cargo doc";    RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet
}
echo "== cargo clippy and cargo doc (in the background, log $lint_log)"
( lint ) >"$lint_log" 2>&1 &
lint_pid=$!
set +e
# the fuzz properties with 256 cases each here; the full tier draws 768 more (.ci/full.sh)
export PROPTEST_CASES=${PROPTEST_CASES:-256}
echo "== cargo test (PROPTEST_CASES=$PROPTEST_CASES)"
cargo test --workspace --profile ci
test_rc=$?
wait "$lint_pid"
lint_rc=$?
set -e
cat "$lint_log"
if [ "$lint_rc" -ne 0 ]; then echo "clippy or rustdoc failed"; exit "$lint_rc"; fi
if [ "$test_rc" -ne 0 ]; then exit "$test_rc"; fi
echo "== install into $VENV (the wheel with the cargo profile ci)"
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
# the profile `ci`: the same results as `release`, which the users' `pip install .` builds
# (tests/test_bitwise*.py hold with both)
MATURIN_PEP517_ARGS="--profile ci" "$VENV/bin/python" -m pip install -q ".[test]"
echo "== pytest (the fast tier: -m 'not slow and not full', two workers)"
set +e
"$VENV/bin/python" -m pytest -q -p no:cacheprovider -n 2 --dist loadfile -m "not slow and not full" --durations=25 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "pytest: no tests collected"; rc=0; fi
exit "$rc"
