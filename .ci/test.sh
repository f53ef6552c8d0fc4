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
# the background while the Rust tests build and run, so that the two fill both cores; the wheel
# builds in the background while the Rust tests run (from their executables). pytest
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
# a failure before the end waits for the background jobs, so that nothing is left running
fail() { echo "$1"; wait; cat "$lint_log"; exit 1; }
echo "== cargo test: build (--no-run)"
cargo test --workspace --profile ci --no-run --message-format=json-render-diagnostics \
    >target/test-artifacts.json || fail "cargo test: the build failed"
# The test executables, in cargo's order (cargo test runs them the same way: cwd the package root).
mapfile -t test_bins < <(python3 -c '
import json, sys
for line in open(sys.argv[1]):
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["profile"]["test"]:
        print(m["executable"])
' target/test-artifacts.json)
[ "${#test_bins[@]}" -gt 0 ] || fail "cargo test --no-run listed no test executable"
# The wheel builds while the Rust tests run (the build's cores are idle while a test binary
# runs on one or two threads); the tests run from their binaries, since a second cargo
# in the same profile directory would wait for the wheel's lock.
wheel_log=target/wheel.log
wheel() {
    set -e
    python3 -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip
    # the profile `ci`: the same results as `release`, which the users' `pip install .` builds
    # (tests/test_bitwise*.py hold with both)
    MATURIN_PEP517_ARGS="--profile ci" "$VENV/bin/python" -m pip install -q ".[test]"
}
echo "== install into $VENV (the wheel with the cargo profile ci; in the background, log $wheel_log)"
( wheel ) >"$wheel_log" 2>&1 &
wheel_pid=$!
set +e
test_rc=0
# the fuzz properties with 256 cases each here; the full tier runs them with 1024 (.ci/full.sh)
export PROPTEST_CASES=${PROPTEST_CASES:-256}
echo "== cargo test: run (${#test_bins[@]} executables; PROPTEST_CASES=$PROPTEST_CASES)"
for exe in "${test_bins[@]}"; do
    echo "     Running $exe"
    (cd rust && CARGO_MANIFEST_DIR="$PWD" "$exe") || test_rc=1
done
wait "$wheel_pid"
wheel_rc=$?
echo "== cargo test --doc"
cargo test --workspace --profile ci --doc || test_rc=1
wait "$lint_pid"
lint_rc=$?
set -e
cat "$lint_log"
if [ "$lint_rc" -ne 0 ]; then echo "clippy or rustdoc failed"; exit "$lint_rc"; fi
if [ "$test_rc" -ne 0 ]; then echo "cargo test failed"; exit "$test_rc"; fi
cat "$wheel_log"
if [ "$wheel_rc" -ne 0 ]; then echo "the wheel's build or install failed"; exit "$wheel_rc"; fi
echo "== pytest (the fast tier: -m 'not slow and not full', two workers)"
set +e
"$VENV/bin/python" -m pytest -q -p no:cacheprovider -n 2 --dist loadfile -m "not slow and not full" --durations=25 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "pytest: no tests collected"; rc=0; fi
exit "$rc"
