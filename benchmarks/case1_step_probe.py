"""Case I (NSM) cost per master step with 1 and 2 threads, measured interleaved (medians).
Prints JSON.

    python benchmarks/case1_step_probe.py [--steps 2000] [--repeats 4]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402

from _common import EXAMPLES, emit, interleaved  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=4)
    a = ap.parse_args(argv)
    deck = pdnsm_rs.load_deck(EXAMPLES / "case1.toml")
    models = {t: pdnsm_rs.build_model(deck, threads=t) for t in (1, 2)}
    for m in models.values():
        m.advance(200)  # warm-up

    def us_per_step(t: int) -> float:
        t0 = time.perf_counter()
        models[t].advance(a.steps)
        return (time.perf_counter() - t0) / a.steps * 1e6

    runs = interleaved(a.repeats, models, us_per_step)  # so that machine noise hits both alike
    emit(
        {
            "benchmark": "case1_step_probe",
            "steps": a.steps,
            "repeats": a.repeats,
            "us_per_step_1_thread": statistics.median(runs[1]),
            "us_per_step_2_threads": statistics.median(runs[2]),
            "all_runs_us": runs,
        }
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
