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


@pytest.mark.parametrize("load", [None, EDGE], ids=["tip node", "tip edge, oblique"])
@pytest.mark.parametrize("method", ["nsm", "fullpd"])
def test_static_deflection_equals_the_settled_explicit_run(method: str, load):
    static = QuasiStatic(build(method, load=load), s0=8e-5).elastic_displacement(1000.0)
    m = build(method, constant=True, load=load)
    prev = None
    for _ in range(200):  # settle: the tip deflection changes by < 1e-6 over 500 steps
        m.advance(500)
        u = m.loaded_displacement
        if prev is not None and abs(u - prev) < 1e-6 * abs(u):
            break
        prev = u
    else:
        pytest.fail(f"explicit {method} did not settle")
    assert static > 0
    assert abs(static - u) / u < 2e-3, (static, u)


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


def test_first_failure_is_where_the_most_stretched_bond_reaches_s0():
    q = QuasiStatic(build("nsm"), s0=8e-5)
    r = q.run(50.0, 1500.0)
    # Linear before the first failure: twice the load, twice the stretch.
    u1 = q._solve(q.alive.copy(), r.first_failure_load)
    s = q._stretch(q.T @ u1)
    assert np.max(s[q.alive & q.breakable]) == pytest.approx(8e-5, rel=1e-9)
    assert r.broken_bonds[0] >= 1
