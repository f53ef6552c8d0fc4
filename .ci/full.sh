#!/usr/bin/env bash
# The full tier of the tests, after the README's test command (.ci/test.sh) has built and installed
# the wheel into its venv: the Rust tests marked `#[ignore = "full tier ..."]` (long runs; tests
# named `measure_*` are measurements, not checks, and are skipped), the fuzz properties with 768
# more cases each (256 in the test command) and `pytest -m full` (the
# whole-deck bitwise guards, restarts through breakage, the softening example, the full-resolution
# comparisons). .ci/run runs it; a contributor may run it too: `bash .ci/full.sh`.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
VENV=${PDNSM_VENV:-.venv-test}
test -x "$VENV/bin/python" || { echo "$VENV: run the README's test command (bash .ci/test.sh) first"; exit 1; }
echo "== cargo test: the full tier (--ignored, measurements skipped)"
cargo test --workspace --profile ci -- --ignored --skip measure_
# 768 more random cases of each fuzz property: with the test command's 256, CI draws the 1024
# that it drew in one run before the tiers (proptest seeds every run afresh)
echo "== cargo test: the fuzz properties with 768 more cases each (the test command runs 256)"
PROPTEST_CASES=768 cargo test --workspace --profile ci --test fuzz_builders
echo "== pytest: the full tier (-m full)"
set +e
"$VENV/bin/python" -m pytest -q -p no:cacheprovider -n 2 --dist loadfile -m full --durations=25 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "pytest: no tests collected"; rc=0; fi
exit "$rc"
