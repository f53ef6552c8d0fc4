"""The exception tree of pdnsm-rs (defined in the Rust core, re-exported here).

PdnsmError
 +-- DeckError            invalid input: deck key, mesh, parameter (CLI exit 2)
 |    +-- MeshError
 |    +-- TimeStepError
 |    +-- UnsupportedError
 +-- InstabilityError     the run blew up (CLI exit 1)
 +-- InterruptedError     stopped by a signal (CLI exit 130/143)
"""

from pdnsm_rs._core import (  # noqa: F401
    DeckError,
    InstabilityError,
    InterruptedError,
    MeshError,
    PdnsmError,
    TimeStepError,
    UnsupportedError,
)

__all__ = [
    "PdnsmError",
    "DeckError",
    "MeshError",
    "TimeStepError",
    "UnsupportedError",
    "InstabilityError",
    "InterruptedError",
]
