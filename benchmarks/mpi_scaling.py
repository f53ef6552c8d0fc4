"""Strong scaling of the substructures over MPI ranks (issue 15) against the thread team.

A long cantilever (4 m x 0.2 m, 0.05 m master elements) with ``--subs`` PD substructures of
0.1 x 0.2 m (5000 free particles each, as case I's) spaced along it, loaded at the tip with case I's
increment so that it stays elastic (every step costs the same). For each solver, the stepping of
``--steps`` master steps is timed (after a warm-up, the model already built) for

* one process with 1 thread and with 2 threads (the thread team), and
* ``mpirun -n K`` for K = 1, 2 (each rank one thread),

with the bytes and messages per master step each rank sent (``Model.exchange_stats``). A cost model
t(K) = t_master + c_sub * ceil(S / K) + a * ceil(log2 K) + bytes(S) / bandwidth per step (S
substructures; t_master the replicated master step, measured with the fe method on the same mesh;
c_sub one substructure's step; bytes(S) what each rank receives per step, measured) predicts
K = 8..1024 for this deck and for one of 1024 such substructures, with the latency a and
bandwidth of a cluster interconnect (``--latency``, ``--bandwidth``).

    python benchmarks/mpi_scaling.py [--subs 16] [--steps 400] [--repeats 3]

Needs the build with the mpi feature (scripts/install-mpi.sh). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import apply, deck_dict, dump_toml, emit, interleaved, machine, progress  # noqa: E402

LENGTH = 4.0


def deck(subs: int, solver: str, path: Path) -> Path:
    """The many-substructure cantilever as a deck file."""
    d = deck_dict("case1")
    xs = [0.0] + [round(0.05 * k, 10) for k in range(1, int(LENGTH / 0.05) + 1)]
    pitch = (LENGTH - 0.4) / subs
    boxes = []
    for k in range(subs):
        x0 = round(0.05 * round(k * pitch / 0.05), 10)
        boxes.append({"box": [x0, 0.0, round(x0 + 0.1, 10), 0.2]})
    d = apply(
        d,
        {
            "mesh": {"x": xs, "y": [0.0, 0.05, 0.1, 0.15, 0.2]},
            "load": [{"box": [LENGTH, 0.1, LENGTH, 0.1], "direction": [0.0, -1.0], "increment": 0.03}],
            "peridynamics": {"solver": solver},
            "analysis": {"max_steps": 10, "record_every": 10},
            "output": {"vtk": False, "plots": False},
        },
    )
    d["substructure"] = boxes
    path.write_text(dump_toml(d))
    return path


def worker(deck_path: str, steps: int, threads: int) -> None:
    """One timed stepping (run in a child; under mpirun on every rank). Rank 0 prints JSON."""
    import pdnsm_rs
    from pdnsm_rs import mpi
    from pdnsm_rs.deck import load_deck

    w = mpi.init()
    model = pdnsm_rs.build_model(load_deck(deck_path), threads=threads)
    ranks = 1
    if w is not None and w.size > 1:
        ranks = model.distribute()
    model.advance(20)  # warm-up (and the assignment)
    if w is not None:
        w.all_gather(0)  # start together
    before = model.exchange_stats()
    t0 = time.perf_counter()
    model.advance(steps)
    dt = time.perf_counter() - t0
    after = model.exchange_stats()
    sent = {k: after[k] - before[k] for k in after}
    rows = w.all_gather({"seconds": dt, "sent": sent}) if w is not None else [{"seconds": dt, "sent": sent}]
    if w is None or w.root:
        print(json.dumps({
            "ranks": ranks,
            "threads": threads,
            "substructures": model.n_substructures,
            "seconds_per_step": max(r["seconds"] for r in rows) / steps,
            "owners": model.substructure_owners(),
            "step_bytes_per_step": sum(r["sent"]["step_bytes"] for r in rows) / steps,
            "step_messages_per_step": sum(r["sent"]["step_exchanges"] for r in rows) / steps,
            "state_bytes": sum(r["sent"]["state_bytes"] for r in rows),
            "state_exchanges": max(r["sent"]["state_exchanges"] for r in rows),
        }))


def measure(deck_path: Path, steps: int, ranks: int, threads: int) -> dict:
    cmd = [sys.executable, __file__, "--worker", str(deck_path), "--steps", str(steps), "--threads", str(threads)]
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    if ranks > 0:
        cmd = [shutil.which("mpirun") or "mpirun", "-n", str(ranks), "--oversubscribe", "--bind-to", "none", *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if p.returncode != 0:
        raise SystemExit(f"mpi_scaling: {' '.join(cmd)} failed:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def allgather_seconds(k: int, nbytes: float, latency: float, bandwidth: float) -> float:
    """One all-gather of ``nbytes`` in total over ``k`` ranks (recursive doubling): log2(k)
    latencies plus the gathered bytes over the bandwidth."""
    if k <= 1:
        return 0.0
    return math.ceil(math.log2(k)) * latency + nbytes * (k - 1) / k / bandwidth


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--subs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--solvers", default="adr,equilibrium")
    ap.add_argument("--latency", type=float, default=2e-6, help="s per message hop (cluster: 1-2 us)")
    ap.add_argument("--bandwidth", type=float, default=10e9, help="bytes/s (cluster: 10-25 GB/s)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        worker(a.worker, a.steps, a.threads)
        return 0
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"pdnsm-mpi-scaling-{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    report = {"benchmark": "mpi_scaling", "machine": machine(), "substructures": a.subs, "steps": a.steps,
              "repeats": a.repeats, "latency_s": a.latency, "bandwidth_bytes_per_s": a.bandwidth, "solvers": {}}
    configs = [("fe", 1), ("threads", 1), ("threads", 2), ("ranks", 1), ("ranks", 2)]
    for solver in a.solvers.split(","):
        path = deck(a.subs, solver, tmp / f"many-{solver}.toml")
        fe_path = tmp / f"many-{solver}-fe.toml"
        fe_path.write_text(path.read_text().replace('method = "nsm"', 'method = "fe"'))

        def one(c, path=path, fe_path=fe_path):
            kind, n = c
            if kind == "fe":
                r = measure(fe_path, a.steps, ranks=0, threads=1)
            else:
                r = measure(path, a.steps, ranks=n if kind == "ranks" else 0, threads=n if kind == "threads" else 1)
            progress({"solver": solver, "config": f"{kind}={n}", "s_per_step": r["seconds_per_step"]})
            return r

        runs = interleaved(a.repeats, configs, one)
        med = {f"{k}={n}": statistics.median(r["seconds_per_step"] for r in runs[(k, n)]) for k, n in configs}
        two = runs[("ranks", 2)][0]
        # The cost model of one master step at K ranks (docs/performance.md "MPI"):
        #   t(K) = t_master + c_sub * ceil(S / K) + t_exchange(K),
        # t_master the replicated master step (the fe method on the same mesh), c_sub one
        # substructure's step (from one rank), t_exchange(K) = a * ceil(log2 K) + b * bytes(K)
        # (recursive-doubling all-gather: latency a, inverse bandwidth b; bytes(K) = the bytes
        # every rank receives per step = all substructures' answers).
        t_master = med["fe=1"]
        c_sub = (med["ranks=1"] - t_master) / a.subs
        bytes_step = two["step_bytes_per_step"]
        per_sub_bytes = bytes_step / a.subs
        exchange_here = med["ranks=2"] - t_master - c_sub * math.ceil(a.subs / 2)
        predict = {}
        for subs in sorted({a.subs, 1024}):
            t_one = t_master + c_sub * subs
            rows = {}
            for k in (1, 2, 8, 16, 32, 64, 128, 256, 512, 1024):
                comm = allgather_seconds(k, per_sub_bytes * subs, a.latency, a.bandwidth)
                t = t_master + c_sub * math.ceil(subs / k) + comm
                rows[str(k)] = {"seconds_per_step": t, "speedup": t_one / t, "exchange_share": comm / t}
            predict[f"{subs}_substructures"] = rows
        report["solvers"][solver] = {
            "median_seconds_per_step": med,
            "speedup_ranks2_over_ranks1": med["ranks=1"] / med["ranks=2"],
            "ranks2_time_over_threads2": med["ranks=2"] / med["threads=2"],
            "exchange_bytes_per_step": bytes_step,
            "exchange_messages_per_step": two["step_messages_per_step"],
            "state_exchange_bytes_per_advance": two["state_bytes"] / max(1, two["state_exchanges"]),
            "owners_k2": two["owners"],
            "model": {
                "t_master_s": t_master,
                "c_sub_s": c_sub,
                "exchange_at_k2_here_s": exchange_here,
                "bytes_per_substructure_per_step": per_sub_bytes,
                "predicted": predict,
            },
            "all_runs": {f"{k}={n}": [r["seconds_per_step"] for r in runs[(k, n)]] for k, n in configs},
        }
    shutil.rmtree(tmp, ignore_errors=True)
    emit(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
