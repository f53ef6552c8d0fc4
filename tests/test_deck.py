"""Decks (docs/design.md §4.2, docs/deck.md): the malformed corpus, the refusals, defaults, fuzzing."""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pdnsm_rs.deck import Deck, load_deck, parse_deck
from pdnsm_rs.errors import DeckError

DECKS = Path(__file__).resolve().parent / "decks"
BAD = sorted((DECKS / "bad").glob("*.toml"))
GOOD_TEXT = (DECKS / "good" / "small.toml").read_text()


def expected_key(path: Path) -> str:
    m = re.search(r"^# expect: (.+)$", path.read_text(), re.M)
    assert m, f"{path.name} has no '# expect:' line"
    return m.group(1).strip()


def errors_of(text: str, source: str = "t.toml", base_dir=None) -> str:
    with pytest.raises(DeckError) as info:
        parse_deck(text, source=source, base_dir=base_dir)
    return str(info.value)


def test_corpus_is_large_enough():
    assert len(BAD) >= 30


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_deck_names_key_and_file(path: Path):
    with pytest.raises(DeckError) as info:
        load_deck(path)
    msg = str(info.value)
    key = expected_key(path)
    assert key in msg, msg
    # every line names the file first
    for line in msg.splitlines():
        assert line.startswith(str(path) + ": "), line


@pytest.mark.parametrize("name", ["case1", "case2", "case3", "case1_adaptive"])
def test_examples_validate(examples_dir: Path, name: str):
    deck = load_deck(examples_dir / f"{name}.toml")
    assert deck.method == "nsm"
    assert deck.source.endswith(f"{name}.toml")
    assert deck.base_dir == examples_dir
    assert deck.analysis.record_every == 500
    assert deck.analysis.stop_at == "through_crack"
    assert deck.load[0].increment == 0.03
    assert deck.critical_stretch() == 8e-5
    assert deck.output.vtk and deck.output.plots
    if name == "case1_adaptive":  # no region up front: the master's strain criterion creates it
        assert deck.crack_detection.enabled and deck.crack_detection.along_support
        assert not deck.substructure


def test_good_decks_validate(decks_dir: Path):
    for p in sorted((decks_dir / "good").glob("*.toml")):
        assert isinstance(load_deck(p), Deck)


def test_all_errors_reported_at_once():
    text = (
        GOOD_TEXT.replace("poissons_ratio = 0.3333333333", "poissons_ratio = 0.25")
        .replace("horizon = 0.006", "horizon = 0.001")
        .replace("thickness = 0.2", "thickness = -1.0")
        .replace("max_steps = 1000", "max_steps = 1000\nbogus = 3")
        .replace("box = [0.3, 0.1, 0.3, 0.1]", "box = [0.7, 0.1, 0.7, 0.1]")
    )
    msg = errors_of(text)
    lines = msg.splitlines()
    for key in (
        "material.poissons_ratio",
        "peridynamics.horizon",
        "material.thickness",
        "analysis.bogus",
        "load[0].box",
    ):
        assert sum(key in line for line in lines) == 1, (key, msg)
    assert len(lines) == 5


def test_cross_checks_survive_type_errors_elsewhere():
    # a type error in [analysis] must not hide the horizon refusal in [peridynamics]
    text = GOOD_TEXT.replace("max_steps = 1000", 'max_steps = "many"').replace(
        "horizon = 0.006", "horizon = 0.001"
    )
    msg = errors_of(text)
    assert "analysis.max_steps" in msg and "peridynamics.horizon" in msg


def test_syntax_error_has_line_and_column():
    msg = errors_of('title = "x"\n[material\n', source="s.toml")
    assert msg.startswith("s.toml: ") and "line 2" in msg and "column" in msg


def test_poissons_ratio_tolerance_and_fe():
    ok = GOOD_TEXT.replace("poissons_ratio = 0.3333333333", "poissons_ratio = 0.33333334")
    parse_deck(ok)  # |nu - 1/3| = 7e-9 relative: accepted
    bad = GOOD_TEXT.replace("poissons_ratio = 0.3333333333", "poissons_ratio = 0.3334")
    assert "material.poissons_ratio" in errors_of(bad)
    fe = bad.replace('method = "nsm"', 'method = "fe"')
    assert parse_deck(fe).material.poissons_ratio == 0.3334


def test_method_override_before_validation(decks_dir: Path):
    bad = decks_dir / "bad" / "refuse_poisson.toml"
    assert load_deck(bad, method="fe").method == "fe"  # nu = 0.3 is fine for the FE reference
    with pytest.raises(DeckError, match="material.poissons_ratio"):
        load_deck(bad, method="pdfem")


def test_fe_needs_no_peridynamics():
    text = re.sub(r"\[peridynamics\]\n(.*\n){6}", "", GOOD_TEXT).replace('"nsm"', '"fe"')
    deck = parse_deck(text)
    assert deck.peridynamics is None and deck.critical_stretch() is None


def test_defaults_match_design():
    minimal = """
[material]
youngs_modulus = 22e9
thickness = 0.2
[mesh]
x = [0.0, 1.0]
y = [0.0, 0.2]
[[support]]
box = [0.0, 0.0, 0.0, 0.2]
fix = ["x", "y"]
[[load]]
box = [1.0, 0.2, 1.0, 0.2]
direction = [0.0, -2.0]
value = 1000.0
[peridynamics]
spacing = 0.002
critical_stretch = 8e-5
[crack_detection]
enabled = true
"""
    d = parse_deck(minimal, source="/some/where/mini.toml")
    assert d.material.poissons_ratio == pytest.approx(1 / 3) and d.material.density == 2400.0
    pd = d.peridynamics
    assert pd.delta == pytest.approx(0.006) and pd.kernel == "huang"
    assert (pd.surface_correction, pd.volume_correction, pd.surface_reference) == (
        "energy",
        "mo14",
        "bulk",
    )
    assert (pd.bond_factor, pd.notch, pd.boundary_bonds_breakable) == ("mo14", "cut", True)
    assert (pd.adr_iterations, pd.adr_tolerance, pd.adr_max_iterations, pd.adr_mass_factor) == (
        1,
        None,
        1000,
        5.0,
    )
    cd = d.crack_detection
    assert (cd.criterion, cd.threshold, cd.strength_fraction, cd.every, cd.growth) == (None, 0.4, 0.9, 100, True)
    assert d.crack_criterion == "max_principal_strain"  # brittle bonds
    a = d.analysis
    assert (a.method, a.time_step, a.damping, a.threads) == ("nsm", None, None, None)
    assert (a.record_every, a.collapse_factor, a.crack_damage, a.stop_at) == (500, 10.0, 0.35, "collapse")
    o = d.output
    assert (o.directory, o.vtk, o.plots, o.checkpoint_every, o.snapshot_loads) == (None, True, True, 0, [])
    assert d.output_dir() == Path("results/mini")
    assert d.load[0].unit_direction == (0.0, -1.0)
    assert d.title == "" and d.substructure == [] and d.precrack == []


@pytest.mark.parametrize(
    "kernel,s0",
    [("huang", 1.20e-3), ("constant", 1.03e-3), ("conical", 1.15e-3)],  # docs/physics.md §1.4, G = 100 N/m
)
def test_critical_stretch_from_fracture_energy(kernel: str, s0: float):
    text = GOOD_TEXT.replace("critical_stretch = 8e-5", "fracture_energy = 100.0").replace(
        'kernel = "huang"', f'kernel = "{kernel}"'
    )
    assert parse_deck(text).critical_stretch() == pytest.approx(s0, rel=5e-3)


def test_paper_s0_implies_paper_fracture_energy():
    # docs/physics.md §1.4: s0 = 8e-5 with the Huang kernel implies G0 = 0.441 N/m
    text = GOOD_TEXT.replace("critical_stretch = 8e-5", "fracture_energy = 0.441")
    assert parse_deck(text).critical_stretch() == pytest.approx(8e-5, rel=2e-3)


def test_box_tolerance_is_relative_to_domain():
    # domain size 0.3 m -> tolerance 3e-10 m
    near = GOOD_TEXT.replace("box = [0.3, 0.1, 0.3, 0.1]", "box = [0.3000000002, 0.1, 0.31, 0.1]")
    parse_deck(near)
    far = GOOD_TEXT.replace("box = [0.3, 0.1, 0.3, 0.1]", "box = [0.300000001, 0.1, 0.31, 0.1]")
    assert "load[0].box" in errors_of(far)


def test_with_method_revalidates(examples_dir: Path):
    deck = load_deck(examples_dir / "case2.toml")
    fe = deck.with_method("fe")
    assert fe.method == "fe" and deck.method == "nsm"
    assert fe.source == deck.source
    assert deck.with_method("pdfem").method == "pdfem"
    with pytest.raises(DeckError, match="analysis.method"):
        deck.with_method("xfem")
    adaptive = parse_deck(GOOD_TEXT.replace("enabled = false", "enabled = true"), source="a.toml")
    with pytest.raises(DeckError, match="crack_detection.enabled"):
        adaptive.with_method("pdfem")


def test_mesh_file_relative_to_deck(decks_dir: Path, tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the deck's folder, not the current directory, anchors the path
    deck = load_deck(decks_dir / "good" / "mesh_file.toml")
    assert deck.mesh.file == "../meshes/beam_quads.inp"
    text = (decks_dir / "good" / "mesh_file.toml").read_text()
    assert "mesh.file" in errors_of(text)  # base_dir None -> current directory: not found
    parse_deck(text, base_dir=decks_dir / "good")


def test_unreadable_deck_file(tmp_path: Path):
    with pytest.raises(DeckError, match="cannot read"):
        load_deck(tmp_path / "nope.toml")


def test_deck_is_plain_data():
    d = parse_deck(GOOD_TEXT)
    dumped = d.model_dump(by_alias=True)
    assert dumped["precrack"][0]["from"] == [0.011, 0.2]
    assert "source" not in dumped


# --------------------------------------------------------------------------------------------------
# Fuzzing: whatever the input, only DeckError comes out.


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(d: dict) -> str:
    lines = []
    for k, v in d.items():
        lines.append(f"{json.dumps(k)} = {toml_value(v)}")
    return "\n".join(lines) + "\n"


KEYS = sorted(
    {
        "title",
        "material",
        "mesh",
        "support",
        "load",
        "peridynamics",
        "substructure",
        "precrack",
        "crack_detection",
        "analysis",
        "output",
        "youngs_modulus",
        "poissons_ratio",
        "thickness",
        "x",
        "y",
        "file",
        "box",
        "fix",
        "direction",
        "increment",
        "value",
        "spacing",
        "horizon",
        "kernel",
        "critical_stretch",
        "fracture_energy",
        "method",
        "max_steps",
        "from",
        "to",
        "width",
        "enabled",
        "threshold",
        "every",
        "directory",
        "zzz",
    }
)
scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.sampled_from(["x", "y", "huang", "nsm", "fe", "pdfem", "fullpd", "cut", "energy"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.sampled_from(KEYS), inner, max_size=5)
    ),
    max_leaves=20,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(KEYS), values, max_size=8))
def test_random_decks_only_raise_deck_error(d):
    try:
        parse_deck(to_toml(d))
    except DeckError:
        pass


GOOD = tomllib.loads(GOOD_TEXT)


def paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from paths(v, prefix + (k,))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for i, item in enumerate(v):
                yield from paths(item, prefix + (k, i))


PATHS = list(paths(GOOD))


def mutate(d, path, value, delete):
    import copy

    d = copy.deepcopy(d)
    cur = d
    for p in path[:-1]:
        cur = cur[p]
    if delete:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return d


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(PATHS), values, st.booleans()), min_size=1, max_size=4))
def test_mutated_good_deck_only_raises_deck_error(mutations):
    d = GOOD
    for path, value, delete in mutations:
        try:
            d = mutate(d, path, value, delete)
        except (KeyError, IndexError, TypeError):
            continue
    try:
        deck = parse_deck(to_toml(d))  # tables as inline tables
    except DeckError as exc:
        assert str(exc).strip()
    else:
        deck.summary()  # a deck that validates can be described


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_random_text_only_raises_deck_error(text):
    try:
        parse_deck(GOOD_TEXT[: len(GOOD_TEXT) // 2] + text)
    except DeckError:
        pass


# ---- named sets of a mesh file: `group` instead of `box` on [[support]] and [[load]]

GROUP_DECK = """
title = "cantilever from a mesh file"
[material]
youngs_modulus = 22e9
poissons_ratio = 0.3333333333
density = 2400.0
thickness = 0.2
[mesh]
file = "{file}"
[[support]]
{support}
fix = ["x", "y"]
[[load]]
{load}
direction = [0.0, -1.0]
increment = 0.5
[analysis]
method = "fe"
max_steps = 300
record_every = 50
stop_at = "max_steps"
[output]
vtk = false
plots = false
"""
BOX_SUPPORT, BOX_LOAD = "box = [0.0, 0.0, 0.0, 0.2]", "box = [1.0, 0.1, 1.0, 0.1]"


def group_deck(tmp_path: Path, kind: str = "msh41", support: str = 'group = "fixed"', load: str = 'group = "tip"'):
    from meshfiles import inp, msh22, msh41

    name = "cantilever.inp" if kind == "inp" else "cantilever.msh"
    {"msh41": msh41, "msh22": msh22, "inp": inp}[kind](tmp_path / name)
    return GROUP_DECK.format(file=name, support=support, load=load)


@pytest.mark.parametrize("kind,names", [("msh41", ("fixed", "tip")), ("msh22", ("fixed", "tip")), ("inp", ("FIXED", "TIP"))])
def test_group_selects_the_nodes_of_the_box(tmp_path: Path, kind: str, names):
    text = group_deck(tmp_path, kind, f'group = "{names[0]}"', f'group = "{names[1]}"')
    deck = parse_deck(text, base_dir=tmp_path)
    boxed = parse_deck(group_deck(tmp_path, kind, BOX_SUPPORT, BOX_LOAD), base_dir=tmp_path)
    for a, b in ((deck.support[0], boxed.support[0]), (deck.load[0], boxed.load[0])):
        assert deck.select_nodes(a).tolist() == boxed.select_nodes(b).tolist()
    assert deck.select_nodes(deck.support[0]).size == 3 and deck.select_nodes(deck.load[0]).size == 1
    assert deck.select_nodes({"group": names[1]}).tolist() == deck.select_nodes(deck.load[0]).tolist()
    assert deck.mesh_file is not None and boxed.summary() == deck.summary()


def test_group_refusals(tmp_path: Path):
    base = dict(base_dir=tmp_path)
    e = errors_of(group_deck(tmp_path, load='group = "tap"'), **base)
    assert 't.toml: load[0].group: "tap" is not a named set of' in e
    assert 'the file has: "body", "fixed", "tip", "top"' in e
    e = errors_of(group_deck(tmp_path, load=f'group = "tip"\n{BOX_LOAD}'), **base)
    assert "load[0].group: give exactly one of box or group, not both" in e
    e = errors_of(group_deck(tmp_path, support=""), **base)
    assert "support[0].box: required: box, or group" in e
    e = errors_of(group_deck(tmp_path, load='group = ""'), **base)
    assert "load[0].group:" in e
    # a grid mesh has no named sets
    grid = GOOD_TEXT.replace('box = [0.3, 0.1, 0.3, 0.1]', 'group = "tip"')
    assert "load[0].group: \"tip\" needs a mesh file ([mesh] file)" in errors_of(grid)
    # a set whose nodes belong to no quad selects nothing
    f = tmp_path / "cantilever.inp"
    text = group_deck(tmp_path, "inp", 'group = "FIXED"', 'group = "LOOSE"')
    f.write_text(f.read_text().replace("*NODE\n", "*NODE\n999, 5.0, 5.0, 0.0\n") + "*NSET, NSET=LOOSE\n999\n")
    assert 'load[0].group: "LOOSE" (of ' in errors_of(text, **base)
    assert "selects no node of a quad" in errors_of(text, **base)


BILINEAR = """
[material]
youngs_modulus = 30e9
poissons_ratio = 0.3333333333333333
thickness = 0.05
[mesh]
x = [0.0, 0.05, 0.1]
y = [0.0, 0.05]
[[support]]
box = [0.0, 0.0, 0.0, 0.05]
fix = ["x", "y"]
[[load]]
box = [0.1, 0.0, 0.1, 0.05]
direction = [1.0, 0.0]
increment = 1.0
[peridynamics]
spacing = 0.005
solver = "adr"
{pd}
[[substructure]]
box = [0.0, 0.0, 0.05, 0.05]
[analysis]
method = "nsm"
max_steps = 10
"""


def test_bilinear_bond_law_keys():
    """bond_law = "bilinear" takes tensile_strength and fracture_energy (docs/deck.md); s0 = f_t/E
    and s1 from G_F as the core computes them (docs/physics.md §1.7)."""
    d = parse_deck(BILINEAR.format(pd='bond_law = "bilinear"\ntensile_strength = 3e6\nfracture_energy = 100.0'))
    s0, s1 = d.softening_stretches()
    assert d.critical_stretch() == s0 == pytest.approx(1e-4, rel=1e-15)
    # s1 = s_c(G_F)^2 / s0 with the brittle s_c of the same G_F (§1.4)
    sc = parse_deck(BILINEAR.format(pd="fracture_energy = 100.0")).critical_stretch()
    assert s1 == pytest.approx(sc * sc / s0, rel=1e-12)
    for pd, key, words in [
        ('bond_law = "bilinear"\ncritical_stretch = 1e-4\nfracture_energy = 100.0\ntensile_strength = 3e6',
         "peridynamics.critical_stretch", "not with"),
        ('bond_law = "bilinear"\nfracture_energy = 100.0', "peridynamics.tensile_strength", "needs both"),
        ("critical_stretch = 1e-4\ntensile_strength = 3e6", "peridynamics.tensile_strength", "only for"),
        ('bond_law = "bilinear"\ntensile_strength = 3e7\nfracture_energy = 1.0', "peridynamics.fracture_energy",
         "too small"),
    ]:
        err = errors_of(BILINEAR.format(pd=pd))
        assert key in err and words in err, err
    # the equilibrium solver iterates softening bonds (docs/decisions.md "Softening bonds"), and so
    # does full PD's quasi-static region
    soft = 'bond_law = "bilinear"\ntensile_strength = 3e6\nfracture_energy = 100.0'
    parse_deck(BILINEAR.format(pd=soft + '\nsolver = "equilibrium"').replace('solver = "adr"\n', ""))
    parse_deck(BILINEAR.format(pd=soft).replace('method = "nsm"', 'method = "fullpd"\nscheme = "quasistatic"'))


def test_trilinear_law_and_material_strength_keys():
    """bond_law = "trilinear" spreads the bilinear law's work over Petersson's two branches (the
    same s0, s1 at 1.8 of the bilinear span); tensile_strength_of = "material" lowers s0 by the
    core's kappa for the deck's lattice (docs/physics.md §1.7, docs/deck.md). The bilinear law of
    the same keys is the independent number; kappa's own check is the Rust bar test (a bar of
    these bonds pulled at equilibrium peaks at f_t)."""
    ft_g = "tensile_strength = 3e6\nfracture_energy = 100.0"
    s0b, s1b = parse_deck(BILINEAR.format(pd=f'bond_law = "bilinear"\n{ft_g}')).softening_stretches()
    s0t, s1t = parse_deck(BILINEAR.format(pd=f'bond_law = "trilinear"\n{ft_g}')).softening_stretches()
    assert s0t == s0b
    assert s1t == pytest.approx(s0b + 1.8 * (s1b - s0b), rel=1e-12)
    for law in ("bilinear", "trilinear"):
        bond = parse_deck(BILINEAR.format(pd=f'bond_law = "{law}"\n{ft_g}')).softening_stretches()
        mat = parse_deck(
            BILINEAR.format(pd=f'bond_law = "{law}"\n{ft_g}\ntensile_strength_of = "material"')
        )
        s0m, s1m = mat.softening_stretches()
        assert mat.critical_stretch() == s0m
        kappa = bond[0] / s0m
        # the PD material of bond-strength bonds is 1.3-1.4 f_t strong (docs/physics.md §1.7)
        assert 1.25 < kappa < 1.45, (law, kappa)
        # G_F is kept: the work s0 s1 of the bilinear law (and so the trilinear span) is the same
        assert s0m * (s0m + (s1m - s0m) / (1.8 if law == "trilinear" else 1.0)) == pytest.approx(
            bond[0] * bond[1] if law == "bilinear" else bond[0] * (bond[0] + (bond[1] - bond[0]) / 1.8),
            rel=1e-12,
        )
    for pd, key, words in [
        ('tensile_strength_of = "material"\ncritical_stretch = 1e-4', "peridynamics.tensile_strength_of",
         "only for"),
        (f'bond_law = "trilinear"\n{ft_g}\ntensile_strength_of = "lab"', "peridynamics.tensile_strength_of",
         "material"),
        ('bond_law = "trilinear"\nfracture_energy = 100.0', "peridynamics.tensile_strength", "needs both"),
        ('bond_law = "trilinear"\ntensile_strength = 3e7\nfracture_energy = 1.0', "peridynamics.fracture_energy",
         "too small"),
    ]:
        err = errors_of(BILINEAR.format(pd=pd))
        assert key in err and words in err, err


def test_a_removed_key_is_refused_saying_so(tmp_path: Path, examples_dir: Path):
    """``analysis.delay`` was removed (issue 24): even its one accepted value, 0, is refused with
    a message that says the key is gone and why, not as an unknown key."""
    text = (examples_dir / "case1.toml").read_text().replace("[analysis]\n", "[analysis]\ndelay = 0\n", 1)
    deck = tmp_path / "delay.toml"
    deck.write_text(text)
    with pytest.raises(DeckError) as e:
        load_deck(deck)
    msg = str(e.value)
    assert "analysis.delay: removed:" in msg and "delete the key" in msg and "unknown key" not in msg


@pytest.mark.parametrize("extra,scheme,method,key,word", [
    ('solver = "adr"', "quasistatic", "nsm", "peridynamics.solver", "quasi-static scheme always"),
    ('solver = "equilibrium"', "explicit", "fullpd", "peridynamics.solver", "always runs ADR"),
    ("break_fraction = 0.1\nsolver = \"adr\"", "explicit", "nsm", "peridynamics.break_fraction", "ADR"),
])
def test_keys_that_a_rule_overrides_are_warnings(tmp_path: Path, examples_dir: Path, extra, scheme, method,
                                                  key, word):
    """A key that the method/scheme rules override (the core's ``effective_solver``) is named in a
    warning, not silently ignored."""
    text = (examples_dir / "case1.toml").read_text()
    text = text.replace("[peridynamics]", f"[peridynamics]\n{extra}", 1)
    text = text.replace('method = "nsm"', f'method = "{method}"\nscheme = "{scheme}"', 1)
    deck = tmp_path / "w.toml"
    deck.write_text(text)
    d = load_deck(deck)
    hits = [w for w in d.warnings() if f": {key}:" in w]
    assert len(hits) == 1 and word in hits[0], d.warnings()
    # the same deck without the key warns of nothing of it
    plain = tmp_path / "plain.toml"
    plain.write_text((examples_dir / "case1.toml").read_text().replace('method = "nsm"', f'method = "{method}"\nscheme = "{scheme}"', 1))
    assert not [w for w in load_deck(plain).warnings() if f": {key}:" in w]


def test_crack_checks_come_after_every_quasistatic_level_unless_the_deck_says(tmp_path: Path, examples_dir: Path):
    """``crack_detection.every`` left out: a check after every level of the quasi-static scheme
    (``record_every`` steps with fixed levels), the table's 100 steps in the explicit scheme; a
    stated value is kept (issue 25 §3)."""
    from pdnsm_rs.deck import load_deck

    text = (examples_dir / "mixed_mode_beam.toml").read_text() + "\n[crack_detection]\nenabled = true\n"
    fixed = text.replace("record_every = 1 ", "record_every = 4 ")
    assert fixed != text
    cases = [
        (text, 1),
        (fixed, 4),
        (text.replace('scheme = "quasistatic"', 'scheme = "explicit"'), 100),
        (text + "every = 7\n", 7),
    ]
    for k, (t, every) in enumerate(cases):
        p = tmp_path / f"d{k}.toml"
        p.write_text(t)
        assert load_deck(p).crack_check_every == every, k
