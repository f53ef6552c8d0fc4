"""The results directory of a run (docs/design.md §4.3), written from plain numpy arrays.

Pure Python (numpy; the VTU files are written directly by :mod:`pdnsm_rs.vtk`, and the tests read
them back with meshio).
It never touches the Rust core, so it can be tested, and a results directory can be re-read, without
the extension. Every file that a reader may open while the run is
still going (or after it was killed, even with SIGKILL) is kept valid at all times:

- ``history.csv`` gets one full row per record, flushed immediately;
- ``fields.pvd`` (the ParaView index) is rewritten through a temporary file + :func:`os.replace`
  *after* the record's ``.vtu`` files are complete, so it never lists a half-written file;
- ``summary.json``, ``final_state.npz`` and ``snapshots.npz`` are written the same atomic way.

Layout written by :class:`ResultWriter`::

    history.csv          step,time,load,displacement,broken_bonds,max_damage,substructures
    summary.json         the run summary (docs/design.md §4.3), JSON-safe (NaN -> null)
    final_state.npz      pd_x (N,2), pd_u (N,2), pd_damage (N,), fe_nodes (M,2), fe_u (M,2), fe_elements (E,4)
    snapshots.npz        per record k: x_<k> (N_k,2) float32, damage_<k> (N_k,) float32,
                         replaced_<k> (E,) uint8; and step, time, load, displacement (R,),
                         fe_nodes (M,2), fe_elements (E,4), title (0-d str)
    fields.pvd           ParaView collection: part 0 = PD particles, part 1 = FE mesh, timestep = load
    fields/pd_<k>.vtu    PD particles (vertex cells; point data damage, displacement (N,3))
    fields/fe_<k>.vtu    FE master mesh (quad cells; point data displacement (M,3); cell data replaced)

``<k>`` is the 0-based record index, zero-padded to six digits.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any, Optional

import numpy as np

from pdnsm_rs.files import atomic_write, check_output_dir, named_os_error
from pdnsm_rs.vtk import points3, pvd_bytes, write_vtu

__all__ = [
    "HISTORY_COLUMNS",
    "ResultWriter",
    "atomic_write",
    "check_output_dir",
    "json_safe",
    "named_os_error",
    "read_history",
    "read_snapshots",
    "read_summary",
    "write_summary",
]

#: Columns of ``history.csv``, in order (docs/design.md §4.3).
HISTORY_COLUMNS: tuple[str, ...] = (
    "step",
    "time",
    "load",
    "displacement",
    "broken_bonds",
    "max_damage",
    "substructures",
)
#: history.csv columns written and read as integers.
INT_COLUMNS = frozenset({"step", "broken_bonds", "substructures"})

#: Files of a previous run in the same directory that a new writer removes (they would mislead).
_STALE_FILES = (
    "summary.json",
    "final_state.npz",
    "snapshots.npz",
    "fields.pvd",
    "load_displacement.png",
    "damage.png",
)


# --------------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------------


def json_safe(obj: Any) -> Any:
    """Convert ``obj`` to plain JSON types: numpy scalars/arrays to Python numbers/lists, NaN and
    infinities to ``None`` (JSON has no NaN), paths to strings, tuples/sets to lists, keys to str."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):  # e.g. np.str_
        return json_safe(obj.item())
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"summary value of type {type(obj).__name__} is not JSON-serialisable: {obj!r}")


def write_summary(out_dir: str | os.PathLike[str], summary: Mapping[str, Any]) -> Path:
    """``<out_dir>/summary.json`` (:func:`json_safe`, atomic, fsynced)."""
    text = json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"
    return atomic_write(Path(out_dir) / "summary.json", lambda f: f.write(text.encode()), fsync=True)


def _fmt(value: Any, integer: bool) -> str:
    """One CSV cell: ints as ints, floats with ``repr`` (shortest round-trip, full precision)."""
    if integer:
        if isinstance(value, (float, np.floating)):
            if not float(value).is_integer():
                raise ValueError(f"expected an integer, got {value!r}")
        return str(int(value))
    return repr(float(value))


def _as_2col(name: str, a: Any, rows: int | None = None) -> np.ndarray:
    """Validate an (n,2) float array (``None`` -> (0,2)); ``rows`` fixes n if given."""
    arr = np.zeros((0, 2)) if a is None else np.asarray(a, dtype=np.float64)
    if arr.size == 0 and arr.ndim != 2:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {arr.shape}")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{name} must have {rows} rows, got {arr.shape[0]}")
    return arr


def _as_1d(name: str, a: Any, rows: int, dtype: Any = np.float64) -> np.ndarray:
    """Validate an (n,) array (``None`` -> zeros when n == 0 only)."""
    if a is None:
        if rows == 0:
            return np.zeros(0, dtype=dtype)
        raise ValueError(f"{name} is required when there are {rows} entries")
    arr = np.asarray(a, dtype=dtype).reshape(-1) if np.ndim(a) <= 1 else np.asarray(a, dtype=dtype)
    if arr.shape != (rows,):
        raise ValueError(f"{name} must have shape ({rows},), got {arr.shape}")
    return arr


def _as_elements(a: Any, n_nodes: int) -> np.ndarray:
    """Validate (E,4) int64 connectivity into ``n_nodes`` nodes (``None`` -> (0,4))."""
    arr = np.zeros((0, 4), dtype=np.int64) if a is None else np.asarray(a)
    if arr.size == 0:
        arr = arr.reshape(0, 4)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"fe_elements must have shape (E, 4), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.all(np.equal(np.mod(arr, 1), 0)):
            raise ValueError("fe_elements must hold integer node indices")
    arr = arr.astype(np.int64)
    if arr.size and (arr.min() < 0 or arr.max() >= n_nodes):
        raise ValueError(f"fe_elements refer to nodes outside 0..{n_nodes - 1}")
    return arr


# --------------------------------------------------------------------------------------------------
# the writer
# --------------------------------------------------------------------------------------------------


class ResultWriter:
    """Writes the results directory of one run, record by record (docs/design.md §4.3).

    Parameters
    ----------
    out_dir
        Results directory (created, and checked by :func:`~pdnsm_rs.files.check_output_dir`:
        :class:`~pdnsm_rs.errors.DeckError` if it cannot be written). Files of a previous run
        with the names above (and the ``fields/pd_*.vtu``, ``fields/fe_*.vtu`` files) are removed
        so that nothing stale is mixed in; ``history.csv`` is truncated.
    vtk
        Write ``fields.pvd`` + ``fields/*.vtu`` (``output.vtk`` of the deck).
    fe_nodes, fe_elements
        The FE master mesh: (M,2) node coordinates in m and (E,4) 0-based connectivity; ``None`` (or
        empty) for a method without a master mesh (``fullpd``).
    title
        The deck title, kept in ``snapshots.npz`` for the plots.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        vtk: bool = True,
        fe_nodes: Any = None,
        fe_elements: Any = None,
        title: str = "",
        extra_columns: Sequence[str] = (),
    ) -> None:
        self.out_dir = Path(out_dir)
        extra = tuple(str(c) for c in extra_columns)
        clash = sorted(set(extra) & set(HISTORY_COLUMNS)) or sorted({c for c in extra if extra.count(c) > 1})
        if clash:
            raise ValueError(f"history columns named twice: {', '.join(clash)}")
        #: The columns of ``history.csv``: :data:`HISTORY_COLUMNS`, then the deck's observations.
        self.columns: tuple[str, ...] = HISTORY_COLUMNS + extra
        self.vtk = bool(vtk)
        self.title = str(title)
        self.fe_nodes = _as_2col("fe_nodes", fe_nodes)
        self.fe_elements = _as_elements(fe_elements, self.fe_nodes.shape[0])
        check_output_dir(self.out_dir)  # before the first file: DeckError for a bad directory
        self.fields_dir = self.out_dir / "fields"
        self._remove_stale()
        if self.vtk:
            self.fields_dir.mkdir(exist_ok=True)
        self._columns: dict[str, list[Any]] = {c: [] for c in self.columns}
        self._pvd_entries: list[tuple[float, int, str]] = []
        self._snap_x: list[np.ndarray] = []
        self._snap_damage: list[np.ndarray] = []
        self._snap_replaced: list[np.ndarray] = []
        self._last: dict[str, np.ndarray] = {}
        self._finished = False
        hist = self.out_dir / "history.csv"
        try:
            self._history_file: IO[str] | None = open(  # noqa: SIM115 - kept open across records
                hist, "w", newline="", encoding="utf-8"
            )
            self._csv = csv.writer(self._history_file, lineterminator="\n")
            self._csv.writerow(self.columns)
            self._history_file.flush()
        except OSError as exc:
            raise named_os_error(exc, hist) from None

    # ---- bookkeeping -----------------------------------------------------------------------------

    def _remove_stale(self) -> None:
        for name in _STALE_FILES:
            (self.out_dir / name).unlink(missing_ok=True)
        if self.fields_dir.is_dir():
            for pattern in ("pd_*.vtu", "fe_*.vtu"):
                for p in self.fields_dir.glob(pattern):
                    p.unlink(missing_ok=True)

    @property
    def records(self) -> int:
        """Number of records written so far."""
        return len(self._columns["step"])

    @property
    def history(self) -> dict[str, np.ndarray]:
        """The columns of ``history.csv`` so far (int64 for counts, float64 otherwise)."""
        return {
            c: np.asarray(v, dtype=np.int64 if c in INT_COLUMNS else np.float64)
            for c, v in self._columns.items()
        }

    # ---- continuing a directory (checkpoint/restart) ---------------------------------------------

    def state(self) -> dict[str, Any]:
        """The records written so far, as plain lists (for a checkpoint): history columns, ParaView
        entries, per-record snapshot arrays and the last record's fields."""
        return {
            "columns": {c: list(v) for c, v in self._columns.items()},
            "pvd_entries": [list(e) for e in self._pvd_entries],
            "snap_x": list(self._snap_x),
            "snap_damage": list(self._snap_damage),
            "snap_replaced": list(self._snap_replaced),
            "last": dict(self._last),
        }

    def continue_from(self, state: Mapping[str, Any]) -> None:
        """Take over the records of :meth:`state` (of an earlier writer of this directory): rewrite
        their ``history.csv`` rows, keep their snapshots and last record, re-list those of their
        ``.vtu`` files that exist in ``fields.pvd``, and rewrite ``snapshots.npz``. Call it on a
        fresh writer, before any :meth:`record`."""
        if self.records:
            raise RuntimeError("ResultWriter.continue_from() called after record()")
        cols = state.get("columns") or {c: [] for c in self.columns}
        missing = [c for c in self.columns if c not in cols]
        if missing:
            raise ValueError(f"the records to continue lack the history columns {', '.join(missing)}")
        assert self._history_file is not None
        for k in range(len(cols["step"])):
            row = [_fmt(cols[c][k], c in INT_COLUMNS) for c in self.columns]
            self._csv.writerow(row)
            for c, cell in zip(self.columns, row):
                self._columns[c].append(int(cell) if c in INT_COLUMNS else float(cell))
        self._history_file.flush()
        self._snap_x = [np.asarray(a) for a in state.get("snap_x", [])]
        self._snap_damage = [np.asarray(a) for a in state.get("snap_damage", [])]
        self._snap_replaced = [np.asarray(a) for a in state.get("snap_replaced", [])]
        self._last = {k: np.asarray(v) for k, v in (state.get("last") or {}).items()}
        if self.vtk:
            entries = [(float(a), int(b), str(c)) for a, b, c in state.get("pvd_entries", [])]
            self._pvd_entries = [e for e in entries if (self.out_dir / e[2]).exists()]
            if self._pvd_entries:
                self._write_pvd()
        self.checkpoint()  # snapshots.npz of the records kept

    # ---- one record ------------------------------------------------------------------------------

    def record(
        self,
        *,
        step: int,
        time: float,
        load: float,
        displacement: float,
        broken_bonds: int,
        max_damage: float,
        substructures: int,
        pd_x: Any = None,
        pd_u: Any = None,
        pd_damage: Any = None,
        fe_u: Any = None,
        replaced: Any = None,
        extra: Optional[Mapping[str, float]] = None,
    ) -> None:
        """Append one record: a row of ``history.csv`` (flushed), the record's ``.vtu`` files and the
        rewritten ``fields.pvd``.

        ``pd_x`` (N,2) reference positions, ``pd_u`` (N,2) displacements and ``pd_damage`` (N,) of the
        PD particles (N may change between records; ``None`` = no particles); ``fe_u`` (M,2) master
        displacements (required when the writer has a mesh) and ``replaced`` (E,) bool, the elements
        isolated into substructures (``None`` = none); ``extra`` the values of the writer's
        ``extra_columns`` (every one of them). Raises ``ValueError`` on inconsistent shapes and
        ``RuntimeError`` after :meth:`finish`.
        """
        if self._finished:
            raise RuntimeError("ResultWriter.record() called after finish()")
        # Validate everything before writing anything: a bad call leaves the files untouched.
        x = _as_2col("pd_x", pd_x)
        n = x.shape[0]
        if n and pd_u is None:
            raise ValueError("pd_u is required when pd_x has particles")
        u = _as_2col("pd_u", pd_u, rows=n)
        d = _as_1d("pd_damage", pd_damage, n)
        m = self.fe_nodes.shape[0]
        e = self.fe_elements.shape[0]
        if m:
            if fe_u is None:
                raise ValueError("fe_u is required: the writer has an FE mesh")
            fu = _as_2col("fe_u", fe_u, rows=m)
        else:
            fu = np.zeros((0, 2))
        rep = np.zeros(e, dtype=bool) if replaced is None else _as_1d("replaced", replaced, e, dtype=bool)
        values = dict(
            step=step,
            time=time,
            load=load,
            displacement=displacement,
            broken_bonds=broken_bonds,
            max_damage=max_damage,
            substructures=substructures,
        )
        given = dict(extra or {})
        wanted = self.columns[len(HISTORY_COLUMNS) :]
        if sorted(given) != sorted(wanted):
            raise ValueError(f"extra: expected values of {list(wanted)}, got {sorted(given)}")
        values.update({k: float(v) for k, v in given.items()})
        row = [_fmt(values[c], c in INT_COLUMNS) for c in self.columns]

        k = self.records
        assert self._history_file is not None
        try:
            self._csv.writerow(row)
            self._history_file.flush()
        except OSError as exc:
            raise named_os_error(exc, self.out_dir / "history.csv") from None
        for c, cell in zip(self.columns, row):
            self._columns[c].append(int(cell) if c in INT_COLUMNS else float(cell))
        self._snap_x.append(x.astype(np.float32))
        self._snap_damage.append(d.astype(np.float32))
        self._snap_replaced.append(rep.astype(np.uint8))
        self._last = dict(pd_x=x, pd_u=u, pd_damage=d, fe_u=fu)

        if self.vtk:
            self._write_vtk(k, float(load), x, u, d, fu, rep)

    def _write_vtk(
        self,
        k: int,
        load: float,
        x: np.ndarray,
        u: np.ndarray,
        d: np.ndarray,
        fu: np.ndarray,
        rep: np.ndarray,
    ) -> None:
        if x.shape[0]:
            name = f"fields/pd_{k:06d}.vtu"
            self._vtu(
                name,
                points3(x),
                "vertex",
                np.arange(x.shape[0], dtype=np.int64),
                {"damage": d.astype(np.float64), "displacement": points3(u)},
            )
            self._pvd_entries.append((load, 0, name))
        if self.fe_nodes.shape[0] and self.fe_elements.shape[0]:
            name = f"fields/fe_{k:06d}.vtu"
            self._vtu(
                name,
                points3(self.fe_nodes),
                "quad",
                self.fe_elements,
                {"displacement": points3(fu)},
                {"replaced": rep.astype(np.int32)},
            )
            self._pvd_entries.append((load, 1, name))
        self._write_pvd()

    def _vtu(self, name: str, *args: Any) -> None:
        """One .vtu file of a record; a failed write (a full disk) removes the partial file and
        names the file."""
        path = self.out_dir / name
        try:
            write_vtu(path, *args)
        except OSError as exc:
            path.unlink(missing_ok=True)
            raise named_os_error(exc, path) from None

    def _write_pvd(self) -> None:
        """Rewrite the ParaView collection atomically (timestep = load, part 0 = PD, 1 = FE)."""
        data = pvd_bytes(self._pvd_entries)
        # Atomic rename, no fsync: a killed process (even SIGKILL) leaves the old or the new index,
        # both valid; fsync would only guard against power loss and cost a disk flush per record.
        atomic_write(self.out_dir / "fields.pvd", lambda f: f.write(data))

    # ---- snapshots, end of run -------------------------------------------------------------------

    def _snapshot_arrays(self) -> dict[str, np.ndarray]:
        h = self.history
        arrays: dict[str, np.ndarray] = {
            "step": h["step"],
            "time": h["time"],
            "load": h["load"],
            "displacement": h["displacement"],
            "fe_nodes": self.fe_nodes,
            "fe_elements": self.fe_elements,
            "title": np.array(self.title),
        }
        for k, (x, d, r) in enumerate(zip(self._snap_x, self._snap_damage, self._snap_replaced)):
            arrays[f"x_{k}"] = x
            arrays[f"damage_{k}"] = d
            arrays[f"replaced_{k}"] = r
        return arrays

    def checkpoint(self) -> Path:
        """Rewrite ``snapshots.npz`` atomically with every record so far (for ``pdnsm plot`` on an
        interrupted run) and return its path."""
        arrays = self._snapshot_arrays()
        return atomic_write(self.out_dir / "snapshots.npz", lambda f: np.savez(f, **arrays))

    def finish(
        self, summary: Mapping[str, Any], final_state: Mapping[str, Any] | None = None
    ) -> dict[str, Path]:
        """Write ``summary.json``, ``final_state.npz`` and ``snapshots.npz`` (all atomic), close
        ``history.csv`` and return the paths written.

        ``final_state`` holds ``pd_x``, ``pd_u``, ``pd_damage``, ``fe_nodes``, ``fe_u``,
        ``fe_elements`` (extra arrays are kept too). A missing key falls back to the writer's mesh
        (``fe_nodes``, ``fe_elements``) or to the last record (the others), else to an empty array of
        the documented rank, e.g. (0,2). Calling it again rewrites the files.
        """
        if not isinstance(summary, Mapping):
            raise ValueError("summary must be a mapping")
        fs = dict(final_state or {})
        last = self._last
        pd_x = _as_2col("pd_x", fs.pop("pd_x", last.get("pd_x")))
        n = pd_x.shape[0]
        pd_u = _as_2col("pd_u", fs.pop("pd_u", last.get("pd_u") if n else None), rows=n)
        pd_damage = _as_1d("pd_damage", fs.pop("pd_damage", last.get("pd_damage") if n else None), n)
        fe_nodes = _as_2col("fe_nodes", fs.pop("fe_nodes", self.fe_nodes))
        m = fe_nodes.shape[0]
        fe_elements = _as_elements(fs.pop("fe_elements", self.fe_elements), m)
        fe_u_default = last.get("fe_u") if m and m == self.fe_nodes.shape[0] else None
        fe_u_in = fs.pop("fe_u", fe_u_default)
        fe_u = _as_2col("fe_u", fe_u_in if fe_u_in is not None or m else None, rows=m)
        arrays = dict(
            pd_x=pd_x,
            pd_u=pd_u,
            pd_damage=pd_damage,
            fe_nodes=fe_nodes,
            fe_u=fe_u,
            fe_elements=fe_elements,
        )
        arrays.update({str(k): np.asarray(v) for k, v in fs.items()})

        paths = {
            "summary": write_summary(self.out_dir, summary),
            "final_state": atomic_write(self.out_dir / "final_state.npz", lambda f: np.savez(f, **arrays)),
            "snapshots": self.checkpoint(),
            "history": self.out_dir / "history.csv",
        }
        if self.vtk and self._pvd_entries:
            paths["fields"] = self.out_dir / "fields.pvd"
        self.close()
        self._finished = True
        return paths

    def close(self) -> None:
        """Close ``history.csv`` (every row is already on disk). Safe to call twice."""
        if self._history_file is not None:
            self._history_file.close()
            self._history_file = None

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------------
# readers (used by plot.py and tests; tolerant of an interrupted run)
# --------------------------------------------------------------------------------------------------


def read_history(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read ``history.csv`` (a file or a results directory) into columns; a header-only file gives
    empty columns. Cells that do not parse (never written by :class:`ResultWriter`) become NaN."""
    p = Path(path)
    if p.is_dir():
        p = p / "history.csv"
    with open(p, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(io.StringIO(f.read())))
    if not rows:
        raise ValueError(f"{p}: empty history file (no header)")
    header = [h.strip() for h in rows[0]]
    cols: dict[str, list[float]] = {h: [] for h in header}
    for r in rows[1:]:
        if len(r) != len(header):  # a truncated last line from a crash outside the writer
            continue
        for h, v in zip(header, r):
            try:
                cols[h].append(float(v))
            except ValueError:
                cols[h].append(math.nan)
    out: dict[str, np.ndarray] = {}
    for h, v in cols.items():
        a = np.asarray(v, dtype=np.float64)
        if h in INT_COLUMNS and np.all(np.isfinite(a)):
            a = a.astype(np.int64)
        out[h] = a
    return out


def read_summary(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """Read ``summary.json`` (a file or a results directory); ``None`` if it does not exist."""
    p = Path(path)
    if p.is_dir():
        p = p / "summary.json"
    if not p.exists():
        return None
    with open(p, encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, dict):
        raise ValueError(f"{p}: summary is not a JSON object")
    return data


def read_snapshots(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """Read ``snapshots.npz`` (a file or a results directory) into ``load``, ``step``, ``time``,
    ``displacement`` (R,), ``x``/``damage``/``replaced`` (lists of per-record arrays), ``fe_nodes``,
    ``fe_elements`` and ``title``; ``None`` if it does not exist."""
    p = Path(path)
    if p.is_dir():
        p = p / "snapshots.npz"
    if not p.exists():
        return None
    with np.load(p, allow_pickle=False) as z:
        load = np.asarray(z["load"], dtype=np.float64)
        r = load.shape[0]
        out: dict[str, Any] = {
            "load": load,
            "step": np.asarray(z["step"]) if "step" in z else np.arange(r),
            "time": np.asarray(z["time"]) if "time" in z else np.full(r, np.nan),
            "displacement": np.asarray(z["displacement"]) if "displacement" in z else np.full(r, np.nan),
            "fe_nodes": np.asarray(z["fe_nodes"]) if "fe_nodes" in z else np.zeros((0, 2)),
            "fe_elements": np.asarray(z["fe_elements"]) if "fe_elements" in z else np.zeros((0, 4), np.int64),
            "title": str(z["title"]) if "title" in z else "",
            "x": [],
            "damage": [],
            "replaced": [],
        }
        for k in range(r):
            x = np.asarray(z[f"x_{k}"]) if f"x_{k}" in z else np.zeros((0, 2), np.float32)
            out["x"].append(x)
            out["damage"].append(np.asarray(z[f"damage_{k}"]) if f"damage_{k}" in z else np.zeros(x.shape[0]))
            out["replaced"].append(np.asarray(z[f"replaced_{k}"]) if f"replaced_{k}" in z else None)
    return out
