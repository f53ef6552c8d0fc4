"""Parallel speed of independent substructures (issue 4): two equal PD substructures advanced with
1 and 2 threads. Prints JSON: median seconds per step for each thread count and their ratio.

    python benchmarks/parallel_substructures.py [--steps 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import pdnsm_rs  # noqa: E402
from pdnsm_rs.deck import parse_deck  # noqa: E402

from _common import emit, interleaved  # noqa: E402
from test_run import deck_text  # noqa: E402

# Two 0.1 x 0.2 m regions of 5000 free particles each (column 1 and the column at x = 0.5..0.6).
TWO = "\n[[substructure]]\nbox = [0.0, 0.0, 0.1, 0.2]\n[[substructure]]\nbox = [0.5, 0.0, 0.6, 0.2]\n"


def measure(threads: int, steps: int) -> float:
    model = pdnsm_rs.build_model(parse_deck(deck_text(tail=TWO)), threads=threads)
    assert model.n_substructures == 2, model.substructure_elements()
    model.advance(50)  # warm-up
    t0 = time.perf_counter()
    model.advance(steps)
    return (time.perf_counter() - t0) / steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    runs = interleaved(a.repeats, (1, 2), lambda t: measure(t, a.steps))  # so that noise hits both alike
    med = {t: statistics.median(v) for t, v in runs.items()}
    emit(
        {
            "benchmark": "parallel_substructures",
            "substructures": 2,
            "particles_per_substructure": 5600,
            "steps": a.steps,
            "repeats": a.repeats,
            "cpus": os.cpu_count(),
            "seconds_per_step_1_thread": med[1],
            "seconds_per_step_2_threads": med[2],
            "speedup": med[1] / med[2],
            "all_runs": runs,
        }
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
