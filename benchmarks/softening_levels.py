"""Per-level cost of softening bonds in the quasi-static scheme (docs/performance.md "Softening
bonds"): the mixed-mode beam with bilinear bonds (examples/mixed_mode_beam.toml with
``bond_law = "bilinear"``, ft = 3.5 MPa), advanced one level at a time; per level its wall time,
its load, and the region's secant rounds, factorisations and secant terms.

    python benchmarks/softening_levels.py --levels 120 [--every 10] [--stop-drop 0.1]
    python benchmarks/softening_levels.py --concrete --levels 24    # docs/performance.md §17

``--concrete``: the example's concrete lines instead (trilinear bonds, the material's strength)
on self-sized levels (``analysis.levels``, 1e-9 m per step, ``level_tolerance`` as the deck's
default), one ``Model.advance_level`` per row.

``--stop-drop f`` stops once the load fell below (1 - f) x the peak so far (past the peak); a level
whose secant iteration fails ends the run with its message in the report.

Run it with two builds of the core (before and after a change of the secant path) on the same
machine, one after the other, and compare the levels' wall times and loads (the path of loads
must agree to the secant tolerance).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import apply, deck_dict, emit, machine, make_deck, progress  # noqa: E402

from pdnsm_rs import build_model  # noqa: E402
from pdnsm_rs.observe import Observer  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, default=120, help="levels to run (3e-7 m each)")
    ap.add_argument("--every", type=int, default=10, help="print a progress line every this many levels")
    ap.add_argument("--tensile-strength", type=float, default=3.5e6, help="peridynamics.tensile_strength (Pa)")
    ap.add_argument("--stop-drop", type=float, help="stop when the load fell below (1 - this) x the peak")
    ap.add_argument("--concrete", action="store_true",
                    help="trilinear bonds with the material's strength on self-sized levels (performance §17)")
    args = ap.parse_args()
    if args.concrete:
        d = deck_dict("mixed_mode_beam")
        d = apply(d, {
            "peridynamics": {"bond_law": "trilinear", "tensile_strength": args.tensile_strength,
                             "tensile_strength_of": "material"},
            "analysis": {"levels": "self-sized", "max_steps": 180000},
        })
        d["load"][0]["displacement_increment"] = 1e-9
        deck = make_deck(d, "mixed_mode_beam_concrete_self_sized")
    else:
        d = apply(
            deck_dict("mixed_mode_beam"),
            {"peridynamics": {"bond_law": "bilinear", "tensile_strength": args.tensile_strength}},
        )
        deck = make_deck(d, "mixed_mode_beam_bilinear")
    model = build_model(deck, 1)
    observer = Observer(deck.observe)

    def stats() -> dict:
        st = model.equilibrium_stats()
        keys = ("rounds", "factorisations", "updates", "factor_seconds", "update_seconds")
        return {k: sum(s[k] for s in st) for k in keys}

    rows = []
    before = stats()
    failed = None
    peak = {"load_N": 0.0}
    for level in range(1, args.levels + 1):
        t0 = time.perf_counter()
        try:
            if args.concrete:
                model.advance_level(180000)
            else:
                model.advance(1, "max_steps")
        except Exception as e:  # a level whose secant iteration did not converge: keep the reason
            failed = {"level": level, "error": str(e)}
            progress(failed)
            break
        wall = time.perf_counter() - t0
        now = stats()
        row = {"level": level, "wall_s": wall, "load_N": model.load, "cmod_m": observer.values(model).get("cmod")}
        row.update({k: now[k] - before[k] for k in now})
        before = now
        rows.append(row)
        if row["load_N"] > peak["load_N"]:
            peak = row
        if level % args.every == 0:
            progress(row)
        if args.stop_drop and row["load_N"] < (1.0 - args.stop_drop) * peak["load_N"]:
            break
    walls = sorted(r["wall_s"] for r in rows)
    emit(
        {
            "benchmark": "softening_levels",
            "concrete_self_sized": args.concrete,
            "machine": machine(),
            "tensile_strength": args.tensile_strength,
            "levels": len(rows),
            "peak": peak,
            "failed": failed,
            "total_wall_s": sum(walls),
            "median_level_s": walls[len(walls) // 2],
            "rows": rows,
        }
    )


if __name__ == "__main__":
    main()
