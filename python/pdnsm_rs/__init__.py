"""pdnsm-rs: cracking in structures with peridynamics coupled to the numerical substructure method.

Public API (docs/design.md §4.4): :func:`load_deck`, :func:`run` (-> :class:`Result` with ``.summary``,
``.history``, ``.out``), :func:`sweep` (a parameter study, -> its table of runs), the exception types, and the core classes for scripting
(:class:`Model`, :func:`build_model`).
"""

import os as _os

# numpy's OpenBLAS threads spin in the background and steal a core from the PD threads; pdnsm does
# no large BLAS work, so keep BLAS single-threaded unless the user chose otherwise (set before numpy
# is first imported).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from pdnsm_rs._core import Model, __version__  # noqa: E402
from pdnsm_rs.errors import (
    DeckError,
    InstabilityError,
    InterruptedError,
    MeshError,
    OutputError,
    PdnsmError,
    TimeStepError,
    UnsupportedError,
)


def load_deck(path):
    """Read and validate a TOML deck (see ``docs/deck.md``); raises DeckError naming every bad key."""
    from pdnsm_rs.deck import load_deck as _load

    return _load(path)


# The run-loop module is imported here, once, so that the name ``pdnsm_rs.run`` stays the function
# below (a first ``import pdnsm_rs.run`` elsewhere would otherwise rebind it to the module).
from pdnsm_rs import run as _run_module  # noqa: E402


def run(deck, out=None, progress=True, threads=None, max_steps=None, **kwargs):
    """Run a deck (a :class:`pdnsm_rs.deck.Deck` or a path) and write its results directory."""
    if not hasattr(deck, "analysis"):
        deck = load_deck(deck)
    return _run_module.run(deck, out=out, progress=progress, threads=threads, max_steps=max_steps, **kwargs)


# The same for ``pdnsm_rs.sweep`` (the module; the function of that name follows).
from pdnsm_rs import sweep as _sweep_module  # noqa: E402


def sweep(deck, params, jobs=None, out=None, resume=False, max_steps=None, progress=True, executor=None):
    """Run a deck over the product of ``params`` (``{"peridynamics.critical_stretch": [6e-5, 8e-5]}``),
    each run in its own process with one thread, ``jobs`` at a time; returns the table of runs (a
    pandas DataFrame when pandas is installed, else a list of dicts). See :mod:`pdnsm_rs.sweep`."""
    return _sweep_module.sweep(
        deck, params, jobs=jobs, out=out, resume=resume, max_steps=max_steps, progress=progress, executor=executor
    )


def build_model(deck, threads=None):
    """The core :class:`Model` of a deck, for scripting."""
    from pdnsm_rs.build import build_model as _build

    return _build(deck, threads)


__all__ = [
    "__version__",
    "load_deck",
    "run",
    "sweep",
    "build_model",
    "Model",
    "PdnsmError",
    "DeckError",
    "MeshError",
    "TimeStepError",
    "UnsupportedError",
    "InstabilityError",
    "InterruptedError",
    "OutputError",
]
