"""Adaptive NSM with concrete's law against the given region (docs/validation.md §9.2, issue 25 §3):
the mixed-mode beam (examples/mixed_mode_beam.toml with its concrete lines: trilinear bonds, the
material's strength) on self-sized levels (1e-9 m per step of the ramp), run with ``pdnsm run``
as a child, each run on one thread:

- ``given``: the example's region (11 x 7 elements around the notch and the path to the load);
- ``adaptive@F``: the example with its region replaced by ``[crack_detection] enabled = true`` and
  nothing else but ``strength_fraction = F`` (the criterion is then the stress criterion, Rankine's,
  docs/physics.md §5.4 step 5; the notch's elements and those within 2 horizons start as PD).

    python benchmarks/adaptive_concrete.py --spacing 0.0025 --fractions 0.8,0.9,1.0
    python benchmarks/adaptive_concrete.py --spacing 0.00125 --fractions 0.9 --repeats 3
    python benchmarks/adaptive_concrete.py --smoke                  # tests/test_benchmarks.py

Every run stops at ``--max-steps`` steps of the ramp (52,000: 52 um at the load point, ~75 % of
the peak on the falling branch) so that all end at the same state. Reported per run: the peak and
its step, the PD particles at the end, the wall time, the cracked particles (damage >= 0.35: the
notch's, as a softening bond breaks only at s1) within a horizon of the given region's both
ways, and the crack by its opening: the rows of particles where the given run opens by more than
ten times s0's strain, and the share of them where the run opens within one (two) horizons of it. ``--repeats``: round-robin
repetitions (medians reported; run two at a time with ``--jobs 2`` only to scan, never to time).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import CLI, apply, deck_dict, dump_toml, emit, machine, near_fraction, progress, run_child  # noqa: E402

#: damage of a cracked particle (analysis.crack_damage's default)
CRACKED = 0.35
#: the opening strain of a row that counts as cracked: ten times s0 (~7.5e-5 at both spacings)
OPENING = 7.5e-4


def deck_of(variant: str, spacing: float, max_steps: int) -> dict:
    """The deck dict of ``given`` or ``adaptive@F``."""
    d = deck_dict("mixed_mode_beam")
    d["analysis"].pop("record_every", None)
    d = apply(d, {
        "peridynamics": {"bond_law": "trilinear", "tensile_strength": 3.5e6, "tensile_strength_of": "material",
                         "spacing": spacing, "horizon": 3 * spacing},
        "analysis": {"levels": "self-sized", "max_steps": max_steps},
        "output": {"plots": False},
    })
    d["load"][0]["displacement_increment"] = 1e-9
    if variant.startswith("adaptive@"):
        d["substructure"] = []
        d["crack_detection"] = {"enabled": True, "strength_fraction": float(variant.split("@")[1])}
    elif variant != "given":
        raise SystemExit(f"unknown variant {variant!r}")
    return d


def opening_path(x: np.ndarray, u: np.ndarray, spacing: float) -> dict[float, tuple[float, float]]:
    """The crack of a softening run by its opening, row by row: for every row of particles, the
    x midway between the two row neighbours whose horizontal displacement jump over their
    distance is largest, with that opening strain. A softening bond breaks only at s1, far past
    the peak, so the particles at damage >= 0.35 are only the notch's here: the opening is
    where the crack is."""
    out: dict[float, tuple[float, float]] = {}
    rows = np.round(x[:, 1] / spacing * 2).astype(np.int64)
    for r in np.unique(rows):
        sel = rows == r
        xr, ur = x[sel, 0], u[sel, 0]
        order = np.argsort(xr)
        xr, ur = xr[order], ur[order]
        if xr.size < 2:
            continue
        dx = np.diff(xr)
        e = np.where(dx < 1.01 * spacing, np.diff(ur) / dx, -np.inf)  # row neighbours only
        k = int(np.argmax(e))
        out[float(r * spacing / 2)] = (float(0.5 * (xr[k] + xr[k + 1])), float(e[k]))
    return out


def path_within(a: dict, ref: dict, radius: float, opening: float) -> Optional[float]:
    """The share of the rows where the reference run opens by more than ``opening`` in which
    run ``a`` has its largest opening within ``radius`` of the reference's (None: no such row)."""
    rows = [y for y, (_, e) in ref.items() if e > opening]
    if not rows:
        return None
    return float(np.mean([y in a and abs(a[y][0] - ref[y][0]) <= radius * (1 + 1e-9) for y in rows]))


def run_one(variant: str, spacing: float, max_steps: int, where: Path) -> dict[str, Any]:
    """One run of ``variant``: its peak, PD particles, cracked particles and wall time."""
    out = where / variant
    deck = where / f"{variant}.toml"
    d = deck_of(variant, spacing, max_steps)
    d["output"]["directory"] = str(out)
    deck.write_text(dump_toml(d), encoding="utf-8")
    r = run_child(CLI + ["run", str(deck), "--threads", "1", "--quiet"])
    rows = list(csv.DictReader(open(out / "history.csv", encoding="utf-8")))
    peak = max(rows, key=lambda x: float(x["load"]))
    z = np.load(out / "final_state.npz")
    return {
        "variant": variant,
        "wall_s": r["wall_s"],
        "peak_N": float(peak["load"]),
        "peak_step": int(peak["step"]),
        "pd_particles": int(len(z["pd_x"])),
        "cracked": z["pd_x"][z["pd_damage"] >= CRACKED].tolist(),
        "opening": opening_path(z["pd_x"], z["pd_u"], spacing),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, default=0.0025, help="peridynamics.spacing (m); horizon 3x")
    ap.add_argument("--fractions", default="0.9", help="strength_fraction values, comma-separated")
    ap.add_argument("--max-steps", type=int, help="steps of the ramp (1e-9 m each; default 52,000)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (timings then compare only within a batch)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny: 5 mm spacing, 6,000 steps unless --max-steps (tests/test_benchmarks.py)")
    args = ap.parse_args()
    if args.smoke:
        args.spacing, args.repeats = 0.005, 1
        args.max_steps = args.max_steps or 6000
    args.max_steps = args.max_steps or 52000
    variants = ["given"] + [f"adaptive@{float(f):g}" for f in args.fractions.split(",")]
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="adaptive-concrete-") as tmp:
        for k in range(args.repeats):
            where = Path(tmp) / f"r{k}"
            where.mkdir()
            with ThreadPoolExecutor(args.jobs) as pool:
                done = list(pool.map(lambda v: run_one(v, args.spacing, args.max_steps, where), variants))
            for r in done:
                runs[r["variant"]].append(r)
                progress({k2: v for k2, v in r.items() if k2 not in ("cracked", "opening")})
    ref = runs["given"][0]
    delta = 3 * args.spacing
    rows = []
    for v in variants:
        r = runs[v][0]
        wall = statistics.median(x["wall_s"] for x in runs[v])
        rows.append({
            "variant": v,
            "peak_N": r["peak_N"],
            "peak_vs_given": r["peak_N"] / ref["peak_N"] - 1.0,
            "peak_step": r["peak_step"],
            "pd_particles": r["pd_particles"],
            "cracked": len(r["cracked"]),
            "cracked_within_delta_of_given": near_fraction(r["cracked"], ref["cracked"], delta),
            "given_within_delta_of_it": near_fraction(ref["cracked"], r["cracked"], delta),
            # rows where the given run opens past ten times s0's strain (~7.5e-4): the crack
            "path_rows_within_delta": path_within(r["opening"], ref["opening"], delta, OPENING),
            "path_rows_within_2_delta": path_within(r["opening"], ref["opening"], 2 * delta, OPENING),
            "wall_s_median": wall,
            "wall_s": [x["wall_s"] for x in runs[v]],
        })
    given_wall = rows[0]["wall_s_median"]
    for row in rows:
        row["speedup_vs_given"] = given_wall / row["wall_s_median"]
    emit({"machine": machine(), "spacing": args.spacing, "max_steps": args.max_steps,
          "repeats": args.repeats, "jobs": args.jobs, "rows": rows})


if __name__ == "__main__":
    main()
