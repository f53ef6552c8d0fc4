"""Parameter studies: one deck, the product of a few keys' values, each as its own run (issue 16).

:func:`sweep` is the API (``pdnsm_rs.sweep``, CLI ``pdnsm sweep``). A sweep:

1. reads the overrides (:mod:`pdnsm_rs.sweep_plan`: :func:`parse_set` for the CLI's ``--set
   KEY=V1,V2``; dotted deck keys with ``[i]`` for arrays of tables, e.g. ``load[0].increment``;
   values are TOML values, a bare word a string) and checks every key against the core's key
   table (:data:`pdnsm_rs.deck_schema.DECK_KEYS`);
2. builds the deck of every combination (:func:`plan`) and validates each one with the code of
   ``pdnsm validate`` (:func:`pdnsm_rs.deck.build_deck`): any problem is a
   :class:`DeckError` naming the run and the key, and nothing runs;
3. runs each deck as ``pdnsm run RUN/deck.toml --out RUN --threads 1 --quiet`` in a process of its
   own (:mod:`pdnsm_rs.sweep_child`), ``jobs`` at a time, on a
   :class:`concurrent.futures.ThreadPoolExecutor` (one thread per child process) or on any
   executor given (``mpi4py.futures`` under MPI: ``pdnsm sweep --mpi``);
4. writes ``sweep.csv`` (:mod:`pdnsm_rs.sweep_table`; one row per run, rewritten atomically after
   every run) and ``sweep.png`` (:mod:`pdnsm_rs.sweep_plot`), and ``sweep.json`` (what the sweep
   is, for ``--resume``).

A failing run does not stop the others: its row says ``failed`` and why. SIGINT/SIGTERM (Ctrl-C)
stops the sweep cleanly: no run starts after it, every running child gets the signal and writes
its checkpoint, the CSV and figure are written, and :class:`~pdnsm_rs.signals.RunInterrupted` is
raised (the CLI exits 130/143). ``resume=True`` (``--resume``) skips the runs that finished,
continues the interrupted ones from their checkpoints and starts the others.

Layout of a sweep directory::

    sweep.json              the deck, the keys and values, the runs (names and values)
    sweep.csv               one row per run (see CSV_COLUMNS)
    sweep.png               each load against the varied parameter; the load-displacement curves
    <run name>/deck.toml    the run's deck (the original with its values set)
    <run name>/run.log      the child's stdout and stderr
    <run name>/...          the run's results directory (docs/design.md §4.3)
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import signal
import sys
from pathlib import Path
from typing import Any, Callable, Optional

from pdnsm_rs.deck import Deck, load_deck
from pdnsm_rs.errors import DeckError
from pdnsm_rs.files import atomic_write, check_output_dir
from pdnsm_rs.progress import progress_bar
from pdnsm_rs.signals import RunInterrupted, SignalGuard
from pdnsm_rs.sweep_child import Children, guarded, run_one, run_status
from pdnsm_rs.sweep_plan import (
    KeyPath,
    Run,
    format_value,
    parse_key,
    parse_set,
    parse_values,
    plan,
    run_deck_text,
    toml_text,
)
from pdnsm_rs.sweep_plot import plot_sweep
from pdnsm_rs.sweep_table import CSV_COLUMNS, LOAD_KEYS, STATUSES, csv_text, echo_line, read_sweep, row_from_dir, table

__all__ = [
    "CSV_COLUMNS",
    "KeyPath",
    "LOAD_KEYS",
    "STATUSES",
    "Run",
    "default_out",
    "format_value",
    "mpi_executor",
    "parse_key",
    "parse_set",
    "parse_values",
    "plan",
    "plot_sweep",
    "read_sweep",
    "run_one",
    "sweep",
    "toml_text",
]


def default_out(deck: Deck) -> Path:
    """A sweep's directory when none is given: ``results/<deck stem>_sweep``."""
    return Path("results") / f"{deck.stem}_sweep"


def sweep(
    deck,
    params: dict[str, list[Any]],
    *,
    jobs: Optional[int] = None,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    max_steps: Optional[int] = None,
    progress: bool = True,
    executor: Optional[cf.Executor] = None,
    plot: bool = True,
    echo: Any = None,
):
    """Run ``deck`` (a :class:`Deck` or a path) over the product of ``params`` (``{key:
    [values]}``), each run in its own process with one thread, ``jobs`` at a time (default: the
    cores); return the table of runs (a pandas DataFrame when pandas is installed, else a list of
    dicts with the columns of ``sweep.csv``).

    ``out`` is the sweep directory (default ``results/<deck stem>_sweep``); ``resume`` skips the
    runs that finished there and continues the interrupted ones; ``max_steps`` overrides
    ``analysis.max_steps`` of every run; ``progress`` shows a tqdm bar over the runs (notebook or
    terminal); ``executor`` runs the runs instead of the local pool (e.g.
    ``mpi4py.futures.MPIPoolExecutor()``: a signal then stops only the runs not yet started);
    ``echo`` (the CLI's) is called with one line per finished run.

    Raises :class:`DeckError` (nothing run) for a bad key or value or an output directory that
    cannot be written, and :class:`RunInterrupted` on SIGINT/SIGTERM after the running runs have
    written their checkpoints and the CSV is written. Failed runs do not raise: their rows say
    ``failed``."""
    if not isinstance(deck, Deck):
        deck = load_deck(deck)
    runs = plan(deck, params)
    keys = list(runs[0].values) if runs else []
    out_dir = Path(out) if out is not None else default_out(deck)
    if jobs is None:
        jobs = os.cpu_count() or 1
    if int(jobs) < 1:
        raise DeckError(f"sweep: jobs = {jobs}: expected a positive integer")
    _write_meta(out_dir, deck, runs, resume, max_steps)
    rows, specs = _prepare_runs(out_dir, runs, resume, max_steps)
    order = [r.name for r in runs]

    def write_csv() -> None:
        atomic_write(out_dir / "sweep.csv", lambda f: f.write(csv_text(keys, [rows[n] for n in order]).encode()))

    write_csv()
    bar = progress_bar(len(runs), progress, initial=len(runs) - len(specs), unit="run", desc="sweep")

    def finished(name: str, res: dict[str, Any]) -> None:
        rows[name].update(res)
        write_csv()
        if bar is not None:
            bar.update(1)
        if echo is not None:
            line = echo_line(rows[name])
            bar.write(line) if bar is not None else echo(line)

    try:
        stop = _execute(specs, finished, int(jobs), executor)
    finally:
        if bar is not None:
            bar.close()
    write_csv()
    cols = ["run", *keys, *CSV_COLUMNS]
    table_rows = [{c: rows[n].get(c) for c in cols} for n in order]
    if plot:
        try:
            plot_sweep(out_dir, keys, table_rows)
        except Exception as e:  # a figure must never lose the results
            print(f"pdnsm: warning: sweep figure failed: {e}", file=sys.stderr)
    if stop is not None:
        raise RunInterrupted(stop)
    return table(table_rows)


def _write_meta(out_dir: Path, deck: Deck, runs: list[Run], resume: bool, max_steps: Optional[int]) -> None:
    """Check the sweep directory and write ``sweep.json``; with ``resume``, DeckError if the
    directory holds another sweep."""
    check_output_dir(out_dir)
    meta = {
        "deck": str(deck.source),
        "runs": [{"name": r.name, "values": r.values} for r in runs],
        "max_steps": max_steps,
    }
    meta_path = out_dir / "sweep.json"
    if resume and meta_path.exists():
        try:
            old = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise DeckError(f"{meta_path}: cannot read the sweep to resume ({e})") from None
        if old.get("runs") != json.loads(json.dumps(meta["runs"])) or old.get("max_steps") != max_steps:
            raise DeckError(
                f"{meta_path}: --resume: this directory holds another sweep (other keys, values or "
                f"max_steps); use another --out or the same --set values"
            )
    atomic_write(meta_path, lambda f: f.write((json.dumps(meta, indent=2) + "\n").encode()))


def _prepare_runs(
    out_dir: Path, runs: list[Run], resume: bool, max_steps: Optional[int]
) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]]]:
    """Every run's directory and deck.toml: the CSV rows (by run name), and the specs of the
    runs to run (:func:`run_one`); with ``resume`` the runs that finished keep their results."""
    rows: dict[str, dict[str, Any]] = {}
    specs = []
    for r in runs:
        d = out_dir / r.name
        d.mkdir(parents=True, exist_ok=True)
        row = {"run": r.name, **r.values}
        if resume and run_status(d) == "done":
            row.update(row_from_dir(d))
            row.update(status="ok", exit_code=0)
            rows[r.name] = row
            continue
        atomic_write(d / "deck.toml", lambda f, r=r: f.write(run_deck_text(r).encode()))
        rows[r.name] = {**row, "status": "not run"}
        specs.append(
            {"name": r.name, "dir": str(d), "deck": str(d / "deck.toml"), "resume": bool(resume), "max_steps": max_steps, "python": sys.executable}
        )
    return rows, specs


def _execute(
    specs: list[dict[str, Any]],
    finished: Callable[[str, dict[str, Any]], None],
    jobs: int,
    executor: Optional[cf.Executor],
) -> Optional[int]:
    """Run ``specs`` on ``executor`` (or ``jobs`` local threads, one child process each), calling
    ``finished(name, row)`` as each ends; the signal that stopped the sweep, or None. After a
    SIGINT/SIGTERM no run starts and every running child gets the signal (once)."""
    children = Children()
    local = executor is None
    pool = cf.ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="pdnsm-sweep") if local else executor
    signals = SignalGuard()  # notes the first signal (never raises: the loop below stops the runs)
    signals.install()

    def submit(spec):
        if local:
            return pool.submit(guarded, {**spec, "_register": children.register}, children)
        return pool.submit(run_one, spec)

    try:
        futures = {submit(s): s["name"] for s in specs}
        pending = set(futures)
        while pending:
            try:
                done, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            except KeyboardInterrupt:  # a KeyboardInterrupt from outside our handler (no main thread)
                signals.pending = signals.pending or signal.SIGINT
                done = set()
            if signals.pending is not None and children.stopping is None:
                children.stop(signals.pending)
                for f in pending:
                    f.cancel()
            for f in done:
                if f.cancelled():
                    continue
                try:
                    res = f.result()
                except Exception as e:  # the executor failed, not the run
                    res = {"status": "failed", "error": f"{type(e).__name__}: {e}"}
                finished(futures[f], res)
            pending = {f for f in pending if not f.cancelled()}
    finally:
        if local:
            pool.shutdown(wait=True, cancel_futures=True)
        signals.restore()
    return signals.pending


def mpi_executor():
    """The executor of ``pdnsm sweep --mpi``: mpi4py's ``MPICommExecutor`` on ``COMM_WORLD``
    (root rank 0), a context manager that gives the executor on the root and None on the other
    ranks, which serve the runs until the root leaves it. Under ``mpirun -n K`` the K − 1 other
    ranks run the runs. :class:`DeckError` (exit 2) when mpi4py cannot be imported."""
    try:
        from mpi4py import MPI  # type: ignore[import-not-found]
        from mpi4py.futures import MPICommExecutor  # type: ignore[import-not-found]
    except ImportError as e:
        raise DeckError(
            f"pdnsm sweep --mpi: mpi4py cannot be imported ({e}); install an MPI library and "
            "mpi4py, or run the sweep without --mpi on this machine"
        ) from None
    return MPICommExecutor(MPI.COMM_WORLD, root=0)
