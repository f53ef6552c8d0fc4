"""`mpirun -n K pdnsm run DECK` gives bitwise the one-process results (issue 15, python/pdnsm_rs/mpi.py,
rust/src/coupling/model/distributed.rs).

Each deck is run once in one process and under ``mpirun -n K`` for K = 1, 2, 3 (3 ranks on 2 cores:
oversubscribed), and the hashes of tests/bitwise.py (every final_state.npz array; summary.json
without the execution keys, which include ``ranks``) must be equal. The decks are case I, case I
with a second substructure at x = 0.45–0.55 m and adaptive case I, with a load increment 20 x
the deck's so that bonds break, the adaptive region is isolated and grows within a few thousand
steps (the cheap form of the run; the exchange is the same at every step).

The tests need the build with the ``mpi`` feature and ``mpirun`` (scripts/install-mpi.sh). Without
them they are skipped, unless ``PDNSM_REQUIRE_MPI=1`` (set by .ci/run), where they fail.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import pytest

from bitwise import ROOT, array_hashes

from pdnsm_rs import _core
from pdnsm_rs.run import EXECUTION_KEYS

REQUIRED = os.environ.get("PDNSM_REQUIRE_MPI", "") not in ("", "0")
MPIRUN = shutil.which("mpirun")


def _need_mpi() -> None:
    missing = []
    if MPIRUN is None:
        missing.append("mpirun")
    if not _core.mpi_available():
        missing.append("a pdnsm_rs built with the mpi feature")
    if missing:
        msg = f"MPI tests need {' and '.join(missing)} (bash scripts/install-mpi.sh)"
        if REQUIRED:
            pytest.fail(msg + "; PDNSM_REQUIRE_MPI is set")
        pytest.skip(msg)


def mpi_env() -> dict[str, str]:
    """The environment of an mpirun: allowed as root (a container, CI), no thread team per rank."""
    env = dict(os.environ)
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
    return env


def deck_variant(name: str, solver: str, tmp: Path, steps: int, s0: Optional[float] = None) -> Path:
    """Case I (``case1``), case I with a second substructure (``two``) or adaptive case I
    (``adaptive``): load increment 0.6 N/step, ``steps`` steps, a record every 500, ``solver``,
    the critical stretch ``s0`` if given."""
    src = ROOT / "examples" / ("case1_adaptive.toml" if name == "adaptive" else "case1.toml")
    text = src.read_text()
    text = re.sub(r"(?m)^increment\s*=.*$", "increment = 0.6", text)
    text = re.sub(r"(?m)^max_steps\s*=.*$", f"max_steps = {steps}", text)
    text = re.sub(r"(?m)^record_every\s*=.*$", "record_every = 500", text)
    if s0 is not None:
        text = re.sub(r"(?m)^critical_stretch\s*=.*$", f"critical_stretch = {s0!r}", text)
    text = re.sub(r"(?m)^vtk\s*=.*$", "vtk = false", text)
    text = re.sub(r"(?m)^plots\s*=.*$", "plots = false", text)
    i = text.index("\n", text.index("[peridynamics]")) + 1
    text = text[:i] + f'solver = "{solver}"\n' + text[i:]
    if name == "two":
        text = text.replace(
            "[crack_detection]", "[[substructure]]\nbox = [0.45, 0.0, 0.55, 0.2]\n\n[crack_detection]", 1
        )
    out = tmp / f"{name}-{solver}.toml"
    out.write_text(text)
    return out


def hashes(out: Path) -> dict:
    s = json.loads((out / "summary.json").read_text())
    for k in EXECUTION_KEYS:
        s.pop(k, None)
    s.pop("deck", None)
    return {"summary": s, "final_state": array_hashes(out / "final_state.npz")}


def run(deck: Path, out: Path, ranks: int = 0, extra: Optional[list[str]] = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--quiet", *(extra or [])]
    if ranks:
        cmd = [MPIRUN, "-n", str(ranks), "--oversubscribe", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=mpi_env())


#: (deck, solver, steps, critical stretch or None for the deck's, whether bonds break, rank
#: counts): the adaptive region is created in both adaptive runs; the paper's scheme (one ADR
#: iteration per step) lags the fast load, so its runs take a lower critical stretch. The default
#: solver's runs take K = 1, 2, 3; the ADR ones one K each (the CI budget).
CASES = [
    ("case1", "equilibrium", 2800, None, True, (1, 2, 3)),
    ("two", "equilibrium", 2800, None, True, (1, 2, 3)),
    ("adaptive", "equilibrium", 2800, None, True, (1, 2, 3)),
    ("two", "adr", 1500, 2e-5, False, (2,)),
    ("adaptive", "adr", 1500, 2e-5, True, (3,)),
]


@pytest.mark.parametrize(("name", "solver", "steps", "s0", "breaks", "ks"), CASES)
def test_mpirun_results_are_bitwise_the_one_process_ones(
    tmp_path: Path, name: str, solver: str, steps: int, s0: Optional[float], breaks: bool, ks: tuple[int, ...]
):
    _need_mpi()
    deck = deck_variant(name, solver, tmp_path, steps, s0)
    p = run(deck, tmp_path / "one")
    assert p.returncode == 0, p.stderr
    want = hashes(tmp_path / "one")
    assert (want["summary"]["broken_bonds"] > 0) == breaks  # the exchange of broken bonds
    if name == "adaptive":
        assert want["summary"]["substructures"] >= 1
    for k in ks:
        out = tmp_path / f"mpi{k}"
        p = run(deck, out, ranks=k)
        assert p.returncode == 0, f"mpirun -n {k}: {p.stderr}"
        assert p.stdout == "" and p.stderr == "", "--quiet silences every rank"
        got = hashes(out)
        assert got["final_state"] == want["final_state"], f"mpirun -n {k}: final_state.npz differs"
        assert got["summary"] == want["summary"], f"mpirun -n {k}: summary.json differs"
        s = json.loads((out / "summary.json").read_text())
        assert s["ranks"] == k and s["threads"] == 1
    if name == "adaptive" and solver == "equilibrium":
        # checkpoint with 2 ranks before the region exists, resume with 3 to the end: the same bits
        text = deck.read_text().replace("[output]\n", "[output]\ncheckpoint_every = 1\n", 1)
        deck.write_text(text)
        out = tmp_path / "resumed"
        p = run(deck, out, ranks=2, extra=["--max-steps", "2200"])
        assert p.returncode == 0, p.stderr
        assert json.loads((out / "summary.json").read_text())["substructures"] == 0
        p = run(deck, out, ranks=3, extra=["--resume", str(out)])
        assert p.returncode == 0, p.stderr
        got = hashes(out)
        assert got["final_state"] == want["final_state"], "resumed with another K: final_state.npz differs"
        got["summary"].pop("checkpoint", None)
        assert got["summary"] == {k: v for k, v in want["summary"].items() if k != "checkpoint"}


def test_a_launch_of_several_ranks_without_the_mpi_build_says_how_to_get_it(tmp_path: Path):
    """The default build under a launcher of 2 ranks refuses to run the job twice (exit 2)."""
    if _core.mpi_available():
        pytest.skip("this build has MPI")
    deck = deck_variant("case1", "equilibrium", tmp_path, 10)
    env = dict(os.environ, OMPI_COMM_WORLD_SIZE="2", OMPI_COMM_WORLD_RANK="0")
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(tmp_path / "o"), "--quiet"],
        capture_output=True, text=True, timeout=120, env=env,
    )
    assert p.returncode == 2, p.stderr
    assert "scripts/install-mpi.sh" in p.stderr and "2 ranks" in p.stderr
    assert not (tmp_path / "o" / "summary.json").exists()


def _long_deck(tmp: Path, steps: int) -> Path:
    """Two ADR substructures, a slow ramp, a checkpoint at every record (500 steps): a run that
    lasts ~1 ms per step, long enough to be stopped in the middle."""
    deck = deck_variant("two", "adr", tmp, steps)
    text = re.sub(r"(?m)^increment\s*=.*$", "increment = 0.03", deck.read_text())
    deck.write_text(text.replace("[output]\n", "[output]\ncheckpoint_every = 1\n", 1))
    return deck


def _start(deck: Path, out: Path, ranks: int) -> subprocess.Popen:
    cmd = [MPIRUN, "-n", str(ranks), "--oversubscribe", sys.executable, "-m", "pdnsm_rs", "run", str(deck),
           "--out", str(out), "--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=mpi_env())


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, f"the run ended before {path.name} appeared: {proc.communicate()}"
        assert time.monotonic() - t0 < timeout, f"no {path} after {timeout} s"
        time.sleep(0.05)


def _rank_pids(mpirun_pid: int) -> list[int]:
    """The ranks: the children of mpirun (Linux /proc)."""
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                fields = (p / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == mpirun_pid:
                out.append(int(p.name))
    return sorted(out)


def test_a_rank_killed_mid_run_ends_the_job_within_10_s_naming_the_rank(tmp_path: Path):
    _need_mpi()
    deck = _long_deck(tmp_path, 200000)
    proc = _start(deck, tmp_path / "out", 2)
    try:
        _wait_for(tmp_path / "out" / "checkpoint.npz", proc)
        ranks = _rank_pids(proc.pid)
        assert len(ranks) == 2, ranks
        os.kill(ranks[-1], signal.SIGKILL)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=10)
        assert time.monotonic() - t0 < 10
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert re.search(r"rank \d+ .*(signal 9|Killed)", err), err


@pytest.mark.slow
def test_sigterm_stops_every_rank_and_a_resume_with_another_k_gives_the_same_bits(tmp_path: Path):
    """SIGTERM to mpirun: rank 0 writes the checkpoint and an interrupted summary; the resume with
    3 ranks ends with the bits of the one-process run in one go (~30 s: slow)."""
    _need_mpi()
    deck = _long_deck(tmp_path, 6000)
    p = run(deck, tmp_path / "one")
    assert p.returncode == 0, p.stderr
    want = hashes(tmp_path / "one")
    out = tmp_path / "out"
    proc = _start(deck, out, 2)
    _wait_for(out / "checkpoint.npz", proc)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=60)
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and s["signal"] == "SIGTERM" and s["steps"] < 6000
    p = run(deck, out, ranks=3, extra=["--resume", str(out)])
    assert p.returncode == 0, p.stderr
    got = hashes(out)
    assert got["final_state"] == want["final_state"]
    assert got["summary"] == want["summary"]


def test_mpi_scaling_benchmark_smoke():
    """benchmarks/mpi_scaling.py runs (tiny sizes), so that it does not rot."""
    _need_mpi()
    p = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "mpi_scaling.py"), "--subs", "2", "--steps", "20",
         "--repeats", "1", "--solvers", "adr"],
        capture_output=True, text=True, timeout=300, env=mpi_env(),
    )
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)["solvers"]["adr"]
    assert r["owners_k2"] == [0, 1] and r["exchange_messages_per_step"] == 2.0
    assert set(r["median_seconds_per_step"]) == {"fe=1", "threads=1", "threads=2", "ranks=1", "ranks=2"}


def test_sweep_over_mpi_ranks_equals_the_runs_made_one_by_one(tmp_path: Path):
    """``mpirun -n 3 pdnsm sweep DECK --set ... --mpi``: rank 0 hands the two runs to the two other
    ranks (mpi4py's MPICommExecutor), each run a child ``pdnsm run`` without the launcher's
    variables (pdnsm_rs.mpi.without_launcher); each run's results are bitwise those of the same
    deck run on its own in one process."""
    _need_mpi()
    try:
        import mpi4py  # noqa: F401
    except ImportError:
        if REQUIRED:
            pytest.fail("pdnsm sweep --mpi needs mpi4py (bash scripts/install-mpi.sh); PDNSM_REQUIRE_MPI is set")
        pytest.skip("pdnsm sweep --mpi needs mpi4py (bash scripts/install-mpi.sh)")
    deck = deck_variant("case1", "adr", tmp_path, 1500, 2e-5)
    out = tmp_path / "sweep"
    cmd = [MPIRUN, "-n", "3", "--oversubscribe", sys.executable, "-m", "pdnsm_rs", "sweep", str(deck),
           "--set", "load[0].increment=0.5,0.6", "--mpi", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=mpi_env())
    assert p.returncode == 0, p.stdout + p.stderr
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [r["status"] for r in rows] == ["ok", "ok"], rows
    for r, inc in zip(rows, ("0.5", "0.6")):
        one = tmp_path / f"one-{inc}.toml"
        one.write_text(re.sub(r"(?m)^increment\s*=.*$", f"increment = {inc}", deck.read_text()))
        q = run(one, tmp_path / f"one-{inc}")
        assert q.returncode == 0, q.stderr
        want, got = hashes(tmp_path / f"one-{inc}"), hashes(out / r["run"])
        assert got["final_state"] == want["final_state"], f"run {r['run']}: final_state.npz differs"
        assert got["summary"] == want["summary"], f"run {r['run']}: summary.json differs"
