"""Loads and supports on PD particles (docs/physics.md §5.11): full PD's pin, roller and
displacement-controlled load point held on the particles within a horizon of their nodes
(rust/src/coupling/model/fullpd.rs), and the same inside an NSM region, with a rigid loading
plate for a force (rust/src/coupling/model/isolation.rs `held_nodes`).
The body-level checks (the reaction of a held displacement equals the force that gives it, held
values exact, ADR against the equilibrium solver) are the unit tests of rust/src/pd/held.rs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_examples import EXAMPLES
from test_observe import run
from test_run import cli

# A 250 x 80 mm beam on supports 200 mm apart, loaded at mid-span on the top: the mixed-mode
# beam's geometry (examples/mixed_mode_beam.toml) at 2.5 mm spacing: 100 x 32 particles.
BEAM = """
title = "three-point bend, full PD"
[material]
youngs_modulus = 33.8e9
poissons_ratio = 0.3333333333
density = 2346.0
thickness = 0.05
[mesh]
x = [0.0, 0.025, 0.05, 0.075, 0.1, 0.125, 0.15, 0.175, 0.2, 0.225, 0.25]
y = [0.0, 0.04, 0.08]
[[support]]
box = [0.025, 0.0, 0.025, 0.0]
fix = ["x", "y"]
[[support]]
box = [0.225, 0.0, 0.225, 0.0]
fix = ["y"]
[[load]]
box = [0.125, 0.08, 0.125, 0.08]
direction = [0.0, -1.0]
{load}
[[observe]]
name = "deflection"
from = [0.125, 0.0]
direction = [0.0, -1.0]
[peridynamics]
spacing = 0.0025
horizon = 0.0075
kernel = "huang"
critical_stretch = {s0}
{extra_pd}
[analysis]
method = "fullpd"
scheme = "{scheme}"
max_steps = {steps}
record_every = {record}
{extra_analysis}
[output]
vtk = false
plots = false
"""


def beam(*, load="displacement = 2e-6", s0="1.0", scheme="quasistatic", steps=1, record=1,
         extra_pd="", extra_analysis="") -> str:
    return BEAM.format(load=load, s0=s0, scheme=scheme, steps=steps, record=record,
                       extra_pd=extra_pd, extra_analysis=extra_analysis)


def last_row(out: Path) -> dict:
    import csv

    with open(out / "history.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: float(v) for k, v in rows[-1].items()}


def test_equilibrium_reaction_is_the_relaxed_one_and_linear(tmp_path: Path):
    # The quasi-static (linearised, factorised) reaction of a held load point against ADR
    # relaxed to a tight tolerance at the same prescribed displacement (the nonlinear bond
    # force: they differ by the linearisation, O(strain) ~ 1e-5 here; measured 1.6e-5); and twice the
    # displacement gives twice the reaction.
    qs, out_qs = run(tmp_path, beam(), "qs")
    qs2, out_qs2 = run(tmp_path, beam(load="displacement = 4e-6"), "qs2")
    adr, out_adr = run(
        tmp_path,
        beam(scheme="explicit", extra_pd="adr_tolerance = 1e-9\nadr_max_iterations = 200000"),
        "adr",
    )
    r_qs, r_qs2, r_adr = (last_row(o)["load"] for o in (out_qs, out_qs2, out_adr))
    assert r_qs > 0.0
    assert abs(r_qs2 - 2.0 * r_qs) <= 1e-9 * r_qs
    print(f"reaction: equilibrium {r_qs:.9e} N, ADR {r_adr:.9e} N, rel {abs(r_adr - r_qs) / r_qs:.2e}")
    assert abs(r_adr - r_qs) <= 1e-4 * r_qs, (r_adr, r_qs)
    # The beam's stiffness P/δ is of the order of beam theory's 48 E I / L^3 (shear and the
    # punch make it softer): a sanity bound, not a reference.
    e, t, h, span = 33.8e9, 0.05, 0.08, 0.2
    k_beam = 48 * e * t * h**3 / 12 / span**3
    assert 0.2 * k_beam < r_qs / 2e-6 < 1.2 * k_beam, (r_qs / 2e-6, k_beam)
    # The held load point (the particles within a horizon of it) moved by exactly the
    # prescribed value, and the pin's by exactly nothing; the roller's slid along x.
    assert qs["control"] == "displacement"
    z = np.load(out_qs / "final_state.npz")
    x, u = z["pd_x"], z["pd_u"]
    near = lambda p: np.hypot(x[:, 0] - p[0], x[:, 1] - p[1]) <= 0.0075 * (1 + 1e-9)
    assert near((0.125, 0.08)).sum() > 5
    assert np.all(u[near((0.125, 0.08)), 1] == -2e-6)
    assert np.all(u[near((0.025, 0.0))] == 0.0)
    assert np.all(u[near((0.225, 0.0)), 1] == 0.0)
    assert np.all(np.abs(u[near((0.225, 0.0)), 0]) > 1e-8)


def test_displacement_control_follows_the_crack_past_the_peak(tmp_path: Path):
    # Brittle bonds: the load rises, peaks and drops as the crack runs from mid-span; the
    # peak is the largest equilibrium reaction, and the run stops at the load drop.
    s, out = run(
        tmp_path,
        beam(load="displacement_increment = 2e-6", s0="4e-4", steps=200,
             extra_analysis='stop_at = "load_drop"\nstop_fraction = 0.2'),
        "crack",
    )
    assert s["peak_load"] > 0.0
    assert s["ultimate_load"] == s["peak_load"]
    assert s["load_drop_load"] < 0.2 * s["peak_load"]
    assert s["first_failure_load"] <= s["peak_load"] * (1 + 1e-12)


@pytest.mark.parametrize(
    "tail, key",
    [
        # A force on the pin's particles: the support would swallow it.
        ("[[load]]\nbox = [0.025, 0.0, 0.025, 0.0]\ndirection = [0.0, 1.0]\nvalue = 10.0\n",
         "the support on node"),
    ],
)
def test_two_entries_on_one_particle_are_refused(tmp_path: Path, tail: str, key: str):
    deck = tmp_path / "bad.toml"
    deck.write_text(beam() + tail)
    p = cli("run", deck, "--out", tmp_path / "bad", "--quiet")
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert key in p.stderr and "Traceback" not in p.stderr, p.stderr


@pytest.mark.parametrize(
    "method, load, key",
    [
        # a plate over master nodes, one of them on the pin: it cannot move as one
        ("nsm", "box = [0.0, 0.0, 0.025, 0.0]\ndirection = [0.0, -1.0]\nvalue = 10.0\nplate = true", "load[0].plate"),
        ("fullpd", "box = [0.125, 0.08, 0.125, 0.08]\ndirection = [0.0, -1.0]\nvalue = 10.0\nplate = true",
         "load[0].plate"),
    ],
)
def test_plates_that_cannot_be_built_are_refused(tmp_path: Path, method: str, load: str, key: str):
    # full PD: a plate under a force needs the quasi-static scheme
    scheme = "explicit" if method == "fullpd" else "quasistatic"
    text = beam(scheme=scheme).replace('method = "fullpd"', f'method = "{method}"')
    start = text.index("[[load]]")
    end = text.index("[[observe]]")
    deck = tmp_path / "bad.toml"
    region = "[[substructure]]\nbox = [0.05, 0.0, 0.075, 0.04]\n" if method == "nsm" else ""
    deck.write_text(text[:start] + "[[load]]\n" + load + "\n" + region + text[end:])
    p = cli("run", deck, "--out", tmp_path / "bad", "--quiet")
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert key in p.stderr and "Traceback" not in p.stderr, p.stderr


def near(x: np.ndarray, p: tuple[float, float], r: float) -> np.ndarray:
    return np.hypot(x[:, 0] - p[0], x[:, 1] - p[1]) <= r * (1 + 1e-9)


@pytest.mark.full
def test_the_mixed_mode_beams_supports_in_pd_are_held(tmp_path: Path):
    """The mixed-mode beam's pin and roller under full PD, and its pin inside an NSM region, hold
    the particles within a horizon of their nodes (docs/physics.md §5.11; they were refused, and
    before that the full-PD body floated): a few quasi-static levels."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text().replace("max_steps = 600", "max_steps = 3")
    decks = {
        "fullpd": text.replace('method = "nsm"', 'method = "fullpd"'),
        "nsm_pin": text.replace("box = [0.06, 0.0, 0.13, 0.07]", "box = [0.0, 0.0, 0.13, 0.07]"),
    }
    delta = 0.00375
    loads = {}
    for name, t in decks.items():
        s, out = run(tmp_path, t, name)
        z = np.load(out / "final_state.npz")
        x, u = z["pd_x"], z["pd_u"]
        pin = near(x, (0.025, 0.0), delta)
        assert pin.sum() >= 5 and np.all(u[pin] == 0.0), name
        if name == "fullpd":
            roller = near(x, (0.225, 0.0), delta)
            assert np.all(u[roller, 1] == 0.0) and np.all(np.abs(u[roller, 0]) > 0.0)
            punch = near(x, (0.125, 0.08), delta)
            # the last level (3 steps) carries the displacement of step 2 (docs/physics.md §5.8)
            assert np.all(u[punch, 1] == -2 * 3e-7)
        loads[name] = s["final_load"]
    # The same beam carries about the same elastic load however its ends are held (the held
    # pin's plate, the punch: a few per cent).
    assert all(v > 0 for v in loads.values())
    assert abs(loads["fullpd"] - loads["nsm_pin"]) < 0.1 * loads["nsm_pin"], loads


def test_a_plate_in_an_nsm_region_carries_the_force_that_its_displacement_needs(tmp_path: Path):
    """The mixed-mode beam with its PD region up to the top face (the load point on PD
    particles), unbreakable: a force of 5 kN through a rigid plate moves the load node by D;
    prescribing D instead gives back 5 kN as the reaction (issue 14's consistency check for NSM,
    1e-6), and the plate's particles move with the node exactly."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text().replace("max_steps = 600", "max_steps = 1")
    text = text.replace("box = [0.06, 0.0, 0.13, 0.07]", "box = [0.06, 0.0, 0.13, 0.08]")
    text = text.replace("fracture_energy = 125.2", "critical_stretch = 1.0").replace('stop_at = "load_drop"', "")
    load = "displacement_increment = 3e-7"
    s1, out1 = run(tmp_path, text.replace(load, "value = 5000.0\nplate = true"), "force")
    z = np.load(out1 / "final_state.npz")
    node = int(np.flatnonzero(np.hypot(z["fe_nodes"][:, 0] - 0.125, z["fe_nodes"][:, 1] - 0.08) < 1e-9)[0])
    d = float(z["fe_u"][node, 1])
    assert d < 0.0
    x, u = z["pd_x"], z["pd_u"]
    plate = near(x, (0.125, 0.08), 0.00375)
    assert plate.sum() >= 10 and np.all(u[plate, 1] == d)
    s2, out2 = run(tmp_path, text.replace(load, f"displacement = {-d!r}"), "displacement")
    assert s2["control"] == "displacement"
    assert s2["final_load"] == pytest.approx(5000.0, rel=1e-6)
    # Without the plate the force is shared in equal parts by the same particles (docs/physics.md
    # §5.11): the plate's constraint can only stiffen, so its work-conjugate displacement is the
    # smaller (measured: by 0.85 %, the punch's own compliance).
    s3, _ = run(tmp_path, text.replace(load, "value = 5000.0"), "shared")
    assert s3["substructure_residual_max"] < 1e-6, s3["substructure_residual_max"]
    assert -d < s3["final_displacement"] < 1.02 * -d, (d, s3["final_displacement"])


def test_forces_shared_by_nsm_particles_obey_reciprocity(tmp_path: Path):
    """Two forces on the mixed-mode beam whose PD region reaches the top face: load[0] at
    mid-span, shared by the particles within a horizon of its node (a load column of the region,
    docs/physics.md §5.11), load[1] on a node of linear elements. Maxwell-Betti: the displacement
    of each under a unit of the other is the same (the region carries its load to the master by
    -S_el lambda and moves its particles by G_l, two parts of one symmetric system): 1e-9."""
    from pdnsm_rs.build import build_model
    from pdnsm_rs.deck import parse_deck

    text = (EXAMPLES / "mixed_mode_beam.toml").read_text().replace("max_steps = 600", "max_steps = 1")
    text = text.replace("box = [0.06, 0.0, 0.13, 0.07]", "box = [0.06, 0.0, 0.13, 0.08]")
    text = text.replace("fracture_energy = 125.2", "critical_stretch = 1.0").replace('stop_at = "load_drop"', "")
    two = text.replace("displacement_increment = 3e-7", "value = {v0}\n[[load]]\nbox = [0.2, 0.08, 0.2, 0.08]"
                       "\ndirection = [0.0, -1.0]\nvalue = {v1}")

    def go(v0: float, v1: float) -> tuple[float, float]:
        m = build_model(parse_deck(two.format(v0=v0, v1=v1)))
        m.advance(1, "max_steps", 1)
        nodes, u = np.asarray(m.fe_nodes()), np.asarray(m.fe_u())
        k = int(np.flatnonzero(np.hypot(nodes[:, 0] - 0.2, nodes[:, 1] - 0.08) < 1e-9)[0])
        return m.loaded_displacement, -float(u[k, 1])

    b0, a0 = go(1000.0, 1000.0)
    b1, _ = go(1000.0, 2000.0)
    _, a2 = go(2000.0, 1000.0)
    c_01, c_10 = (b1 - b0) / 1000.0, (a2 - a0) / 1000.0
    assert c_01 > 0.0
    assert c_01 == pytest.approx(c_10, rel=1e-9)


def test_a_gauge_controls_a_force_shared_by_nsm_particles(tmp_path: Path):
    """Observation control in the quasi-static scheme (docs/physics.md §5.10) of a force shared
    by the particles of an NSM region (§5.11: the unit response carries the region's load
    column): controlled so that the CMOD reads what 5 kN give, the force is 5 kN (1e-6)."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text().replace("max_steps = 600", "max_steps = 1")
    text = text.replace("box = [0.06, 0.0, 0.13, 0.07]", "box = [0.06, 0.0, 0.13, 0.08]")
    text = text.replace("fracture_energy = 125.2", "critical_stretch = 1.0").replace('stop_at = "load_drop"', "")
    load = "displacement_increment = 3e-7"
    _, out = run(tmp_path, text.replace(load, "value = 5000.0"), "force")
    cmod = last_row(out)["cmod"]
    assert cmod > 0.0
    s, _ = run(tmp_path, text.replace(load, f"displacement = {cmod!r}\ncontrol = \"cmod\""), "control")
    assert s["control"] == "observation"
    assert s["final_load"] == pytest.approx(5000.0, rel=1e-6)


def test_isolating_the_load_points_elements_moves_the_force_to_their_particles():
    """Adaptive NSM with a force at mid-span (docs/physics.md §5.11): the load-point elements
    isolated at run time share the force among the particles within a horizon of the load node
    from then on. The model after isolation equals one whose region holds those elements from
    the start (1e-9)."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text().replace("max_steps = 600", "max_steps = 4")
    text = text.replace("fracture_energy = 125.2", "critical_stretch = 1.0").replace('stop_at = "load_drop"', "")
    text = text.replace("displacement_increment = 3e-7", "increment = 100.0")
    run_time, up_front, _ = isolated_at_run_time_and_up_front(text)
    assert run_time.load == up_front.load == 300.0
    assert run_time.loaded_displacement == pytest.approx(up_front.loaded_displacement, rel=1e-9)
    assert run_time.loaded_displacement > 0.0
    xa, ua, _ = run_time.pd_fields()
    xb, ub, _ = up_front.pd_fields()
    assert np.allclose(xa, xb) and np.allclose(ua, ub, rtol=0.0, atol=1e-9 * np.abs(ub).max())


@pytest.mark.parametrize("scheme", [pytest.param("quasistatic", marks=pytest.mark.full), "explicit"])
def test_restart_with_held_particles_is_bitwise_identical(tmp_path: Path, scheme: str):
    """Full PD with its pin, roller and punch held, in one go and in two parts with a restart
    while bonds break (quasi-static: the region's log replays the held columns' rank-1 updates;
    explicit: the relaxation re-imposes the held values from the deck's ramp)."""
    from pdnsm_rs.checkpoint import load_checkpoint
    from pdnsm_rs.deck import parse_deck
    from test_checkpoint import run_mod, same_results

    if scheme == "quasistatic":
        text = beam(load="displacement_increment = 2e-6", s0="4e-4", steps=120, record=2)
    else:
        text = beam(load="displacement_increment = 4e-7", s0="1.5e-4", scheme="explicit", steps=400,
                    record=20, extra_pd="adr_iterations = 4")
    every = 2 if scheme == "quasistatic" else 20
    deck = parse_deck(text.replace("[output]\n", f"[output]\ncheckpoint_every = {every}\n"))
    one = tmp_path / "one"
    res = run_mod.run(deck, out=one, progress=False, threads=1)
    s = res.summary
    assert s["broken_bonds"] > 0, s
    first = s["events"]["first_failure"]["step"]
    # a record step while bonds are breaking
    cut = next(int(k) for k in res.history["step"] if first < k < s["steps"])
    two = tmp_path / "two"
    run_mod.run(deck, out=two, progress=False, threads=2, max_steps=cut)
    assert load_checkpoint(two).step == cut
    run_mod.run(deck, progress=False, threads=2, resume=two)
    same_results(one, two)


def isolated_at_run_time_and_up_front(text: str):
    """The mixed-mode beam deck `text` two levels on, its two load-point elements isolated at run
    time and two levels more; and the same with those elements a PD region from the start, four
    levels on (the same region). Returns both models and the run-time model's load before the
    isolation."""
    from pdnsm_rs.build import build_model
    from pdnsm_rs.deck import parse_deck

    run_time = build_model(parse_deck(text))
    run_time.advance(2, "max_steps", 1)
    before = run_time.load
    top = [e for e, nodes in enumerate(run_time.fe_elements())
           if any(np.allclose(run_time.fe_nodes()[n], (0.125, 0.08)) for n in nodes)]
    assert len(top) == 2
    assert run_time.isolate(top) == 2
    run_time.advance(2, "max_steps", 1)
    both = "box = [0.06, 0.0, 0.13, 0.07]\n[[substructure]]\nbox = [0.12, 0.07, 0.13, 0.08]"
    up_front = build_model(parse_deck(text.replace("box = [0.06, 0.0, 0.13, 0.07]", both)))
    assert [sorted(e) for e in up_front.substructure_elements()] == [sorted(e) for e in run_time.substructure_elements()]
    up_front.advance(4, "max_steps", 1)
    return run_time, up_front, before


def test_isolating_the_load_points_elements_moves_the_displacement_to_their_particles(tmp_path: Path):
    """Adaptive NSM (docs/physics.md §5.11): the mixed-mode beam's load-point elements isolated at
    run time take the prescribed displacement onto the particles within a horizon of the load
    node, and never give it back. The model after isolation equals one whose region holds those
    elements from the start (1e-9), and its reaction is the linear master's within 10 % (the PD
    patch under the punch against two Q4 elements)."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text().replace("max_steps = 600", "max_steps = 4")
    text = text.replace("fracture_energy = 125.2", "critical_stretch = 1.0").replace('stop_at = "load_drop"', "")
    run_time, up_front, r_fe = isolated_at_run_time_and_up_front(text)
    x, u, _ = run_time.pd_fields()
    punch = near(x, (0.125, 0.08), 0.00375)
    assert punch.sum() >= 10 and np.all(u[punch, 1] == -3 * 3e-7)
    assert run_time.load == pytest.approx(up_front.load, rel=1e-9)
    # the level after 2 steps carries the displacement of step 1, after 4 steps that of step 3
    # (docs/physics.md §5.8): 3 times as much; a rigid punch 2δ wide is stiffer than a nodal force
    # on two Q4 elements (measured: 7 %)
    assert 3.0 * r_fe < run_time.load < 1.1 * 3.0 * r_fe


def test_full_pd_plate_under_a_force_and_control_by_a_gauge(tmp_path: Path):
    """Full PD in the quasi-static scheme (docs/physics.md §5.10-5.11), the beam unbreakable:
    a 1 kN force through a rigid plate (the load node's particles held on one displacement w,
    solved with the equilibrium) moves them together exactly, and prescribing w instead gives
    back 1 kN as the reaction (1e-6); the force spread without a plate, controlled by the
    mid-span deflection gauge so that it reads what 1 kN gives, is 1 kN (1e-6)."""
    s1, out1 = run(tmp_path, beam(load="value = 1000.0\nplate = true"), "plate")
    assert s1["final_load"] == 1000.0
    z = np.load(out1 / "final_state.npz")
    x, u = z["pd_x"], z["pd_u"]
    plate = near(x, (0.125, 0.08), 0.0075)
    w = float(u[plate, 1][0])
    assert plate.sum() >= 10 and w < 0.0 and np.all(u[plate, 1] == w)
    s2, _ = run(tmp_path, beam(load=f"displacement = {-w!r}"), "displacement")
    assert s2["final_load"] == pytest.approx(1000.0, rel=1e-6)
    s3, out3 = run(tmp_path, beam(load="value = 1000.0"), "force")
    gauge = last_row(out3)["deflection"]
    assert gauge > 0.0
    s4, _ = run(tmp_path, beam(load=f"displacement = {gauge!r}\ncontrol = \"deflection\""), "control")
    assert s4["control"] == "observation" and s4["control_observation"] == "deflection"
    assert s4["final_load"] == pytest.approx(1000.0, rel=1e-6)
