"""Files a run or a sweep writes: atomic writes, and the check of a results directory before the
first file goes into it (docs/design.md §4.5).

Pure Python: :class:`~pdnsm_rs.output.ResultWriter` (a run) and :mod:`pdnsm_rs.sweep` (a sweep
directory) call :func:`check_output_dir` as they start writing.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

__all__ = ["PROBE_BYTES", "atomic_write", "check_output_dir", "named_os_error"]

#: Bytes the output-directory check writes (and removes): a disk without this much room fails it.
PROBE_BYTES = 1 << 16

_UMASK = os.umask(0)  # read once at import (os has no getter), restored at once
os.umask(_UMASK)


def check_output_dir(path: str | os.PathLike[str]) -> Path:
    """Create the results directory ``path`` (with its parents) and write, fsync and remove a
    small probe file in it, so that a directory that cannot be created or written, or a full disk,
    is found before anything is written: :class:`~pdnsm_rs.errors.DeckError` naming the directory
    (CLI exit 2)."""
    p = Path(path)
    what = "create"
    try:
        if p.exists() and not p.is_dir():
            _refuse(f"{p}: the output directory is a file")
        p.mkdir(parents=True, exist_ok=True)
        what = "write to"
        fd, tmp = tempfile.mkstemp(prefix=".pdnsm-probe-", dir=p)
        try:
            os.write(fd, b"\0" * PROBE_BYTES)
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(tmp)
    except OSError as e:
        _refuse(f"{p}: cannot {what} the output directory: {e.strerror or e}")
    return p


def _refuse(message: str) -> None:
    # imported here: the rest of this module (and output.py) works without the compiled core
    from pdnsm_rs.errors import DeckError

    raise DeckError(message) from None


def named_os_error(e: OSError, path: str | os.PathLike[str]) -> OSError:
    """``e`` with ``path`` as its file name (a failed ``write`` on an open file names none; a
    temporary file's name would mislead): the error a run reports (docs/design.md §4.5)."""
    if e.filename is not None and Path(os.fsdecode(e.filename)) == Path(path):
        return e
    named = OSError(e.errno, e.strerror or str(e), os.fspath(path))
    named.__cause__ = e
    return named


def atomic_write(
    path: str | os.PathLike[str], write: Callable[[IO[bytes]], None], *, fsync: bool = False
) -> Path:
    """Write ``path`` atomically: ``write(f)`` fills a temporary file in the same directory, which then
    replaces ``path`` with :func:`os.replace`, so readers see either the old or the new file, never a
    partial one (also after SIGKILL). On a failure (a full disk) the old file is kept, the
    temporary one removed, and the OSError names ``path``."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise named_os_error(e, path) from None
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise named_os_error(e, path) from None
        raise
    return path
