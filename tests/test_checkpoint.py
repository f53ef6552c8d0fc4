"""Checkpoint/restart (issue 7): a run in two parts equals a run in one go, bit for bit.

The reference is the same deck run without a break: the comparison covers bond breakage (the
reduced case I at 3 N/step breaks its first bonds at step ~1200 and cracks through at ~1470) and,
in the adaptive test, substructures created and merged at run time.
"""

from __future__ import annotations

import re

import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pdnsm_rs.checkpoint import CHECKPOINT_NAME, deck_hash, load_checkpoint
from pdnsm_rs.deck import load_deck, parse_deck
from pdnsm_rs.errors import DeckError
from pdnsm_rs.output import read_history

run_mod = importlib.import_module("pdnsm_rs.run")

ROOT = Path(__file__).resolve().parents[1]
CASE1 = (ROOT / "examples" / "case1.toml").read_text()


def case1_text(
    *,
    increment: float = 3.0,
    max_steps: int = 1600,
    record: int = 100,
    checkpoint_every: int = 1,
    stop_at: str = "through_crack",
    vtk: bool = True,
    adaptive: bool = False,
    solver: str = "equilibrium",
    scheme: str = "explicit",
) -> str:
    """Case I reduced: load increment 3 N/step (bonds break after ~470 steps at equilibrium, ~1,200
    with ADR)."""
    t = CASE1.replace("increment = 0.03", f"increment = {increment!r}")
    if solver != "equilibrium":
        t = t.replace("[peridynamics]", f'[peridynamics]\nsolver = "{solver}"', 1)
    if scheme != "explicit":
        t = t.replace("[analysis]", f'[analysis]\nscheme = "{scheme}"', 1)
    t, n = re.subn(r"(?m)^max_steps\s*=.*$", f"max_steps = {max_steps}", t)
    assert n == 1, "the example deck's max_steps line moved"
    t = t.replace("record_every = 500", f"record_every = {record}")
    t = t.replace('stop_at = "through_crack"', f'stop_at = "{stop_at}"')
    t = t.replace("vtk = true", f"vtk = {'true' if vtk else 'false'}")
    t = t.replace("plots = true", f"plots = false\ncheckpoint_every = {checkpoint_every}")
    t = t.replace('directory = "results/case1"\n', "")
    if adaptive:
        t = t.replace("[[substructure]]", "# no substructure up front").replace(
            "box = [0.0, 0.0, 0.1, 0.2]\n\n[crack_detection]", "\n[crack_detection]"
        )
        t = t.replace(
            "enabled = false                 # the PD region is given up front",
            "enabled = true\nthreshold = 0.4\nevery = 50 #",
        )
    return t


def same_results(a: Path, b: Path, ignore: tuple[str, ...] = ()) -> None:
    """final_state.npz, history.csv, snapshots.npz, fields.pvd and every .vtu bitwise; summary.json
    equal but for the timing keys (and the keys in ``ignore``, e.g. ``deck``: the deck's path)."""
    assert (a / "history.csv").read_bytes() == (b / "history.csv").read_bytes()
    with np.load(a / "final_state.npz") as za, np.load(b / "final_state.npz") as zb:
        assert sorted(za.files) == sorted(zb.files)
        for k in za.files:
            assert za[k].dtype == zb[k].dtype and za[k].shape == zb[k].shape, k
            assert za[k].tobytes() == zb[k].tobytes(), k
    with np.load(a / "snapshots.npz") as za, np.load(b / "snapshots.npz") as zb:
        assert sorted(za.files) == sorted(zb.files)
        for k in za.files:
            assert za[k].tobytes() == zb[k].tobytes(), k
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for key in (*run_mod.EXECUTION_KEYS, *ignore):
        sa.pop(key, None)
        sb.pop(key, None)
    assert sa == sb
    if (a / "fields.pvd").exists():
        assert (a / "fields.pvd").read_bytes() == (b / "fields.pvd").read_bytes()
        fa = sorted(p.name for p in (a / "fields").iterdir())
        fb = sorted(p.name for p in (b / "fields").iterdir())
        assert fa == fb
        for name in fa:
            assert (a / "fields" / name).read_bytes() == (b / "fields" / name).read_bytes(), name


@pytest.mark.parametrize("solver,scheme", [
    # the fast tier keeps the ADR restart; the equilibrium solver's run through breakage is long
    pytest.param("equilibrium", "explicit", marks=pytest.mark.full),
    ("adr", "explicit"),
    pytest.param("equilibrium", "quasistatic", marks=pytest.mark.full),
])
def test_case1_restart_is_bitwise_identical(tmp_path: Path, solver: str, scheme: str):
    """Issue 7's acceptance test: case I to the through-crack in one go, and in two parts with a
    restart while bonds are breaking. At equilibrium the restart replays the region's log of
    rank-1 updates (docs/physics.md §5.7), so it must be non-empty at the restart."""
    # quasi-static: levels of 30 N (10 steps of 3 N), so that bonds break over several levels;
    # explicit: records every 50 steps, so that the restart is at the first record after the first
    # failure (step ~735 at equilibrium): the breakage runs in the resumed part only (with records
    # every 100 the restart was at step 800, after the costliest ~1,000 breaks, which ran twice)
    deck = parse_deck(case1_text(solver=solver, scheme=scheme, record=10 if scheme == "quasistatic" else 50))
    one = tmp_path / "one"
    res = run_mod.run(deck, out=one, progress=False, threads=1)
    s = res.summary
    assert s["solver"] == solver and s["scheme"] == scheme
    assert s["broken_bonds"] > 100, "the comparison must cover bond breakage"
    assert s["failure_mode"] == "through_crack"
    first = s["events"]["first_failure"]["step"]
    assert s["steps"] > first + 2
    # a record step while bonds are breaking: between the first failure and the through-crack
    cut = next(int(k) for k in res.history["step"] if first < k < s["steps"])
    two = tmp_path / "two"
    part1 = run_mod.run(deck, out=two, progress=False, threads=2, max_steps=cut)
    assert part1.summary["steps"] == cut and 0 < part1.summary["broken_bonds"] < s["broken_bonds"]
    ck = load_checkpoint(two)
    assert ck.step == cut and ck.run["post_done"] is False  # taken before the step's record
    if solver == "equilibrium":
        assert len(ck.model["substructures"][0]["eq_log"]) > 0, "the restart must replay updates"
    res2 = run_mod.run(deck, progress=False, threads=2, resume=two)
    assert res2.summary["resumed_from"] == cut
    same_results(one, two)
    assert res2.summary["broken_bonds"] == s["broken_bonds"]


@pytest.mark.full
def test_adaptive_restart_rebuilds_runtime_substructures(tmp_path: Path):
    """Substructures created by crack detection (and grown) are rebuilt from the checkpoint. The
    region is made near step 700 and grown by step 750, the restart's step; its bonds break from
    step ~735 (2 broken at the restart, ~960 by step 800, the end), so the resumed part is the region's
    breakage. (The restart was at step 1,000 of 1,450, after the last break: the breakage ran
    twice before the restart and the resumed part compared none of it.)"""
    text = case1_text(adaptive=True, max_steps=800, stop_at="max_steps", vtk=False, record=50, checkpoint_every=2)
    deck = parse_deck(text)
    one = tmp_path / "one"
    res = run_mod.run(deck, out=one, progress=False, threads=1)
    h = res.history
    cut = list(h["step"]).index(750)
    assert h["substructures"][0] == 0 and 0 < h["substructures"][cut]  # created before the restart
    assert h["broken_bonds"][-1] > h["broken_bonds"][cut] + 100  # the resumed part breaks bonds
    two = tmp_path / "two"
    run_mod.run(deck, out=two, progress=False, max_steps=750)
    ck = load_checkpoint(two)
    assert ck.step == 750 and len(ck.model["substructures"]) >= 1
    run_mod.run(deck, progress=False, resume=two)
    same_results(one, two)


def test_resume_after_a_simulated_kill_truncates_the_history(tmp_path: Path):
    """A run 'killed' after its checkpoint (files of later records left behind) resumes cleanly.
    The run loop's files are the same for every solver; with ADR the bonds break from step 1,221,
    after the restart, so the resumed part covers bond breakage (at equilibrium they all broke
    before step 1,000, at ~15 x the cost)."""
    deck = parse_deck(case1_text(max_steps=1400, stop_at="max_steps", checkpoint_every=3, solver="adr"))
    one = tmp_path / "one"
    run_mod.run(deck, out=one, progress=False)
    two = tmp_path / "two"
    run_mod.run(deck, out=two, progress=False, max_steps=1100)
    # what a SIGKILL at step ~1250 would leave: the checkpoint of record 9 (step 900), the rows and
    # the .vtu files of the records after it, no summary
    ck = load_checkpoint(two)
    assert ck.step == 1100 or ck.step == 900
    hist = read_history(two)
    assert hist["step"][-1] == 1100
    (two / "summary.json").unlink()
    with open(two / "history.csv", "a") as f:
        f.write("1200,0.1,3600.0,0.1,0,0.0,1\n1300,0.1")  # a later row and a torn one
    run_mod.run(deck, progress=False, resume=two)
    same_results(one, two)
    assert read_history(two)["broken_bonds"][-1] > read_history(two)["broken_bonds"][11] == 0


def test_changed_deck_is_refused(tmp_path: Path):
    deck_path = tmp_path / "case1.toml"
    deck_path.write_text(case1_text(max_steps=300, vtk=False))
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "pdnsm_rs", "run", str(deck_path), "--out", str(out), "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert (out / CHECKPOINT_NAME).exists()
    # an unchanged deck extends the run (exit 0) ...
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck_path), "--resume", str(out), "--max-steps", "400", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "summary.json").read_text())["steps"] == 400
    # ... a changed one is refused: exit 2, a clear message, no traceback, results untouched
    before = (out / "history.csv").read_bytes()
    deck_path.write_text(case1_text(max_steps=300, vtk=False).replace("critical_stretch = 8e-5", "critical_stretch = 9e-5"))
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck_path), "--resume", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2, p.stderr
    assert "deck differs" in p.stderr and "Traceback" not in p.stderr
    assert (out / "history.csv").read_bytes() == before


def test_deck_hash_ignores_only_where_and_how_many_threads():
    base = parse_deck(case1_text())
    # comments, spacing and key order are not content
    assert deck_hash(base) == deck_hash(parse_deck("# a comment\n" + case1_text().replace(" = ", "=")))
    threads = parse_deck(case1_text().replace('method = "nsm"', 'method = "nsm"\nthreads = 2'))
    assert deck_hash(threads) == deck_hash(base)
    moved = parse_deck(case1_text().replace("[output]", '[output]\ndirectory = "elsewhere"'))
    assert deck_hash(moved) == deck_hash(base)
    other = parse_deck(case1_text(increment=3.5))
    assert deck_hash(other) != deck_hash(base)


#: The examples' deck hashes as checkpoints written before the newer keys (analysis.levels,
#: level_tolerance, record_interval; crack_detection.strength_fraction and the criterion's
#: derived default) carry them: a key added at its default must not refuse an old checkpoint.
OLD_EXAMPLE_HASHES = {
    "case1.toml": "75de60a18edb256542a29588a141171271f39ab4f1f0036f76cb0f6443f67a11",
    "case1_adaptive.toml": "46fbac410bb3d1acc1f9b9ba4064bcedc958b5f4ee04700e86632c2f17477e73",
    "case1_displacement.toml": "4692d894262531f63b54913bbf8f9511342e56fbc314316b09358d72c8a579f6",
    "case2.toml": "ed16b6e0afc854deeb83ed3dbb4c0d9cdab43d0c8de44e0b23a9aaeaee2b0e33",
    "case3.toml": "b0cf4688c5d8aecb422e8619b658b0d57bc34b3dd54d1fc4968037c7bb1fdbff",
    "mixed_mode_beam.toml": "995f6586f9ab2d3e0cfad4c09994b04d0d677ba7253cd3961e73b408ae798d95",
}


def test_newer_keys_at_their_defaults_keep_old_checkpoints(examples_dir: Path):
    for name, old in OLD_EXAMPLE_HASHES.items():
        assert deck_hash(load_deck(examples_dir / name)) == old, name
    # the criterion counts as it acts: an adaptive deck of softening bonds now uses the stress
    # criterion, so its hash moves (its old checkpoints, made with the strain criterion, are refused)
    text = (examples_dir / "mixed_mode_beam.toml").read_text().replace("# bond_law =", "bond_law =")
    text = text.replace("# tensile_strength", "tensile_strength")
    off = parse_deck(text)
    on = parse_deck(text + "\n[crack_detection]\nenabled = true\n")
    strain = parse_deck(text + '\n[crack_detection]\nenabled = true\ncriterion = "max_principal_strain"\n')
    stress = parse_deck(text + '\n[crack_detection]\nenabled = true\ncriterion = "max_principal_stress"\n')
    assert deck_hash(on) == deck_hash(stress) != deck_hash(strain)
    assert deck_hash(off) != deck_hash(on)


@pytest.mark.parametrize(
    "damage",
    ["missing", "garbage", "truncated", "foreign-npz", "wrong-version"],
)
def test_bad_checkpoints_are_refused_with_a_message(tmp_path: Path, damage: str):
    deck = parse_deck(case1_text(max_steps=200, vtk=False))
    out = tmp_path / "o"
    run_mod.run(deck, out=out, progress=False)
    ck = out / CHECKPOINT_NAME
    data = ck.read_bytes()
    if damage == "missing":
        ck.unlink()
    elif damage == "garbage":
        ck.write_bytes(b"\x00not a zip file" * 10)
    elif damage == "truncated":
        ck.write_bytes(data[: len(data) // 2])
    elif damage == "foreign-npz":
        np.savez(ck, meta=np.array("{}"), x=np.zeros(3))
    else:
        z = dict(np.load(ck))
        meta = json.loads(str(z["meta"]))
        meta["version"] = 999
        z["meta"] = np.array(json.dumps(meta))
        with open(ck, "wb") as f:
            np.savez(f, **z)
    with pytest.raises(DeckError) as e:
        run_mod.run(deck, progress=False, resume=out)
    assert str(out) in str(e.value) or "checkpoint" in str(e.value)


def test_tampered_state_is_refused_not_a_panic(tmp_path: Path):
    """A checkpoint whose arrays do not fit the model: DeckError from the core, never a panic."""
    deck = parse_deck(case1_text(max_steps=200, vtk=False))
    out = tmp_path / "o"
    run_mod.run(deck, out=out, progress=False)
    ck = out / CHECKPOINT_NAME
    z = dict(np.load(ck))
    variants = {
        "short_u": lambda z: z.__setitem__("sub.0.u", z["sub.0.u"][:-1]),
        "nan_d": lambda z: z["model.displacements"].__setitem__(3, np.nan),
        "bad_bond": lambda z: z.__setitem__("sub.0.broken", np.array([[0, 10**6]], dtype=np.int64)),
        "bad_element": lambda z: z.__setitem__("sub.0.elements", np.array([0, 10**6], dtype=np.int64)),
        "float_elements": lambda z: z.__setitem__("sub.0.elements", np.array([0.5])),
        "bad_eq_log": lambda z: z.__setitem__("sub.0.eq_log", np.array([[0, 10**6]], dtype=np.int64)),
        "intact_eq_log": lambda z: z.__setitem__("sub.0.eq_log", np.array([[0, 1]], dtype=np.int64)),
    }
    for name, spoil in variants.items():
        zz = {k: np.array(v, copy=True) for k, v in z.items()}
        spoil(zz)
        with open(ck, "wb") as f:
            np.savez(f, **zz)
        with pytest.raises(DeckError):
            run_mod.run(deck, progress=False, resume=out)


@pytest.mark.parametrize("law", [pytest.param('bond_law = "bilinear"', marks=pytest.mark.full),
                                 'bond_law = "trilinear"\ntensile_strength_of = "material"'])
def test_softening_bonds_restart_is_bitwise_identical(tmp_path: Path, law: str):
    """Softening bonds (docs/physics.md §1.7): the bonds' largest stretches are state, so a
    restart while bonds soften and break continues bit for bit (checkpoint keys sub.<k>.softened,
    sub.<k>.max_stretch), for the bilinear law and for the trilinear one with the material's
    strength. Case I reduced, ADR, 1600 steps of 3 N: softening from ~1000, breaks from step
    ~1540 (bilinear)."""
    t = case1_text(solver="adr", max_steps=1600, record=50, vtk=False)
    t, n = re.subn(
        r"(?m)^critical_stretch\s*=.*$",
        f"{law}\ntensile_strength = 1.76e6\nfracture_energy = 2.0",
        t,
    )
    assert n == 1
    deck = parse_deck(t)
    s0 = deck.critical_stretch()
    one = tmp_path / "one"
    s = run_mod.run(deck, out=one, progress=False, threads=1).summary
    assert s["broken_bonds"] > 0 and s["events"]["first_failure"]["step"] < 1575
    two = tmp_path / "two"
    run_mod.run(deck, out=two, progress=False, threads=2, max_steps=1575)
    ck = load_checkpoint(two)
    sub = ck.model["substructures"][0]
    assert len(sub["softened"]) > 0 and len(sub["softened"]) == len(sub["max_stretch"])
    assert np.all(sub["max_stretch"] > s0)
    if "material" in law:
        # the core's elastic limit is the deck's f_t/(kappa E) (kappa = 1.03 here, where s1/s0
        # is small), below f_t/E: some bonds soften between the two (they would not if the key
        # did not reach the core)
        assert s0 < 0.99 * 1.76e6 / 22e9
        assert np.min(sub["max_stretch"]) < 1.76e6 / 22e9
    res2 = run_mod.run(deck, progress=False, threads=2, resume=two)
    same_results(one, two)
    assert res2.summary["broken_bonds"] == s["broken_bonds"]


@pytest.mark.full
def test_adaptive_quasistatic_restart_at_a_grown_level_is_bitwise_identical(tmp_path: Path):
    """Adaptive NSM in the quasi-static scheme (examples/mixed_mode_beam.toml at 2.5 mm, only the
    notch's elements PD at the start), in one go and in two parts, the restart at the level where
    the crack runs: that level paused at a collar, and its checkpoint (taken before the level's
    post-chunk work) holds the paused state, so the resumed run grows the region and solves the
    level again (docs/physics.md §5.8, "Growth within a level") from the peak kept before the
    level (the checkpoint's ``level_start``)."""
    text = (ROOT / "examples" / "mixed_mode_beam.toml").read_text()
    text = text.replace("spacing = 0.00125 ", "spacing = 0.0025 ").replace("horizon = 0.00375 ", "horizon = 0.0075 ")
    text = text.replace("box = [0.06, 0.0, 0.13, 0.07]", "box = [0.0625, 0.0, 0.0875, 0.02]")
    text = text.replace("plots = true", "plots = false").replace("[output]\n", "[output]\ncheckpoint_every = 50\n")
    text += "\n[crack_detection]\nenabled = true\ngrowth = true\nevery = 1\nbuffer = 1\n"
    deck = parse_deck(text)
    one = tmp_path / "one"
    res = run_mod.run(deck, out=one, progress=False, threads=1)
    s = res.summary
    assert s["events"]["load_drop"] is not None
    from pdnsm_rs.output import read_snapshots

    snaps = read_snapshots(one)
    sizes = np.array([len(x) for x in snaps["x"]])
    first = int(s["events"]["first_failure"]["step"])
    # a level after the first failure at which the region grew (its record has more particles)
    grown = [int(snaps["step"][k]) for k in range(1, len(sizes))
             if sizes[k] > sizes[k - 1] and first < snaps["step"][k] < s["steps"]]
    assert grown, "the comparison must cover growth within a level"
    cut = grown[0]
    two = tmp_path / "two"
    part1 = run_mod.run(deck, out=two, progress=False, threads=2, max_steps=cut)
    ck = load_checkpoint(two)
    assert ck.step == cut and ck.run["post_done"] is False
    assert len(ck.model["level_start"]) == 4
    assert part1.summary["steps"] == cut
    run_mod.run(deck, progress=False, threads=2, resume=two)
    same_results(one, two)
