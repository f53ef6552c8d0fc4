"""Every example deck runs through `pdnsm run` with a reduced number of steps (issue 5), and writes the
full results directory of docs/design.md §4.3."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def reduced(deck: Path, tmp: Path, steps: int = 1000, record: int = 250) -> Path:
    return reduced_text(deck.read_text(), tmp / deck.name, steps, record)


def reduced_text(text: str, out: Path, steps: int, record: int) -> Path:
    """Deck ``text`` with ``max_steps`` and ``record_every`` replaced, written to ``out``."""
    text = re.sub(r"(?m)^max_steps\s*=.*$", f"max_steps = {steps}", text)
    text = re.sub(r"(?m)^record_every\s*=.*$", f"record_every = {record}", text)
    out.write_text(text)
    return out


def run_cli(deck: Path, out: Path) -> dict:
    """`pdnsm run DECK --out OUT --quiet` in a subprocess; its summary.json."""
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("case", ["case1", "case2", "case3"])
def test_example_runs_and_writes_every_result(tmp_path: Path, case: str):
    deck = reduced(EXAMPLES / f"{case}.toml", tmp_path)
    out = tmp_path / "out"
    s = run_cli(deck, out)
    for key in (
        "title", "method", "steps", "time_step", "wall_time_s", "threads", "version", "first_failure_load",
        "elastic_limit_load", "ultimate_load", "collapse_load", "collapsed", "failure_mode", "final_load",
        "final_displacement", "substructures", "pd_nodes", "bonds", "broken_bonds",
    ):
        assert key in s, key
    assert s["method"] == "nsm" and s["steps"] == 1000 and s["substructures"] == 1
    # Load ramp of 0.03 N per step: the last applied load is 0.03 x 999 N.
    assert abs(s["final_load"] - 0.03 * 999) < 1e-9
    # 5000 free particles (4975 with a notch) + 300 embedded + 300 fixed (case III: 600 embedded).
    assert s["pd_nodes"] == (5600 if case == "case1" else 5575)
    hist = (out / "history.csv").read_text().splitlines()
    assert hist[0] == "step,time,load,displacement,broken_bonds,max_damage,substructures"
    assert len(hist) == 1 + 5  # steps 0, 250, 500, 750, 1000
    z = np.load(out / "final_state.npz")
    n = z["pd_x"].shape[0]
    assert z["pd_x"].shape == (n, 2) and z["pd_u"].shape == (n, 2) and z["pd_damage"].shape == (n,)
    assert z["fe_nodes"].shape == (100, 2) and z["fe_u"].shape == (100, 2) and z["fe_elements"].shape == (76, 4)
    files = [d.get("file") for d in ET.parse(out / "fields.pvd").getroot().iter("DataSet")]
    assert len(files) == 2 * 5
    for f in files:
        meshio.read(out / f)
    for png in ("load_displacement.png", "damage.png"):
        assert (out / png).stat().st_size > 10_000


@pytest.mark.parametrize("method", ["pdfem", "fullpd", "fe"])
def test_case1_with_other_methods(tmp_path: Path, method: str):
    deck = reduced(EXAMPLES / "case1.toml", tmp_path, steps=200, record=100)
    out = tmp_path / method
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--method", method, "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["method"] == method and s["steps"] == 200
    assert s["final_displacement"] > 0


def test_adaptive_example_creates_no_region_before_its_threshold(tmp_path: Path):
    """examples/case1_adaptive.toml, reduced: at 0.03 N/step nothing may be isolated in the first
    1000 steps (30 N, far below the ~1.36 kN at which the root's FE strain reaches 0.46 s0)."""
    deck = reduced(EXAMPLES / "case1_adaptive.toml", tmp_path)
    out = tmp_path / "out"
    s = run_cli(deck, out)
    assert s["substructures"] == 0 and s["pd_nodes"] == 0
    assert abs(s["final_load"] - 0.03 * 999) < 1e-9


def test_displacement_example_runs_and_draws_its_observations(tmp_path: Path):
    """examples/case1_displacement.toml, reduced: the reaction is the load, the observations are
    history columns with a figure each."""
    deck = reduced(EXAMPLES / "case1_displacement.toml", tmp_path)
    out = tmp_path / "out"
    s = run_cli(deck, out)
    assert s["control"] == "displacement" and s["steps"] == 1000
    # quasi-static levels carry the displacement of the step before the record (docs/physics.md §5.8)
    assert s["final_displacement"] == pytest.approx(999 * 3.3e-9, rel=1e-12)
    # elastic so far: the reaction is near the displacement over the master's compliance (1.107e-4
    # m/kN); the PD root region makes the beam 2.1 % softer (the exact equality of the reaction and
    # the force that gives the displacement is rust/tests/coupling_control.rs)
    assert s["final_load"] == pytest.approx(999 * 3.3e-9 / 1.10718573e-7 * 0.979, rel=0.005)
    hist = (out / "history.csv").read_text().splitlines()
    assert hist[0].endswith(",substructures,tip_deflection,root_opening")
    for png in ("load_displacement.png", "load_tip_deflection.png", "load_root_opening.png", "damage.png"):
        assert (out / png).stat().st_size > 10_000


def test_mixed_mode_beam_example_nsm_equals_pdfem_at_equilibrium(tmp_path: Path):
    """examples/mixed_mode_beam.toml, its first 12 levels: NSM and the conventional PD-FE coupling
    solve the same statics (they differ only in where the replaced elements' mass sits, docs/physics.md
    §5.8), so their reactions and CMODs agree; the notch opens (CMOD > 0) as the load point goes down."""
    deck = reduced(EXAMPLES / "mixed_mode_beam.toml", tmp_path, steps=12, record=1)
    s = run_cli(deck, tmp_path / "nsm")
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(tmp_path / "pdfem"), "--quiet",
         "--method", "pdfem"],
        capture_output=True, text=True, timeout=600,
    )
    assert p.returncode == 0, p.stderr
    a = np.genfromtxt(tmp_path / "nsm" / "history.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "pdfem" / "history.csv", delimiter=",", names=True)
    assert np.allclose(a["load"], b["load"], rtol=1e-9, atol=1e-9)
    assert np.allclose(a["cmod"], b["cmod"], rtol=1e-9, atol=1e-15)
    # a level carries the displacement of the step before its record: records 0 and 1 are at rest
    assert s["control"] == "displacement" and np.all(a["cmod"][2:] > 0) and np.all(np.diff(a["load"][1:]) > 0)
    assert (tmp_path / "nsm" / "load_cmod.png").stat().st_size > 10_000


def test_mixed_mode_beam_explicit_at_equilibrium_breaks_where_the_quasistatic_scheme_does(tmp_path: Path):
    """examples/mixed_mode_beam.toml at 2.5 mm spacing (1016 particles), brittle bonds: the explicit
    scheme with the substructure at equilibrium every step, its load point pushed down 3e-9 m per
    step (~85 first periods to the crack), against the quasi-static scheme on 3e-7 m levels
    (docs/validation.md §9.4). A quasi-static event carries the reaction of the last level that held,
    so the equilibrium load of the first bond break, and of the crack forming (the peak), lies in
    [that reaction, that reaction + one level's load increment]. The explicit reaction adds the drag
    of the mass-proportional damping, positive and at most alpha * M * v (every node's damping force
    alpha m_i v_i, no node faster than the load point on a quasi-static ramp; M the beam's mass).
    So the explicit first failure and crack formation lie in [quasi-static, quasi-static + level +
    alpha M v]; the paper's one ADR iteration per step leaves this window at such a rate (§9.4)."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text()
    text = text.replace("spacing = 0.00125 ", "spacing = 0.0025 ").replace("horizon = 0.00375 ", "horizon = 0.0075 ")
    assert "spacing = 0.0025 " in text and "horizon = 0.0075 " in text

    def deck(name: str, scheme: str, rate: float, steps: int, record: int) -> Path:
        t = text.replace('scheme = "quasistatic"', f'scheme = "{scheme}"')
        t = t.replace("displacement_increment = 3e-7", f"displacement_increment = {rate!r}")
        t = re.sub(r"(?m)^max_steps\s*=.*$", f"max_steps = {steps}", t)
        t = re.sub(r"(?m)^record_every\s*=.*$", f"record_every = {record}", t)
        t = t.replace("plots = true", "plots = false")
        p = tmp_path / f"{name}.toml"
        p.write_text(t)
        return p

    # the quasi-static crack forms at level 349 on this deck; explicit: to 1.08e-4 m, past the window
    qs = run_cli(deck("qs", "quasistatic", 3e-7, 352, 1), tmp_path / "qs")
    rate = 3e-9
    ex = run_cli(deck("ex", "explicit", rate, 36_000, 4000), tmp_path / "ex")
    assert qs["scheme"] == "quasistatic" and ex["scheme"] == "explicit" and ex["solver"] == "equilibrium"
    h = np.genfromtxt(tmp_path / "qs" / "history.csv", delimiter=",", names=True)
    level = float(np.max(np.diff(h["load"][: int(np.argmax(h["load"])) + 1])))  # one level's increment, elastic
    mass = 2346.0 * 0.25 * 0.08 * 0.05
    drag = ex["damping"] * mass * rate / ex["time_step"]
    assert 0.0 < level < 0.005 * qs["peak_load"] and 0.0 < drag < 0.01 * qs["peak_load"]
    for q, e in ((qs["first_failure_load"], ex["first_failure_load"]), (qs["peak_load"], ex["elastic_limit_load"])):
        assert e is not None and q <= e <= q + level + drag, (q, e, level, drag)


def test_mixed_mode_beam_adaptive_at_equilibrium_follows_the_predefined_region(tmp_path: Path):
    """examples/mixed_mode_beam.toml at 2.5 mm spacing, brittle bonds, quasi-static to the load drop:
    adaptive NSM (only the elements the notch crosses start as PD, the strain criterion checked at
    every level with one ring of buffer, so that the PD-FE boundary is not at the notch tip once
    the elements around it trip, growth on) against the example's predefined region, the reference (which full PD
    confirms, docs/validation.md §9.3). Within a level the crack runs to a collar, the level pauses,
    the region grows and the level is solved again (docs/physics.md §5.8, "Growth within a level"):
    so the adaptive crack follows the predefined one instead of running along the PD-FE boundary
    of the moment, and both runs reach their load drop; the peaks agree within 2 %."""
    from pdnsm_rs.output import read_snapshots

    text = (EXAMPLES / "mixed_mode_beam.toml").read_text()
    text = text.replace("spacing = 0.00125 ", "spacing = 0.0025 ").replace("horizon = 0.00375 ", "horizon = 0.0075 ")
    text = text.replace("plots = true", "plots = false")
    assert "spacing = 0.0025 " in text and "box = [0.06, 0.0, 0.13, 0.07]" in text
    adaptive = text.replace("box = [0.06, 0.0, 0.13, 0.07]", "box = [0.0625, 0.0, 0.0875, 0.02]")
    adaptive += "\n[crack_detection]\nenabled = true\ngrowth = true\nevery = 1\nbuffer = 1\n"
    (tmp_path / "pre.toml").write_text(text)
    (tmp_path / "ad.toml").write_text(adaptive)
    pre = run_cli(tmp_path / "pre.toml", tmp_path / "pre")
    ad = run_cli(tmp_path / "ad.toml", tmp_path / "ad")
    for s in (pre, ad):
        assert s["events"]["load_drop"] is not None, s["events"]
    assert ad["pd_nodes"] < pre["pd_nodes"], (ad["pd_nodes"], pre["pd_nodes"])
    assert ad["peak_load"] == pytest.approx(pre["peak_load"], rel=0.02)

    def cracked(out: Path) -> np.ndarray:
        snaps = read_snapshots(out)
        x, d = np.asarray(snaps["x"][-1]), np.asarray(snaps["damage"][-1])
        return x[d >= 0.35]

    a, b = cracked(tmp_path / "ad"), cracked(tmp_path / "pre")
    # the crack's mean x in each 10 mm band above the notch tip (20 mm) to the top of the
    # predefined region (70 mm): within one horizon (7.5 mm) of the predefined crack's
    for y0 in (0.02, 0.03, 0.04, 0.05, 0.06):
        xa, xb = (c[(c[:, 1] > y0) & (c[:, 1] < y0 + 0.01), 0] for c in (a, b))
        assert len(xa) and len(xb), y0
        assert abs(xa.mean() - xb.mean()) <= 0.0075, (y0, xa.mean(), xb.mean())


def _adaptive_from_defaults(text: str) -> str:
    """The beam's deck with its predefined region replaced by ``[crack_detection] enabled = true``
    and nothing else (issue 25 §3): the notch's elements are PD from the start, the criterion is
    checked at every level."""
    box = "[[substructure]]                # the notch and the path to the load point: 11 x 7 elements, 68.75 x 70 mm\nbox = [0.06, 0.0, 0.13, 0.07]\n"
    assert box in text
    return text.replace(box, "") + "\n[crack_detection]\nenabled = true\n"


def _crack(out: Path) -> np.ndarray:
    """Positions of the particles at damage >= 0.35 in a run's final state."""
    z = np.load(out / "final_state.npz")
    return np.asarray(z["pd_x"])[np.asarray(z["pd_damage"]) >= 0.35]


def _within(a: np.ndarray, b: np.ndarray, h: float) -> float:
    """The fraction of the points of ``a`` within ``h`` of a point of ``b``."""
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=-1)).min(axis=1)
    return float((d <= h).mean())


@pytest.mark.parametrize("spacing", [pytest.param(0.0025, id="2.5mm"), pytest.param(0.00125, id="1.25mm", marks=pytest.mark.full)])
def test_mixed_mode_beam_adaptive_from_its_defaults_follows_the_given_region(tmp_path: Path, spacing: float):
    """examples/mixed_mode_beam.toml (brittle bonds, quasi-static to the load drop) with its region
    replaced by ``enabled = true`` alone, against the deck as shipped (the reference, docs/validation.md
    §9.3): the peak within 2 % and the crack within a horizon, with fewer PD particles. Before the
    notch's elements were PD from the start the notch lay in no region, the master never saw it and
    the crack formed at mid-span: 41.19 kN against 20.05 kN at 1.25 mm."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text().replace("plots = true", "plots = false")
    if spacing != 0.00125:
        text = text.replace("spacing = 0.00125 ", "spacing = 0.0025 ").replace("horizon = 0.00375 ", "horizon = 0.0075 ")
        assert "spacing = 0.0025 " in text
    (tmp_path / "given.toml").write_text(text)
    (tmp_path / "adaptive.toml").write_text(_adaptive_from_defaults(text))
    given = run_cli(tmp_path / "given.toml", tmp_path / "given")
    adaptive = run_cli(tmp_path / "adaptive.toml", tmp_path / "adaptive")
    assert adaptive["peak_load"] == pytest.approx(given["peak_load"], rel=0.02)
    assert adaptive["pd_nodes"] < given["pd_nodes"]
    a, g = _crack(tmp_path / "adaptive"), _crack(tmp_path / "given")
    assert len(a) > 20 and len(g) > 20
    horizon = 3 * spacing
    assert _within(a, g, horizon) >= 0.9 and _within(g, a, horizon) >= 0.9


@pytest.mark.full
def test_mixed_mode_beam_with_concretes_law_peaks_within_the_goal_and_adaptive_nsm_follows(tmp_path: Path):
    """examples/mixed_mode_beam.toml with its commented concrete lines (bond_law = "trilinear",
    tensile_strength_of = "material"; docs/physics.md §1.7) at 2.5 mm spacing, NSM, quasi-static,
    the first 150 levels of 3e-7 m (the peak comes at ~128): the peak load against the published tests' band,
    4.89-5.41 kN (Garcia-Alvarez, Gettu & Carol 2012), within the issue's goal of the band or 10 %
    above it (docs/validation.md §9.2: 5.74 kN here, 5.62 kN at the example's 1.25 mm), and the run
    past its peak on the softening branch."""
    text = (EXAMPLES / "mixed_mode_beam.toml").read_text()
    text = text.replace("spacing = 0.00125 ", "spacing = 0.0025 ").replace("horizon = 0.00375 ", "horizon = 0.0075 ")
    text = text.replace("plots = true", "plots = false")
    text, n = re.subn(r"(?m)^# (bond_law|tensile_strength|tensile_strength_of) = ", r"\1 = ", text)
    assert n == 3 and "spacing = 0.0025 " in text
    # levels of 3e-7 m, the example's (a level is record_every steps: coarser levels of softening
    # bonds skip the unloading of the bonds that localisation relieves, and peak higher)
    deck = reduced_text(text, tmp_path / "concrete.toml", steps=150, record=1)
    s = run_cli(deck, tmp_path / "concrete")
    band = (4890.0, 5410.0)
    assert band[0] <= s["peak_load"] <= 1.10 * band[1], s["peak_load"]
    assert s["final_load"] < 0.98 * s["peak_load"], (s["final_load"], s["peak_load"])
    # adaptive NSM from its defaults on the same levels (issue 25 §3): the stress criterion
    # (the default with softening bonds) takes the elements ahead of the crack, the peak within
    # 2 % of the given region's, with fewer PD particles, and the crack (by its opening: a
    # softening bond breaks only at s1) within a horizon of the given region's in >= 90 % of the
    # rows where that one opens (docs/validation.md §9.2: +0.27 % here)
    sys.path.insert(0, str(EXAMPLES.parent / "benchmarks"))
    from adaptive_concrete import OPENING, opening_path, path_within

    deck = reduced_text(_adaptive_from_defaults(text), tmp_path / "adaptive.toml", steps=150, record=1)
    a = run_cli(deck, tmp_path / "adaptive")
    assert a["peak_load"] == pytest.approx(s["peak_load"], rel=0.02)
    assert a["pd_nodes"] < s["pd_nodes"], (a["pd_nodes"], s["pd_nodes"])
    paths = []
    for out in ("adaptive", "concrete"):
        z = np.load(tmp_path / out / "final_state.npz")
        paths.append(opening_path(z["pd_x"], z["pd_u"], 0.0025))
    assert sum(e > OPENING for _, e in paths[1].values()) >= 10, paths[1]
    assert path_within(paths[0], paths[1], 0.0075, OPENING) >= 0.9
