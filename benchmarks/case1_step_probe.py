"""Case I (NSM) cost per master step with 1 and 2 threads, measured interleaved (medians).
Prints JSON.

    python benchmarks/case1_step_probe.py [--steps 2000] [--repeats 4]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import pdnsm_rs

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=4)
    a = ap.parse_args(argv)
    deck = pdnsm_rs.load_deck(ROOT / "examples" / "case1.toml")
    models = {t: pdnsm_rs.build_model(deck, threads=t) for t in (1, 2)}
    for m in models.values():
        m.advance(200)  # warm-up
    runs: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(a.repeats):  # interleaved, so that machine noise hits both alike
        for t, m in models.items():
            t0 = time.perf_counter()
            m.advance(a.steps)
            runs[t].append((time.perf_counter() - t0) / a.steps * 1e6)
    print(
        json.dumps(
            {
                "benchmark": "case1_step_probe",
                "steps": a.steps,
                "repeats": a.repeats,
                "us_per_step_1_thread": statistics.median(runs[1]),
                "us_per_step_2_threads": statistics.median(runs[2]),
                "all_runs_us": runs,
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
