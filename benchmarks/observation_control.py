"""Case I under control by an observation (docs/physics.md §5.10): the explicit scheme's feedback
against the quasi-static scheme's constraint, on `examples/case1_displacement.toml` with its first
load controlled by the root gauge (`root_opening`) or the tip deflection (`tip_deflection`).
Prints JSON: per run the first failure, the peak, the load after it, the observation's lag behind
its ramp, the feedback's gain and compliance, and the wall time (docs/validation.md §8).

    python benchmarks/observation_control.py            # 4 runs, ~5-7 min
    python benchmarks/observation_control.py --only tip_deflection:explicit
    python benchmarks/observation_control.py --smoke    # fe only, a few seconds
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from _common import apply, deck_dict, emit, machine, make_deck, progress  # noqa: E402

#: the observations and their ramps (m per master step): the root gauge at 2e-9 m per 100-step
#: level (validation.md §8), the tip deflection at the example's 3.3e-9 m per step
RAMPS = {"root_opening": 2e-11, "tip_deflection": 3.3e-9}


def controlled(obs: str, scheme: str, max_steps: int, smoke: bool) -> dict:
    """The example deck with its load controlled by ``obs`` in ``scheme``."""
    d = deck_dict("case1_displacement")
    load = dict(d["load"][0])
    load.pop("displacement_increment")
    load.update({"displacement_increment": RAMPS[obs], "control": obs})
    changes: dict = {
        "load": [load],
        "analysis": {"scheme": scheme, "max_steps": max_steps, "record_every": 100 if scheme == "quasistatic" else 500},
        "output": {"vtk": False, "plots": False, "snapshot_loads": []},
    }
    if smoke:
        changes["analysis"]["method"] = "fe"
    return apply(d, changes)


def one(obs: str, scheme: str, max_steps: int, smoke: bool, out: Path) -> dict:
    d = controlled(obs, scheme, max_steps, smoke)
    deck = make_deck(d, source=f"case1_{obs}_{scheme}.toml")
    model = pdnsm_rs.build_model(deck, threads=1)
    t0 = time.perf_counter()
    res = pdnsm_rs.run(deck, out=out / f"{obs}_{scheme}", progress=False, threads=1)
    wall = time.perf_counter() - t0
    s, h = res.summary, res.history
    step = np.asarray(h["step"], dtype=float)
    o = np.asarray(h[obs], dtype=float)
    load = np.asarray(h["load"], dtype=float)
    target = step * RAMPS[obs]
    k = int(np.argmax(np.abs(load)))
    ff = (s.get("events") or {}).get("first_failure")
    row = {
        "observation": obs,
        "scheme": scheme,
        "method": s["method"],
        "steps": s["steps"],
        "first_failure_load": None if not ff else ff["load"],
        "first_failure_step": None if not ff else ff["step"],
        "peak_load": s["peak_load"],
        "peak_step": (s.get("peak") or {}).get("step"),
        "record_of_largest_load": {"step": int(step[k]), "load": float(load[k]), "observation": float(o[k])},
        "final_load": s["final_load"],
        "lag_before_first_failure": None if not ff else float(
            (target - o)[step < ff["step"]][-1]),
        "lag_at_largest_load": float(target[k] - o[k]),
        "lag_max_before_it": float(np.max(np.abs(target[: k + 1] - o[: k + 1]))),
        "damping": model.damping,
        "feedback_rate": model.feedback_rate,
        "feedback_compliance": model.feedback_compliance,
        "time_step": model.time_step,
        "integral_lag": (RAMPS[obs] / (model.feedback_rate * model.time_step)) if model.feedback_rate else None,
        "wall_seconds": wall,
    }
    progress(row)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--smoke", action="store_true", help="fe master only, 2000 steps (a few seconds)")
    ap.add_argument("--max-steps", type=int, default=80000)
    ap.add_argument("--only", action="append", default=[], metavar="OBS:SCHEME",
                    help="run only these (e.g. tip_deflection:explicit); repeatable")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        if args.smoke:
            rows.append(one("tip_deflection", "explicit", 2000, True, Path(tmp)))
        else:
            for obs in ("root_opening", "tip_deflection"):
                for scheme in ("quasistatic", "explicit"):
                    if not args.only or f"{obs}:{scheme}" in args.only:
                        rows.append(one(obs, scheme, args.max_steps, False, Path(tmp)))
    emit({"benchmark": "observation_control", "machine": machine(), "runs": rows})


if __name__ == "__main__":
    main()
