"""Case I's ultimate load: adaptive NSM against the region given up front (issue 4, "Adaptive").

The through-crack load of the explicit scheme (one ADR iteration per master step) is not a
well-conditioned number for case I. This script measures how it behaves:

1. **Reproducibility of the reference.** The run with the paper's root column given up front
   (`examples/case1.toml`, no growth) is repeated with the load increment changed by a relative
   1e-12 to 1e-10 (near round-off: 3e-14 to 3e-12 N per step). Per run: the through-crack or collapse
   load, the path class (down the clamp face, or into the body as in the paper's Fig. 7), and
   whether the crack reached the PD region's edge.
2. **The adaptive run under the first perturbations** (`examples/case1_adaptive.toml`).
3. **Like with like.** The adaptive deck with the root column given up front as well: the same
   crack detection and growth, only the first region's creation time differs. Run under the same
   perturbations as part 2, and once each far (default 200,000 steps, 6 kN; with --far-steps
   also further, e.g. 400,000 steps = 12 kN). Their crack depths, load-displacement curves and
   final top-fibre strains are compared, as ranges over the perturbations.

Prints JSON (docs/adaptive_ultimate.json); ``--figure`` draws the final damage of the runs.

    python benchmarks/adaptive_ultimate.py [--ensemble-steps 125000] [--long-steps 200000]
                                           [--far-steps 400000]
                                           [--figure docs/figures/adaptive_ultimate.png]  # ~11 min
    python benchmarks/adaptive_ultimate.py --smoke                                       # tiny
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from pdnsm_rs.plot import _lattice_image, _spacing  # noqa: E402

from _common import ROOT, apply, deck_dict, emit, make_deck, progress  # noqa: E402
from validate_paper import crack_reaches_boundary, cracked_records  # noqa: E402

#: Relative changes of the load increment (0 = the deck itself).
PERTURBATIONS = [0.0, 1e-12, -1e-12, 2e-12, -2e-12, 3e-12, 1e-11, -1e-11, 1e-10, -1e-10]
#: The paper's root column, given up front in the like-for-like runs (with the adaptive deck's growth).
ROOT_COLUMN = [{"box": [0.0, 0.0, 0.1, 0.2]}]
#: Depths (m, y of the crack's lowest cracked particle) at which the crack growth is compared.
DEPTHS = [0.15, 0.10, 0.05, 0.03]
#: The summary entries kept per run (docs/design.md §4.3).
SUMMARY_KEYS = ("first_failure_load", "elastic_limit_load", "ultimate_load", "collapse_load", "final_load",
                "final_displacement", "pd_nodes")
#: A crack beyond this x (m) is a second crack, away from the root's.
SECOND_CRACK_X = 0.4
#: x (m) at which the final top-fibre strain is compared with beam theory.
TOP_FIBRE_X = [0.225, 0.325, 0.525]
#: Loads (N) at which the load-displacement curves are compared.
COMPARE_LOADS = [1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0, 9000.0, 12000.0]


def path_class(x: np.ndarray, cracked: np.ndarray) -> str | None:
    """"clamp face" when most cracked particles between y = 60 and 150 mm lie within 4 mm of the
    clamp (x = 0), "body" otherwise; None without a crack there."""
    band = cracked & (x[:, 1] > 0.06) & (x[:, 1] < 0.15)
    if not band.any():
        return None
    return "clamp face" if np.mean(x[band, 0] < 0.004) > 0.5 else "body"


def crack_depths(out: Path, crack_damage: float, spacing: float) -> dict[str, float | None]:
    """Load of the first record at which a cracked particle connected to the top surface by
    cracked particles lies at or below each depth of DEPTHS (the crack tip's descent). The top
    surface is the master mesh's top, ``spacing`` the particle spacing."""
    res: dict[str, float | None] = {f"{y:.2f}": None for y in DEPTHS}
    top = float(np.load(out / "final_state.npz")["fe_nodes"][:, 1].max())
    for load, x, c in cracked_records(out, crack_damage):
        low = lowest_connected_to_top(x[c], spacing=spacing, top=top)
        for y in DEPTHS:
            key = f"{y:.2f}"
            if res[key] is None and low is not None and low <= y + 1e-9:
                res[key] = load
    return res


def lowest_connected_to_top(p: np.ndarray, spacing: float, top: float = 0.2) -> float | None:
    """Lowest y of the cracked particles reachable from the top row (the row next to the surface
    y = ``top``) through neighbours on the lattice (8-connectivity); None if no cracked particle
    lies in the top row."""
    if not len(p):
        return None
    ij = np.floor(p / spacing).astype(np.int64)  # particles sit at cell centres, (k + 1/2) dx
    key = {tuple(v): i for i, v in enumerate(ij.tolist())}
    if p[:, 1].max() < top - spacing:  # the top row's centres sit at top - spacing / 2
        return None
    row = ij[:, 1].max()
    seen = {i for i in range(len(p)) if ij[i, 1] == row}
    stack = list(seen)
    while stack:
        i = stack.pop()
        a, b = ij[i]
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                j = key.get((a + da, b + db))
                if j is not None and j not in seen:
                    seen.add(j)
                    stack.append(j)
    return float(p[list(seen), 1].min())


def displacement_at(out: Path, loads: list[float]) -> dict[str, float | None]:
    """Loaded displacement (m) at the record nearest each load, if one lies within 15 N."""
    h = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    res: dict[str, float | None] = {}
    for L in loads:
        k = int(np.argmin(np.abs(h["load"] - L)))
        res[f"{L:.0f}"] = float(h["displacement"][k]) if abs(h["load"][k] - L) <= 15.0 else None
    return res


def top_fibre_ratio(x: np.ndarray, u: np.ndarray, nodes: np.ndarray, load: float,
                    deck: dict[str, Any]) -> dict[str, float | None]:
    """PD top-row strain ε_xx at the x of TOP_FIBRE_X, as a ratio to beam theory's
    6 P (L - x) / (E b h²) for the load P; None where the region does not cover x ± 12 dx. It
    measures how far the region carries its share of the bending moment: settled regions read
    0.94-0.95 on it (benchmarks/strip_relaxation.py), not 1."""
    length, h = float(nodes[:, 0].max()), float(nodes[:, 1].max())
    dx = float(deck["peridynamics"]["spacing"])
    e, b = float(deck["material"]["youngs_modulus"]), float(deck["material"]["thickness"])
    res: dict[str, float | None] = {}
    row = np.abs(x[:, 1] - (h - dx / 2)) < dx / 4
    for xc in TOP_FIBRE_X:
        # The particles nearest xc ± 12 dx in the top row (a central difference over 24 dx).
        lo = row & (np.abs(x[:, 0] - (xc - 12 * dx)) <= dx / 2)
        hi = row & (np.abs(x[:, 0] - (xc + 12 * dx)) <= dx / 2)
        if not (lo.any() and hi.any()):
            res[f"{xc:.3f}"] = None
            continue
        strain = (u[hi, 0][0] - u[lo, 0][0]) / (x[hi, 0][0] - x[lo, 0][0])
        res[f"{xc:.3f}"] = float(strain / (6.0 * load * (length - xc) / (e * b * h * h)))
    return res


def top_fibre_strain(out: Path, load: float, deck: dict[str, Any]) -> dict[str, float | None]:
    """:func:`top_fibre_ratio` of a run's final state (``out/final_state.npz``)."""
    z = np.load(out / "final_state.npz")
    return top_fibre_ratio(z["pd_x"], z["pd_u"], z["fe_nodes"], load, deck)


def one_run(job: dict[str, Any]) -> dict[str, Any]:
    d = job["deck"]
    out = Path(job["out"])
    deck = make_deck(d, f"{out.name}.toml")
    t0 = time.perf_counter()
    s = pdnsm_rs.run(deck, out=out, progress=False, threads=1).summary
    z = np.load(out / "final_state.npz")
    x, dmg = z["pd_x"], z["pd_damage"]
    r = {
        "name": job["name"],
        "perturbation": job["rel"],
        "steps": s["steps"],
        "wall_time_s": round(time.perf_counter() - t0, 2),
        **{k: s[k] for k in SUMMARY_KEYS},
        "path": path_class(x, dmg >= 0.35) if len(x) else None,
        "out": out.name,
    }
    r["crack_at_region_edge_load"] = crack_reaches_boundary(out, 0.35)
    r["second_crack_load"] = next((load for load, x, c in cracked_records(out, 0.35)
                                   if (c & (x[:, 0] > SECOND_CRACK_X)).any()), None)
    r["crack_depth_loads"] = crack_depths(out, 0.35, float(d["peridynamics"]["spacing"]))
    r["displacement_at"] = displacement_at(out, COMPARE_LOADS)
    r["top_fibre_strain_vs_beam_theory"] = top_fibre_strain(out, s["final_load"], d)
    return r


def build_deck(base: str, rel: float, steps: int, record_every: int, extra: dict[str, Any],
               smoke: bool) -> dict[str, Any]:
    d = apply(deck_dict(base), extra)
    # the study of issue 4 is of the paper's scheme (one ADR iteration per step); the equilibrium
    # solver's adaptive result is benchmarks/equilibrium_validation.py's (docs/validation.md §7)
    d = apply(d, {"peridynamics": {"solver": "adr"}})
    d = apply(d, {"analysis": {"max_steps": steps, "stop_at": "through_crack", "record_every": record_every},
                  "output": {"vtk": False, "plots": False}})
    d["load"][0]["increment"] = d["load"][0]["increment"] * (1.0 + rel)
    if smoke:
        d["load"][0]["increment"] *= 100.0  # the master responds within ~1,300 steps (one period)
        d.setdefault("crack_detection", {})["every"] = 20
    return d


def relative(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else (a - b) / b


def figure(rows: list[dict[str, Any]], out_dir: Path, path: Path) -> None:
    """Top row: the final damage near the root (x ≤ 0.36 m) of every run given; bottom row: the
    whole final PD region of the last two (the long runs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    states = [np.load(out_dir / r["out"] / "final_state.npz") for r in rows]
    cmap = plt.get_cmap("jet").with_extremes(bad=(0, 0, 0, 0))
    fig = plt.figure(figsize=(3.6 * len(rows), 6.2))
    grid = fig.add_gridspec(2, len(rows), height_ratios=[1.0, 0.75])

    def draw(ax, z, width: float) -> None:
        img, extent = _lattice_image(z["pd_x"], z["pd_damage"], _spacing(z["pd_x"]))
        ax.imshow(img, origin="lower", extent=extent, cmap=cmap, vmin=0.0, vmax=0.6, interpolation="nearest")
        ax.set_xlim(0.0, width)
        ax.set_ylim(0.0, 0.2)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")

    for k, (r, z) in enumerate(zip(rows, states)):
        ax = fig.add_subplot(grid[0, k])
        draw(ax, z, 0.36)
        if r["ultimate_load"]:
            end = f"through-crack {r['ultimate_load'] / 1e3:.3f} kN"
        elif r["collapse_load"]:
            end = f"collapse {r['collapse_load'] / 1e3:.3f} kN"
        else:
            end = f"no through-crack by {r['final_load'] / 1e3:.2f} kN"
        rel = f"\nload increment x (1 {r['perturbation']:+.0e})" if r["perturbation"] else ""
        ax.set_title(f"{r['name']}{rel}\n{end}", fontsize=8)
        if k == 0:
            ax.set_ylabel("y (m)")
    half = len(rows) // 2
    for k, (r, z) in enumerate(zip(rows[-2:], states[-2:])):
        ax = fig.add_subplot(grid[1, k * half:(k + 1) * half])
        draw(ax, z, 1.0)
        ax.set_title(f"{r['name']}: the whole PD region at {r['final_load'] / 1e3:.2f} kN "
                     f"({r['pd_nodes']:,} particles)", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def figure_of(results: list[dict[str, Any]], out_dir: Path, path: Path) -> None:
    """The unperturbed reference, one reference run on the other path, and the two long runs."""
    col = [r for r in results if r["group"] == "column"]
    picks = [col[0]] + [r for r in col[1:] if r["path"] != col[0]["path"]][:1]
    long_a, long_c = [r for r in results if r["group"] == "long"]
    figure(picks + [long_c, long_a], out_dir, path)


def group_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and ranges over one group of runs; rows[0] is the unperturbed one."""
    ult = [r["ultimate_load"] for r in rows if r["ultimate_load"] is not None]
    base = rows[0]["ultimate_load"]
    vs_base = [relative(r["ultimate_load"], base) for r in rows[1:]]

    def span(values: list[Any]) -> list[Any] | None:
        """[min, max] when every run has the value, else None."""
        v = [x for x in values if x is not None]
        return [min(v), max(v)] if v and len(v) == len(values) else None

    return {
        "runs": len(rows),
        "through_cracks": len(ult),
        "ultimate_load_min": min(ult) if ult else None,
        "ultimate_load_median": float(np.median(ult)) if ult else None,
        "ultimate_load_max": max(ult) if ult else None,
        "collapses": [r["collapse_load"] for r in rows if r["ultimate_load"] is None and r["collapse_load"]],
        "perturbed_ultimate_vs_unperturbed": vs_base,
        "perturbed_within_3_percent": (None if base is None else
                                       sum(1 for v in vs_base if v is not None and abs(v) <= 0.03)),
        "elastic_limit_load_range": span([r["elastic_limit_load"] for r in rows]),
        "first_failure_load_range": span([r["first_failure_load"] for r in rows]),
        "paths": {str(p): sum(1 for r in rows if r["path"] == p) for p in ("clamp face", "body", None)},
        "crack_at_region_edge": sum(1 for r in rows if r["crack_at_region_edge_load"] is not None),
        "crack_depth_load_range": {y: span([r["crack_depth_loads"][y] for r in rows])
                                   for y in rows[0]["crack_depth_loads"]},
        "displacement_range": {L: span([r["displacement_at"][L] for r in rows]) for L in rows[0]["displacement_at"]},
        "pd_nodes_range": span([r["pd_nodes"] for r in rows]),
    }


def pair_comparison(ad: dict[str, Any], given: dict[str, Any]) -> dict[str, Any]:
    """Adaptive against the region given up front, quantity by quantity (relative = ad/given - 1)."""

    def pair(a: Any, b: Any) -> dict[str, Any]:
        return {"adaptive": a, "given": b, "relative": relative(a, b)}

    res: dict[str, Any] = {k: pair(ad[k], given[k]) for k in SUMMARY_KEYS + ("second_crack_load",)}
    for k in ("crack_depth_loads", "displacement_at"):
        res[k] = {y: pair(ad[k][y], given[k][y]) for y in ad[k]}
    return res


def summaries(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The report's group summaries and like-for-like comparisons, from its runs."""

    def rows(group: str) -> list[dict[str, Any]]:
        return [r for r in results if r["group"] == group]

    return {
        "column": group_summary(rows("column")),
        "adaptive": group_summary(rows("adaptive")),
        "column_growth": group_summary(rows("column_growth")),
        "like_with_like": pair_comparison(*rows("long")),
        "like_with_like_far": pair_comparison(*rows("far")) if rows("far") else None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ensemble-steps", type=int, default=125000, help="step cap of the perturbed runs (3.75 kN)")
    ap.add_argument("--long-steps", type=int, default=200000, help="step cap of the two long runs (6 kN)")
    ap.add_argument("--far-steps", type=int, default=0,
                    help="also run both unperturbed like-for-like decks this far (400,000 = 12 kN; 0 = not)")
    ap.add_argument("--adaptive-ensemble", type=int, default=5,
                    help="perturbations of the adaptive run and of the given region with growth")
    ap.add_argument("--workers", type=int, default=2, help="runs at once (each on one thread)")
    ap.add_argument("--smoke", action="store_true", help="tiny runs for the test suite")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "adaptive_ultimate")
    ap.add_argument("--postprocess", type=Path, default=None,
                    help="add the top-fibre strains to this earlier JSON report from the runs under --out")
    ap.add_argument("--replot", type=Path, default=None,
                    help="only draw --figure from this earlier JSON report and the runs under --out")
    a = ap.parse_args(argv)
    if a.postprocess is not None:  # re-derive an earlier report from its runs' result folders
        rep = json.loads(a.postprocess.read_text())
        for r in rep["runs"]:
            r["top_fibre_strain_vs_beam_theory"] = top_fibre_strain(a.out / r["out"], r["final_load"],
                                                                    deck_dict("case1"))
        rep.update(summaries(rep["runs"]))
        emit(rep)
        return 0
    if a.replot is not None:
        if a.figure is None:
            ap.error("--replot needs --figure")
        figure_of(json.loads(a.replot.read_text())["runs"], a.out, a.figure)
        return 0
    pert = PERTURBATIONS[:2] if a.smoke else PERTURBATIONS
    ens_steps, long_steps = (1500, 1500) if a.smoke else (a.ensemble_steps, a.long_steps)
    adaptive = apply(deck_dict("case1_adaptive"), {})
    growth = {"crack_detection": adaptive["crack_detection"], "substructure": ROOT_COLUMN}
    jobs: list[dict[str, Any]] = []
    for k, rel in enumerate(pert):
        jobs.append({"group": "column", "name": "root column given, no growth (examples/case1.toml)", "rel": rel,
                     "deck": build_deck("case1", rel, ens_steps, 500, {}, a.smoke), "out": str(a.out / f"column_{k}")})
    for k, rel in enumerate(pert[: max(1, min(a.adaptive_ensemble, len(pert)))]):
        jobs.append({"group": "adaptive", "name": "adaptive (examples/case1_adaptive.toml)", "rel": rel,
                     "deck": build_deck("case1_adaptive", rel, ens_steps, 500, {}, a.smoke),
                     "out": str(a.out / f"adaptive_{k}")})
        jobs.append({"group": "column_growth", "name": "root column given, same growth", "rel": rel,
                     "deck": build_deck("case1", rel, ens_steps, 500, growth, a.smoke),
                     "out": str(a.out / f"column_growth_{k}")})
    if a.far_steps:  # the longest runs first, so that the two workers finish together
        far_steps = 1500 if a.smoke else a.far_steps
        for base, extra, name in (("case1_adaptive", {}, "adaptive"), ("case1", growth, "root column given, same growth")):
            jobs.insert(0, {"group": "far", "name": name, "rel": 0.0,
                            "deck": build_deck(base, 0.0, far_steps, 1000, extra, a.smoke),
                            "out": str(a.out / f"far_{base}")})
        jobs[:2] = jobs[1::-1]  # adaptive first
    jobs.append({"group": "long", "name": "adaptive", "rel": 0.0,
                 "deck": build_deck("case1_adaptive", 0.0, long_steps, 500, {}, a.smoke),
                 "out": str(a.out / "long_adaptive")})
    jobs.append({"group": "long", "name": "root column given, same growth", "rel": 0.0,
                 "deck": build_deck("case1", 0.0, long_steps, 500, growth, a.smoke),
                 "out": str(a.out / "long_column_growth")})
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as ex:
        results = list(ex.map(one_run, jobs))
    for j, r in zip(jobs, results):
        r["group"] = j["group"]
        progress(r)

    report = {
        "benchmark": "adaptive_ultimate",
        "version": pdnsm_rs.__version__,
        "ensemble_steps": ens_steps,
        "long_steps": long_steps,
        "far_steps": (1500 if a.smoke else a.far_steps) if a.far_steps else None,
        "perturbations": pert,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        **summaries(results),
        "runs": results,
    }
    if a.figure is not None:
        figure_of(results, a.out, a.figure)
    emit(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
