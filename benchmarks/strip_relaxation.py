"""How fast a coupled model settles, by the shape and place of its PD region (docs/validation.md §5.2).

The adaptive case I grows its region along the top row, since the strain criterion trips the top
elements from the root outwards as the load rises. By 6 kN the region is a strip 0.05 m deep
reaching x = 0.8 m. This script measures how such regions, and regions away from the clamp, settle
under a constant 1000 N at the tip, with no failure (critical stretch 1.0), against the master
alone (`fe`), on the mesh of examples/case1.toml.

Per run it records the tip deflection after each 1,000 steps, its ratio to the FE deflection at
the end, its drift over the last 1,000 steps (as a fraction of the FE deflection), and, where the
region covers it, the final top-fibre strain at x = 0.525 m against beam theory (as
benchmarks/adaptive_ultimate.py measures it).

With ``--solver equilibrium`` (issue 13) every region runs with its substructures at equilibrium at
every master step (docs/physics.md §5.7; the runs that vary ADR settings are left out), and each
row also gets the region's own equilibrium deflection: the same deck in the quasi-static scheme
(``equilibrium_tip``), and ``settled_by_fe_step``: whether the run is within 0.5 % of it by the
first 1,000-step sample at which the master alone is within 0.5 % of its settled value.

    python benchmarks/strip_relaxation.py [--steps 20000] [--solver adr|equilibrium]
    python benchmarks/strip_relaxation.py --smoke           # tiny, for the tests
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from _common import apply, deck_dict, emit, make_deck  # noqa: E402
from adaptive_ultimate import top_fibre_ratio  # noqa: E402

#: (name, method, [[substructure]] boxes, ADR iterations per step, or the [peridynamics] ADR keys)
RUNS: list[tuple[str, str, list[list[float]], Any]] = [
    ("master alone", "fe", [], 1),
    ("root column [0, 0.1] x [0, 0.2] (examples/case1.toml)", "nsm", [[0.0, 0.0, 0.1, 0.2]], 1),
    ("top row, x = 0-0.3 m", "nsm", [[0.0, 0.15, 0.3, 0.2]], 1),
    ("top row, x = 0.3-0.45 m", "nsm", [[0.3, 0.15, 0.45, 0.2]], 1),
    ("top row, x = 0.3-0.6 m", "nsm", [[0.3, 0.15, 0.6, 0.2]], 1),
    ("top row, x = 0.3-0.6 m, 3 ADR iterations per step", "nsm", [[0.3, 0.15, 0.6, 0.2]], 3),
    ("top row, x = 0.3-0.6 m, 30 ADR iterations per step", "nsm", [[0.3, 0.15, 0.6, 0.2]], 30),
    ("top row, x = 0.3-0.6 m, ADR to a tolerance of 1e-3 (at most 300 iterations)", "nsm",
     [[0.3, 0.15, 0.6, 0.2]], {"adr_tolerance": 1e-3, "adr_max_iterations": 300}),
    ("two rows, x = 0.3-0.6 m, y = 0.1-0.2 m", "nsm", [[0.3, 0.1, 0.6, 0.2]], 1),
    ("full depth, x = 0.3-0.6 m", "nsm", [[0.3, 0.0, 0.6, 0.2]], 1),
    ("case III's region, x = 0.45-0.55 m, full depth (examples/case3.toml's mesh differs)", "nsm",
     [[0.45, 0.0, 0.55, 0.2]], 1),
    ("top row, x = 0-0.9 m", "nsm", [[0.0, 0.15, 0.9, 0.2]], 1),
    ("the adaptive region at 6 kN: root column, [0.1, 0.2] x [0, 0.05], top row to x = 0.8 m", "nsm",
     [[0.0, 0.0, 0.1, 0.2], [0.1, 0.0, 0.2, 0.05], [0.1, 0.15, 0.8, 0.2]], 1),
    ("top row, x = 0-0.9 m, PD-FEM", "pdfem", [[0.0, 0.15, 0.9, 0.2]], 1),
    ("top row, x = 0-0.9 m, 10 ADR iterations per step", "nsm", [[0.0, 0.15, 0.9, 0.2]], 10),
]


def one(job: tuple[str, str, list[list[float]], int, int, int, str]) -> dict[str, Any]:
    name, method, boxes, adr, steps, chunk, solver = job  # adr: an iteration count or ADR keys
    # examples/case1.toml with a constant tip load, no failure, and the region under test.
    adr_keys = adr if isinstance(adr, dict) else {"adr_iterations": adr}
    if solver == "equilibrium":
        adr_keys = {}
    d = apply(deck_dict("case1"), {"peridynamics": {"critical_stretch": 1.0, "solver": solver, **adr_keys},
                                   "analysis": {"method": method, "max_steps": steps, "stop_at": "max_steps"},
                                   "output": {"vtk": False, "plots": False}})
    d["load"][0] = {"box": d["load"][0]["box"], "direction": d["load"][0]["direction"], "value": 1000.0}
    d["substructure"] = [{"box": b} for b in boxes]
    if not boxes:
        del d["substructure"]
    deck = make_deck(d, f"{name}.toml")
    model = pdnsm_rs.build_model(deck, threads=1)
    t0 = time.perf_counter()
    tip = []
    while model.step < steps:
        model.advance(min(chunk, steps - model.step))
        tip.append(model.loaded_displacement)
    ratio = None
    if boxes:
        x, u, _ = model.pd_fields()
        ratio = top_fibre_ratio(x, u, model.fe_nodes(), 1000.0, d)["0.525"]
    eq_tip = None
    if solver == "equilibrium" and boxes:
        # The region's own equilibrium: the same deck, quasi-static (one level of a constant load).
        qs = pdnsm_rs.build_model(make_deck(apply(d, {"analysis": {"scheme": "quasistatic"}}), f"{name}_qs.toml"),
                                  threads=1)
        qs.advance(1)
        eq_tip = qs.loaded_displacement
    return {"name": name, "method": method, "boxes": boxes, "adr_iterations": adr, "solver": solver,
            "equilibrium_tip": eq_tip, "pd_nodes": model.pd_nodes,
            "steps": model.step, "time_step": model.time_step, "time_s": model.time, "wall_time_s": round(time.perf_counter() - t0, 1),
            "top_fibre_strain_vs_beam_theory_at_0.525": ratio, "tip_deflection": tip}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--solver", choices=("adr", "equilibrium"), default="adr")
    a = ap.parse_args(argv)
    steps, chunk = (400, 100) if a.smoke else (a.steps, 1000)
    runs = RUNS[:3] if a.smoke else RUNS
    if a.solver == "equilibrium":  # the ADR-setting variants mean nothing here
        runs = [r for r in runs if r[3] == 1]
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as ex:
        rows = list(ex.map(one, [(n, m, b, k, steps, chunk, a.solver) for n, m, b, k in runs]))
    fe_tips = rows[0]["tip_deflection"]
    fe = fe_tips[-1]
    # the first sample at which the master alone is within 0.5 % of its settled value
    fe_settled = next((k for k, v in enumerate(fe_tips) if abs(v / fe - 1) <= 5e-3), None)
    for r in rows:
        d = r["tip_deflection"]
        r["tip_vs_fe_at_end"] = d[-1] / fe
        r["drift_last_chunk_vs_fe"] = (d[-1] - d[-2]) / fe if len(d) > 1 else None
        if r["equilibrium_tip"] is not None and fe_settled is not None:
            r["vs_equilibrium_at_fe_settled"] = d[fe_settled] / r["equilibrium_tip"] - 1
            r["settled_by_fe_step"] = abs(d[fe_settled] / r["equilibrium_tip"] - 1) <= 5e-3
    emit({"benchmark": "strip_relaxation", "version": pdnsm_rs.__version__, "steps": steps,
          "solver": a.solver, "load_N": 1000.0,
          "fe_settled_step": None if fe_settled is None else (fe_settled + 1) * chunk, "runs": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
