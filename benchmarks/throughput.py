"""PD bond-update throughput vs particle count (issue 6, Performance 1).

``pdnsm_rs.bench.bench(nx, ny, steps, threads)`` (the ``pdnsm bench`` kernel: horizon 3 dx,
constant kernel, all bonds intact, docs/design.md §4.1) on square grids from 1e4 to 1e6 particles, with
1 and 2 threads. Every (grid, threads) point is measured ``--repeats`` times, interleaved (grid by
grid, threads alternating) so that the other users of the machine hit all points alike; the
number of steps per measurement is chosen for about ``--target-s`` seconds each. Prints JSON with
the medians, min/max and the spread; ``--figure PNG`` draws throughput vs particles (log x).

    .venv/bin/python benchmarks/throughput.py [--grids 100,200,300,500,700,1000] [--repeats 3]
        [--figure docs/figures/perf_throughput.png] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import emit, interleaved, machine, stats  # noqa: E402

import pdnsm_rs.bench as pbench  # noqa: E402


def steps_for(nx: int, ny: int, target_s: float, rate_guess: float = 6e8) -> int:
    """Steps for about ``target_s`` seconds at ``rate_guess`` bond updates/s (14 bonds/particle)."""
    bonds = 14.0 * nx * ny
    return max(3, min(2000, int(target_s * rate_guess / bonds)))


def figure(result: dict, path: Path) -> None:
    """Median bond updates per second vs particle count, one line per thread count (log x)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for t, rows in result["by_threads"].items():
        n = [r["particles"] for r in rows]
        med = [r["bond_updates_per_second"]["median"] / 1e6 for r in rows]
        lo = [r["bond_updates_per_second"]["min"] / 1e6 for r in rows]
        hi = [r["bond_updates_per_second"]["max"] / 1e6 for r in rows]
        ax.errorbar(
            n,
            med,
            yerr=[[m - a for m, a in zip(med, lo)], [b - m for m, b in zip(med, hi)]],
            marker="o",
            capsize=3,
            label=f"{t} thread{'s' if t != '1' else ''}",
        )
    ax.set_xscale("log")
    ax.set_xlabel("particles")
    ax.set_ylabel("bond updates per second [millions]")
    ax.set_ylim(bottom=0)
    ax.grid(True, which="both", alpha=0.3)
    commit = (result["machine"].get("git_commit") or "?")[:8]
    ax.set_title(f"PD bond-force throughput ({result['machine']['cpu_model']}, commit {commit})", fontsize=9)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grids", default="100,200,300,500,700,1000", help="square grid sizes n (n x n)")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--target-s", type=float, default=1.0, help="seconds per measurement (about)")
    ap.add_argument("--figure", type=Path, default=None, help="write the figure here (PNG)")
    ap.add_argument("--smoke", action="store_true", help="grids 20, 40; tiny step counts")
    a = ap.parse_args(argv)
    grids = [int(g) for g in a.grids.split(",") if g.strip()]
    threads = [int(t) for t in a.threads.split(",") if t.strip()]
    if a.smoke:
        grids, a.target_s = [20, 40], 0.01
    if not grids or any(g < 2 for g in grids) or any(t < 1 for t in threads) or a.repeats < 1:
        raise SystemExit("--grids must be >= 2, --threads and --repeats positive")
    env = machine()
    rows: dict[int, list[dict]] = {t: [] for t in threads}
    for n in grids:
        steps = steps_for(n, n, a.target_s)
        pbench.bench(n, n, 2, threads[0])  # warm-up (allocation, page faults)
        runs = interleaved(a.repeats, threads, lambda t: pbench.bench(n, n, steps, t))  # noqa: B023
        for t in threads:
            r0 = runs[t][0]
            med_rate = statistics.median(r["bond_updates_per_second"] for r in runs[t])
            rows[t].append(
                {
                    "grid": f"{n}x{n}",
                    "particles": r0["particles"],
                    "bonds": r0["bonds"],
                    "steps": steps,
                    "threads_reported": r0["threads"],
                    "seconds_per_step": stats([r["seconds_per_step"] for r in runs[t]]),
                    "bond_updates_per_second": stats([r["bond_updates_per_second"] for r in runs[t]]),
                    "ns_per_bond_update": 1e9 / med_rate,
                }
            )
    result = {
        "benchmark": "throughput",
        "smoke": a.smoke,
        "repeats": a.repeats,
        "machine": env,
        "api": "pdnsm_rs.bench.bench(nx, ny, steps, threads)",
        "by_threads": {str(t): rows[t] for t in threads},
    }
    if len(threads) >= 2:
        t1, t2 = threads[0], threads[1]
        result["speedup"] = {
            r1["grid"]: r2["bond_updates_per_second"]["median"] / r1["bond_updates_per_second"]["median"]
            for r1, r2 in zip(rows[t1], rows[t2])
        }
    result["machine"]["loadavg_end"] = list(os.getloadavg())
    if a.figure is not None:
        figure(result, a.figure)
        result["figure"] = str(a.figure)
    emit(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
