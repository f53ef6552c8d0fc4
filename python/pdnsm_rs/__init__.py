"""pdnsm-rs: cracking in structures with peridynamics coupled to the numerical substructure method.

Public API: :func:`load_deck`, :func:`run`, the exception types, and the core classes for scripting.
"""

from pdnsm_rs._core import __version__
from pdnsm_rs.errors import (
    DeckError,
    InstabilityError,
    InterruptedError,
    MeshError,
    PdnsmError,
    TimeStepError,
    UnsupportedError,
)

__all__ = [
    "__version__",
    "PdnsmError",
    "DeckError",
    "MeshError",
    "TimeStepError",
    "UnsupportedError",
    "InstabilityError",
    "InterruptedError",
]
