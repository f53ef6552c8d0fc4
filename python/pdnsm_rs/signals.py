"""SIGINT/SIGTERM during a run: stop cleanly, between two chunks of steps (docs/design.md §4.3).

:class:`SignalGuard` is installed by the run loop (:class:`pdnsm_rs.run.RunLoop`) for the duration
of a run. While the core advances, a signal raises :class:`RunInterrupted` at once: the core's
``check_signals`` (every ``chunk`` steps, GIL released in between) turns it into an error between
two steps, with the model in a consistent state. Elsewhere (policy, recording, writing) the signal
is only noted, and the loop raises it at the end of its post-chunk work, so that no file is left
half-written. The CLI exits 128 + signal number (130 SIGINT, 143 SIGTERM).
"""

from __future__ import annotations

import signal
import threading
from typing import Any, Optional

__all__ = ["RunInterrupted", "SignalGuard"]


class RunInterrupted(KeyboardInterrupt):
    """The run was stopped by a signal (SIGINT or SIGTERM). ``exit_code`` = 128 + signal number."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        try:
            self.signame = signal.Signals(self.signum).name
        except ValueError:  # pragma: no cover
            self.signame = f"signal {self.signum}"
        super().__init__(self.signame)


class SignalGuard:
    """SIGINT/SIGTERM handlers for the duration of a run (main thread only).

    While the core advances (``in_advance``) the handler raises :class:`RunInterrupted` at once:
    the core's ``check_signals`` turns it into an error between two chunks of steps, with the model
    in a consistent state. Elsewhere (recording, policy, writing) it only notes the signal, and the
    loop raises at the end of the post-chunk work (:meth:`raise_pending`), so that no file is left
    half-written."""

    def __init__(self) -> None:
        self.in_advance = False
        self.pending: Optional[int] = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum, frame) -> None:  # noqa: ARG002 - signal API
        if self.in_advance:
            self.in_advance = False
            raise RunInterrupted(signum)
        if self.pending is None:
            self.pending = signum

    def install(self) -> None:
        """Install the handlers (a no-op outside the main thread, where KeyboardInterrupt still works)."""
        if threading.current_thread() is not threading.main_thread():
            return  # signal.signal works only in the main thread; KeyboardInterrupt still works
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[s] = signal.signal(s, self._handler)
            except (ValueError, OSError):  # pragma: no cover - embedded interpreters
                pass

    def restore(self) -> None:
        """Put back the handlers that were there before :meth:`install`."""
        for s, h in self._old.items():
            try:
                signal.signal(s, h)
            except (ValueError, OSError):  # pragma: no cover
                pass
        self._old.clear()

    def raise_pending(self) -> None:
        """Raise :class:`RunInterrupted` for a signal noted outside the core's advance."""
        if self.pending is not None:
            s, self.pending = self.pending, None
            raise RunInterrupted(s)
