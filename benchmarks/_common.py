"""What the benchmark and validation scripts share: where things are, which machine, deck building,
child-process timing, medians, the JSON report.

Each script in benchmarks/ prints one JSON object (docs/performance.md, docs/validation.md) and
imports its helpers from here (``sys.path`` gets this folder first, as running a script does):

- :func:`machine`: CPU, load average, git commit, the core library's file hash;
- decks: :func:`deck_dict` (an example deck as a dict), :func:`apply` (override sections),
  :func:`dump_toml`, :func:`make_deck` (a validated deck from a dict); or on the text of a deck
  file, :func:`deck_text` / :func:`write_deck` (``max_steps`` and ``method`` replaced);
- timing: :func:`run_child` (wall, CPU and peak RSS of a child), :func:`run_cli` (``pdnsm run`` in a
  child, with its summary), :func:`interleaved` (repeats taken round-robin so that machine noise
  hits every configuration alike), :func:`stats` (median, min, max, spread);
- crack paths: :func:`near_fraction` (the share of one run's cracked particles within a radius
  of another's);
- :func:`emit`: the report on stdout, :func:`progress`: one line of it on stderr as it comes.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, Optional, TypeVar

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
PYTHON = sys.executable
CLI = [PYTHON, "-m", "pdnsm_rs"]

K = TypeVar("K")

# --------------------------------------------------------------------------------------------
# the machine


def machine() -> dict[str, Any]:
    """Which machine, which code: CPU model and count, load average, git commit, core library."""
    model = platform.processor() or "?"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        m = re.search(r"^Model name:\s*(.+)$", out, re.M)
        if m:
            model = m.group(1).strip()
    except OSError:
        pass
    commit = None
    dirty = None
    try:
        commit = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        st = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--", "rust"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        dirty = bool(st.strip())
    except (OSError, subprocess.CalledProcessError):
        pass
    core = None
    try:
        import pdnsm_rs._core as c

        p = Path(c.__file__)
        core = {
            "file": p.name,
            "sha256_12": hashlib.sha256(p.read_bytes()).hexdigest()[:12],
            "mtime": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(p.stat().st_mtime)),
            "version": getattr(c, "__version__", None),
        }
    except Exception as e:  # pragma: no cover - reported, not fatal
        core = {"error": str(e)}
    return {
        "cpu_model": model,
        "cpus": os.cpu_count(),
        "loadavg": list(os.getloadavg()),
        "git_commit": commit,
        "rust_tree_dirty": dirty,
        "core": core,
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


# --------------------------------------------------------------------------------------------
# decks as dicts


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def dump_toml(d: dict) -> str:
    """A minimal TOML writer for decks (scalars, arrays, tables, arrays of tables)."""
    out = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, (dict, list)) or (
        isinstance(v, list) and not (v and isinstance(v[0], dict)))]
    for k, v in d.items():
        if isinstance(v, dict):
            out.append(f"\n[{k}]")
            out += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                out.append(f"\n[[{k}]]")
                out += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(out) + "\n"


def deck_dict(case: str) -> dict:
    """``examples/<case>.toml`` as a dict."""
    with open(EXAMPLES / f"{case}.toml", "rb") as f:
        return tomllib.load(f)


def apply(d: dict, changes: dict) -> dict:
    """A copy of deck dict ``d`` with ``changes`` ({section: {key: value}} merged into the
    section, or {section: value} replacing it)."""
    d = copy.deepcopy(d)
    for sec, kv in changes.items():
        if isinstance(kv, dict):
            d.setdefault(sec, {}).update(kv)
        else:
            d[sec] = kv
    return d


def make_deck(d: dict, source: str):
    """The validated deck of dict ``d`` (relative paths from examples/), named ``source``."""
    from pdnsm_rs.deck import parse_deck

    return parse_deck(dump_toml(d), source=source, base_dir=EXAMPLES)


# --------------------------------------------------------------------------------------------
# decks as text (for the CLI in a child)


def deck_text(deck: Path, max_steps: Optional[int] = None, method: Optional[str] = None) -> str:
    """The deck's text, optionally with ``analysis.max_steps`` / ``analysis.method`` replaced."""
    text = deck.read_text(encoding="utf-8")
    if max_steps is not None:
        text, n = re.subn(r"(?m)^max_steps\s*=.*$", f"max_steps = {int(max_steps)}", text)
        if n != 1:
            raise SystemExit(f"{deck}: cannot find one 'max_steps =' line to replace")
    if method is not None:
        text, n = re.subn(r'(?m)^method\s*=\s*"[a-z]+"', f'method = "{method}"', text)
        if n != 1:
            raise SystemExit(f"{deck}: cannot find one 'method =' line to replace")
    return text


def write_deck(
    deck: Path, where: Path, max_steps: Optional[int] = None, method: Optional[str] = None
) -> Path:
    """A copy of ``deck`` (edited as :func:`deck_text`) in ``where``; returns its path."""
    if max_steps is None and method is None:
        return deck
    where.mkdir(parents=True, exist_ok=True)
    p = where / f"{deck.stem}_{method or 'deck'}_{max_steps or 'full'}.toml"
    p.write_text(deck_text(deck, max_steps, method), encoding="utf-8")
    return p


# --------------------------------------------------------------------------------------------
# timing


def run_child(cmd: list[str], cwd: Path = ROOT) -> dict[str, Any]:
    """Run ``cmd``; wall time, exit code, user/system CPU and peak RSS of that child (os.wait4)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, cwd=str(cwd), stdout=out, stderr=err)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout = out.read().decode(errors="replace")
        stderr = err.read().decode(errors="replace")
    if p.returncode != 0:
        raise SystemExit(f"command failed ({p.returncode}): {' '.join(cmd)}\n{stderr[-2000:]}")
    return {
        "wall_s": wall,
        "user_s": ru.ru_utime,
        "sys_s": ru.ru_stime,
        "max_rss_mb": ru.ru_maxrss / 1024.0,  # Linux: kilobytes
        "stdout": stdout,
    }


#: The summary.json entries :func:`run_cli` keeps (docs/design.md §4.3).
CLI_SUMMARY_KEYS = (
    "method",
    "steps",
    "wall_time_s",
    "threads",
    "pd_nodes",
    "bonds",
    "broken_bonds",
    "first_failure_load",
    "elastic_limit_load",
    "ultimate_load",
    "final_load",
    "failure_mode",
    "time_step",
    "solver",
    "scheme",
    "substructure_residual_max",
)


def run_cli(deck: Path, out: Path, threads: Optional[int], method: Optional[str] = None) -> dict[str, Any]:
    """``pdnsm run DECK --out OUT --quiet [--threads N] [--method M]`` as a child, with its summary."""
    cmd = CLI + ["run", str(deck), "--out", str(out), "--quiet"]
    if threads is not None:
        cmd += ["--threads", str(threads)]
    if method is not None:
        cmd += ["--method", method]
    r = run_child(cmd)
    r.pop("stdout")
    s = json.loads((out / "summary.json").read_text())
    r["summary"] = {k: s.get(k) for k in CLI_SUMMARY_KEYS}
    return r


def interleaved(repeats: int, configs: Iterable[K], measure: Callable[[K], Any]) -> dict[K, list[Any]]:
    """``measure(c)`` for every config ``c``, ``repeats`` times, round-robin (all configs once,
    then again), so that machine noise hits every configuration alike; the results by config."""
    configs = list(configs)
    out: dict[K, list[Any]] = {c: [] for c in configs}
    for _ in range(repeats):
        for c in configs:
            out[c].append(measure(c))
    return out


def stats(values: list[float]) -> dict[str, float]:
    """Median, min, max and relative spread ((max - min) / median) of a list of timings."""
    med = statistics.median(values)
    return {
        "median": med,
        "min": min(values),
        "max": max(values),
        "spread": (max(values) - min(values)) / med if med else 0.0,
        "n": len(values),
    }


# --------------------------------------------------------------------------------------------
# crack paths


def near_fraction(a: list, b: list, radius: float) -> Optional[float]:
    """Fraction of the points of ``a`` within ``radius`` of a point of ``b`` (None if ``a`` is empty)."""
    if not a:
        return None
    if not b:
        return 0.0
    import numpy as np

    pa, pb = np.asarray(a), np.asarray(b)
    d = np.min(np.hypot(pa[:, None, 0] - pb[None, :, 0], pa[:, None, 1] - pb[None, :, 1]), axis=1)
    return float(np.mean(d <= radius * (1 + 1e-9)))


# --------------------------------------------------------------------------------------------
# the report


def emit(report: dict[str, Any]) -> None:
    """Print the script's JSON report (indented) on stdout."""
    print(json.dumps(report, indent=2))


def progress(row: dict[str, Any]) -> None:
    """One finished row of the report, on one line of stderr (to follow a long run)."""
    print(json.dumps(row), file=sys.stderr)
