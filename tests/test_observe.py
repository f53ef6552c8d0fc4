"""Displacement control and observations (docs/physics.md §5.9, docs/deck.md [[load]], [[observe]])
through the deck, the run loop and the CLI; the core's consistency checks are in
rust/tests/coupling_control.rs and rust/tests/fe_cantilever.rs."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest
from test_run import COLUMN1, cli, deck_text

TIP_DEFLECTION = """
[[observe]]
name = "tip"
from = [1.0, 0.1]
direction = [0.0, -1.0]
"""
GAUGES = """
[[observe]]
name = "top_master"
from = [0.5, 0.2]
to = [0.6, 0.2]
[[observe]]
name = "root_pd"
from = [0.0, 0.2]
to = [0.02, 0.2]
"""


QS = 'scheme = "quasistatic"'
CONTROL = 'displacement = 1e-4\ncontrol = "tip"'


def run(tmp_path: Path, text: str, name: str = "deck") -> tuple[dict, Path]:
    deck = tmp_path / f"{name}.toml"
    deck.write_text(text)
    out = tmp_path / name
    p = cli("run", deck, "--out", out, "--quiet", "--threads", "1")
    assert p.returncode == 0, p.stderr
    return json.loads((out / "summary.json").read_text()), out


@pytest.mark.parametrize(
    "text, key",
    [
        (deck_text(load="increment = 0.03\ndisplacement_increment = 1e-9"), "load[0].displacement_increment"),
        (deck_text(load="value = 1.0\ndisplacement = 1e-6"), "load[0].displacement"),
        (deck_text(load="displacement = 1e-6").replace("direction = [0.0, -1.0]", "direction = [1.0, -1.0]"),
         "load[0].direction"),
        (deck_text(extra_analysis="").replace('stop_at = "max_steps"', 'stop_at = "load_drop"'), "analysis.stop_at"),
        (deck_text(load="displacement = 1e-6", extra_analysis="stop_fraction = 1.5"), "analysis.stop_fraction"),
        (deck_text(tail='[[observe]]\nname = "a"\nfrom = [1.5, 0.1]\ndirection = [0.0, 1.0]\n'), "observe[0].from"),
        (deck_text(tail='[[observe]]\nname = "a"\nfrom = [0.5, 0.1]\ndirection = [0.0, 0.0]\n'), "observe[0].direction"),
        (deck_text(tail='[[observe]]\nname = "a"\nfrom = [0.5, 0.1]\n'), "observe[0].to"),
        (deck_text(tail='[[observe]]\nname = "a"\nfrom = [0.5, 0.1]\nto = [0.6, 0.1]\ndirection = [0.0, 1.0]\n'),
         "observe[0].to"),
        (deck_text(tail='[[observe]]\nname = "a"\nfrom = [0.5, 0.1]\nto = [0.6, 0.3]\n'), "observe[0].to"),
        (deck_text(tail='[[observe]]\nname = "load"\nfrom = [0.5, 0.1]\ndirection = [0.0, 1.0]\n'), "observe[0].name"),
        (deck_text(tail=TIP_DEFLECTION + TIP_DEFLECTION), "observe[1].name"),
        (deck_text(load='value = 1.0\ncontrol = "tip"', extra_analysis=QS, tail=COLUMN1 + TIP_DEFLECTION), "load[0].control"),
        (deck_text(load='displacement = 1e-4\ncontrol = "cmod"', extra_analysis=QS, tail=COLUMN1 + TIP_DEFLECTION),
         "load[0].control"),
        (deck_text(load=CONTROL, extra_analysis="damping = 0.0", tail=COLUMN1 + TIP_DEFLECTION), "load[0].control"),
        (deck_text(load=CONTROL, method="pdfem", extra_pd='solver = "adr"', tail=COLUMN1 + TIP_DEFLECTION),
         "load[0].control"),
        (deck_text(load=CONTROL, method="fe", extra_analysis=QS, tail=TIP_DEFLECTION), "load[0].control"),
        # full PD: in the quasi-static scheme only (the explicit full-PD step has no master to feed back on)
        (deck_text(load=CONTROL, method="fullpd", tail=TIP_DEFLECTION), "load[0].control"),
        (deck_text(extra_analysis=QS, tail=COLUMN1 + TIP_DEFLECTION
                   + '[[load]]\nbox = [1.0, 0.2, 1.0, 0.2]\ndirection = [0.0, -1.0]\ndisplacement = 1e-4\ncontrol = "tip"\n'),
         "load[1].control"),
    ],
)
def test_bad_displacement_control_and_observations_exit_2_naming_the_key(tmp_path: Path, text: str, key: str):
    deck = tmp_path / "bad.toml"
    deck.write_text(text)
    p = cli("validate", deck)
    assert p.returncode == 2, (key, p.stdout, p.stderr)
    assert key in p.stderr and "Traceback" not in p.stderr, (key, p.stderr)


def test_the_core_configuration_gives_the_observation_with_the_first_loads_control():
    """The control by an observation belongs to the first load (the core's lead load, docs/physics.md
    §5.10): model_config puts the observation itself in the first load's ``control``, and
    ``_core.Model`` refuses a ``control`` on any other load, or on a force ramp, naming the key."""
    from pdnsm_rs import _core
    from pdnsm_rs.build import model_config
    from pdnsm_rs.deck import parse_deck
    from pdnsm_rs.errors import DeckError

    deck = parse_deck(deck_text(load=CONTROL, method="fe", tail=TIP_DEFLECTION))
    nodes, elements, cfg = model_config(deck, 1)
    assert "observation" not in cfg
    assert cfg["loads"][0]["control"] == {"from": (1.0, 0.1), "to": None, "direction": (0.0, -1.0)}
    assert _core.Model(nodes, elements, cfg).control == "observation"
    plain = {k: v for k, v in cfg["loads"][0].items() if k != "control"}
    assert _core.Model(nodes, elements, dict(cfg, loads=[plain])).control == "displacement"
    second = dict(plain, nodes=[0], control=cfg["loads"][0]["control"])
    with pytest.raises(DeckError, match=r"loads\[1\]\.control: only the first load"):
        _core.Model(nodes, elements, dict(cfg, loads=[plain, second]))
    ramp = dict(cfg["loads"][0], displacement=None, increment=1000.0)
    with pytest.raises(DeckError, match="not a force"):
        _core.Model(nodes, elements, dict(cfg, loads=[ramp]))


def test_observations_read_the_master_field_and_the_pd_field(tmp_path: Path):
    """An elastic NSM run: a deflection at the loaded node is its displacement (the history's own
    column); a gauge between two master nodes is their change of distance; a gauge in the PD region
    reads the nearest free particles of final_state.npz (independent arithmetic)."""
    s, out = run(tmp_path, deck_text(s0="1.0", steps=300, tail=COLUMN1 + TIP_DEFLECTION + GAUGES))
    h = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert list(h.dtype.names[-3:]) == ["tip", "top_master", "root_pd"]
    assert np.array_equal(h["tip"], h["displacement"]) and h["tip"][-1] > 0
    z = np.load(out / "final_state.npz")
    nodes, u = z["fe_nodes"], z["fe_u"]

    def node(x, y):
        return int(np.flatnonzero((abs(nodes[:, 0] - x) < 1e-12) & (abs(nodes[:, 1] - y) < 1e-12))[0])

    a, b = node(0.5, 0.2), node(0.6, 0.2)
    want = np.hypot(*(nodes[b] + u[b] - nodes[a] - u[a])) - np.hypot(*(nodes[b] - nodes[a]))
    assert h["top_master"][-1] == pytest.approx(want, rel=1e-9, abs=1e-18)
    assert h["top_master"][-1] > 0  # the top fibre of a cantilever under a downward tip load stretches
    x, up = z["pd_x"], z["pd_u"]

    def nearest(p):
        return int(np.argmin(np.hypot(x[:, 0] - p[0], x[:, 1] - p[1])))

    i, j = nearest((0.0, 0.2)), nearest((0.02, 0.2))
    pa, pb = np.array([0.0, 0.2]), np.array([0.02, 0.2])
    want = np.hypot(*(pb + up[j] - pa - up[i])) - np.hypot(*(pb - pa))
    assert h["root_pd"][-1] == pytest.approx(want, rel=1e-9, abs=1e-18)
    assert s["control"] == "force" and s["peak_load"] is None
    for png in ("load_displacement.png", "load_tip.png", "load_top_master.png", "load_root_pd.png"):
        assert not (out / png).exists()  # plots = false
    p = cli("plot", out, "--x", "root_pd")
    assert p.returncode == 0 and (out / "load_root_pd.png").stat().st_size > 5_000, p.stderr
    p = cli("plot", out, "--x", "cmod")
    assert p.returncode == 2 and "cmod" in p.stderr and "root_pd" in p.stderr and "Traceback" not in p.stderr


def test_reaction_under_displacement_control_equals_the_force_that_gives_it(tmp_path: Path):
    """Quasi-static NSM, elastic bonds, one level: the force 1000 N gives the tip displacement u;
    prescribing u gives back a reaction of 1000 N (1e-6), reported as the load and the peak."""
    qs = 'scheme = "quasistatic"'
    s1, _ = run(tmp_path, deck_text(load="value = 1000.0", s0="1.0", steps=1, record=1,
                                    extra_analysis=qs, tail=COLUMN1), "force")
    u = s1["final_displacement"]
    assert u > 1e-4
    s2, out = run(tmp_path, deck_text(load=f"displacement = {u!r}", s0="1.0", steps=1, record=1,
                                      extra_analysis=qs, tail=COLUMN1), "driven")
    assert s2["control"] == "displacement"
    assert s2["final_load"] == pytest.approx(1000.0, rel=1e-6)
    assert s2["final_displacement"] == u
    assert s2["peak_load"] == s2["ultimate_load"] == s2["final_load"]
    assert s2["peak_displacement"] == u
    h = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert h["load"][-1] == pytest.approx(1000.0, rel=1e-6)


def test_explicit_displacement_control_settles_to_the_static_reaction(tmp_path: Path):
    """fe, explicit: a constant tip displacement of 1.10718573e-4 m, which 1000 N gives on this mesh
    in OpenSees (and in the master's static solve, rust/tests/fe_cantilever.rs), settles under the
    default damping to a reaction of 1000 N (1e-4); a ramp moves the tip by exactly n x increment."""
    s, out = run(tmp_path, deck_text(load="displacement = 1.10718573e-4", method="fe", steps=8000, record=4000))
    assert s["control"] == "displacement" and s["collapse_load"] is None
    assert s["final_load"] == pytest.approx(1000.0, rel=1e-4)
    assert s["final_displacement"] == 1.10718573e-4
    s, out = run(tmp_path, deck_text(load="displacement_increment = 3.3e-9", method="fe", steps=300, record=100), "ramp")
    h = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert np.array_equal(h["displacement"], h["step"] * 3.3e-9)
    # the start of a ramp is dynamic (the reaction overshoots): the peak is the largest of them
    assert s["peak_load"] >= s["final_load"] > 0 and s["load_drop_load"] is None


def test_observation_control_finds_the_force_that_gives_the_observation(tmp_path: Path):
    """Quasi-static NSM, elastic bonds: 1000 N gives the gauge across the root (in the PD region) an
    opening g; controlling the load by that gauge at g gives back 1000 N (1e-6), the gauge at g."""
    gauge = '\n[[observe]]\nname = "root"\nfrom = [0.0, 0.2]\nto = [0.02, 0.2]\n'
    s1, out1 = run(tmp_path, deck_text(load="value = 1000.0", s0="1.0", steps=1, record=1,
                                       extra_analysis=QS, tail=COLUMN1 + gauge), "force")
    g = float(np.genfromtxt(out1 / "history.csv", delimiter=",", names=True)["root"][-1])
    assert g > 0
    s2, out2 = run(tmp_path, deck_text(load=f'displacement = {g!r}\ncontrol = "root"', s0="1.0", steps=1, record=1,
                                       extra_analysis=QS, tail=COLUMN1 + gauge), "driven")
    assert s2["control"] == "observation" and s2["control_observation"] == "root"
    assert s2["final_load"] == pytest.approx(1000.0, rel=1e-6)
    h = np.genfromtxt(out2 / "history.csv", delimiter=",", names=True)
    assert h["root"][-1] == pytest.approx(g, rel=1e-9)
    assert s2["final_displacement"] == pytest.approx(s1["final_displacement"], rel=1e-6)


def test_explicit_observation_control_settles_to_the_static_force(tmp_path: Path):
    """fe, explicit: the tip deflection held by the feedback at 1.10718573e-4 m (what 1000 N gives
    in OpenSees) settles to 1000 N (1e-4; 7000 steps are 11 time constants of the slowest
    closed-loop pole, docs/physics.md §5.10), and so does the history's tip column."""
    s, out = run(tmp_path, deck_text(load='displacement = 1.10718573e-4\ncontrol = "tip"', method="fe",
                                     steps=7000, record=3500, tail=TIP_DEFLECTION))
    assert s["control"] == "observation" and s["control_observation"] == "tip"
    assert s["final_load"] == pytest.approx(1000.0, rel=1e-4)
    h = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert h["tip"][-1] == pytest.approx(1.10718573e-4, rel=1e-4)


def test_explicit_gauge_control_in_a_pd_region_resumes_bitwise(tmp_path: Path):
    """NSM, equilibrium solver, elastic bonds: the gauge across the root (nearest free particles of the
    PD column) on a ramp; a run resumed from its checkpoint at step 600 ends bit for bit where the
    run in one go ends, and the load is the force the feedback set (positive, growing)."""
    run_mod = importlib.import_module("pdnsm_rs.run")
    from pdnsm_rs.checkpoint import load_checkpoint
    from pdnsm_rs.deck import parse_deck
    from test_checkpoint import same_results

    gauge = '\n[[observe]]\nname = "root"\nfrom = [0.0, 0.2]\nto = [0.02, 0.2]\n'
    text = deck_text(load='displacement_increment = 1e-11\ncontrol = "root"', s0="1.0", steps=1200, record=600,
                     tail=COLUMN1 + gauge)
    deck = parse_deck(text.replace("plots = false", "plots = false\ncheckpoint_every = 1"))
    one = tmp_path / "one"
    res = run_mod.run(deck, out=one, progress=False, threads=1)
    assert res.summary["control"] == "observation" and res.summary["solver"] == "equilibrium"
    assert 0 < res.history["load"][1] < res.history["load"][2]
    two = tmp_path / "two"
    run_mod.run(deck, out=two, progress=False, threads=1, max_steps=600)
    ck = load_checkpoint(two)
    assert ck.step == 600 and ck.model["controlled_force"] > 0 and ck.model["control_compliance"] > 0
    run_mod.run(deck, progress=False, threads=2, resume=two)
    same_results(one, two)

