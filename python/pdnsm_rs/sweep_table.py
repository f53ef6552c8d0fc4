"""A sweep's table: ``sweep.csv`` (one row per run, from its summary.json), read back by
:func:`read_sweep`, and the line a finished run prints.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tomllib
from pathlib import Path
from typing import Any

from pdnsm_rs.output import read_summary
from pdnsm_rs.summary import brief

__all__ = ["CSV_COLUMNS", "LOAD_KEYS", "STATUSES", "csv_text", "echo_line", "read_sweep", "row_from_dir", "table"]

#: The summary.json loads of a run that the CSV and the figure show (docs/design.md §4.3).
LOAD_KEYS = (
    "first_softening_load",
    "first_failure_load",
    "elastic_limit_load",
    "ultimate_load",
    "collapse_load",
    "final_load",
)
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


def row_from_dir(run_dir: Path) -> dict[str, Any]:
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


def table(rows: list[dict[str, Any]]):
    """The rows as a pandas DataFrame when pandas is installed, else the list itself."""
    try:
        import pandas as pd  # type: ignore[import-not-found]
    except ImportError:
        return rows
    return pd.DataFrame(rows)


def csv_text(keys: list[str], rows: list[dict[str, Any]]) -> str:
    """``sweep.csv``: the run, the varied ``keys``, :data:`CSV_COLUMNS`; floats at full precision."""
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


def echo_line(row: dict[str, Any]) -> str:
    """The line of a finished run: its name, status, steps and loads (``1549.41 N``), error."""
    bits = [f"{row['run']}: {row.get('status')}"]
    loads = brief(row, ("steps", "elastic_limit_load", "ultimate_load", "final_load"))
    if loads:
        bits.append(loads)
    if row.get("error"):
        bits.append(f"error: {row['error']}")
    return ", ".join(bits)
