"""Crack-detection policy (policy.py, docs/physics.md §5.4 step 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pdnsm_rs.deck import load_deck, parse_deck
from pdnsm_rs.policy import CrackPolicy, MasterState, MaxPrincipalStrain, MaxPrincipalStress, policy_from_deck

S0 = 8e-5


def state(step, strain, replaced=None, growth=(), s0=S0):
    strain = np.asarray(strain, float)
    rep = np.zeros(strain.size, bool) if replaced is None else np.asarray(replaced, bool)
    return MasterState(
        step=step,
        load=0.03 * step,
        element_strain=strain,
        replaced=rep,
        growth_candidates=np.asarray(growth, np.int64),
        critical_stretch=s0,
    )


def test_threshold_times_s0():
    p = MaxPrincipalStrain(threshold=0.4, every=1)
    strain = [0.39 * S0, 0.4 * S0, 0.41 * S0, 2 * S0, -5 * S0, np.nan]
    assert p.select(state(1, strain)) == [1, 2, 3]


def test_replaced_elements_are_never_returned():
    p = MaxPrincipalStrain(threshold=0.5, every=1)
    assert p.select(state(1, [S0, S0, S0], replaced=[True, False, True])) == [1]


def test_checked_only_every_n_steps():
    p = MaxPrincipalStrain(threshold=0.4, every=100)
    hot = [S0, 0.0]
    assert p.select(state(50, hot)) == []  # before the first 100 steps
    assert p.select(state(120, hot)) == [0]  # chunks need not end on multiples of every
    assert p.select(state(150, hot)) == []  # only 30 steps since the last check
    assert p.select(state(220, hot)) == [0]


def test_growth_candidates():
    p = MaxPrincipalStrain(threshold=0.4, every=1000)
    s = state(10, [0.0, 0.0, 0.0, 0.0], replaced=[True, False, False, False], growth=[3, 0, 1, 3])
    assert p.select(s) == [1, 3]  # not due for strain, growth acted on; replaced 0 dropped
    off = MaxPrincipalStrain(threshold=0.4, every=1000, growth=False)
    assert off.select(s) == []


def test_protocol_and_bad_arguments():
    assert isinstance(MaxPrincipalStrain(), CrackPolicy)
    for kw in ({"threshold": 0.0}, {"threshold": float("nan")}, {"every": 0}, {"every": 1.5}):
        with pytest.raises(ValueError):
            MaxPrincipalStrain(**kw)
    p = MaxPrincipalStrain(every=1)
    with pytest.raises(ValueError):
        p.select(state(1, [0.0, 0.0], replaced=[False]))
    with pytest.raises(ValueError):
        p.select(state(1, [0.0], growth=[5]))


def test_calibration_note_of_physics():
    # docs/physics.md §5.4: the root Gauss point of the 76-element mesh sees 2.552e-5 per kN. At the paper's
    # elastic limit (1.545 kN) threshold 0.4 trips, threshold 1 does not.
    strain = [2.552e-5 * 1.545]
    assert MaxPrincipalStrain(0.4, 1).select(state(1, strain)) == [0]
    assert MaxPrincipalStrain(1.0, 1).select(state(1, strain)) == []


def test_policy_from_deck(examples_dir: Path):
    deck = load_deck(examples_dir / "case1.toml")
    assert policy_from_deck(deck) is None  # detection off in the examples
    text = (
        (examples_dir / "case1.toml")
        .read_text()
        .replace("enabled = false", "enabled = true\nthreshold = 0.3\nevery = 7\ngrowth = false")
    )
    p = policy_from_deck(parse_deck(text))
    assert isinstance(p, MaxPrincipalStrain)
    assert (p.threshold, p.every, p.growth) == (0.3, 7, False)
    assert policy_from_deck(parse_deck(text).with_method("fe")) is None


FT = 3.5e6


def stress_state(step, stress, replaced=None, growth=()):
    st = state(step, np.zeros(len(stress)), replaced, growth)
    st.element_stress = np.asarray(stress, float)
    return st


def test_stress_criterion_trips_at_fraction_of_strength():
    p = MaxPrincipalStress(FT, fraction=0.8, every=1)
    assert p.needs_stress and not MaxPrincipalStrain().needs_stress
    stress = [0.79 * FT, 0.8 * FT, 0.81 * FT, 2 * FT, -5 * FT, np.nan]
    assert p.select(stress_state(1, stress)) == [1, 2, 3]
    # the strain measure plays no part: a hot strain with a cold stress does not trip
    st = stress_state(1, [0.0])
    st.element_strain = np.asarray([10 * S0])
    assert MaxPrincipalStress(FT, 0.8, 1).select(st) == []
    # replaced elements, the every rule and growth are the strain criterion's (one owner)
    p = MaxPrincipalStress(FT, 0.8, every=100)
    s = stress_state(50, [FT, FT, 0.0], replaced=[False, True, False], growth=[2])
    assert p.select(s) == [2]  # not due: only the growth candidate
    s.step = 120
    assert p.select(s) == [0, 2]


def test_stress_criterion_bad_arguments_and_missing_stress():
    for args in ((0.0, 0.8), (FT, 0.0), (FT, float("nan")), (float("inf"), 0.8), (True, 0.8)):
        with pytest.raises(ValueError):
            MaxPrincipalStress(*args, every=1)
    with pytest.raises(ValueError, match="element_stress"):
        MaxPrincipalStress(FT, 0.8, 1).select(state(1, [0.0]))  # no stress read
    with pytest.raises(ValueError, match="entries"):
        MaxPrincipalStress(FT, 0.8, 1).select(stress_state(1, [0.0, 0.0], replaced=[False]))


def test_policy_from_deck_chooses_the_criterion_by_bond_law(examples_dir: Path):
    on = "\n[crack_detection]\nenabled = true\n"
    text = (examples_dir / "mixed_mode_beam.toml").read_text() + on

    def more(t: str, keys: str) -> str:
        """Deck ``t`` with ``keys`` added to its [crack_detection] section."""
        assert t.endswith(on)
        return t + keys + "\n"

    brittle = parse_deck(text)
    assert brittle.crack_criterion == "max_principal_strain"
    assert isinstance(policy_from_deck(brittle), MaxPrincipalStrain)
    concrete = text.replace("# bond_law =", "bond_law =").replace("# tensile_strength", "tensile_strength")
    deck = parse_deck(concrete)
    assert deck.crack_criterion == "max_principal_stress"
    p = policy_from_deck(deck)
    assert isinstance(p, MaxPrincipalStress)
    assert (p.strength, p.fraction, p.every) == (3.5e6, 0.9, 1)
    stated = parse_deck(more(concrete, 'criterion = "max_principal_strain"'))
    assert isinstance(policy_from_deck(stated), MaxPrincipalStrain)
    # brittle bonds under the stress criterion: f_t = E s0
    b = parse_deck(more(text, 'criterion = "max_principal_stress"\nstrength_fraction = 0.5'))
    pb = policy_from_deck(b)
    assert isinstance(pb, MaxPrincipalStress) and pb.fraction == 0.5
    assert pb.strength == pytest.approx(b.material.youngs_modulus * b.critical_stretch(), rel=1e-15)
    # a key of the other criterion draws a warning naming it
    assert not [w for w in deck.warnings() if "crack_detection" in w]
    w = parse_deck(more(concrete, "threshold = 0.3")).warnings()
    assert [x for x in w if "crack_detection.threshold" in x and "max_principal_stress" in x]
    w = parse_deck(more(text, "strength_fraction = 0.9")).warnings()
    assert [x for x in w if "crack_detection.strength_fraction" in x and "max_principal_strain" in x]


def test_buffer_rings_add_node_neighbours_but_never_replaced_elements():
    from pdnsm_rs.mesh import grid_mesh
    from pdnsm_rs.policy import MasterState, MaxPrincipalStrain

    nodes, elements = grid_mesh([0.0, 1.0, 2.0, 3.0, 4.0], [0.0, 1.0, 2.0, 3.0])  # 4 x 3 elements
    strain = np.zeros(len(elements))
    strain[5] = 1.0  # the element (i=1, j=1), interior
    replaced = np.zeros(len(elements), dtype=bool)
    replaced[0] = True
    p = MaxPrincipalStrain(threshold=0.5, every=1, growth=False, buffer=1)
    got = p.select(
        MasterState(step=1, load=0.0, element_strain=strain, replaced=replaced, critical_stretch=1.0,
                    element_nodes=elements)
    )
    # Its 8 node-neighbours (i in 0..2, j in 0..2) minus the replaced element 0.
    expected = sorted({j * 4 + i for i in range(3) for j in range(3)} - {0})
    assert got == expected
    p0 = MaxPrincipalStrain(threshold=0.5, every=1, growth=False, buffer=0)
    assert p0.select(MasterState(step=1, load=0.0, element_strain=strain, replaced=replaced,
                                 critical_stretch=1.0, element_nodes=elements)) == [5]


def test_along_support_brings_the_whole_supported_face():
    """A tripped element with an edge on the clamp brings every element along that clamp (and only
    those); an element off the support, or the rule switched off, brings nothing."""
    from pdnsm_rs.mesh import grid_mesh

    xs, ys = [0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 2.0, 3.0, 4.0]
    nodes, elements = grid_mesh(xs, ys)  # 3 columns x 4 rows, element id = j * 3 + i
    supported = np.isclose(nodes[:, 0], 0.0)  # clamped left edge
    # A single clamped corner node at the bottom right must not chain the bottom row in.
    supported |= np.isclose(nodes[:, 0], 3.0) & np.isclose(nodes[:, 1], 0.0)
    n_el = len(elements)

    def pick(tripped_el, along, replaced=()):
        strain = np.zeros(n_el)
        strain[tripped_el] = 1.0
        rep = np.zeros(n_el, dtype=bool)
        rep[list(replaced)] = True
        p = MaxPrincipalStrain(threshold=0.5, every=1, growth=False, along_support=along)
        return p.select(MasterState(step=1, load=0.0, element_strain=strain, replaced=rep, critical_stretch=1.0,
                                    element_nodes=elements, supported_nodes=supported))

    left_column = [j * 3 for j in range(4)]
    top_left = 3 * 3
    assert pick(top_left, True) == left_column
    assert pick(top_left, False) == [top_left]
    assert pick(3 * 3 + 1, True) == [3 * 3 + 1]  # the top row's middle element: not on the support
    assert pick(2, True) == [2]  # bottom right: touches the clamped corner node, but no clamped edge
    assert pick(top_left, True, replaced=[0]) == [3, 6, 9]  # never a replaced element
