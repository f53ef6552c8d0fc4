#!/usr/bin/env bash
# Install MPI and pdnsm-rs built with the `mpi` feature into the active Python environment
# (README "MPI", issue 15). One command, from the repository root:
#
#     bash scripts/install-mpi.sh [--profile PROFILE]
#
# 1. the distribution's Open MPI (Debian/Ubuntu: libopenmpi-dev openmpi-bin, and libclang-dev for
#    the binding's build) when `mpicc` or libclang is missing (apt-get, with sudo when not root);
# 2. the wheel built with `--features python,mpi` (maturin; `--auditwheel skip`: the wheel links
#    the system's libmpi instead of bundling it), installed with its dependencies as
#    `pip install .` does. PROFILE is a cargo profile: `release` (default) or `ci` (the
#    lighter build of CI, no fat LTO);
# 3. mpi4py, for `pdnsm sweep --mpi` (its runs spread over the ranks).
#
# Python: $VIRTUAL_ENV's when one is active, else $PYTHON or python3. After it:
#     mpirun -n 2 pdnsm run examples/case1.toml         (as root: --allow-run-as-root, or export
#     OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; more ranks than cores:
#     --oversubscribe)
set -euo pipefail
cd "$(dirname "$0")/.."
profile=release
while [ $# -gt 0 ]; do
    case "$1" in
        --profile) profile=${2:?--profile needs a cargo profile}; shift 2 ;;
        *) echo "install-mpi.sh: unknown argument $1 (usage: install-mpi.sh [--profile PROFILE])" >&2; exit 2 ;;
    esac
done
if [ -n "${VIRTUAL_ENV:-}" ]; then py="$VIRTUAL_ENV/bin/python"; else py=${PYTHON:-python3}; fi

have_libclang() { ldconfig -p 2>/dev/null | grep -q 'libclang[-.0-9]*\.so' || ls /usr/lib/llvm-*/lib/libclang*.so* >/dev/null 2>&1; }
if ! command -v mpicc >/dev/null 2>&1 || ! command -v mpirun >/dev/null 2>&1 || ! have_libclang; then
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "install-mpi.sh: no mpicc/mpirun/libclang and no apt-get: install an MPI library (Open MPI or MPICH, with mpicc) and libclang, then rerun" >&2
        exit 1
    fi
    sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
    echo "== apt-get install libopenmpi-dev openmpi-bin libclang-dev"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq libopenmpi-dev openmpi-bin libclang-dev >/dev/null
fi
echo "== MPI: $(mpirun --version 2>/dev/null | head -n 1)"
"$py" -m pip install -q "maturin>=1.5,<2"
wheels=$(mktemp -d)
trap 'rm -rf "$wheels"' EXIT
echo "== build the wheel with the mpi feature (profile $profile)"
CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$PWD/target/mpi} "$py" -m maturin build -q --profile "$profile" \
    --features python,mpi --auditwheel skip -i "$py" -o "$wheels"
whl=$(ls "$wheels"/*.whl)
"$py" -m pip install -q --force-reinstall --no-deps "$whl"
"$py" -m pip install -q "$whl"
# mpi4py (built against the same MPI by its mpicc): `pdnsm sweep --mpi` runs its runs on the ranks
"$py" -m pip install -q "mpi4py>=3.1"
"$py" -c "import pdnsm_rs._core as c; assert c.mpi_available(); print('pdnsm_rs with MPI installed into', __import__('sys').prefix)"
