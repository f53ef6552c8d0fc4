"""The exception tree of pdnsm-rs (defined in the Rust core, re-exported here).

PdnsmError
 +-- DeckError            invalid input: deck key, mesh, parameter (CLI exit 2)
 |    +-- MeshError
 |    +-- TimeStepError
 |    +-- UnsupportedError
 +-- InstabilityError     the run blew up (CLI exit 1)
 +-- InterruptedError     stopped by a signal (CLI exit 130/143)
 +-- OutputError          a results file could not be written mid-run, e.g. a full disk (CLI exit 1)

``OutputError`` is the Python layer's own (the core writes no files); the others are the core's.
"""

import os as _os
from typing import Optional as _Optional


from pdnsm_rs._core import (  # noqa: F401
    DeckError,
    InstabilityError,
    InterruptedError,
    MeshError,
    PdnsmError,
    TimeStepError,
    UnsupportedError,
)



class OutputError(PdnsmError):
    """A results file could not be written during a run (a full disk, a directory made read-only).

    ``file`` is the file, ``step`` the master step, ``errno`` the OS error number. What was
    written before stays (history rows, the last good checkpoint), and the summary records the
    error when there is room for it (docs/design.md §4.5)."""

    def __init__(self, file: "str | _os.PathLike[str] | None", step: int, cause: OSError) -> None:
        self.file = None if file is None else _os.fspath(file)
        self.step = int(step)
        self.errno: _Optional[int] = cause.errno
        what = cause.strerror or str(cause)
        code = f" [Errno {cause.errno}]" if cause.errno is not None else ""
        super().__init__(f"cannot write {self.file or 'a results file'} at step {self.step}: {what}{code}")


__all__ = [
    "PdnsmError",
    "DeckError",
    "MeshError",
    "TimeStepError",
    "UnsupportedError",
    "InstabilityError",
    "InterruptedError",
    "OutputError",
]
