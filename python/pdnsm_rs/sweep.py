"""Parameter studies: one deck, the product of a few keys' values, each as its own run (issue 16).

:func:`sweep` is the API (``pdnsm_rs.sweep``, CLI ``pdnsm sweep``). A sweep:

1. reads the overrides (:func:`parse_set` for the CLI's ``--set KEY=V1,V2``; dotted deck keys with
   ``[i]`` for arrays of tables, e.g. ``load[0].increment``; values are TOML values, a bare word a
   string) and checks every key against the core's key table (:data:`pdnsm_rs.deck_schema.DECK_KEYS`);
2. builds the deck of every combination (:func:`plan`) and validates each one with the code of
   ``pdnsm validate`` (:func:`pdnsm_rs.deck.parse_deck`'s validation): any problem is a
   :class:`DeckError` naming the run and the key, and nothing runs;
3. runs each deck as ``pdnsm run RUN/deck.toml --out RUN --threads 1 --quiet`` in a process of its
   own, ``jobs`` at a time, on a :class:`concurrent.futures.ThreadPoolExecutor` (one thread per
   child process) or on any executor given (``mpi4py.futures`` under MPI: ``pdnsm sweep --mpi``);
4. writes ``sweep.csv`` (one row per run, rewritten atomically after every run) and ``sweep.png``
   (:func:`plot_sweep`), and ``sweep.json`` (what the sweep is, for ``--resume``).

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
import copy
import csv
import io
import itertools
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from pdnsm_rs.deck import Deck, build_deck, load_deck
from pdnsm_rs.deck_schema import DECK_KEYS
from pdnsm_rs.errors import DeckError
from pdnsm_rs.output import atomic_write, read_history, read_summary
from pdnsm_rs.run import check_output_dir
from pdnsm_rs.signals import RunInterrupted
from pdnsm_rs.summary import brief

__all__ = [
    "CSV_COLUMNS",
    "LOAD_KEYS",
    "Run",
    "parse_set",
    "parse_values",
    "plan",
    "plot_sweep",
    "read_sweep",
    "sweep",
    "toml_text",
]

#: The summary.json loads of a run that the CSV and the figure show (docs/design.md §4.3).
LOAD_KEYS = ("first_failure_load", "elastic_limit_load", "ultimate_load", "collapse_load", "final_load")
#: The CSV's columns after the run name and the varied keys (one column per key, in order given).
CSV_COLUMNS = (
    "status",
    "exit_code",
    "steps",
    *LOAD_KEYS,
    "final_displacement",
    "failure_mode",
    "wall_time_s",
    "resumed_from",
    "error",
)
#: The CSV's ``status`` values: ``ok`` (the run finished), ``failed`` (it exited non-zero, or
#: wrote an error), ``interrupted`` (a signal stopped it: resume it), ``not run`` (the sweep was
#: stopped before it started).
STATUSES = ("ok", "failed", "interrupted", "not run")

_ARRAY_SECTIONS = frozenset(
    name for name, f in Deck.model_fields.items() if typing.get_origin(f.annotation) is list
)
_KEY_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?(?:\.([A-Za-z_][A-Za-z0-9_]*))?$")
_BARE_WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_.+\-]*$")


# --------------------------------------------------------------------------------------------------
# keys and values


@dataclass(frozen=True)
class KeyPath:
    """A deck key: ``section.key``, ``section[i].key`` or a top-level ``key``."""

    text: str
    section: str
    index: Optional[int]
    key: Optional[str]

    @property
    def table_path(self) -> str:
        """The path in the core's key table (no index): ``load.increment``."""
        return self.section if self.key is None else f"{self.section}.{self.key}"


def parse_key(text: str, source: str = "--set") -> KeyPath:
    """Check ``text`` against the deck's key table; :class:`DeckError` naming it if unknown."""
    t = text.strip()
    m = _KEY_RE.match(t)
    if not m:
        raise DeckError(f"{source}: {text!r}: not a deck key (section.key, or section[i].key for an array of tables)")
    sec, idx, key = m.group(1), m.group(2), m.group(3)
    kp = KeyPath(t, sec, None if idx is None else int(idx), key)
    if kp.table_path not in DECK_KEYS:
        import difflib

        near = difflib.get_close_matches(kp.table_path, list(DECK_KEYS), n=1)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise DeckError(f"{source}: {t}: unknown deck key{hint}; the keys are in docs/deck.md")
    if sec in _ARRAY_SECTIONS and kp.index is None:
        raise DeckError(f"{source}: {t}: [[{sec}]] is an array of tables: give its index, e.g. {sec}[0].{key}")
    if sec not in _ARRAY_SECTIONS and kp.index is not None:
        raise DeckError(f"{source}: {t}: [{sec}] is a table, not an array of tables: drop the [{kp.index}]")
    return kp


def _split_top(text: str) -> list[str]:
    """Split at the commas outside brackets and quotes."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def parse_values(key: str, text: str) -> list[Any]:
    """``V1,V2,...`` as TOML values (a bare word such as ``nsm`` is a string); DeckError naming
    ``key`` for an empty list or an empty value."""
    if not text.strip():
        raise DeckError(f"--set {key}: no values (give KEY=V1,V2,...)")
    values = []
    for tok in _split_top(text):
        tok = tok.strip()
        if not tok:
            raise DeckError(f"--set {key}={text}: an empty value in the list")
        try:
            values.append(tomllib.loads(f"v = {tok}")["v"])
        except tomllib.TOMLDecodeError:
            if _BARE_WORD.match(tok):
                values.append(tok)
            else:
                raise DeckError(f"--set {key}: {tok!r} is not a TOML value") from None
    return values


def parse_set(items: list[str]) -> dict[str, list[Any]]:
    """The CLI's ``--set KEY=V1,V2`` items as ``{key: [values]}`` (keys checked, in order given)."""
    out: dict[str, list[Any]] = {}
    for item in items:
        if "=" not in item:
            raise DeckError(f"--set {item}: expected KEY=V1,V2,...")
        key, _, text = item.partition("=")
        kp = parse_key(key, "--set")
        if kp.text in out:
            raise DeckError(f"--set {kp.text}: given twice")
        out[kp.text] = parse_values(kp.text, text)
    return out


def _set(raw: dict, kp: KeyPath, value: Any, source: str) -> None:
    """Set ``kp`` to ``value`` in the deck dict ``raw``."""
    if kp.key is None:
        raw[kp.section] = value
        return
    if kp.section in _ARRAY_SECTIONS:
        items = raw.get(kp.section)
        n = len(items) if isinstance(items, list) else 0
        if kp.index is None or kp.index >= n:
            raise DeckError(f"{source}: {kp.text}: the deck has {n} [[{kp.section}]] table(s)")
        table = items[kp.index]
    else:
        table = raw.setdefault(kp.section, {})
    if not isinstance(table, dict):
        raise DeckError(f"{source}: {kp.text}: [{kp.section}] is not a table in the deck")
    table[kp.key] = value


# --------------------------------------------------------------------------------------------------
# the runs


def _fmt_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_fmt_value(x) for x in v) + "]"
    return str(v)


def _short_names(keys: list[str]) -> list[str]:
    """The last component of each key (``critical_stretch``), or the whole path where two keys
    share it."""
    last = [k.split(".")[-1] for k in keys]
    return [ls if last.count(ls) == 1 else k for k, ls in zip(keys, last)]


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+\-]", "_", text)


@dataclass
class Run:
    """One run of a sweep: its name (the results directory's), its values, its deck."""

    name: str
    values: dict[str, Any]
    deck: Deck
    raw: dict = field(repr=False, default_factory=dict)


def plan(deck: Deck, params: dict[str, list[Any]]) -> list[Run]:
    """The runs of ``deck`` over the product of ``params`` (``{key: [values]}``), each deck
    validated as ``pdnsm validate`` does. Every problem of every run is collected into one
    :class:`DeckError`, one line each, naming the run and the key; nothing is run."""
    if not params:
        raise DeckError("sweep: no parameter to vary (give --set KEY=V1,V2,...)")
    keys = []
    for k, vals in params.items():
        kp = parse_key(k, "sweep")
        if isinstance(vals, (str, bytes)) or not hasattr(vals, "__iter__"):
            raise DeckError(f"sweep: {kp.text}: expected a list of values, got {vals!r}")
        vals = list(vals)
        if not vals:
            raise DeckError(f"sweep: {kp.text}: an empty list of values")
        keys.append((kp, vals))
    short = _short_names([kp.text for kp, _ in keys])
    runs: list[Run] = []
    errors: list[str] = []
    seen: dict[str, int] = {}
    for combo in itertools.product(*[vals for _, vals in keys]):
        values = {kp.text: v for (kp, _), v in zip(keys, combo)}
        name = _safe("__".join(f"{s}={_fmt_value(v)}" for s, v in zip(short, combo)))
        if name in seen:
            seen[name] += 1
            name = f"{name}__{seen[name]}"
        else:
            seen[name] = 1
        raw = deck.toml_dict()
        label = f"sweep run {name}"
        try:
            for (kp, _), v in zip(keys, combo):
                _set(raw, kp, v, f"{label}: {deck.source}")
            run_deck = build_deck(raw, deck.source, deck.base_dir)
        except DeckError as e:
            errors += [f"{label}: {line}" for line in str(e).splitlines()]
            continue
        runs.append(Run(name, values, run_deck, raw))
    if errors:
        raise DeckError("\n".join(dict.fromkeys(errors)))
    return runs


# --------------------------------------------------------------------------------------------------
# a deck as TOML (the run's deck.toml)


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_\-]+", k) else json.dumps(k)


def _toml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_scalar(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_scalar(x)}" for k, x in v.items()) + "}"
    raise DeckError(f"a deck value of type {type(v).__name__} cannot be written as TOML: {v!r}")


def toml_text(raw: dict) -> str:
    """A deck dict (top-level values, tables, arrays of tables) as TOML text that
    :func:`tomllib.loads` reads back to the same dict."""
    top, tables = [], []
    for k, v in raw.items():
        if isinstance(v, dict):
            tables.append(f"\n[{_toml_key(k)}]")
            tables += [f"{_toml_key(kk)} = {_toml_scalar(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                tables.append(f"\n[[{_toml_key(k)}]]")
                tables += [f"{_toml_key(kk)} = {_toml_scalar(vv)}" for kk, vv in item.items()]
        else:
            top.append(f"{_toml_key(k)} = {_toml_scalar(v)}")
    return "\n".join(top + tables) + "\n"


def _run_deck_text(run: Run) -> str:
    raw = copy.deepcopy(run.raw)
    mesh = raw.get("mesh")
    if isinstance(mesh, dict) and isinstance(mesh.get("file"), str):
        p = Path(mesh["file"])
        if not p.is_absolute():  # the run's deck lives elsewhere: anchor the mesh file
            mesh["file"] = str(((run.deck.base_dir or Path.cwd()) / p).resolve())
    return toml_text(raw)


# --------------------------------------------------------------------------------------------------
# one run in a child process


def _run_status(run_dir: Path) -> str:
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


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run as ``pdnsm run`` in a child process; the row of its CSV line.

    ``spec``: ``name``, ``dir``, ``deck`` (the path of its deck.toml), ``resume`` (bool),
    ``max_steps`` (or None), ``python`` (the interpreter). A plain function of plain data, so that
    any executor (threads, ``mpi4py.futures``) can run it; ``_register`` (local runs only) is
    called with the child's Popen handle, so that a signal can be forwarded to it."""
    run_dir = Path(spec["dir"])
    cmd = [spec.get("python") or sys.executable, "-m", "pdnsm_rs", "run", str(spec["deck"]), "--threads", "1", "--quiet"]
    resumed = False
    if spec.get("resume") and _run_status(run_dir) == "resumable":
        cmd += ["--resume", str(run_dir)]
        resumed = True
    else:
        cmd += ["--out", str(run_dir)]
    if spec.get("max_steps") is not None:
        cmd += ["--max-steps", str(int(spec["max_steps"]))]
    register = spec.get("_register")
    t0 = time.perf_counter()
    log_path = run_dir / "run.log"
    try:
        log = open(log_path, "wb")  # noqa: SIM115 - closed below
    except OSError as e:
        return {"status": "failed", "exit_code": None, "error": f"cannot write {log_path}: {e.strerror or e}"}
    try:
        env = dict(os.environ)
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
    row = _row_from_dir(run_dir)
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


def _row_from_dir(run_dir: Path) -> dict[str, Any]:
    """The CSV row of a run from its summary.json (empty if there is none)."""
    try:
        s = read_summary(run_dir) or {}
    except (OSError, ValueError):
        s = {}
    row: dict[str, Any] = {k: s.get(k) for k in ("steps", *LOAD_KEYS, "final_displacement", "failure_mode")}
    row["wall_time_s"] = s.get("wall_time_s")
    row["resumed_from"] = s.get("resumed_from")
    err = s.get("error")
    if isinstance(err, dict):
        err = err.get("message") or json.dumps(err)
    row["error"] = err
    if s.get("interrupted"):
        row["status"] = "interrupted"
    return {k: v for k, v in row.items() if v is not None}


# --------------------------------------------------------------------------------------------------
# the sweep


class _Children:
    """The running child processes of a local sweep, and whether the sweep is stopping."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.procs: set[subprocess.Popen] = set()
        self.stopping: Optional[int] = None

    def register(self, proc: subprocess.Popen, remove: bool = False) -> bool:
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


def _default_out(deck: Deck) -> Path:
    return Path("results") / f"{deck.stem}_sweep"


def _table(rows: list[dict[str, Any]]):
    """The rows as a pandas DataFrame when pandas is installed, else the list itself."""
    try:
        import pandas as pd  # type: ignore[import-not-found]
    except ImportError:
        return rows
    return pd.DataFrame(rows)


def _csv_text(keys: list[str], rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = ["run", *keys, *CSV_COLUMNS]
    w.writerow(cols)
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            if v is None:
                cells.append("")
            elif isinstance(v, float):
                cells.append(repr(v))
            elif isinstance(v, (list, dict)):
                cells.append(json.dumps(v))
            else:
                cells.append(str(v))
        w.writerow(cells)
    return buf.getvalue()


def read_sweep(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read ``sweep.csv`` (a file or a sweep directory) into a list of dicts, numbers as numbers
    (the varied keys' cells read back as TOML values)."""
    p = Path(path)
    if p.is_dir():
        p = p / "sweep.csv"
    with open(p, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    out = []
    for r in rows:
        d: dict[str, Any] = {}
        for k, v in r.items():
            if v == "" or v is None:
                d[k] = None
            elif k in ("run", "status", "failure_mode", "error"):
                d[k] = v
            else:
                try:
                    d[k] = tomllib.loads(f"v = {v}")["v"]
                except tomllib.TOMLDecodeError:
                    d[k] = v
        out.append(d)
    return out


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
    out_dir = Path(out) if out is not None else _default_out(deck)
    check_output_dir(out_dir)
    if jobs is None:
        jobs = os.cpu_count() or 1
    if int(jobs) < 1:
        raise DeckError(f"sweep: jobs = {jobs}: expected a positive integer")
    jobs = int(jobs)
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

    rows: dict[str, dict[str, Any]] = {}
    specs = []
    for r in runs:
        d = out_dir / r.name
        d.mkdir(parents=True, exist_ok=True)
        row = {"run": r.name, **r.values}
        if resume and _run_status(d) == "done":
            row.update(_row_from_dir(d))
            row.update(status="ok", exit_code=0)
            rows[r.name] = row
            continue
        atomic_write(d / "deck.toml", lambda f, r=r: f.write(_run_deck_text(r).encode()))
        rows[r.name] = {**row, "status": "not run"}
        specs.append(
            {"name": r.name, "dir": str(d), "deck": str(d / "deck.toml"), "resume": bool(resume), "max_steps": max_steps, "python": sys.executable}
        )
    order = [r.name for r in runs]

    def write_csv() -> None:
        atomic_write(out_dir / "sweep.csv", lambda f: f.write(_csv_text(keys, [rows[n] for n in order]).encode()))

    write_csv()
    children = _Children()
    local = executor is None
    pool = cf.ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="pdnsm-sweep") if local else executor
    bar = _progress(len(runs), progress, initial=len(runs) - len(specs))
    stop: list[int] = []
    old_handlers: dict[int, Any] = {}

    def handler(signum, frame):  # noqa: ARG001 - signal API
        if not stop:
            stop.append(signum)

    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                old_handlers[s] = signal.signal(s, handler)
            except (ValueError, OSError):  # pragma: no cover
                pass

    def submit(spec):
        if local:
            spec = {**spec, "_register": children.register}
            return pool.submit(_guarded, spec, children)
        return pool.submit(run_one, spec)

    futures = {}
    try:
        futures = {submit(s): s["name"] for s in specs}
        pending = set(futures)
        while pending:
            try:
                done, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            except KeyboardInterrupt:  # a KeyboardInterrupt from outside our handler (no main thread)
                stop.append(signal.SIGINT)
                done = set()
            if stop and children.stopping is None:
                children.stop(stop[0])
                for f in pending:
                    f.cancel()
            for f in done:
                name = futures[f]
                if f.cancelled():
                    continue
                try:
                    res = f.result()
                except Exception as e:  # the executor failed, not the run
                    res = {"status": "failed", "error": f"{type(e).__name__}: {e}"}
                rows[name].update(res)
                write_csv()
                if bar is not None:
                    bar.update(1)
                if echo is not None:
                    line = _echo_line(rows[name])
                    bar.write(line) if bar is not None else echo(line)
            pending = {f for f in pending if not f.cancelled()}
    finally:
        if local:
            pool.shutdown(wait=True, cancel_futures=True)
        for s, h in old_handlers.items():
            try:
                signal.signal(s, h)
            except (ValueError, OSError):  # pragma: no cover
                pass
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
    if stop:
        raise RunInterrupted(stop[0])
    return _table(table_rows)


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


def _guarded(spec: dict[str, Any], children: _Children) -> dict[str, Any]:
    if children.stopping is not None:
        return {"status": "not run"}
    return run_one(spec)


def _echo_line(row: dict[str, Any]) -> str:
    bits = [f"{row['run']}: {row.get('status')}"]
    loads = brief(row, ("steps", "elastic_limit_load", "ultimate_load", "final_load"))
    if loads:
        bits.append(loads)
    if row.get("error"):
        bits.append(f"error: {row['error']}")
    return ", ".join(bits)


def _progress(total: int, enabled: bool, initial: int = 0):
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    if "ipykernel" not in sys.modules and not sys.stderr.isatty():
        return None
    return tqdm(total=total, initial=initial, unit="run", desc="sweep")


# --------------------------------------------------------------------------------------------------
# the figure


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_sweep(out_dir: str | os.PathLike[str], keys: list[str], rows: list[dict[str, Any]]) -> Path:
    """``sweep.png``: left, each load of :data:`LOAD_KEYS` against the first varied key (one line
    per combination of the other keys; categories when the values are not numbers); right, the
    load-displacement curves of every run (from its history.csv), labelled by their values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    key = keys[0]
    xs_all = list(dict.fromkeys(r.get(key) for r in rows))
    numeric = _numeric(xs_all)
    pos = {v: i for i, v in enumerate(xs_all)}
    others = keys[1:]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(_fmt_value(r.get(k)) for k in others), []).append(r)
    markers = {"first_failure_load": "v", "elastic_limit_load": "o", "ultimate_load": "s", "collapse_load": "x", "final_load": "^"}
    for gi, (g, rs) in enumerate(groups.items()):
        tag = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in zip(others, g))
        for li, lk in enumerate(LOAD_KEYS):
            pts = [(r.get(key), r.get(lk)) for r in rs if isinstance(r.get(lk), (int, float))]
            if not pts:
                continue
            pts.sort(key=lambda p: p[0] if numeric else pos[p[0]])
            x = [p[0] if numeric else pos[p[0]] for p in pts]
            y = [p[1] / 1e3 for p in pts]
            ax.plot(x, y, marker=markers[lk], color=f"C{li}", linestyle="-" if gi == 0 else "--",
                    label=lk.replace("_", " ") + (f" ({tag})" if tag else ""))
    if not numeric:
        ax.set_xticks(range(len(xs_all)), [_fmt_value(v) for v in xs_all])
    ax.set_xlabel(key)
    ax.set_ylabel("load (kN)")
    ax.set_title("loads of the runs")
    if ax.lines:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    for i, r in enumerate(rows):
        try:
            h = read_history(out_dir / str(r["run"]))
        except (OSError, ValueError):
            continue
        if len(h.get("load", [])) == 0:
            continue
        label = ", ".join(f"{k.split('.')[-1]}={_fmt_value(r.get(k))}" for k in keys)
        if r.get("status") != "ok":
            label += f" ({r.get('status')})"
        ax2.plot(h["displacement"] * 1e3, h["load"] / 1e3, color=f"C{i % 10}", label=label)
    ax2.set_xlabel("loaded displacement (mm)")
    ax2.set_ylabel("load (kN)")
    ax2.set_title("load-displacement curves")
    if ax2.lines:
        ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "sweep.png"
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
    return path
