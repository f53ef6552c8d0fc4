"""Full PD against PD-NSM and FE in the elastic range (issue 6, validation item 3, elastic part):
case I under a constant 1000 N tip load with unbreakable bonds (s0 = 1), each run until its tip
deflection changes by less than 1e-5 (relative) over a block of steps. Prints JSON.

    python benchmarks/fullpd_elastic.py            # ~4 min here (full PD needs ~1.5e5 ADR iterations)
    python benchmarks/fullpd_elastic.py --smoke    # a few thousand steps, for the test suite
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from pdnsm_rs.deck import parse_deck  # noqa: E402

from _common import EXAMPLES, emit  # noqa: E402


def deck(method: str) -> "pdnsm_rs.deck.Deck":
    s = (EXAMPLES / "case1.toml").read_text()
    s = s.replace("increment = 0.03", "value = 1000.0").replace("critical_stretch = 8e-5", "critical_stretch = 1.0")
    s = re.sub(r'(?m)^method = "nsm"', f'method = "{method}"', s)
    return parse_deck(s, source=f"case1_elastic_{method}.toml", base_dir=EXAMPLES)


def settle(method: str, block: int, max_steps: int, tol: float) -> dict:
    model = pdnsm_rs.build_model(deck(method))
    t0 = time.perf_counter()
    prev = None
    while model.step < max_steps:
        model.advance(block)
        u = model.loaded_displacement
        if prev is not None and abs(u - prev) <= tol * abs(u):
            break
        prev = u
    return {
        "method": method,
        "steps": model.step,
        "tip_deflection_m": model.loaded_displacement,
        "converged": prev is not None and abs(model.loaded_displacement - prev) <= tol * abs(model.loaded_displacement),
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "pd_nodes": model.pd_nodes,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--smoke", action="store_true")
    a = ap.parse_args(argv)
    block, cap = (500, 2000) if a.smoke else (5000, 300000)
    runs = {m: settle(m, block, cap, 1e-5) for m in ("fe", "nsm", "fullpd")}
    fe = runs["fe"]["tip_deflection_m"]
    out = {
        "benchmark": "fullpd_elastic",
        "load_N": 1000.0,
        "runs": runs,
        "ratio_to_fe": {m: r["tip_deflection_m"] / fe for m, r in runs.items()},
        "nsm_vs_fullpd": runs["nsm"]["tip_deflection_m"] / runs["fullpd"]["tip_deflection_m"] - 1.0,
        "beam_theory_m": {"euler_bernoulli": 1.1364e-4, "timoshenko": 1.1727e-4},
    }
    emit(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
