"""Adaptive NSM against the region given up front (issue 4, "Adaptive"): case I with no predefined
PD region, for crack-detection thresholds and the ``along_support`` rule, next to the runs with the
region given up front (the paper's root column, and an L-shaped region of the size the adaptive
run ends with). Prints JSON: per run, when the first region was created, the first bond, the
elastic limit and the through-crack load, the PD particles at the end, and the errors against the
run with the paper's region.

    python benchmarks/adaptive_case1.py [--max-steps 57000] [--figures DIR]   # ~3 min here
    python benchmarks/adaptive_case1.py --smoke                               # tiny, for the tests
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from _common import ROOT, apply, deck_dict, emit, make_deck, progress  # noqa: E402

RUNS: list[tuple[str, str, dict[str, Any]]] = [
    # (name, base deck, changes)
    ("given up front: root column (examples/case1.toml)", "case1", {}),
    ("given up front: root column + top row to x = 0.35 m", "case1",
     {"substructure": [{"box": [0.0, 0.0, 0.1, 0.2]}, {"box": [0.1, 0.15, 0.35, 0.2]}]}),
    ("adaptive, threshold 0.40, along_support off", "case1_adaptive",
     {"crack_detection": {"threshold": 0.4, "along_support": False}}),
    ("adaptive, threshold 0.40, along_support on", "case1_adaptive",
     {"crack_detection": {"threshold": 0.4, "along_support": True}}),
    ("adaptive, threshold 0.46, along_support off", "case1_adaptive",
     {"crack_detection": {"threshold": 0.46, "along_support": False}}),
    ("adaptive, threshold 0.46, along_support on (examples/case1_adaptive.toml)", "case1_adaptive", {}),
]


def first_region_load(out: Path) -> float | None:
    with open(out / "history.csv", newline="") as f:
        for row in csv.DictReader(f):
            if int(row["substructures"]) > 0:
                return float(row["load"])
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-steps", type=int, default=57000, help="step cap (57,000 = 1.71 kN)")
    ap.add_argument("--smoke", action="store_true", help="tiny runs for the test suite")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "adaptive_case1")
    a = ap.parse_args(argv)
    report: dict[str, Any] = {"benchmark": "adaptive_case1", "version": pdnsm_rs.__version__,
                              "max_steps": a.max_steps, "runs": []}
    for k, (name, base, changes) in enumerate(RUNS):
        d = apply(deck_dict(base), changes)
        d = apply(d, {"analysis": {"max_steps": a.max_steps, "stop_at": "through_crack", "record_every": 100},
                      "output": {"vtk": False, "plots": False}})
        if a.smoke:
            d = apply(d, {"analysis": {"max_steps": 1200, "record_every": 100}})
            d["load"][0]["increment"] = 3.0  # the master responds within ~1,300 steps (one period)
            d.setdefault("crack_detection", {})["every"] = 20
            # the paper's scheme (the policy reads the master's strains under either solver): its
            # bonds break from step ~1,100, the equilibrium solver's from ~730, and that breakage
            # made the six smoke runs cost ~3 min of the test suite instead of ~30 s
            d = apply(d, {"peridynamics": {"solver": "adr"}})
        out = a.out / f"run_{k}"
        deck = make_deck(d, f"{out.name}.toml")
        t0 = time.perf_counter()
        s = pdnsm_rs.run(deck, out=out, progress=False).summary
        r = {
            "name": name,
            "steps": s["steps"],
            "wall_time_s": round(time.perf_counter() - t0, 2),
            "first_region_load": first_region_load(out),
            "first_failure_load": s["first_failure_load"],
            "elastic_limit_load": s["elastic_limit_load"],
            "ultimate_load": s["ultimate_load"],
            "pd_nodes": s["pd_nodes"],
            "out": out.name,
        }
        z = np.load(out / "final_state.npz")
        if z["pd_x"].size:
            r["pd_extent"] = [z["pd_x"].min(axis=0).tolist(), z["pd_x"].max(axis=0).tolist()]
            i = int(np.argmax(z["pd_damage"]))
            r["max_damage_at"] = z["pd_x"][i].tolist()
        report["runs"].append(r)
        progress(r)
    ref = report["runs"][0]
    for r in report["runs"]:
        for key in ("first_failure_load", "elastic_limit_load", "ultimate_load"):
            r[key + "_vs_given"] = (None if r[key] is None or ref[key] is None else (r[key] - ref[key]) / ref[key])
    emit(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
