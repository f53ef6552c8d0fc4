"""One sweep run in a child process: ``pdnsm run RUN/deck.toml --out RUN --threads 1 --quiet``.

:func:`run_one` is a plain function of plain data, so that any executor (the sweep's threads,
``mpi4py.futures``) can run it; :class:`Children` keeps the running children of a local sweep, to
forward a signal to them once.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Optional

from pdnsm_rs.mpi import without_launcher
from pdnsm_rs.output import read_summary
from pdnsm_rs.sweep_table import row_from_dir

__all__ = ["Children", "guarded", "run_one", "run_status"]


def run_status(run_dir: Path) -> str:
    """What a run's directory holds: ``done`` (a summary without error or interrupt),
    ``resumable`` (a checkpoint to continue from), ``fresh`` (neither)."""
    s = None
    try:
        s = read_summary(run_dir)
    except (OSError, ValueError):
        s = None
    if s is not None and not s.get("interrupted") and not s.get("error"):
        return "done"
    if (run_dir / "checkpoint.npz").exists():
        return "resumable"
    return "fresh"


def _command(spec: dict[str, Any], run_dir: Path) -> tuple[list[str], bool]:
    """The child's command line, and whether it resumes from a checkpoint."""
    cmd = [spec.get("python") or sys.executable, "-m", "pdnsm_rs", "run", str(spec["deck"]), "--threads", "1", "--quiet"]
    resumed = False
    if spec.get("resume") and run_status(run_dir) == "resumable":
        cmd += ["--resume", str(run_dir)]
        resumed = True
    else:
        cmd += ["--out", str(run_dir)]
    if spec.get("max_steps") is not None:
        cmd += ["--max-steps", str(int(spec["max_steps"]))]
    return cmd, resumed


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run as ``pdnsm run`` in a child process; the row of its CSV line.

    ``spec``: ``name``, ``dir``, ``deck`` (the path of its deck.toml), ``resume`` (bool),
    ``max_steps`` (or None), ``python`` (the interpreter). ``_register`` (local runs only) is
    called with the child's Popen handle, so that a signal can be forwarded to it."""
    run_dir = Path(spec["dir"])
    cmd, resumed = _command(spec, run_dir)
    register = spec.get("_register")
    t0 = time.perf_counter()
    log_path = run_dir / "run.log"
    try:
        log = open(log_path, "wb")  # noqa: SIM115 - closed below
    except OSError as e:
        return {"status": "failed", "exit_code": None, "error": f"cannot write {log_path}: {e.strerror or e}"}
    try:
        # a run of its own, even when the sweep runs on MPI ranks (pdnsm sweep --mpi)
        env = without_launcher(dict(os.environ))
        env.setdefault("PYTHONUNBUFFERED", "1")
        proc = subprocess.Popen(
            cmd,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,  # a terminal's Ctrl-C reaches the sweep only; it forwards it once
        )
        if register is not None and not register(proc):
            # the sweep was stopped while this child started: stop it at once
            proc.send_signal(signal.SIGINT)
        code = proc.wait()
        if register is not None:
            register(proc, remove=True)
    finally:
        log.close()
    row = row_from_dir(run_dir)
    row["exit_code"] = code
    row.setdefault("wall_time_s", time.perf_counter() - t0)
    if code == 0:
        row["status"] = "ok"
    elif code in (130, 143) or (code < 0 and -code in (signal.SIGINT, signal.SIGTERM)):
        row["status"] = "interrupted"
    else:
        row["status"] = "failed"
        if not row.get("error"):
            row["error"] = _last_line(log_path) or f"exit code {code}"
    if resumed and row.get("resumed_from") is None:
        row["resumed_from"] = "checkpoint"
    return row


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(encoding="utf-8", errors="replace").splitlines()]
    except OSError:
        return ""
    lines = [ln for ln in lines if ln]
    return lines[-1] if lines else ""


class Children:
    """The running child processes of a local sweep, and whether the sweep is stopping."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.procs: set[subprocess.Popen] = set()
        self.stopping: Optional[int] = None

    def register(self, proc: subprocess.Popen, remove: bool = False) -> bool:
        """Add ``proc`` (or with ``remove``, drop it); False when the sweep is stopping."""
        with self.lock:
            if remove:
                self.procs.discard(proc)
                return True
            self.procs.add(proc)
            return self.stopping is None

    def stop(self, signum: int) -> None:
        """Forward ``signum`` to every running child (once), and start no new one."""
        with self.lock:
            if self.stopping is not None:
                return
            self.stopping = signum
            for p in self.procs:
                if p.poll() is None:
                    try:
                        p.send_signal(signum)
                    except OSError:
                        pass


def guarded(spec: dict[str, Any], children: Children) -> dict[str, Any]:
    """:func:`run_one` of a local sweep: ``not run`` once the sweep is stopping."""
    if children.stopping is not None:
        return {"status": "not run"}
    return run_one(spec)
