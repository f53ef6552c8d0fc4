"""Runs over MPI ranks (issue 15): ``mpirun -n K pdnsm run DECK`` (or ``srun``).

SPMD with a replicated master (docs/design.md "MPI", docs/decisions.md "MPI"): every rank builds
the same model from the same deck and runs the same run loop; the core steps on each rank only the
substructures that rank owns and exchanges their answers after each master step
(``_core.Model.distribute``), so that every result is bitwise that of one process. Rank 0 writes
the results and prints; the other ranks write nothing (a private scratch directory, removed at the
end) and print nothing.

The core (``_core.mpi_init``) owns MPI_Init; :func:`init` calls it once when the process was started
by an MPI launcher and registers MPI_Finalize with :mod:`atexit`. Outside a launcher nothing is
initialised and :func:`world` is None: a plain one-process run.
"""

from __future__ import annotations

import atexit
import os
import pickle
from dataclasses import dataclass
from typing import Any, Optional

from pdnsm_rs import _core
from pdnsm_rs.errors import UnsupportedError

__all__ = ["World", "init", "is_root", "launched", "launcher_size", "without_launcher", "world"]

#: Environment variables an MPI launcher sets in every rank (Open MPI's mpirun, PMI/PMIx as in
#: MPICH's mpiexec and Slurm's srun): (variable of the rank count, or of the rank).
LAUNCHER_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "PMI_RANK")

#: Prefixes of the variables an MPI launcher (Open MPI / PRRTE / PMIx, MPICH's Hydra, Intel MPI)
#: gives its ranks; a child process that inherits them takes itself for a rank.
LAUNCHER_PREFIXES = ("OMPI_", "OPAL_", "PRTE_", "PMIX_", "PMI_", "HYDRA_", "HYD_", "MPI_LOCAL", "I_MPI_")


def without_launcher(env: dict[str, str]) -> dict[str, str]:
    """``env`` without an MPI launcher's variables (:data:`LAUNCHER_PREFIXES`): the environment
    of a child process that must run on its own, e.g. a sweep's ``pdnsm run`` started by a rank of
    ``pdnsm sweep --mpi``, whose own :func:`init` would otherwise see an MPI launch."""
    return {k: v for k, v in env.items() if not k.startswith(LAUNCHER_PREFIXES)}


@dataclass(frozen=True)
class World:
    """MPI_COMM_WORLD as the run loop sees it."""

    rank: int
    size: int

    @property
    def root(self) -> bool:
        """Whether this is rank 0 (the one that writes and prints)."""
        return self.rank == 0

    def all_gather(self, obj: Any) -> list[Any]:
        """Every rank's ``obj`` (picklable), in rank order, on every rank."""
        return [pickle.loads(b) for b in _core.mpi_all_gather(pickle.dumps(obj))]

    def any(self, flag: bool) -> bool:
        """Whether ``flag`` is true on any rank."""
        return any(self.all_gather(bool(flag)))

    def from_root(self, obj: Any) -> Any:
        """Rank 0's ``obj`` on every rank."""
        return self.all_gather(obj if self.root else None)[0]

    def abort(self, code: int) -> None:
        """End every rank of the job with ``code`` (MPI_Abort)."""
        _core.mpi_abort(int(code))


_WORLD: Optional[World] = None


def launched() -> bool:
    """Whether this process was started by an MPI launcher (mpirun, mpiexec, srun with PMI)."""
    return any(v in os.environ for v in LAUNCHER_VARS)


def launcher_size() -> int:
    """The rank count the launcher announces (1 when it does not say)."""
    for v in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE"):
        try:
            return max(1, int(os.environ[v]))
        except (KeyError, ValueError):
            continue
    return 1


def init() -> Optional[World]:
    """Initialise MPI once when launched by an MPI launcher; the :class:`World`, or None for a
    one-process run. Launched with more than one rank by a build without the ``mpi`` feature:
    :class:`UnsupportedError` (each rank would otherwise repeat the whole run)."""
    global _WORLD
    if _WORLD is not None or not launched():
        return _WORLD
    if not _core.mpi_available():
        if launcher_size() > 1:
            raise UnsupportedError(
                f"started by an MPI launcher with {launcher_size()} ranks, but this pdnsm_rs was built "
                "without MPI: install it with `bash scripts/install-mpi.sh`"
            )
        return None
    # A rank waiting in an exchange yields its core instead of spinning (Open MPI busy-polls by
    # default): on a machine with other work, a spinning rank takes the core the rank it waits
    # for needs (docs/performance.md "MPI"; the thread team's stepping aside, issue 16). The
    # user's own setting wins.
    os.environ.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")
    rank, size = _core.mpi_init()
    atexit.register(_core.mpi_finalize)
    _WORLD = World(rank=int(rank), size=int(size))
    return _WORLD


def world() -> Optional[World]:
    """The :class:`World` after :func:`init`, or None (one process)."""
    return _WORLD


def is_root() -> bool:
    """Whether this process prints and writes: rank 0, or a one-process run."""
    return _WORLD is None or _WORLD.root
