"""Interrupts and instability (issue 7): SIGINT / SIGTERM / SIGKILL during `pdnsm run`, and a
deliberately unstable model (time step forced above the critical one) ending in InstabilityError.

Every resumed run is compared with a run in one go of the same deck (bitwise), so "a usable
checkpoint" means: it reproduces the uninterrupted results.
"""

from __future__ import annotations

import errno
import functools
import importlib
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from pdnsm_rs import _core
from pdnsm_rs.build import model_config
from pdnsm_rs.checkpoint import CHECKPOINT_NAME, load_checkpoint
from pdnsm_rs.deck import parse_deck
from pdnsm_rs.errors import InstabilityError
from pdnsm_rs.output import read_history
from pdnsm_rs.summary import instability_step

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_checkpoint import case1_text, same_results  # noqa: E402

run_mod = importlib.import_module("pdnsm_rs.run")

LONG = dict(max_steps=100_000, stop_at="max_steps", record=100, checkpoint_every=5, vtk=True)


def start(deck: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for(proc: subprocess.Popen, out: Path, rows: int, checkpoint: bool = False, timeout: float = 300) -> None:
    """Until history.csv has ``rows`` records (and a checkpoint exists, if asked)."""
    t0 = time.time()
    hist = out / "history.csv"
    while True:
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early: {proc.returncode} {proc.stderr.read()}")
        n = len(hist.read_text().splitlines()) - 1 if hist.exists() else 0
        if n >= rows and (not checkpoint or (out / CHECKPOINT_NAME).exists()):
            return
        assert time.time() - t0 < timeout
        time.sleep(0.05)


def check_pvd(out: Path) -> list[str]:
    """fields.pvd parses and every file it lists exists and is readable by meshio."""
    import meshio

    root = ET.parse(out / "fields.pvd").getroot()
    files = [d.get("file") for d in root.iter("DataSet")]
    assert files
    for f in files:
        assert (out / f).exists(), f
    meshio.read(out / files[-1])
    meshio.read(out / files[-2])
    return files


def resume_and_compare(tmp_path: Path, deck: Path, out: Path, ck_step: int) -> None:
    """Resume ``out`` to a few records past the checkpoint, run the same in one go, compare."""
    target = (ck_step // 100 + 3) * 100
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--resume", str(out), "--max-steps", str(target), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    ref = tmp_path / "ref"
    run_mod.run(parse_deck(deck.read_text(), source=str(deck)), out=ref, progress=False, max_steps=target)
    same_results(ref, out)


@pytest.mark.parametrize("sig,code", [pytest.param(signal.SIGINT, 130, marks=pytest.mark.full), (signal.SIGTERM, 143)])
def test_signal_writes_results_and_a_usable_checkpoint(tmp_path: Path, sig: int, code: int):
    deck = tmp_path / "long.toml"
    deck.write_text(case1_text(**LONG))
    out = tmp_path / "run"
    proc = start(deck, out)
    wait_for(proc, out, rows=8)
    t_sig = time.time()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    latency = time.time() - t_sig
    assert proc.returncode == code, err
    assert "Traceback" not in err
    assert "--resume" in err  # tells the user how to continue
    assert latency < 30, latency
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["signal"] == signal.Signals(sig).name
    assert s["error"] is None
    check_pvd(out)
    ck = load_checkpoint(out)
    assert ck.run["reason"] == "interrupt"
    assert ck.step == s["steps"] >= 700
    hist = read_history(out)
    assert hist["step"][-1] == s["steps"]  # the record of the interruption
    if sig == signal.SIGINT:  # the full comparison once (it costs a reference run)
        resume_and_compare(tmp_path, deck, out, ck.step)


@pytest.mark.full
def test_sigkill_leaves_a_readable_pvd_and_the_last_checkpoint(tmp_path: Path):
    deck = tmp_path / "long.toml"
    deck.write_text(case1_text(**LONG))
    out = tmp_path / "run"
    proc = start(deck, out)
    wait_for(proc, out, rows=14, checkpoint=True)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "summary.json").exists()
    check_pvd(out)
    hist = read_history(out)
    ck = load_checkpoint(out)
    assert ck.run["reason"] == "periodic"
    # A periodic checkpoint is written before its chunk's record (the post-chunk work, redone on
    # resume): a kill between the two leaves it one record ahead of history.csv.
    ahead = 0 if ck.run["post_done"] else LONG["record"]
    assert 0 < ck.step <= hist["step"][-1] + ahead
    resume_and_compare(tmp_path, deck, out, max(ck.step, int(hist["step"][-1])))


def unstable_setup(factor: float = 1.5):
    deck = parse_deck(case1_text(max_steps=2000, stop_at="max_steps", record=10, checkpoint_every=1, vtk=True))
    nodes, elements, cfg = model_config(deck, 1)
    crit = _core.Model(nodes, elements, cfg).critical_time_step
    return deck, nodes, elements, cfg, factor * crit, crit


def blow_up_step(nodes, elements, cfg, dt) -> tuple[int, int]:
    """(first step whose displacements exceed 10 x the static response to the current load, the
    step of the InstabilityError), stepping the unsafe model one step at a time. A stable run stays
    below ~2 x (dynamic amplification of a ramp), so the first number is an independent onset."""
    m = _core.Model(nodes, elements, dict(cfg, time_step=dt, unsafe_time_step=True))
    onset = None
    for _ in range(5000):
        try:
            m.advance(1)
        except InstabilityError as e:
            return (onset if onset is not None else m.step), instability_step(e)
        bound = 10.0 * m.compliance * abs(m.load)
        u = np.abs(m.fe_u()).max()
        if onset is None and m.step > 1 and not (u <= bound):
            onset = m.step
    raise AssertionError("no InstabilityError in 5000 steps")


def test_unstable_time_step_ends_in_instability_error(tmp_path: Path):
    deck, nodes, elements, cfg, dt, crit = unstable_setup(1.5)
    # refused without the escape hatch
    with pytest.raises(_core.TimeStepError):
        _core.Model(nodes, elements, dict(cfg, time_step=dt))
    onset, err_step = blow_up_step(nodes, elements, cfg, dt)
    assert err_step is not None and err_step <= onset + 100, (onset, err_step)

    out = tmp_path / "unstable"
    with pytest.raises(InstabilityError) as e:
        run_mod.run(deck, out=out, progress=False, config_overrides={"time_step": dt, "unsafe_time_step": True})
    msg = str(e.value)
    assert f"step {err_step}" in msg
    assert "node" in msg and "1.50 x the critical step" in msg
    # results up to the last good record are written
    s = json.loads((out / "summary.json").read_text())
    assert s["error"].startswith("InstabilityError") and s["instability"]["step"] == err_step
    assert s["interrupted"] is False
    hist = read_history(out)
    assert len(hist["step"]) >= 2 and hist["step"][-1] <= err_step
    assert np.all(np.isfinite(hist["displacement"]))
    assert s["steps"] == hist["step"][-1] and s["final_load"] == hist["load"][-1]
    with np.load(out / "final_state.npz") as z:
        assert np.all(np.isfinite(z["fe_u"])) and np.all(np.isfinite(z["pd_u"]))
    check_pvd(out)
    # the last periodic checkpoint is kept, with finite states, and it is before the blow-up
    ck = load_checkpoint(out)
    assert ck.step <= err_step and np.all(np.isfinite(ck.model["displacements"]))


def test_cli_exit_code_of_an_instability(tmp_path: Path, monkeypatch, capsys):
    deck, nodes, elements, cfg, dt, crit = unstable_setup(1.5)
    path = tmp_path / "u.toml"
    path.write_text(case1_text(max_steps=2000, stop_at="max_steps", record=10, vtk=False))
    monkeypatch.setattr(
        run_mod, "run", functools.partial(run_mod.run, config_overrides={"time_step": dt, "unsafe_time_step": True})
    )
    from pdnsm_rs.cli import main

    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "InstabilityError" in err and "Traceback" not in err


def test_slightly_unstable_step_is_also_caught(tmp_path: Path):
    """1.1 x the (conservative, Lanczos-estimated) critical step: slower growth than at 1.5 x, the
    guard still stops it within 100 steps of the onset. (At 1.05 x this model is still stable: the
    estimate of docs/physics.md §5.6 is on the safe side by 5-10 %.)"""
    deck, nodes, elements, cfg, dt, crit = unstable_setup(1.1)
    onset, err_step = blow_up_step(nodes, elements, cfg, dt)
    assert err_step <= onset + 100, (onset, err_step)


@pytest.mark.full
def test_stable_runs_never_trip_the_energy_guard():
    """At 0.9 x critical the kinetic energy stays below the external work (T <= W_ext)."""
    deck, nodes, elements, cfg, dt, crit = unstable_setup(0.9)
    m = _core.Model(nodes, elements, dict(cfg, time_step=dt))
    worst = 0.0
    for _ in range(16):
        m.advance(100)
        if m.external_work > 0:
            worst = max(worst, m.kinetic_energy / m.external_work)
    assert m.broken_bonds > 0  # through fracture
    assert worst < 1.0


def test_sigterm_handler_is_restored_after_a_run(tmp_path: Path):
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    run_mod.run(parse_deck(case1_text(max_steps=50, vtk=False)), out=tmp_path / "o", progress=False)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_sigint_in_process_raises_run_interrupted(tmp_path: Path):
    """The Python API: a signal during run() raises RunInterrupted (a KeyboardInterrupt) after the
    files and the checkpoint are written."""
    import threading

    deck = parse_deck(case1_text(**LONG))
    timer = threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt) as e:
            run_mod.run(deck, out=tmp_path / "o", progress=False)
    finally:
        timer.cancel()
    assert isinstance(e.value, run_mod.RunInterrupted) and e.value.exit_code == 130
    assert load_checkpoint(tmp_path / "o").run["reason"] == "interrupt"


# ---- a full disk, an unwritable results directory (issue 16 item 5) --------------------------------

FULL = dict(max_steps=1000, stop_at="max_steps", record=100, checkpoint_every=2, vtk=True)


def _no_space(*_a, **_k):
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.fixture(scope="module")
def full_deck(tmp_path_factory) -> tuple[Path, Path]:
    """The deck of the full-disk tests (one file, so that every summary names the same deck) and
    its run in one go, made once for the module: the reference of every resumed run below."""
    where = tmp_path_factory.mktemp("full")
    deck = where / "d.toml"
    deck.write_text(case1_text(**FULL))
    ref = where / "ref"
    run_mod.run(parse_deck(deck.read_text(), source=str(deck)), out=ref, progress=False, threads=1)
    return deck, ref


def _full_setup(tmp_path: Path, full_deck: tuple[Path, Path]) -> tuple[Path, Path]:
    return full_deck[0], tmp_path / "run"


def _resume_equals_one_go(full_deck: tuple[Path, Path], out: Path, capsys) -> None:
    from pdnsm_rs import cli

    deck, ref = full_deck
    assert cli.main(["run", str(deck), "--resume", str(out), "--quiet"]) == 0, capsys.readouterr().err
    same_results(ref, out)


def test_a_full_disk_mid_run_names_the_file_and_the_step_and_resumes(tmp_path: Path, monkeypatch, capsys, full_deck):
    from pdnsm_rs import cli, output

    deck, out = _full_setup(tmp_path, full_deck)
    real = output.write_vtu

    def fills_at_record_5(path, *a, **k):
        if Path(path).name == "pd_000005.vtu":  # the record of step 500
            with open(path, "wb") as f:  # a partial file, as a full disk leaves it
                f.write(b"<?xml")
            _no_space()
        return real(path, *a, **k)

    monkeypatch.setattr(output, "write_vtu", fills_at_record_5)
    code = cli.main(["run", str(deck), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert str(out / "fields" / "pd_000005.vtu") in err and "at step 500" in err and "No space left" in err
    assert "Traceback" not in err and "unexpected error" not in err
    assert f"--resume {out}" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["error"].startswith("OutputError: cannot write") and "pd_000005.vtu" in s["error"]
    assert s["steps"] == 500
    assert not (out / "fields" / "pd_000005.vtu").exists(), "the partial file is removed"
    assert read_history(out)["step"].tolist() == [0, 100, 200, 300, 400, 500]
    assert load_checkpoint(out).step == 400  # the last good one (every 2nd record)
    check_pvd(out)
    monkeypatch.undo()
    _resume_equals_one_go(full_deck, out, capsys)


@pytest.mark.full
def test_a_failed_checkpoint_write_keeps_the_previous_checkpoint(tmp_path: Path, monkeypatch, capsys, full_deck):
    from pdnsm_rs import checkpoint as ckpt_mod
    from pdnsm_rs import cli

    deck, out = _full_setup(tmp_path, full_deck)
    real = ckpt_mod.atomic_write
    calls = {"n": 0}

    def second_fails(path, write, **kw):
        calls["n"] += 1
        if calls["n"] == 2:  # the checkpoint of step 400: the disk fills while it is written
            def partial(f):
                f.write(b"PK\x03\x04")
                _no_space()

            return real(path, partial, **kw)
        return real(path, write, **kw)

    monkeypatch.setattr(ckpt_mod, "atomic_write", second_fails)
    code = cli.main(["run", str(deck), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert str(out / CHECKPOINT_NAME) in err and "at step 400" in err and "Traceback" not in err
    assert load_checkpoint(out).step == 200  # the previous one, intact
    assert not list(out.glob(".checkpoint.npz.*")), "no temporary file left behind"
    s = json.loads((out / "summary.json").read_text())
    assert "checkpoint.npz" in s["error"] and s["steps"] == 400
    monkeypatch.undo()
    _resume_equals_one_go(full_deck, out, capsys)


def test_an_output_directory_that_cannot_be_made_or_written_exits_2(tmp_path: Path, monkeypatch, capsys):
    from pdnsm_rs import cli

    deck = tmp_path / "d.toml"
    deck.write_text(case1_text(**FULL))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert cli.main(["run", str(deck), "--out", str(blocker / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(blocker / "out") in err and "cannot create the output directory" in err
    # a full disk before the start: the probe write fails
    monkeypatch.setattr(os, "fsync", _no_space)
    out = tmp_path / "out"
    assert cli.main(["run", str(deck), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{out}: cannot write to the output directory: No space left on device" in err
    assert "Traceback" not in err
    assert list(out.iterdir()) == [], "nothing written, the probe removed"


@pytest.fixture()
def small_tmpfs(tmp_path: Path):
    """A 3 MiB tmpfs (needs root and mount(8)); skipped where it cannot be mounted."""
    where = tmp_path / "small"
    where.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(where)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.mark.full
def test_a_real_full_disk_stops_cleanly_and_the_checkpoint_resumes(tmp_path: Path, small_tmpfs: Path):
    import shutil

    deck = tmp_path / "d.toml"
    deck.write_text(case1_text(**dict(FULL, checkpoint_every=1)))
    out = small_tmpfs / "run"
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=300,
    )
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr and "unexpected error" not in p.stderr
    assert f"cannot write {out}" in p.stderr and " at step " in p.stderr and "No space left" in p.stderr
    step = int(p.stderr.split(" at step ")[1].split(":")[0])
    hist = read_history(out)
    assert 0 <= hist["step"][-1] <= step
    ck = load_checkpoint(out)
    assert ck.step <= step
    # make room (here: move the directory to a disk with room), then resume from that checkpoint
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    r = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--resume", str(moved), "--quiet"],
        capture_output=True, text=True, timeout=300,
    )
    assert r.returncode == 0, r.stderr
    ref = tmp_path / "ref"
    run_mod.run(parse_deck(deck.read_text(), source=str(deck)), out=ref, progress=False, threads=1)
    same_results(ref, moved)
