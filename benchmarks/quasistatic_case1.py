"""Case I at equilibrium (issue 6, "Against full PD"): full PD over the whole beam and PD-NSM, each
converged at every load level (`pdnsm_rs.quasistatic`: sparse direct solves with bond breaking
until no bond exceeds s0), compared on their loads and crack paths. Prints JSON; with --figure it
also draws the damage of both at the paper's frames.

    python benchmarks/quasistatic_case1.py [--increment 15] [--max-load 3300] [--figure F]   # ~5-15 min
    python benchmarks/quasistatic_case1.py --solve-cost     # cost of one solve per method (~1 min)
    python benchmarks/quasistatic_case1.py --smoke                                           # tiny

The full-PD beam (50,000 particles) is condensed beyond x = 0.2 m (`--linear-beyond`). Its bonds
there stay intact; the run reports the largest stretch they reach (`far_max_stretch`, against s0).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from pdnsm_rs.quasistatic import QuasiStatic  # noqa: E402
from _common import apply, deck_dict, emit, make_deck, progress  # noqa: E402

FRAMES = [1545.0, 1605.0, 1755.0, 1995.0]  # the paper's case I frames (docs/physics.md §8.4)


def small_deck() -> dict:
    """A 0.4 x 0.1 m cantilever, PD over its root column (for --smoke)."""
    d = deck_dict("case1")
    d["mesh"] = {"x": [0.0, 0.05, 0.1, 0.2, 0.3, 0.4], "y": [0.0, 0.05, 0.1]}
    d["support"] = [{"box": [0.0, 0.0, 0.0, 0.1], "fix": ["x", "y"]}]
    d["load"] = [{"box": [0.4, 0.05, 0.4, 0.05], "direction": [0.0, -1.0], "increment": 0.03}]
    d["substructure"] = [{"box": [0.0, 0.0, 0.05, 0.1]}]
    d["peridynamics"]["spacing"] = 0.005
    d["peridynamics"]["horizon"] = 0.015
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--increment", type=float, default=15.0, help="load step (N): the paper's record interval")
    ap.add_argument("--max-load", type=float, default=3300.0)
    ap.add_argument("--band", type=float, default=0.05,
                    help="per re-solve, break the bonds within this fraction of the most critical one")
    ap.add_argument("--linear-beyond", type=float, default=0.2, help="full PD: condense x > this (m)")
    ap.add_argument("--methods", default="nsm,fullpd")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--solve-cost", action="store_true",
                    help="only time one factorisation + solve per method (median of 3), full PD with and without condensation")
    a = ap.parse_args(argv)
    if a.solve_cost:
        return solve_cost(small_deck() if a.smoke else deck_dict("case1"), a.linear_beyond)
    base = small_deck() if a.smoke else deck_dict("case1")
    if a.smoke:
        a.max_load, a.increment, a.linear_beyond = 2000.0, 100.0, 0.2
    s0 = float(base["peridynamics"]["critical_stretch"])
    cd = float(base.get("analysis", {}).get("crack_damage", 0.35))
    report: dict = {"benchmark": "quasistatic_case1", "version": pdnsm_rs.__version__, "increment": a.increment,
                    "max_load": a.max_load, "band": a.band, "runs": {}}
    results = {}
    for method in a.methods.split(","):
        d = apply(base, {"analysis": {"method": method}, "output": {"vtk": False, "plots": False}})
        deck = make_deck(d, f"qs_{method}.toml")
        t0 = time.perf_counter()
        model = pdnsm_rs.build_model(deck)
        qs = QuasiStatic(model, s0=s0, crack_damage=cd,
                         linear_beyond_x=a.linear_beyond if method == "fullpd" else None)
        elastic = qs.elastic_displacement(1000.0)
        r = qs.run(a.increment, a.max_load, snapshot_loads=FRAMES, band=a.band,
                   log=lambda msg: print(f"{msg}, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True))
        row = r.summary()
        row["tip_deflection_1kN_m"] = elastic
        row["wall_time_s"] = round(time.perf_counter() - t0, 1)
        row["particles"] = int(qs.free.sum())
        row["cracked_at_frames"] = {str(k): int(np.sum(qs.free & (v >= cd))) for k, v in sorted(r.snapshots.items())}
        report["runs"][method] = row
        results[method] = r
        progress(row)
    if "nsm" in results and "fullpd" in results:
        # Crack-path agreement in the NSM region (full PD is cut to it), within one horizon.
        h = float(base["peridynamics"]["horizon"])
        rn, rf = results["nsm"], results["fullpd"]
        agree = {}
        for L in FRAMES:
            if L in rn.snapshots and L in rf.snapshots:
                xn = rn.x[rn.free & (rn.snapshots[L] >= cd)]
                box = (rf.x[:, 0] <= rn.x[rn.free][:, 0].max() + 1e-9)
                xf = rf.x[rf.free & box & (rf.snapshots[L] >= cd)]
                agree[str(L)] = _disagreement(xn, xf, h)
        report["path_disagreement_within_horizon"] = agree
    if a.figure is not None:
        _figure(results, cd, a.figure)
    emit(report)
    return 0


def solve_cost(base: dict, linear_beyond: float) -> int:
    from pdnsm_rs.quasistatic import _factor

    s0 = float(base["peridynamics"]["critical_stretch"])
    out = {"benchmark": "quasistatic_case1 --solve-cost", "version": pdnsm_rs.__version__, "runs": []}
    for method, x_lin in (("fullpd", None), ("fullpd", linear_beyond), ("nsm", None)):
        d = apply(base, {"analysis": {"method": method}, "output": {"vtk": False, "plots": False}})
        model = pdnsm_rs.build_model(make_deck(d, f"qs_{method}.toml"))
        qs = QuasiStatic(model, s0=s0, linear_beyond_x=x_lin)
        t0 = time.perf_counter()
        qs._prepare()
        prep = time.perf_counter() - t0
        rhs = qs.F if x_lin is None else qs._Fa
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            _factor(qs._K0).solve(rhs)
            times.append(time.perf_counter() - t0)
        out["runs"].append({"method": method, "linear_beyond_x": x_lin, "unknowns": int(qs._K0.shape[0]),
                            "prepare_s": round(prep, 3), "factor_solve_s": sorted(times)[1]})
    nsm = out["runs"][-1]["factor_solve_s"]
    for r in out["runs"]:
        r["vs_nsm"] = r["factor_solve_s"] / nsm
    emit(out)
    return 0


def _disagreement(xa: np.ndarray, xb: np.ndarray, h: float) -> float | None:
    if len(xa) + len(xb) == 0:
        return None

    def unmatched(p, q):
        if len(p) == 0:
            return 0
        if len(q) == 0:
            return len(p)
        d2 = ((p[:, None, :] - q[None, :, :]) ** 2).sum(-1)
        return int(np.sum(d2.min(axis=1) > h * h))

    return (unmatched(xa, xb) + unmatched(xb, xa)) / (len(xa) + len(xb))


def _figure(results: dict, cd: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(results)
    loads = sorted({L for r in results.values() for L in r.snapshots})
    fig, axes = plt.subplots(len(methods), len(loads), figsize=(2.6 * len(loads), 4.2 * len(methods)),
                             squeeze=False, sharex=True, sharey=True)
    for i, m in enumerate(methods):
        r = results[m]
        for j, L in enumerate(loads):
            ax = axes[i][j]
            if L in r.snapshots:
                sel = r.free & (r.x[:, 0] <= 0.1 + 1e-9)
                ax.scatter(r.x[sel, 0], r.x[sel, 1], c=r.snapshots[L][sel], s=2, cmap="jet", vmin=0, vmax=1,
                           marker="s", linewidths=0)
            ax.set_title(f"{m} (static): {L / 1e3:.4g} kN", fontsize=8)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
