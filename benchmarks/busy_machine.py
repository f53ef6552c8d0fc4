"""Case I on a busy machine (issue 16 item 1): the first 30,000 steps with one thread and with the
default thread count (all cores), on an idle machine and with one and with two CPU-bound processes
beside it, which this script starts and stops itself. Prints JSON.

    python benchmarks/busy_machine.py [--steps 30000] [--repeats 3] [--hogs 0,1,2] [--smoke]

Every run is ``pdnsm run`` in a child process (``--quiet``, outputs as the example deck has them);
the time compared is the run loop's ``wall_time_s`` of summary.json (the child's wall time, which
adds the start-up and the plots, is reported too). The repeats are interleaved over the two thread
settings, so that the machine's other load hits both alike. Targets (docs/performance.md §10):
under load the default is at most 1.1 x one thread; idle it is at least 1.3 x faster.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import EXAMPLES, PYTHON, emit, interleaved, machine, progress, run_cli, stats, write_deck  # noqa: E402

#: A CPU-bound process: a pure-Python busy loop (one runnable thread, no memory traffic to speak of).
HOG = [PYTHON, "-c", "while True: pass"]


def start_hogs(n: int) -> list[subprocess.Popen]:
    """``n`` CPU-bound processes, started now."""
    return [subprocess.Popen(HOG, stdin=subprocess.DEVNULL) for _ in range(n)]


def stop_hogs(hogs: list[subprocess.Popen]) -> None:
    """Stop the processes of :func:`start_hogs` (by their own handles) and reap them."""
    for h in hogs:
        h.kill()
    for h in hogs:
        h.wait()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=30_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--hogs", default="0,1,2", help="numbers of CPU-bound processes beside the run")
    ap.add_argument("--smoke", action="store_true", help="600 steps, 1 repeat, 0 and 1 hog (tests)")
    a = ap.parse_args(argv)
    # SIGTERM unwinds (SystemExit), so that the processes started here are stopped, not orphaned
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    if a.smoke:
        a.steps, a.repeats, a.hogs = 600, 1, "0,1"
    levels = [int(x) for x in a.hogs.split(",") if x.strip()]
    cores = os.cpu_count() or 1
    report: dict = {
        "benchmark": "busy_machine",
        "machine": machine(),
        "steps": a.steps,
        "repeats": a.repeats,
        "cores": cores,
        "by_hogs": {},
    }
    with tempfile.TemporaryDirectory(prefix="pdnsm-busy-") as tmp:
        tmpd = Path(tmp)
        deck = write_deck(EXAMPLES / "case1.toml", tmpd, max_steps=a.steps)
        for n in levels:
            hogs = start_hogs(n)
            try:
                time.sleep(0.5 if n else 0.0)  # let the scheduler see them

                def measure(threads):
                    label = "1" if threads == 1 else "default"
                    out = tmpd / f"out_{n}_{label}"
                    r = run_cli(deck, out, threads)
                    row = {
                        "hogs": n,
                        "threads": label,
                        "loop_s": r["summary"]["wall_time_s"],
                        "wall_s": r["wall_s"],
                        "cpu_s": r["user_s"] + r["sys_s"],
                        "steps": r["summary"]["steps"],
                        "threads_used": r["summary"]["threads"],
                        "final_load": r["summary"]["final_load"],
                    }
                    progress(row)
                    return row

                runs = interleaved(a.repeats, [1, None], measure)
            finally:
                stop_hogs(hogs)
            one = [r["loop_s"] for r in runs[1]]
            dflt = [r["loop_s"] for r in runs[None]]
            same = {r["final_load"] for r in runs[1] + runs[None]}
            report["by_hogs"][str(n)] = {
                "one_thread_loop_s": stats(one),
                "default_loop_s": stats(dflt),
                "one_thread_wall_s": stats([r["wall_s"] for r in runs[1]]),
                "default_wall_s": stats([r["wall_s"] for r in runs[None]]),
                "default_cpu_s": stats([r["cpu_s"] for r in runs[None]]),
                "default_threads": runs[None][0]["threads_used"],
                # > 1: the default is slower than one thread
                "default_over_one": statistics.median(dflt) / statistics.median(one),
                "same_final_load": len(same) == 1,
                "runs": {"1": runs[1], "default": runs[None]},
            }
    by = report["by_hogs"]
    checks = {}
    if "0" in by:
        checks["idle_speedup"] = 1.0 / by["0"]["default_over_one"]
        checks["idle_speedup_ge_1_3"] = checks["idle_speedup"] >= 1.3
    loaded = [k for k in by if k != "0"]
    if loaded:
        checks["worst_loaded_ratio"] = max(by[k]["default_over_one"] for k in loaded)
        checks["loaded_ratio_le_1_1"] = checks["worst_loaded_ratio"] <= 1.1
    report["checks"] = checks
    report["machine_end_loadavg"] = list(os.getloadavg())
    emit(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
