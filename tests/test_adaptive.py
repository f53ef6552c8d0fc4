"""Adaptive NSM (issue 4): a crack that reaches the collar of a one-element substructure makes it
absorb its neighbours, and the crack runs on across the old boundary without an artificial arrest."""

from __future__ import annotations

import numpy as np
import pytest

import pdnsm_rs
from pdnsm_rs.deck import parse_deck
from test_run import deck_text

ONE_ELEMENT = "\n[[substructure]]\nbox = [0.0, 0.15, 0.1, 0.2]\n"
GROWTH_ONLY = "\n[crack_detection]\nenabled = true\nthreshold = 1.0\nevery = 50\ngrowth = true\n"


@pytest.mark.full
def test_substructure_grows_and_the_crack_crosses_the_old_boundary(tmp_path):
    text = deck_text(load="increment = 0.3", steps=8000, record=500, tail=ONE_ELEMENT + GROWTH_ONLY)
    deck = parse_deck(text)
    model = pdnsm_rs.build_model(deck)
    assert model.substructure_elements() == [[int(e) for e in np.flatnonzero(model.replaced())]]
    start = set(model.substructure_elements()[0])
    assert len(start) == 1
    start_nodes = model.pd_nodes
    start_free = model.pd_fields()[0].shape[0]
    assert start_free == 1250  # 50 x 25 particles in the 0.1 x 0.05 m element
    res = pdnsm_rs.run(deck, out=tmp_path / "grow", progress=False)
    final = np.load(tmp_path / "grow" / "final_state.npz")
    s = res.summary
    assert s["substructures"] == 1
    # The region grew beyond its first element ...
    assert s["pd_nodes"] > start_nodes
    x, d = final["pd_x"], final["pd_damage"]
    assert x.shape[0] >= start_free + 1250  # at least one more 0.1 x 0.05 element
    # ... and the crack that started at the clamped top corner continued below y = 0.15, the
    # original lower boundary of the substructure (cracked particles well inside the new region).
    cracked = d >= 0.35
    assert cracked[x[:, 1] > 0.15].any()
    assert cracked[x[:, 1] < 0.14].sum() >= 5, "crack arrested at the old substructure boundary"


@pytest.mark.full
def test_adaptive_case1_matches_the_region_given_up_front(tmp_path):
    """Issue 4, "Adaptive", at the paper's loading (0.03 N per step, full resolution) up to 1.86 kN:
    examples/case1_adaptive.toml against the same deck with the root column given up front (same
    crack detection and growth), and against examples/case1.toml (root column, no growth). The
    region is created before the first bond of the given column breaks; the elastic limits agree
    within 3 % with both, and the load at which the crack reaches y = 0.10 m within 3 % with the
    like-for-like run. No ultimate load is compared here: see benchmarks/adaptive_ultimate.py and
    docs/validation.md §5.1. Not marked slow (about 25 s): it is the issue's own claim."""
    import re
    import sys
    from pathlib import Path

    examples = Path(__file__).resolve().parent.parent / "examples"
    sys.path.insert(0, str(examples.parent / "benchmarks"))
    from adaptive_ultimate import crack_depths

    def deck(name: str, extra: str = ""):
        text = (examples / name).read_text()
        for key, value in (("max_steps", "62000"), ("record_every", "500"), ("vtk", "false"), ("plots", "false")):
            text = re.sub(rf"(?m)^{key}\s*=.*$", f"{key} = {value}", text)
        return parse_deck(text + extra, source=name, base_dir=examples)

    root_column = "\n[[substructure]]\nbox = [0.0, 0.0, 0.1, 0.2]\n"
    runs = {
        "adaptive": deck("case1_adaptive.toml"),
        "given, same growth": deck("case1_adaptive.toml", root_column),
        "given, no growth": deck("case1.toml"),
    }
    res = {k: pdnsm_rs.run(d, out=tmp_path / str(i), progress=False) for i, (k, d) in enumerate(runs.items())}
    s = {k: r.summary for k, r in res.items()}

    h = res["adaptive"].history
    created = h["load"][np.argmax(h["substructures"] > 0)]
    assert h["substructures"][0] == 0 and created > 0
    assert created < s["given, no growth"]["first_failure_load"]

    el = {k: v["elastic_limit_load"] for k, v in s.items()}
    assert all(v is not None for v in el.values()), el
    assert abs(el["adaptive"] / el["given, same growth"] - 1) < 0.03, el
    assert abs(el["adaptive"] / el["given, no growth"] - 1) < 0.03, el

    depth = {k: crack_depths(res[k].out, 0.35, runs[k].peridynamics.spacing)["0.10"] for k in ("adaptive", "given, same growth")}
    assert None not in depth.values(), depth
    assert abs(depth["adaptive"] / depth["given, same growth"] - 1) < 0.03, depth
