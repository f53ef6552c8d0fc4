"""Case I end to end (issue 6, Performance 2): `pdnsm run examples/case1.toml` to its stop.

Runs the CLI as a child process, ``--repeats`` times for each thread count, interleaved so that
machine noise hits every configuration alike; reports the median wall time (and min/max), the
loop time the run itself records (summary.json ``wall_time_s``), CPU times and peak RSS of each
child (``os.wait4``). Then profiles one run twice over:

* ``python``: the run in a child under cProfile: imports, deck, model build, Rust stepping
  (``Model.advance``), records (``pd_fields`` + history/VTK writing), finish (npz, summary) and
  plots;
* ``perf``: ``perf record`` of the CLI, its samples grouped into bond loop, ADR, other PD,
  coupling, master, thread pool, Python and libraries, kernel.

``--solvers equilibrium,adr`` times every thread count with each substructure solver
(``peridynamics.solver``, docs/physics.md §5.7) in the same interleaved run and reports
``speedup_vs_adr`` (median wall and loop time of ADR over each solver's, per thread count); the
first solver listed is profiled and also reported as ``by_threads``. Issue 13's measurement is
``--solvers equilibrium,adr --max-steps 51000`` (1.53 kN, just before the equilibrium through-crack).

Prints one JSON object. ``--smoke`` runs a 600-step version (tests/test_benchmarks.py).

    .venv/bin/python benchmarks/case1_timing.py [--repeats 3] [--threads 1,2] [--solvers S,..] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    CLI,
    PYTHON,
    ROOT,
    emit,
    interleaved,
    machine,
    run_child,
    run_cli,
    stats,
    write_deck,
)

# --------------------------------------------------------------------------------------------
# profiles


def _pyprofile_child(deck: Path, out: Path, threads: int, result: Path) -> None:
    """(in a child) Time the imports, then run the deck under cProfile; write the breakdown."""
    t0 = time.perf_counter()
    import importlib

    import pdnsm_rs  # noqa: F401
    from pdnsm_rs.deck import load_deck

    run_mod = importlib.import_module("pdnsm_rs.run")  # the module, not the function pdnsm_rs.run

    t_import = time.perf_counter() - t0
    t1 = time.perf_counter()
    deck_obj = load_deck(deck)
    t_deck = time.perf_counter() - t1

    import cProfile
    import pstats

    prof = cProfile.Profile()
    t2 = time.perf_counter()
    prof.enable()
    res = run_mod.run(deck_obj, out=out, progress=False, threads=threads)
    prof.disable()
    t_run = time.perf_counter() - t2
    st = pstats.Stats(prof)
    cum: dict[str, float] = {}
    for (file, _line, name), (_cc, _nc, _tt, ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
        key = None
        if "advance" in name and "Model" in name:
            key = "rust_advance"
        elif file.endswith("pdnsm_rs/run.py") and name == "record":  # RunLoop.record
            key = "records"
        elif "pd_fields" in name:
            key = "records_pd_fields"
        elif file.endswith("pdnsm_rs/output.py") and name == "_write_vtk":
            key = "records_vtk"
        elif file.endswith("pdnsm_rs/output.py") and name == "finish":
            key = "finish"
        elif name == "plot_results":
            key = "plots"
        elif file.endswith("pdnsm_rs/plot.py") and name == "<module>":
            key = "plots_import"
        elif file.endswith("pdnsm_rs/build.py") and name == "build_model":
            key = "build_model"
        elif file.endswith("pdnsm_rs/output.py") and name == "__init__":
            key = "writer_init"
        if key is not None:
            cum[key] = cum.get(key, 0.0) + ct
    parts = {
        "imports_s": t_import,
        "load_deck_s": t_deck,
        "build_model_s": cum.get("build_model", 0.0),
        "rust_advance_s": cum.get("rust_advance", 0.0),
        "records_s": cum.get("records", 0.0),
        "records_pd_fields_s": cum.get("records_pd_fields", 0.0),
        "records_vtk_s": cum.get("records_vtk", 0.0),
        "finish_s": cum.get("finish", 0.0),
        "plots_s": cum.get("plots", 0.0),
        "plots_import_s": cum.get("plots_import", 0.0),
        "run_total_s": t_run,
    }
    accounted = sum(
        parts[k]
        for k in ("build_model_s", "rust_advance_s", "records_s", "finish_s", "plots_s", "plots_import_s")
    )
    parts["run_other_s"] = t_run - accounted
    parts["steps"] = res.summary["steps"]
    parts["threads"] = threads
    items = [
        kv
        for kv in st.stats.items()  # type: ignore[attr-defined]
        if "importlib" not in kv[0][0] and "<built-in" not in kv[0][2]
    ]
    top = sorted(items, key=lambda kv: -kv[1][3])[:15]
    parts["top_cumulative"] = [
        {"function": f"{Path(f).name}:{ln}:{n}", "cumulative_s": round(v[3], 4), "calls": v[1]}
        for (f, ln, n), v in top
    ]
    result.write_text(json.dumps(parts))


def python_profile(deck: Path, out: Path, threads: int) -> dict[str, Any]:
    """cProfile breakdown of one run, in a child process (fresh imports)."""
    res = out.parent / (out.name + "_pyprofile.json")
    cmd = [PYTHON, str(Path(__file__).resolve()), "--_pyprofile", str(deck), str(out), str(threads), str(res)]
    r = run_child(cmd)
    d = json.loads(res.read_text())
    d["process_wall_s"] = r["wall_s"]
    d["interpreter_start_s"] = r["wall_s"] - d["run_total_s"] - d["imports_s"] - d["load_deck_s"]
    return d


# perf symbol -> category (first match wins); shared objects outside _core go by name
_CORE_RULES = [
    ("adr", ("PdBody::adr", "PdBody::iterate", "pd::adr::update", "pd::kernel::update")),  # the fused ADR update
    ("bond_loop", ("pd::kernel::", "pd::adr::partial")),  # the damping partials ride in the bond chunk
    ("pd_other", ("pdnsm::pd::",)),
    ("coupling", ("pdnsm::coupling::",)),
    ("master", ("pdnsm::fe::",)),
    ("thread_pool", ("pdnsm::par", "rayon", "crossbeam", "Mutex", "futex", "Condvar", "std::thread", "__rust_begin_short_backtrace")),
]


def _category(dso: str, sym: str) -> str:
    if dso.startswith("_core."):
        for cat, keys in _CORE_RULES:
            if any(k in sym for k in keys):
                return cat
        return "core_other"
    if dso.startswith("[kernel"):
        return "kernel"
    if dso.startswith(("libc.", "libm.", "ld-linux", "libgcc")):
        return "libc"
    return "python_and_libraries"  # libpython, numpy, matplotlib, PIL, zlib, pydantic, ...


def perf_profile(deck: Path, out: Path, threads: int, freq: int = 499) -> dict[str, Any]:
    """``perf record`` of one CLI run; samples by category, the top symbols, and CPU seconds."""
    perf = shutil.which("perf")
    if perf is None:
        return {"available": False, "reason": "perf not found"}
    data = out.parent / (out.name + ".perf.data")
    cmd = [perf, "record", "-F", str(freq), "-q", "-o", str(data), "--"] + CLI
    cmd += ["run", str(deck), "--out", str(out), "--quiet", "--threads", str(threads)]
    try:
        r = run_child(cmd)
    except SystemExit as e:
        return {"available": False, "reason": str(e)[:500]}
    rep = subprocess.run(
        [perf, "report", "-i", str(data), "--stdio", "--no-children"]
        + ["--sort", "dso,sym", "-g", "none", "-n"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    line = re.compile(r"^\s*([\d.]+)%\s+(\d+)\s+(\S+)\s+\[(.)\]\s+(.*?)\s*$")
    cats: dict[str, int] = {}
    top = []
    total = 0
    for ln in rep.splitlines():
        m = line.match(ln)
        if not m:
            continue
        n, dso, sym = int(m.group(2)), m.group(3), m.group(5)
        total += n
        c = _category(dso, sym)
        cats[c] = cats.get(c, 0) + n
        if len(top) < 15:
            top.append({"dso": dso, "symbol": sym[:90], "samples": n, "category": c})
    if total == 0:
        return {"available": False, "reason": "no samples parsed", "report_head": rep[:500]}
    data.unlink(missing_ok=True)
    return {
        "available": True,
        "frequency_hz": freq,
        "threads": threads,
        "wall_s": r["wall_s"],
        "samples": total,
        "cpu_s_sampled": total / freq,
        "categories": {
            k: {"samples": v, "share": v / total, "cpu_s": v / freq}
            for k, v in sorted(cats.items(), key=lambda kv: -kv[1])
        },
        "top_symbols": top,
    }


_RUST = ("bond_loop", "adr", "pd_other", "coupling", "master", "thread_pool", "core_other")


def wall_breakdown(py: dict[str, Any], perf: dict[str, Any]) -> dict[str, float]:
    """Wall seconds of one run by part: the Python phases from cProfile, and the Rust stepping
    (``Model.advance``) split by the perf CPU-sample shares of the core's categories."""
    out = {
        "python start + imports": py["interpreter_start_s"] + py["imports_s"] + py["load_deck_s"],
        "build model": py["build_model_s"],
    }
    adv = py["rust_advance_s"]
    cats = perf.get("categories", {}) if perf.get("available") else {}
    rust = {k: cats[k]["samples"] for k in _RUST if k in cats}
    tot = sum(rust.values())
    if tot:
        for k, v in rust.items():
            out[f"rust: {k.replace('_', ' ')}"] = adv * v / tot
    else:
        out["rust: stepping"] = adv
    out["records (VTK, history)"] = py["records_s"]
    out["finish (npz, summary)"] = py["finish_s"]
    out["plots (incl. matplotlib import)"] = py["plots_s"] + py["plots_import_s"]
    out["other python"] = max(0.0, py["run_other_s"])
    return out


def figure(breakdown: dict[str, float], title: str, path: Path) -> None:
    """Horizontal bars of :func:`wall_breakdown`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(breakdown)[::-1]
    vals = [breakdown[n] for n in names]
    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=120)
    colors = ["tab:orange" if n.startswith("rust") else "tab:blue" for n in names]
    ax.barh(names, vals, color=colors)
    for y, v in enumerate(vals):
        ax.text(v, y, f" {v:.2f} s", va="center", fontsize=8)
    ax.set_xlabel("wall time [s]")
    ax.set_title(title, fontsize=9)
    ax.set_xlim(0, max(vals) * 1.25 if vals else 1)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


# --------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--deck", type=Path, default=ROOT / "examples" / "case1.toml")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts (default 1,2)")
    ap.add_argument("--profile-threads", type=int, default=None, help="threads of the profiled runs")
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--figure", type=Path, default=None, help="draw the profile's wall breakdown (PNG)")
    ap.add_argument("--max-steps", type=int, default=None, help="cap analysis.max_steps (a shorter run)")
    ap.add_argument("--smoke", action="store_true", help="600 steps, one repeat, one thread")
    ap.add_argument("--solvers", default="equilibrium", help="comma-separated: equilibrium, adr")
    ap.add_argument("--_pyprofile", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a._pyprofile:
        d, o, t, r = a._pyprofile
        _pyprofile_child(Path(d), Path(o), int(t), Path(r))
        return 0
    threads = [int(t) for t in a.threads.split(",") if t.strip()]
    if any(t < 1 for t in threads) or a.repeats < 1:
        raise SystemExit("--threads and --repeats must be positive")
    max_steps = a.max_steps
    if a.smoke:
        max_steps, a.repeats, threads = 600, 1, [1]
    env = machine()
    with tempfile.TemporaryDirectory(prefix="pdnsm_case1_") as tmp:
        tmpd = Path(tmp)
        solvers = [x.strip() for x in a.solvers.split(",") if x.strip()]
        if not solvers or any(x not in ("equilibrium", "adr") for x in solvers):
            raise SystemExit("--solvers: a comma-separated list of equilibrium and adr")
        base = write_deck(a.deck.resolve(), tmpd, max_steps=max_steps)
        decks = {}
        for sv in solvers:
            text = base.read_text()
            i = text.index("[peridynamics]")
            j = text.index("\n", i) + 1
            decks[sv] = tmpd / f"case1_{sv}.toml"
            decks[sv].write_text(text[:j] + f'solver = "{sv}"\n' + text[j:])
        deck = decks[solvers[0]]
        configs = [(sv, t) for sv in solvers for t in threads]
        count = {c: 0 for c in configs}

        def one(c: tuple[str, int]) -> dict[str, Any]:
            count[c] += 1
            sv, t = c
            return run_cli(decks[sv], tmpd / f"run_{sv}_t{t}_r{count[c] - 1}", t)

        runs_by = interleaved(a.repeats, configs, one)
        runs = {t: runs_by[(solvers[0], t)] for t in threads}
        result: dict[str, Any] = {
            "benchmark": "case1_timing",
            "deck": str(a.deck),
            "max_steps_override": max_steps,
            "smoke": a.smoke,
            "repeats": a.repeats,
            "machine": env,
            "command": "pdnsm run DECK --out TMP --quiet --threads N",
            "by_threads": {},
        }
        def block(rs: list[dict[str, Any]]) -> dict[str, Any]:
            s0 = rs[0]["summary"]
            return {
                "wall_s": stats([r["wall_s"] for r in rs]),
                "loop_s": stats([r["summary"]["wall_time_s"] for r in rs]),
                "user_s": stats([r["user_s"] for r in rs]),
                "sys_s": stats([r["sys_s"] for r in rs]),
                "max_rss_mb": stats([r["max_rss_mb"] for r in rs]),
                "seconds_per_step_loop": statistics.median(
                    r["summary"]["wall_time_s"] / max(1, r["summary"]["steps"]) for r in rs
                ),
                "summary": s0,
                "all_wall_s": [r["wall_s"] for r in rs],
            }

        result["solvers"] = solvers
        result["by_solver"] = {sv: {str(t): block(runs_by[(sv, t)]) for t in threads} for sv in solvers}
        result["by_threads"] = result["by_solver"][solvers[0]]
        if "adr" in solvers:
            result["speedup_vs_adr"] = {
                sv: {
                    str(t): {
                        k: result["by_solver"]["adr"][str(t)][k]["median"] / result["by_solver"][sv][str(t)][k]["median"]
                        for k in ("wall_s", "loop_s")
                    }
                    for t in threads
                }
                for sv in solvers
                if sv != "adr"
            }
        best = min(threads, key=lambda t: result["by_threads"][str(t)]["wall_s"]["median"])
        result["best_threads"] = best
        result["best_wall_s"] = result["by_threads"][str(best)]["wall_s"]["median"]
        result["target_s"] = 10.0
        result["target_met"] = result["best_wall_s"] <= 10.0
        if not a.no_profile:
            pt = a.profile_threads or best
            result["profile_perf"] = perf_profile(deck, tmpd / "prof_perf", pt)
            try:
                result["profile_python"] = python_profile(deck, tmpd / "prof_py", pt)
            except SystemExit as e:  # keep the timings measured so far
                result["profile_python"] = {"error": str(e)[-1500:]}
                emit(result)
                return 1
            bd = wall_breakdown(result["profile_python"], result["profile_perf"])
            result["wall_breakdown_s"] = bd
            if a.figure is not None:
                commit = (env.get("git_commit") or "?")[:8]
                steps = result["profile_python"]["steps"]
                title = f"Case I end to end, {steps} steps, {pt} thread(s), commit {commit}"
                figure(bd, title, a.figure)
                result["figure"] = str(a.figure)
        result["machine"]["loadavg_end"] = list(os.getloadavg())
    emit(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
