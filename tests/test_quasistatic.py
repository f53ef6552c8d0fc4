"""The quasi-static reference (pdnsm_rs.quasistatic) against the explicit methods of the project
at equilibrium: with every bond intact, a static solve and an explicit run settled under a constant
load must give the same deflection."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("scipy")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import pdnsm_rs  # noqa: E402
from pdnsm_rs.deck import parse_deck  # noqa: E402
from pdnsm_rs.quasistatic import QuasiStatic  # noqa: E402
from quasistatic_case1 import small_deck  # noqa: E402
from validate_paper import EXAMPLES, apply, dump_toml  # noqa: E402


EDGE = [{"box": [0.4, 0.0, 0.4, 0.1], "direction": [0.3, -1.0], "increment": 0.03}]  # 3 nodes, oblique


def build(method: str, constant: bool = False, load=None, **analysis):
    d = small_deck()
    if load is not None:
        d["load"] = [dict(x) for x in load]
    if constant:
        d["load"][0].pop("increment")
        d["load"][0]["value"] = 1000.0
        d["peridynamics"]["critical_stretch"] = 1.0  # no failure
    d = apply(d, {"analysis": {"method": method, **analysis}, "output": {"vtk": False, "plots": False}})
    return pdnsm_rs.build_model(parse_deck(dump_toml(d), source=f"{method}.toml", base_dir=EXAMPLES))


_SETTLED: dict = {}


def settled(method: str, load):
    """An explicit run under a constant 1000 N with unbreakable bonds, until the tip deflection
    changes by < 1e-6 (relative) over 500 steps. Made once per (method, load) for the module (two
    tests read the settled NSM run: its deflection and its bond stretches); nothing advances it
    after."""
    key = (method, repr(load))
    if key not in _SETTLED:
        _SETTLED[key] = _settle(method, load)
    return _SETTLED[key]


def _settle(method: str, load):
    m = build(method, constant=True, load=load)
    prev = None
    for _ in range(200):
        m.advance(500)
        u = m.loaded_displacement
        if prev is not None and abs(u - prev) < 1e-6 * abs(u):
            return m
        prev = u
    pytest.fail(f"explicit {method} did not settle")


@pytest.mark.parametrize("load", [None, EDGE], ids=["tip node", "tip edge, oblique"])
@pytest.mark.parametrize("method", ["nsm", "fullpd"])
def test_static_deflection_equals_the_settled_explicit_run(method: str, load):
    static = QuasiStatic(build(method, load=load), s0=8e-5).elastic_displacement(1000.0)
    u = settled(method, load).loaded_displacement
    assert static > 0
    assert abs(static - u) / u < 2e-3, (static, u)


@pytest.mark.full
def test_condensing_the_linear_far_region_changes_nothing():
    full = QuasiStatic(build("fullpd"), s0=8e-5)
    cond = QuasiStatic(build("fullpd"), s0=8e-5, linear_beyond_x=0.2)
    assert cond.far is not None and cond.far.sum() > 0
    a, b = full.elastic_displacement(1000.0), cond.elastic_displacement(1000.0)
    assert abs(a - b) <= 1e-6 * abs(a)  # round-off of the dense Schur complement
    ra = full.run(100.0, 2000.0)
    rb = cond.run(100.0, 2000.0)
    assert ra.first_failure_load == pytest.approx(rb.first_failure_load, rel=1e-9)
    assert ra.elastic_limit_load == rb.elastic_limit_load
    assert rb.far_max_stretch < 8e-5  # the condensed bonds indeed stay below s0


def test_first_failure_load_matches_the_settled_explicit_stretches():
    """The first failure is where the most stretched bond reaches s0: checked against the bond
    stretches of the explicit run settled at 1000 N (the response is linear until then)."""
    q = QuasiStatic(build("nsm"), s0=8e-5)
    r = q.run(50.0, 1500.0)
    b = settled("nsm", None).pd_bonds(0)
    u = b["u"]
    s = np.einsum("ij,ij->i", b["direction"], u[b["j"]] - u[b["i"]]) / b["length"]
    explicit = 8e-5 / np.max(s[b["status"] == 1]) * 1000.0
    assert r.first_failure_load == pytest.approx(explicit, rel=1e-3)
    assert r.broken_bonds[0] >= 1  # that bond breaks at the first level


@pytest.mark.parametrize("method", ["nsm", "fullpd"])
def test_the_cores_quasistatic_scheme_follows_the_reference_path(method: str):
    """`analysis.scheme = "quasistatic"` (docs/physics.md §5.8) against the independent scipy
    reference on the same model: first failure and elastic limit within one 15 N level (the core's levels carry the load of every 500th step, 14.97 N, 29.97 N, ...; the
    reference's are multiples of 15 N after its exact first failure), and the static deflection
    before any failure to round-off."""
    ref = QuasiStatic(build(method), s0=8e-5).run(15.0, 3000.0)
    assert ref.ultimate_load is not None, "the reference must reach its through-crack"
    # the reference has no collapse test: a deep crack makes this small cantilever ~10x as
    # compliant before it runs through, which the default collapse_factor would call a collapse
    m = build(method, scheme="quasistatic", record_every=500, max_steps=100_000, stop_at="through_crack",
              collapse_factor=1000.0)
    assert m.scheme == "quasistatic" and m.solver == "equilibrium"
    m.advance(500)  # one level: 14.97 N, every bond intact
    static = QuasiStatic(build(method), s0=8e-5).elastic_displacement(m.load)
    assert m.loaded_displacement == pytest.approx(static, rel=1e-6)
    m.advance(100_000, stop_at="through_crack")
    ev = m.events()
    got = {k: (None if ev[k] is None else ev[k][1]) for k in ("first_failure", "elastic_limit")}
    want = {"first_failure": ref.first_failure_load, "elastic_limit": ref.elastic_limit_load}
    for k in got:
        assert got[k] is not None and abs(got[k] - want[k]) <= 15.0 + 1e-6, (k, got, want)
    # The end of the path: the two through-crack tests differ (the core's flood fill joins free
    # surfaces within two horizons and reads a lost load path as the through-crack, docs/physics.md
    # §5.8; the reference needs cracked particles from the top to the bottom face and keeps
    # loading a structure held by its weak springs), so on this coarse deck (5 mm particles) the
    # core may stop earlier, never later, and not before its own elastic limit. Case I at full
    # resolution agrees exactly (docs/validation.md §7).
    end = ev["through_crack"] or ev["collapse"]
    assert end is not None, ev
    assert got["elastic_limit"] <= end[1] <= ref.ultimate_load + 15.0 + 1e-6, (ev, ref.ultimate_load)
    if method == "nsm":
        lin, _ = m.substructure_residuals()
        assert lin <= 1e-8
