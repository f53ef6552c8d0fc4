"""The run loop and the coupled methods through the public API and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pdnsm_rs
from pdnsm_rs.deck import parse_deck

MESH_X = "[0.0, 0.1, " + ", ".join(f"{0.05 * k:.2f}" for k in range(3, 21)) + "]"

BASE = """
title = "{title}"
[material]
youngs_modulus = 22e9
poissons_ratio = 0.3333333333333333
density = 2400.0
thickness = 0.2
[mesh]
x = {mesh_x}
y = [0.0, 0.05, 0.1, 0.15, 0.2]
[[support]]
box = [0.0, 0.0, 0.0, 0.2]
fix = ["x", "y"]
[[load]]
box = [1.0, 0.1, 1.0, 0.1]
direction = [0.0, -1.0]
{load}
[peridynamics]
spacing = 0.002
horizon = 0.006
kernel = "huang"
critical_stretch = {s0}
{extra_pd}
[analysis]
method = "{method}"
max_steps = {steps}
record_every = {record}
stop_at = "max_steps"
{extra_analysis}
[output]
vtk = {vtk}
plots = false
"""


def deck_text(
    *,
    title="test",
    load="increment = 0.03",
    s0="8e-5",
    method="nsm",
    steps=200,
    record=100,
    vtk="false",
    extra_pd="",
    extra_analysis="",
    tail="",
):
    return (
        BASE.format(
            title=title,
            mesh_x=MESH_X,
            load=load,
            s0=s0,
            method=method,
            steps=steps,
            record=record,
            vtk=vtk,
            extra_pd=extra_pd,
            extra_analysis=extra_analysis,
        )
        + tail
    )


COLUMN1 = "\n[[substructure]]\nbox = [0.0, 0.0, 0.1, 0.2]\n"
MIDDLE = "\n[[substructure]]\nbox = [0.5, 0.05, 0.6, 0.15]\n"


def cli(*args, timeout=900):
    return subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.full
def test_threads_give_bitwise_identical_results(tmp_path: Path):
    """Two substructures advanced in parallel: 1 and 2 threads agree bit for bit, with bonds breaking
    (at 40 N per step the root region breaks its first bonds near step 220, ~1,600 by step 300)."""
    text = deck_text(load="increment = 40.0", steps=300, record=100, tail=COLUMN1 + MIDDLE)
    deck = tmp_path / "two.toml"
    deck.write_text(text)
    outs = []
    for threads in (1, 2):
        out = tmp_path / f"t{threads}"
        p = cli("run", deck, "--out", out, "--threads", threads, "--quiet")
        assert p.returncode == 0, p.stderr
        outs.append(out)
    s = [json.loads((o / "summary.json").read_text()) for o in outs]
    assert s[0]["substructures"] == 2
    assert s[0]["broken_bonds"] > 0, "the comparison must cover bond breakage"
    assert s[0]["broken_bonds"] == s[1]["broken_bonds"]
    a, b = (np.load(o / "final_state.npz") for o in outs)
    for key in ("pd_x", "pd_u", "pd_damage", "fe_u"):
        assert a[key].shape == b[key].shape
        assert np.array_equal(a[key], b[key]), key
    assert (outs[0] / "history.csv").read_bytes().split(b"\n")[1:] == (outs[1] / "history.csv").read_bytes().split(
        b"\n"
    )[1:]


def test_equilibrium_substructures_keep_the_masters_critical_step():
    """docs/physics.md §5.7: at equilibrium the region is a superelement in place of K_s; case I's
    coupled step is the master's own (an independent check: 1.548605e-5 s, against 8.73e-6 s with
    the ADR collar)."""
    model = pdnsm_rs.build_model(parse_deck(deck_text(tail=COLUMN1)))
    assert model.solver == "equilibrium"
    assert model.critical_time_step == pytest.approx(model.critical_time_step_fe, rel=1e-6)
    assert model.critical_time_step == pytest.approx(1.548605e-5, rel=1e-5)


def test_quasistatic_fe_and_bad_solver_keys_are_refused_naming_the_key(tmp_path: Path):
    for text, key in (
        (deck_text(method="fe", extra_analysis='scheme = "quasistatic"'), "analysis.scheme"),
        (deck_text(extra_pd='solver = "newton"', tail=COLUMN1), "peridynamics.solver"),
        (deck_text(extra_pd="break_fraction = 0.0", tail=COLUMN1), "peridynamics.break_fraction"),
        (deck_text(extra_pd="break_fraction = 1.5", tail=COLUMN1), "peridynamics.break_fraction"),
        (deck_text(extra_analysis='scheme = "implicit"', tail=COLUMN1), "analysis.scheme"),
        (deck_text(extra_pd='bond_factor = "paper"', tail=COLUMN1), "peridynamics.bond_factor"),
    ):
        deck = tmp_path / "bad.toml"
        deck.write_text(text)
        p = cli("validate", deck)
        assert p.returncode == 2, (key, p.stdout, p.stderr)
        assert key in p.stderr and "Traceback" not in p.stderr, (key, p.stderr)
    # the bond factor's refusal is the core's one text (options.rs bond_factor_refusal): in the
    # quasi-static scheme it names the scheme, which overrides any solver; without the energy
    # correction the factor is unused and accepted
    deck.write_text(deck_text(extra_pd='bond_factor = "paper"', extra_analysis='scheme = "quasistatic"', tail=COLUMN1))
    p = cli("validate", deck)
    assert p.returncode == 2 and "quasi-static scheme cannot use it" in p.stderr, p.stderr
    assert 'solver = "adr"' not in p.stderr, p.stderr
    deck.write_text(deck_text(extra_pd='bond_factor = "paper"\nsolver = "adr"', tail=COLUMN1))
    assert cli("validate", deck).returncode == 0
    deck.write_text(deck_text(extra_pd='bond_factor = "paper"\nsurface_correction = "none"', tail=COLUMN1))
    p = cli("validate", deck)
    assert p.returncode == 0, p.stderr
    # an adr_* key under the equilibrium solver is a warning, not an error
    deck.write_text(deck_text(extra_pd="adr_iterations = 3", tail=COLUMN1))
    p = cli("validate", deck)
    assert p.returncode == 0 and "warning" in p.stderr and "peridynamics.adr_iterations" in p.stderr


def test_time_step_above_the_coupled_critical_one_is_refused(tmp_path: Path):
    adr = 'solver = "adr"'
    model = pdnsm_rs.build_model(parse_deck(deck_text(tail=COLUMN1, extra_pd=adr)))
    crit = model.critical_time_step
    assert crit < 0.7 * model.critical_time_step_fe  # the collar stiffens the master (docs/physics.md §5.6)
    deck = tmp_path / "dt.toml"
    deck.write_text(deck_text(extra_analysis=f"time_step = {1.1 * crit!r}", tail=COLUMN1, extra_pd=adr))
    p = cli("run", deck, "--out", tmp_path / "o", "--quiet")
    assert p.returncode == 2, p.stderr
    assert "analysis.time_step" in p.stderr and "Traceback" not in p.stderr
    import re

    numbers = [float(v) for v in re.findall(r"\d\.\d+e-?\d+", p.stderr)]
    assert any(abs(v / (1.1 * crit) - 1) < 1e-3 for v in numbers), p.stderr  # the given step
    assert any(abs(v / crit - 1) < 1e-3 for v in numbers), p.stderr  # the critical step


def test_fe_method_ignores_pd_and_nsm_reports_pd_counts():
    fe = pdnsm_rs.build_model(parse_deck(deck_text(method="fe", tail=COLUMN1)))
    assert fe.n_substructures == 0 and fe.pd_nodes == 0
    nsm = pdnsm_rs.build_model(parse_deck(deck_text(tail=COLUMN1)))
    # docs/physics.md §8.1: 5000 free + 300 embedded + 300 fixed particles.
    assert nsm.n_substructures == 1
    assert nsm.pd_nodes == 5600
    x, u, d = nsm.pd_fields()
    assert x.shape == (5000, 2) and u.shape == (5000, 2) and d.shape == (5000,)


def test_pdfem_and_fullpd_build_the_reference_models():
    pdfem = pdnsm_rs.build_model(parse_deck(deck_text(method="pdfem", tail=COLUMN1)))
    assert pdfem.pd_nodes == 5600
    full = pdnsm_rs.build_model(parse_deck(deck_text(method="fullpd")))
    # The whole beam: 500 x 100 free particles plus the 3 x 100 clamp layer.
    assert full.pd_nodes == 50000 + 300
    full.advance(5)
    assert full.step == 5 and full.loaded_displacement > 0


def test_adaptive_isolation_happens_before_the_first_bond_failure(tmp_path: Path):
    """The region is made at step ~700 (2.1 kN), the first bond breaks at step 736; the run stops
    soon after (it went on to step 1,200, through ~1,500 breaks it does not read)."""
    text = deck_text(
        load="increment = 3.0",
        steps=760,
        record=100,
        tail="\n[crack_detection]\nenabled = true\nthreshold = 0.4\nevery = 20\n",
    )
    res = pdnsm_rs.run(parse_deck(text), out=tmp_path / "ad", progress=False)
    s = res.summary
    assert s["substructures"] >= 1
    h = res.history
    first_sub = h["load"][np.argmax(h["substructures"] > 0)]
    assert s["first_failure_load"] is not None and s["first_failure_load"] > first_sub


def test_history_time_sums_the_steps_when_isolation_shortens_the_step(tmp_path: Path):
    """history.csv's time is Σ Δt: creating a substructure shrinks the step (docs/physics.md §5.6:
    the ADR collar), and the time of the records before it must not be rescaled to the new step."""
    text = deck_text(
        load="increment = 3.0",
        steps=1200,
        record=100,
        extra_pd='solver = "adr"',
        tail="\n[crack_detection]\nenabled = true\nthreshold = 0.4\nevery = 20\n",
    )
    deck = parse_deck(text)
    model = pdnsm_rs.build_model(deck)
    dt_fe = model.time_step
    res = pdnsm_rs.run(deck, out=tmp_path / "ad", progress=False)
    h = res.history
    dt_end = res.summary["time_step"]
    assert dt_end < 0.9 * dt_fe  # the run did change its step
    assert np.all(np.diff(h["time"]) > 0)
    # Until the first substructure the master alone runs, at its own step.
    before = h["substructures"] == 0
    assert before.sum() >= 2
    assert np.allclose(h["time"][before], h["step"][before] * dt_fe, rtol=1e-12, atol=0.0)
    # After it, each step is at most the master's (the collar only stiffens, docs/physics.md §5.6) ...
    k = int(np.argmax(~before))
    assert h["time"][-1] - h["time"][k - 1] <= (h["step"][-1] - h["step"][k - 1]) * dt_fe * (1 + 1e-12)
    # ... and the past is not rescaled to the final step (the old step x time_step).
    assert h["time"][-1] > h["step"][-1] * dt_end * (1 + 1e-6)


def test_interrupt_writes_valid_results(tmp_path: Path):
    """SIGINT during `pdnsm run`: exit 130, a summary marked interrupted, a valid history."""
    import signal
    import time

    deck = tmp_path / "long.toml"
    deck.write_text(deck_text(steps=2_000_000, record=500, vtk="true", tail=COLUMN1))
    out = tmp_path / "int"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.time()
    while not (out / "history.csv").exists() or len((out / "history.csv").read_text().splitlines()) < 3:
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() - t0 < 300
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True
    hist = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert hist.size >= 2
    import meshio  # noqa: F401  (the .pvd lists readable files)
    import xml.etree.ElementTree as ET

    root = ET.parse(out / "fields.pvd").getroot()
    files = [d.get("file") for d in root.iter("DataSet")]
    assert files and all((out / f).exists() for f in files)


# ---- the run loop's steps, one by one (pdnsm_rs.run.RunLoop) -----------------------------------


def _run_loop(tmp_path: Path, text: str, **kw):
    import importlib

    run_mod = importlib.import_module("pdnsm_rs.run")  # the module (pdnsm_rs.run is the function)
    return run_mod.RunLoop(parse_deck(text), out=tmp_path / "loop", **kw)


def test_failure_names_the_mode():
    """The one Python reading of the core's events: the summary's failure mode (the stop rule is the
    core's, `Model.stop_reached`)."""
    from pdnsm_rs.summary import Failure

    def ev(tc=None, col=None):
        return {"first_failure": None, "elastic_limit": None, "through_crack": tc, "collapse": col}

    cases = {
        (None, None): (None, False),
        ((10, 1.0), None): ("through_crack", False),
        (None, (12, 1.2)): ("collapse", True),
        ((10, 1.0), (12, 1.2)): ("through_crack", True),  # a crack through, then the collapse
        ((12, 1.2), (12, 1.2)): ("through_crack", True),  # both at one step: the crack names it
        ((14, 1.4), (12, 1.2)): ("collapse", True),
    }
    for (tc, col), (mode, collapsed) in cases.items():
        f = Failure.from_events(ev(tc, col))
        assert (f.mode, f.collapsed) == (mode, collapsed)


def test_run_loop_start_one_chunk_record_and_finish(tmp_path: Path):
    """start() writes the record of step 0; run_chunk() advances to the next record step and records
    it; finish() writes the summary of where the model is."""
    loop = _run_loop(tmp_path, deck_text(steps=200, record=100, tail=COLUMN1))
    assert loop.writer.records == 0 and loop.model.step == 0
    loop.start()
    assert loop.writer.records == 1 and loop.post_done
    assert loop.next_target() == 100
    assert not loop.chunk_end(0) and loop.chunk_end(100) and not loop.chunk_end(150) and loop.chunk_end(200)
    asked, done = loop.advance_chunk()
    assert (asked, done) == (100, 100) and loop.model.step == 100
    assert not loop.post_done and not loop.stop_reached(asked, done)
    loop.end_chunk()
    assert loop.post_done and list(loop.writer.history["step"]) == [0, 100]
    loop.record()  # a record is a record, due or not
    assert loop.writer.records == 3
    res = loop.finish()
    assert res.summary["steps"] == 100 and res.summary["failure_mode"] is None
    assert json.loads((tmp_path / "loop" / "summary.json").read_text())["steps"] == 100


def test_stop_reached_asks_the_core_and_reads_a_stop_on_the_last_step(tmp_path: Path):
    """The core stops advance() at the through-crack (fewer steps done than asked); a stop on the
    last step asked is read from the core's events, with the same answer. The stop rule is the
    model's, the same for every solver: ADR reaches the through-crack (step 1,473) in a sixth of the
    equilibrium solver's time (its stop at the through-crack: tests/test_checkpoint.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_checkpoint import case1_text

    text = case1_text(max_steps=1600, record=1600, checkpoint_every=0, vtk=False, solver="adr")
    loop = _run_loop(tmp_path, text)
    asked, done = loop.advance_chunk()  # to max_steps in one call; the core stops at the crack
    assert done < asked and loop.stop_reached(asked, done)
    crack = loop.model.events()["through_crack"]
    assert crack is not None
    # the same model again, asked for exactly the steps to the crack: done == asked
    again = _run_loop(tmp_path / "again", text)
    n = loop.model.step
    assert not again.stop_reached(n - 1, again.model.advance(n - 1, stop_at=again.stop_at))
    assert again.model.advance(1, stop_at=again.stop_at) == 1
    assert again.stop_reached(1, 1)  # the core's events say so
    assert again.model.events()["through_crack"] == crack


def test_policy_runs_between_chunks_and_not_after_the_stop(tmp_path: Path):
    """apply_policy() isolates what the policy selects; post_chunk() skips it once stopped."""
    # threshold 0.2 s0: 7 root elements by step 100 (0.05 s0 took 49 of the 76, whose region then
    # broke ~1,500 bonds in the next chunk: minutes of equilibrium solves this test does not read)
    text = deck_text(
        load="increment = 40.0",
        steps=400,
        record=100,
        tail="\n[crack_detection]\nenabled = true\nthreshold = 0.2\nevery = 100\n",
    )
    loop = _run_loop(tmp_path, text)
    loop.start()
    loop.run_chunk()
    assert loop.model.n_substructures > 0  # the strain of 40 N/step trips 0.2 s0 by step 100
    before = np.asarray(loop.model.replaced()).sum()
    loop.stopped = True  # as at the stop: the record is due, the policy is not
    loop.advance_chunk()
    loop.post_chunk()
    assert np.asarray(loop.model.replaced()).sum() == before
    assert loop.writer.records == 3
    # ... although the policy had elements to isolate there: the check above can fail
    loop.stopped = False
    assert loop.apply_policy() and np.asarray(loop.model.replaced()).sum() > before


def test_run_errors_name_the_mesh_files_tags(tmp_path: Path):
    # an error of the core during a run (master ids, 0-based) reaches the user in the file's tags
    from meshfiles import NODE_TAG0, TIP, msh41

    from pdnsm_rs.errors import InstabilityError, OutputError
    from pdnsm_rs.build import in_file_tags

    msh41(tmp_path / "c.msh")
    text = (Path(__file__).parent / "decks" / "good" / "small.toml").read_text().split("[peridynamics]")[0]
    text = text.replace("x = [0.0, 0.1, 0.15, 0.2, 0.25, 0.3]\ny = [0.0, 0.05, 0.1, 0.15, 0.2]", 'file = "c.msh"')
    text = text.replace("[0.3, 0.1, 0.3, 0.1]", "[1.0, 0.1, 1.0, 0.1]") + '[analysis]\nmethod = "fe"\n'
    deck = parse_deck(text, base_dir=tmp_path)
    k = int(deck.select_nodes(deck.load[0])[0])
    e = in_file_tags(InstabilityError(f"step 7: worst master node {k} at (1, 0.1) m"), deck)
    assert type(e) is InstabilityError and str(e) == f"step 7: worst master Gmsh node {NODE_TAG0 + TIP} at (1, 0.1) m"
    own = OutputError("h.csv", 3, OSError(28, "No space left on device"))
    assert in_file_tags(own, deck) is own  # the Python layer's own errors are kept
