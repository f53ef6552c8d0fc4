"""Reproduce the paper's table (issue 6, validation): cases I-III with `nsm` and `pdfem`, the crack-path
agreement between the two, and a sensitivity study of case I. Prints JSON; writes figures with --figures.

    python benchmarks/validate_paper.py                    # the table (6 runs, ~3-5 min here)
    python benchmarks/validate_paper.py --max-steps 110000 # the same, capped at 3.3 kN instead
    python benchmarks/validate_paper.py --sensitivity      # + case I variants
    python benchmarks/validate_paper.py --smoke            # tiny, for the test suite
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from pdnsm_rs.output import read_snapshots  # noqa: E402

# EXAMPLES, apply, dump_toml are also imported from here by tests/test_quasistatic.py
from _common import EXAMPLES, ROOT, apply, deck_dict, dump_toml, emit, make_deck, progress  # noqa: E402,F401


# docs/physics.md §8.4: (elastic limit, ultimate) in N, and the loads of the paper's damage figures.
PAPER = {
    "case1": {"nsm": (1545.0, 1995.0), "pdfem": (1545.0, 1995.0), "frames": [1545.0, 1605.0, 1755.0, 1995.0]},
    "case2": {"nsm": (1020.0, 1740.0), "pdfem": (1020.0, 1785.0), "frames": [1020.0, 1125.0, 1305.0, 1740.0]},
    "case3": {"nsm": (1020.0, 1845.0), "pdfem": (1020.0, 1845.0), "frames": [1020.0, 1170.0, 1260.0, 1845.0]},
}

# Case I variants: (name, {section: {key: value}}) applied to the example deck.
SENSITIVITY = [
    ("baseline", {}),
    ("kernel=constant", {"peridynamics": {"kernel": "constant"}}),
    ("kernel=conical", {"peridynamics": {"kernel": "conical"}}),
    ("surface_correction=none", {"peridynamics": {"surface_correction": "none"}}),
    ("surface_reference=classical", {"peridynamics": {"surface_reference": "classical"}}),
    ("bond_factor=paper", {"peridynamics": {"bond_factor": "paper"}}),
    ("boundary bonds unbreakable", {"peridynamics": {"boundary_bonds_breakable": False}}),
    ("adr_iterations=4", {"peridynamics": {"adr_iterations": 4}}),
    ("adr_mass_factor=2.5", {"peridynamics": {"adr_mass_factor": 2.5}}),
    ("crack_damage=0.25", {"analysis": {"crack_damage": 0.25}}),
    ("crack_damage=0.5", {"analysis": {"crack_damage": 0.5}}),
    ("load at the tip edge (5 nodes)", {"load": [{"box": [1.0, 0.0, 1.0, 0.2], "direction": [0.0, -1.0], "increment": 0.03}]}),
]


# Case II variants: the notch model moves the elastic limit most (docs/physics.md §6, §8.2).
SENSITIVITY_CASE2 = [
    ("baseline", {}),
    ("notch=removal_only", {"peridynamics": {"notch": "removal_only"}}),
    ("surface_correction=none", {"peridynamics": {"surface_correction": "none"}}),
    ("adr_iterations=4", {"peridynamics": {"adr_iterations": 4}}),
]


def run_one(d: dict, out: Path, *, method: str, smoke: bool, max_steps: int | None = None) -> dict:
    d = apply(d, {"analysis": {"method": method, "stop_at": "through_crack"}, "output": {"vtk": False, "plots": False}})
    if max_steps is not None:
        d = apply(d, {"analysis": {"max_steps": max_steps}})
    if smoke:
        d = apply(d, {"analysis": {"max_steps": 300, "record_every": 100}})
        d["load"][0]["increment"] = 10.0
    deck = make_deck(d, f"{out.name}.toml")
    t0 = time.perf_counter()
    res = pdnsm_rs.run(deck, out=out, progress=False)
    s = res.summary
    return {
        "method": method,
        "steps": s["steps"],
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "first_failure_load": s["first_failure_load"],
        "elastic_limit_load": s["elastic_limit_load"],
        "ultimate_load": s["ultimate_load"],
        "collapse_load": s["collapse_load"],
        "failure_mode": s["failure_mode"],
        "broken_bonds": s["broken_bonds"],
        "out": out.name,  # a folder under --out (no machine paths in the report)
    }


def cracked_at(snap: dict, load: float, crack_damage: float) -> tuple[np.ndarray, np.ndarray, float] | None:
    loads = snap["load"]
    have = [k for k in range(len(loads)) if len(snap["x"][k])]
    if not have:
        return None
    k = min(have, key=lambda i: abs(loads[i] - load))
    x = np.asarray(snap["x"][k], dtype=np.float64)
    return x, np.asarray(snap["damage"][k]) >= crack_damage, float(loads[k])


def path_disagreement(a: Path, b: Path, load: float, crack_damage: float = 0.35) -> dict | None:
    """Fraction of particles cracked in one run and not the other, among those cracked in either."""
    sa, sb = read_snapshots(a), read_snapshots(b)
    if sa is None or sb is None:
        return None
    ra, rb = cracked_at(sa, load, crack_damage), cracked_at(sb, load, crack_damage)
    if ra is None or rb is None:
        return None
    keys_a = {tuple(k): c for k, c in zip(np.round(ra[0] / 1e-4).astype(np.int64).tolist(), ra[1])}
    keys_b = {tuple(k): c for k, c in zip(np.round(rb[0] / 1e-4).astype(np.int64).tolist(), rb[1])}
    common = keys_a.keys() & keys_b.keys()
    ca = {k for k in common if keys_a[k]}
    cb = {k for k in common if keys_b[k]}
    union = ca | cb
    # The same fraction with a tolerance: a cracked particle agrees if the other run has a cracked
    # particle within one horizon (3 dx) of it, so a crack shifted by a particle or two still agrees.
    pa = np.array(sorted(ca), dtype=np.float64).reshape(-1, 2) * 1e-4
    pb = np.array(sorted(cb), dtype=np.float64).reshape(-1, 2) * 1e-4
    tol = 0.006 + 1e-9

    def far(p: np.ndarray, q: np.ndarray) -> int:
        if not len(p):
            return 0
        if not len(q):
            return len(p)
        d = np.sqrt(((p[:, None, :] - q[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        return int((d > tol).sum())

    n = len(pa) + len(pb)
    return {
        "load": load,
        "record_loads": [ra[2], rb[2]],
        "cracked": [len(ca), len(cb)],
        "disagreement": (len(ca ^ cb) / len(union)) if union else 0.0,
        "disagreement_within_horizon": ((far(pa, pb) + far(pb, pa)) / n) if n else 0.0,
    }


def cracked_records(out: Path, crack_damage: float = 0.35):
    """(load, particle positions, cracked mask) of each record of a run with PD particles (none
    when the run wrote no snapshots)."""
    snap = read_snapshots(out)
    if snap is None:
        return
    for k, load in enumerate(snap["load"]):
        x = np.asarray(snap["x"][k], dtype=np.float64)
        if len(x):
            yield float(load), x, np.asarray(snap["damage"][k]) >= crack_damage


def crack_reaches_boundary(out: Path, crack_damage: float = 0.35) -> float | None:
    """Load of the first record at which a cracked particle lies within 1.5 dx of the PD region's
    left or right edge (the collar, or the clamp layer: where a fixed region stops the crack), not
    counting the clamp side of case I/II (x < 2.5 mm), whose corner fails first."""
    for load, x, c in cracked_records(out, crack_damage):
        hi = x[:, 0].max() - 0.0025
        lo = x[:, 0].min() + 0.0025
        near = (x[:, 0] >= hi) | ((x[:, 0] <= lo) & (x[:, 0].min() > 0.01))
        if (c & near).any():
            return float(load)
    return None


def figure(case: str, runs: dict[str, Path], frames: list[float], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(runs)
    fig, axes = plt.subplots(len(methods), len(frames), figsize=(3.0 * len(frames), 4.6 * len(methods)), squeeze=False)
    for i, m in enumerate(methods):
        snap = read_snapshots(runs[m])
        for j, L in enumerate(frames):
            ax = axes[i][j]
            r = cracked_at(snap, L, 0.35) if snap else None
            if r is not None:
                loads = snap["load"]
                have = [k for k in range(len(loads)) if len(snap["x"][k])]
                k = min(have, key=lambda q: abs(loads[q] - L))
                x = np.asarray(snap["x"][k])
                sc = ax.scatter(x[:, 0], x[:, 1], c=np.asarray(snap["damage"][k]), s=5, marker="s", linewidths=0, cmap="jet", vmin=0, vmax=1)
                ax.set_title(f"{m}: {loads[k] / 1e3:.3f} kN\n(paper frame {L / 1e3:.3f} kN)", fontsize=8)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
    fig.colorbar(sc, ax=axes, shrink=0.6, label="damage")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--smoke", action="store_true", help="tiny runs for the test suite")
    ap.add_argument("--cases", default="case1,case2,case3")
    ap.add_argument("--methods", default="nsm,pdfem")
    ap.add_argument("--sensitivity", action="store_true", help="also run the case I variants")
    ap.add_argument("--sensitivity2", action="store_true", help="also run the case II variants")
    ap.add_argument("--figures", type=Path, default=None, help="write crack-path figures into this folder")
    ap.add_argument("--max-steps", type=int, default=None,
                    help="step cap of the table's runs (default: each example deck's max_steps)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "validation",
                    help="folder of the runs' results (also where --postprocess finds them)")
    ap.add_argument("--postprocess", nargs="+", type=Path, default=None,
                    help="merge earlier JSON reports and recompute the diagnostics from their result folders")
    a = ap.parse_args(argv)
    if a.postprocess:
        merged: dict[str, Any] = {}
        for f in a.postprocess:
            for k, v in json.loads(f.read_text()).items():
                if isinstance(v, list):
                    merged.setdefault(k, []).extend(v)
                else:
                    merged.setdefault(k, v)
        for group in ("table", "sensitivity", "sensitivity_case2"):
            for r in merged.get(group, []):
                r["crack_at_region_boundary_load"] = crack_reaches_boundary(a.out / r["out"])
        merged["paths"] = []
        runs = {(r["case"], r["method"]): a.out / r["out"] for r in merged.get("table", [])}
        for case in PAPER:
            if (case, "nsm") in runs and (case, "pdfem") in runs:
                for L in PAPER[case]["frames"]:
                    d = path_disagreement(runs[(case, "nsm")], runs[(case, "pdfem")], L)
                    if d is not None:
                        d["case"] = case
                        merged["paths"].append(d)
                if a.figures is not None:
                    a.figures.mkdir(parents=True, exist_ok=True)
                    figure(case, {"nsm": runs[(case, "nsm")], "pdfem": runs[(case, "pdfem")]},
                           PAPER[case]["frames"], a.figures / f"paths_{case}.png")
        emit(merged)
        return 0
    cases = [c for c in a.cases.split(",") if c]
    methods = a.methods.split(",")
    report: dict[str, Any] = {"benchmark": "validate_paper", "version": pdnsm_rs.__version__, "table": [], "paths": [], "sensitivity": []}
    for case in cases:
        runs = {}
        for m in methods:
            out = a.out / f"{case}_{m}"
            r = run_one(deck_dict(case), out, method=m, smoke=a.smoke, max_steps=a.max_steps)
            paper = PAPER[case][m]
            r["case"] = case
            r["paper_elastic_limit"], r["paper_ultimate"] = paper
            for key, ref in (("elastic_limit_load", paper[0]), ("ultimate_load", paper[1])):
                r[key + "_error"] = None if r[key] is None else (r[key] - ref) / ref
            report["table"].append(r)
            runs[m] = out
            progress(r)
        if len(runs) == 2:
            for L in PAPER[case]["frames"]:
                d = path_disagreement(runs[methods[0]], runs[methods[1]], L)
                if d is not None:
                    d["case"] = case
                    report["paths"].append(d)
        if a.figures is not None:
            a.figures.mkdir(parents=True, exist_ok=True)
            figure(case, runs, PAPER[case]["frames"], a.figures / f"paths_{case}.png")
    if a.sensitivity:
        for name, ch in SENSITIVITY:
            out = a.out / f"sens_{len(report['sensitivity']):02d}"
            r = run_one(apply(deck_dict("case1"), ch), out, method="nsm", smoke=a.smoke)
            r["variant"] = name
            report["sensitivity"].append(r)
            progress(r)
    if a.sensitivity2:
        for name, ch in SENSITIVITY_CASE2:
            out = a.out / f"sens2_{len(report.setdefault('sensitivity_case2', [])):02d}"
            r = run_one(apply(deck_dict("case2"), ch), out, method="nsm", smoke=a.smoke)
            r["variant"] = name
            report["sensitivity_case2"].append(r)
            progress(r)
    for group in ("table", "sensitivity", "sensitivity_case2"):
        for r in report.get(group, []):
            r["crack_at_region_boundary_load"] = crack_reaches_boundary(a.out / r["out"])
    emit(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
