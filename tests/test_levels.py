"""Self-sized quasi-static levels (`analysis.levels = "self-sized"`, docs/physics.md §5.8): the
levels go straight to the next bond's limit, a softening run restarts bit for bit with the
controller's state, old checkpoints are refused with the reason, and the deck's new keys are
checked and warned about (fast tier: seconds). The controller's rules have Rust unit tests
(rust/src/coupling/model/quasistatic/controller.rs)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("scipy")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import pdnsm_rs  # noqa: E402
from pdnsm_rs.deck import parse_deck  # noqa: E402
from pdnsm_rs.errors import DeckError, PdnsmError  # noqa: E402
from pdnsm_rs.quasistatic import QuasiStatic  # noqa: E402
from quasistatic_case1 import small_deck  # noqa: E402
from validate_paper import EXAMPLES, apply, dump_toml  # noqa: E402


def deck(softening: bool = False, output: dict | None = None, **analysis):
    d = small_deck()
    if softening:
        pd = d["peridynamics"]
        pd.pop("critical_stretch", None)
        pd.update({"bond_law": "bilinear", "tensile_strength": 1.76e6, "fracture_energy": 60.0})
    a = {"method": "nsm", "scheme": "quasistatic", "max_steps": 100_000, "stop_at": "through_crack",
         "collapse_factor": 1000.0, "record_every": None, **analysis}
    d = apply(d, {"analysis": a, "output": {"vtk": False, "plots": False, **(output or {})}})
    d["analysis"] = {k: v for k, v in d["analysis"].items() if v is not None}
    return parse_deck(dump_toml(d), source="levels.toml", base_dir=EXAMPLES)


def levels(m, limit: int, stop: str = "through_crack", most: int = 10_000) -> list[tuple[int, float]]:
    """(step, load) after every level until `stop` or `limit`."""
    out = []
    while m.step < limit and not m.stop_reached(stop) and len(out) < most:
        m.advance_level(limit)
        out.append((m.step, m.load))
    return out


def test_a_deck_without_record_every_sizes_its_levels_and_one_with_it_keeps_them():
    d = deck()
    assert "record_every" not in (d._raw.get("analysis") or {})
    assert d.self_sized_levels and pdnsm_rs.build_model(d).self_sized_levels
    fixed = deck(record_every=500)
    assert not fixed.self_sized_levels and not pdnsm_rs.build_model(fixed).self_sized_levels
    assert deck(record_every=500, levels="self-sized").self_sized_levels
    assert not deck(levels="fixed").self_sized_levels
    assert not deck(scheme="explicit").self_sized_levels


def test_brittle_levels_go_straight_to_the_next_bonds_limit():
    """The first level ends at the last step before the first bond reaches s0 (an elastic
    equilibrium), the next crosses it: the first failure falls on the step where the linear
    elastic stretch reaches s0, found independently from a fixed level of one step at a load
    below it (stretches are linear in the load), and far fewer levels than fixed ones reach the
    through-crack."""
    m = pdnsm_rs.build_model(deck())
    path = levels(m, 100_000)
    ev = m.events()
    first = ev["first_failure"]
    assert first is not None and ev["through_crack"] is not None
    # independent: the exact first-failure load of the scipy reference on the same model
    exact = QuasiStatic(pdnsm_rs.build_model(deck(scheme="explicit")), s0=8e-5).run(15.0, 3000.0).first_failure_load
    assert path[0][0] == first[0], "the first level stops right before the first failure"
    assert first[1] == pytest.approx(0.03 * first[0], rel=1e-12)
    assert 0.03 * (first[0] - 1) < exact * (1 + 1e-9) and exact <= 0.03 * first[0] * (1 + 1e-9), (exact, first)
    fixed = pdnsm_rs.build_model(deck(record_every=500))
    fixed.advance(100_000, stop_at="through_crack")
    fe = fixed.events()
    # the fixed levels' first failure lies within one 15 N level above the self-sized one's
    assert first[1] <= fe["first_failure"][1] <= first[1] + 15.0 + 1e-9
    assert len(path) < fixed.step // 500


def test_a_softening_run_restarts_bit_for_bit_with_the_controllers_state():
    d = deck(softening=True, stop_at="max_steps", max_steps=40_000)
    a = pdnsm_rs.build_model(d)
    first = levels(a, 40_000, "max_steps", most=6)
    st = a.state()
    assert "level_size" in st
    # the regions keep their secant terms from level to level, and the state carries them for the
    # restart to replay (docs/decisions.md "Softening bonds")
    assert any(len(sub.get("eq_secant", [])) > 0 for sub in st["substructures"]), "no secant terms kept"
    more = levels(a, 40_000, "max_steps", most=4)
    assert len(first) == 6 and len(more) == 4
    b = pdnsm_rs.build_model(d)
    b.restore(st)
    assert levels(b, 40_000, "max_steps", most=4) == more
    # a state without the controller's (a fixed-level run's, an older version's) is refused
    old = dict(st)
    old.pop("level_size")
    with pytest.raises(PdnsmError, match="fixed quasi-static levels"):
        pdnsm_rs.build_model(d).restore(old)


@pytest.mark.parametrize("key", ["level_tolerance", "record_interval"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_a_non_positive_tolerance_or_record_interval_is_refused_naming_the_key(key: str, value: float):
    with pytest.raises(DeckError, match=f"analysis.{key}"):
        deck(**{key: value})


def test_level_keys_warn_where_no_level_sizes_itself():
    w = deck(scheme="explicit", level_tolerance=0.01, record_interval=1.0, levels="self-sized").warnings()
    for k in ("levels", "level_tolerance", "record_interval"):
        assert any(f"analysis.{k}: applies only to the quasi-static scheme" in x for x in w), (k, w)
    w = deck(record_every=500, level_tolerance=0.01).warnings()
    assert any("analysis.level_tolerance: applies only to self-sized levels" in x for x in w), w
    assert not [x for x in deck(level_tolerance=0.01).warnings() if "analysis." in x]


def test_a_softening_checkpoint_carries_the_secant_terms_and_resumes_bit_for_bit(tmp_path: Path):
    """The regions keep their secant terms from level to level (docs/decisions.md "Softening
    bonds"): the checkpoint file holds them (sub.<k>.eq_secant, eq_secant_k, eq_secant_batches)
    and a run resumed from it is the run in one go, file for file."""
    import importlib

    from pdnsm_rs.checkpoint import load_checkpoint
    from test_checkpoint import same_results

    run_mod = importlib.import_module("pdnsm_rs.run")
    d = deck(softening=True, output={"checkpoint_every": 1}, stop_at="max_steps", max_steps=40_000)
    cut = levels(pdnsm_rs.build_model(d), 40_000, "max_steps", most=6)[-1][0]
    one, two = tmp_path / "one", tmp_path / "two"
    run_mod.run(d, out=one, progress=False, threads=1)
    run_mod.run(d, out=two, progress=False, threads=2, max_steps=cut)
    sub = load_checkpoint(two).model["substructures"][0]
    assert len(sub["eq_secant"]) > 0 and len(sub["eq_secant_k"]) == len(sub["eq_secant"])
    assert sum(sub["eq_secant_batches"]) == len(sub["eq_secant"])
    run_mod.run(d, progress=False, threads=2, resume=two)
    same_results(one, two)
