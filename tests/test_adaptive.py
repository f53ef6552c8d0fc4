"""Adaptive NSM (issue 4): a crack that reaches the collar of a one-element substructure makes it
absorb its neighbours, and the crack runs on across the old boundary without an artificial arrest."""

from __future__ import annotations

import numpy as np

import pdnsm_rs
from pdnsm_rs.deck import parse_deck
from test_run import deck_text

ONE_ELEMENT = "\n[[substructure]]\nbox = [0.0, 0.15, 0.1, 0.2]\n"
GROWTH_ONLY = "\n[crack_detection]\nenabled = true\nthreshold = 1.0\nevery = 50\ngrowth = true\n"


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
