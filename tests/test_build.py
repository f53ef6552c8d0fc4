"""Deck -> core model (build.py): named sets become node ids; core messages name the mesh file's tags."""

from __future__ import annotations

from pathlib import Path

import pytest

from meshfiles import NODE_TAG0, TIP, msh41
from pdnsm_rs.build import build_model, model_config
from pdnsm_rs.deck import parse_deck
from pdnsm_rs.errors import UnsupportedError

DECK = """
[material]
youngs_modulus = 22e9
poissons_ratio = 0.3333333333
density = 2400.0
thickness = 0.2
[mesh]
file = "cantilever.msh"
[[support]]
group = "fixed"
fix = ["x", "y"]
[[load]]
group = "tip"
direction = [0.0, -1.0]
increment = 0.5
[peridynamics]
spacing = 0.01
critical_stretch = 8e-5
[[substructure]]
box = [{x0}, 0.0, 1.0, 0.2]
[analysis]
method = "nsm"
"""


def test_groups_become_the_nodes_of_the_file(tmp_path: Path):
    msh41(tmp_path / "cantilever.msh")
    deck = parse_deck(DECK.format(x0=0.5), source="d.toml", base_dir=tmp_path)
    nodes, _, cfg = model_config(deck)
    assert sorted(tuple(nodes[n]) for n, _ in cfg["supports"]) == [(0.0, y) for y in (0.0, 0.0, 0.1, 0.1, 0.2, 0.2)]
    assert [tuple(nodes[n]) for n in cfg["loads"][0]["nodes"]] == [(1.0, 0.1)]


def test_core_message_names_the_files_node_tag(tmp_path: Path):
    # the tip node lies in the predefined substructure of pdfem, and a plate loads it: the core
    # refuses it (no master DOF there) by its 0-based master id, the message reaching the user
    # names the node by its Gmsh tag
    msh41(tmp_path / "cantilever.msh")
    text = DECK.format(x0=0.75).replace("increment = 0.5", "increment = 0.5\nplate = true")
    deck = parse_deck(text.replace('method = "nsm"', 'method = "pdfem"'), source="d.toml", base_dir=tmp_path)
    k = int(deck.select_nodes(deck.load[0])[0])
    assert k != NODE_TAG0 + TIP
    with pytest.raises(UnsupportedError) as info:
        build_model(deck)
    msg = str(info.value)
    assert msg.startswith("d.toml: ") and f"Gmsh node {NODE_TAG0 + TIP} at [1.0, 0.1] lies inside a PD" in msg, msg


@pytest.mark.parametrize(
    "law, keys, refused",
    [
        ("bilinear", {"critical_stretch": 1e-4, "fracture_energy": 100.0, "tensile_strength": 3e6},
         "peridynamics.critical_stretch"),
        ("trilinear", {"critical_stretch": 1e-4, "fracture_energy": 100.0, "tensile_strength": 3e6},
         "peridynamics.critical_stretch"),
        ("bilinear", {"fracture_energy": 100.0}, "peridynamics.tensile_strength"),
        ("trilinear", {"tensile_strength": 3e6}, "peridynamics.fracture_energy"),
        ("brittle", {"critical_stretch": 1e-4, "tensile_strength": 3e6}, "peridynamics.tensile_strength"),
        ("brittle", {"critical_stretch": 1e-4, "fracture_energy": 100.0}, "peridynamics.fracture_energy"),
        ("brittle", {}, "peridynamics.critical_stretch"),
    ],
)
def test_the_binding_refuses_the_failure_keys_the_deck_refuses(tmp_path: Path, law, keys, refused):
    """A bond law's failure keys have one rule (the core's BondLaw, docs/decisions.md "The second
    step of the house"): the deck refuses them, and ``_core.Model`` given the same keys directly
    cannot build the law either; it refuses with the deck's words for the same key (a softening
    law never has a critical stretch)."""
    from pdnsm_rs import _core
    from pdnsm_rs.errors import DeckError

    msh41(tmp_path / "cantilever.msh")
    fail = "".join(f"{k} = {v}\n" for k, v in keys.items())
    text = DECK.format(x0=0.5).replace("critical_stretch = 8e-5\n", f'bond_law = "{law}"\n{fail}')
    with pytest.raises(DeckError) as deck_err:
        parse_deck(text, source="d.toml", base_dir=tmp_path)
    why = next(m for k, m in _core.bond_law_refusals(
        law, *(k in keys for k in ("critical_stretch", "fracture_energy", "tensile_strength")), False, "nsm"
    ) if k == refused)
    assert f"{refused}: {why}" in str(deck_err.value), str(deck_err.value)
    # the same deck, built directly: a good deck's configuration with these keys instead
    nodes, elements, cfg = model_config(parse_deck(DECK.format(x0=0.5), source="d.toml", base_dir=tmp_path))
    pd = {**cfg["pd"], "critical_stretch": None, "bond_law": law, **keys}
    with pytest.raises(DeckError) as core_err:
        _core.Model(nodes, elements, {**cfg, "pd": pd})
    assert f"{refused}: {why}" in str(core_err.value), str(core_err.value)
