"""The master mesh (mesh.py): grid numbering, orientation, files through meshio, box selection."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import pytest

from pdnsm_rs.deck import load_deck
from pdnsm_rs.errors import DeckError, MeshError
from meshfiles import ELEMENT_TAG0, NODE_TAG0, TIP, X, Y, inp, msh22, msh41, quads
from pdnsm_rs.mesh import (
    box_tolerance,
    element_centroids,
    elements_crossed,
    elements_in_box,
    grid_mesh,
    mesh_from,
    nodes_in_box,
    read_mesh,
    read_mesh_file,
    select_nodes,
    tag_list,
)


def areas(nodes, elements):
    p = nodes[elements]
    q = np.roll(p, -1, axis=1)
    return 0.5 * np.sum(p[..., 0] * q[..., 1] - q[..., 0] * p[..., 1], axis=1)


def test_grid_numbering_and_orientation():
    x, y = [0.0, 1.0, 3.0], [0.0, 2.0, 5.0, 6.0]
    nodes, el = grid_mesh(x, y)
    assert nodes.dtype == np.float64 and el.dtype == np.int64
    assert nodes.shape == (12, 2) and el.shape == (6, 4)
    nx = 3
    for j, yy in enumerate(y):
        for i, xx in enumerate(x):
            assert tuple(nodes[j * nx + i]) == (xx, yy)
    # element (j, i) = j*(nx-1)+i, counter-clockwise from its lower-left node
    assert el[3].tolist() == [4, 5, 8, 7]  # j = 1, i = 1
    a = areas(nodes, el)
    assert np.all(a > 0)
    assert a.sum() == pytest.approx(3.0 * 6.0)
    assert a[3] == pytest.approx(2.0 * 3.0)


def test_grid_refuses_bad_lines():
    with pytest.raises(MeshError):
        grid_mesh([0.0, 0.0, 1.0], [0.0, 1.0])
    with pytest.raises(MeshError):
        grid_mesh([0.0], [0.0, 1.0])


@pytest.mark.parametrize("name", ["case1", "case2", "case3"])
def test_paper_mesh(examples_dir: Path, name: str):
    # docs/physics.md §8.1: 76 Q4 elements, 100 nodes, area L x H = 0.2 m^2, 4 elements in the PD region
    deck = load_deck(examples_dir / f"{name}.toml")
    nodes, el = deck.master_mesh()
    assert nodes.shape == (100, 2) and el.shape == (76, 4)
    assert areas(nodes, el).sum() == pytest.approx(0.2)
    tol = box_tolerance(nodes)
    sub = elements_in_box(nodes, el, deck.substructure[0].box, tol)
    assert sub.size == 4
    assert areas(nodes, el)[sub].sum() == pytest.approx(0.1 * 0.2)
    assert nodes_in_box(nodes, deck.support[0].box, tol).size == 5
    tip = nodes_in_box(nodes, deck.load[0].box, tol)
    assert tip.size == 1 and tuple(nodes[tip[0]]) == (1.0, 0.1)


def test_box_selection_inclusive_with_tolerance():
    nodes, el = grid_mesh([0.0, 0.5, 1.0], [0.0, 1.0])
    assert nodes_in_box(nodes, [0.5, 0.0, 0.5, 1.0]).tolist() == [1, 4]
    assert nodes_in_box(nodes, [0.5 + 1e-12, 0.0, 0.6, 1.0]).size == 0
    assert nodes_in_box(nodes, [0.5 + 1e-12, 0.0, 0.6, 1.0], tol=1e-9).tolist() == [1, 4]
    c = element_centroids(nodes, el)
    assert c.tolist() == [[0.25, 0.5], [0.75, 0.5]]
    assert elements_in_box(nodes, el, [0.0, 0.0, 0.5, 1.0]).tolist() == [0]
    assert elements_in_box(nodes, el, [0.3, 0.0, 0.7, 1.0]).size == 0


def test_read_inp_reorders_clockwise(decks_dir: Path):
    nodes, el = read_mesh_file(decks_dir / "meshes" / "beam_quads.inp")
    assert nodes.shape == (15, 2) and el.shape == (8, 4)
    assert np.all(areas(nodes, el) > 0)  # element 0 is clockwise in the file
    assert areas(nodes, el).sum() == pytest.approx(1.0 * 0.2)
    gnodes, gel = grid_mesh([0, 0.25, 0.5, 0.75, 1.0], [0, 0.1, 0.2])
    np.testing.assert_allclose(nodes, gnodes)
    assert {tuple(sorted(e)) for e in el.tolist()} == {tuple(sorted(e)) for e in gel.tolist()}


def test_read_msh_ignores_lines(decks_dir: Path):
    _, el = read_mesh_file(decks_dir / "meshes" / "beam_quads.msh")
    assert el.shape == (8, 4)
    np.testing.assert_array_equal(el, grid_mesh([0, 0.25, 0.5, 0.75, 1.0], [0, 0.1, 0.2])[1])


def test_unused_nodes_removed_and_z_dropped(tmp_path: Path):
    pts = np.array([[9, 9, 1.0], [0, 0, 1.0], [2, 0, 1.0], [2, 1, 1.0], [0, 1, 1.0]])
    f = tmp_path / "one.msh"
    meshio.write(f, meshio.Mesh(pts, [("quad", np.array([[1, 2, 3, 4]]))]), file_format="gmsh22")
    nodes, el = read_mesh_file(f)
    assert nodes.tolist() == [[0, 0], [2, 0], [2, 1], [0, 1]]
    assert el.tolist() == [[0, 1, 2, 3]]


@pytest.mark.parametrize(
    "pts,msg",
    [
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], "degenerate"),
        ([[0, 0, 0], [2, 0, 0], [0.5, 0.5, 0], [0, 2, 0]], "convex"),
    ],
)
def test_bad_quads_refused_with_number(tmp_path: Path, pts, msg):
    f = tmp_path / "bad.msh"
    good = [[10, 10, 0], [11, 10, 0], [11, 11, 0], [10, 11, 0]]
    cells = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    meshio.write(f, meshio.Mesh(np.array(good + pts, float), [("quad", cells)]), file_format="gmsh22", binary=False)
    # meshio writes element tags 1, 2: the bad quad is named by its Gmsh tag, not its position
    with pytest.raises(MeshError, match=f"Gmsh element 2 .*{msg}"):
        read_mesh_file(f)


@pytest.mark.parametrize("name", ["triangles.msh", "lines_only.msh", "garbage.msh", "missing.msh"])
def test_unreadable_files_are_deck_errors(decks_dir: Path, name: str, capsys):
    with pytest.raises(DeckError) as info:
        read_mesh_file(decks_dir / "meshes" / name)
    assert name in str(info.value)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""  # meshio's chatter is swallowed


def test_master_mesh_of_file_deck(decks_dir: Path):
    deck = load_deck(decks_dir / "good" / "mesh_file.toml")
    nodes, el = deck.master_mesh()
    assert el.shape == (8, 4)
    nodes[0] = 99.0  # a copy: the deck's cached mesh is not modified
    assert deck.master_mesh()[0][0].tolist() == [0.0, 0.0]


def test_mesh_from_plain_data(decks_dir: Path):
    # the deck hands the mesh module plain data: grid lines, or a file relative to a folder
    nodes, el = mesh_from(x=[0.0, 1.0, 2.0], y=[0.0, 1.0])
    assert nodes.shape == (6, 2) and el.tolist() == [[0, 1, 4, 3], [1, 2, 5, 4]]
    deck = load_deck(decks_dir / "good" / "mesh_file.toml")
    n2, e2 = mesh_from(file=deck.mesh.file, base_dir=deck.base_dir)
    n1, e1 = deck.master_mesh()
    assert np.array_equal(n1, n2) and np.array_equal(e1, e2)
    with pytest.raises(MeshError):
        mesh_from(x=[0.0, 1.0])


# ---- the file's own numbering and named sets (tests/meshfiles.py: tags differ from positions)

WRITERS = {"msh41": (msh41, "cantilever.msh"), "msh22": (msh22, "cantilever.msh"), "inp": (inp, "cantilever.inp")}


def grid_id(p) -> int:
    """The grid id j*5 + i of a node of the meshfiles cantilever, from its coordinates."""
    return int(np.argmin(np.abs(np.asarray(Y) - p[1]))) * 5 + int(np.argmin(np.abs(np.asarray(X) - p[0])))


def write(kind: str, tmp_path: Path, **kw) -> Path:
    fn, name = WRITERS[kind]
    return fn(tmp_path / name, **kw)


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_read_mesh_keeps_the_files_tags(tmp_path: Path, kind: str):
    mf = read_mesh(write(kind, tmp_path))
    assert mf.tagged and mf.kind == ("Abaqus" if kind == "inp" else "Gmsh")
    assert mf.nodes.shape == (15, 2) and mf.elements.shape == (8, 4)
    # every node's tag is the tag written for its coordinates (the file lists them in reverse order)
    assert [int(t) for t in mf.node_tags] == [NODE_TAG0 + grid_id(p) for p in mf.nodes]
    # every quad's tag is the tag written for its corners
    by_corners = {frozenset(q): ELEMENT_TAG0 + e for e, q in enumerate(quads())}
    got = [by_corners[frozenset(grid_id(mf.nodes[n]) for n in el)] for el in mf.elements]
    assert mf.element_tags.tolist() == got
    assert read_mesh_file(tmp_path / WRITERS[kind][1])[1].tolist() == mf.elements.tolist()


def test_named_groups_gmsh(tmp_path: Path):
    for kind in ("msh41", "msh22"):
        mf = read_mesh(write(kind, tmp_path))
        # the unnamed physical curve (the bottom edge) is not offered; lines and the vertex are groups
        assert sorted(mf.groups) == ["body", "fixed", "tip", "top"], kind
        g = {k: sorted(grid_id(mf.nodes[n]) for n in v) for k, v in mf.groups.items()}
        assert g["fixed"] == [0, 5, 10] and g["tip"] == [TIP] and g["top"] == [10, 11, 12, 13, 14]
        assert g["body"] == list(range(15))


def test_named_groups_abaqus(tmp_path: Path):
    mf = read_mesh(write("inp", tmp_path))
    assert sorted(mf.groups) == ["BODY", "FIXED", "TIP"]
    g = {k: sorted(grid_id(mf.nodes[n]) for n in v) for k, v in mf.groups.items()}
    assert g == {"FIXED": [0, 5, 10], "TIP": [TIP], "BODY": list(range(15))}  # an *ELSET: its quads' nodes


def test_group_selects_the_nodes_of_the_equivalent_box(tmp_path: Path):
    mf = read_mesh(write("msh41", tmp_path))
    tol = box_tolerance(mf.nodes)
    for group, box in (("fixed", [0, 0, 0, 0.2]), ("tip", [1, 0.1, 1, 0.1]), ("top", [0, 0.2, 1, 0.2])):
        by_group = select_nodes(mf.nodes, group=group, mesh_file=mf)
        assert by_group.tolist() == select_nodes(mf.nodes, box=box, tol=tol).tolist()
    with pytest.raises(MeshError, match='"tap" is not a named set .*"body", "fixed", "tip", "top"'):
        select_nodes(mf.nodes, group="tap", mesh_file=mf)
    with pytest.raises(MeshError, match="needs a mesh file"):
        select_nodes(mf.nodes, group="tip")


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_every_bad_quad_is_listed_by_its_tag(tmp_path: Path, kind: str):
    rows = quads()
    rows[1] = [0, 1, 2, 3]  # four collinear corners: zero area
    rows[6] = [10, 11, 12, 13]  # again
    rows[3] = [3, 4, 4, 8]  # a repeated corner: a triangle, not a convex quad
    with pytest.raises(MeshError) as info:
        read_mesh(write(kind, tmp_path, quad_rows=rows))
    what = "Abaqus" if kind == "inp" else "Gmsh"
    t = [ELEMENT_TAG0 + e for e in (1, 3, 6)]
    msg = str(info.value)
    assert f"{what} elements {t[0]}, {t[2]} are degenerate" in msg, msg
    assert f"{what} element {t[1]} is not a convex quadrilateral" in msg, msg


def test_unsupported_cells_listed_by_tag(tmp_path: Path):
    extra = [f"{k} 2 2 3 1 {NODE_TAG0} {NODE_TAG0 + 1} {NODE_TAG0 + 6}" for k in (40, 41, 43)]
    with pytest.raises(MeshError, match=r"the file also has triangle: Gmsh elements 40-41, 43$"):
        read_mesh(msh22(tmp_path / "tri.msh", extra=extra))


def test_binary_gmsh_falls_back_to_positions(tmp_path: Path):
    # meshio keeps no tags and a binary file is not parsed here: positions (from 1) are named instead
    f = tmp_path / "bin.msh"
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    cells = [("quad", np.array([[0, 1, 5, 4], [0, 1, 2, 3]]))]
    meshio.write(f, meshio.Mesh(pts, cells), file_format="gmsh22", binary=True)
    with pytest.raises(MeshError, match=r"element 2 \(positions in the file, from 1\) is degenerate"):
        read_mesh(f)


def test_core_messages_are_translated_to_file_tags(tmp_path: Path):
    mf = read_mesh(write("inp", tmp_path))
    k = int(np.flatnonzero(mf.node_tags == NODE_TAG0 + TIP)[0])
    e = int(np.flatnonzero(mf.element_tags == ELEMENT_TAG0 + 5)[0])
    msg = f"the load on master node {k} at [1.0, 0.1] lies inside a PD substructure; element {e}: bad; 15 nodes"
    assert mf.translate(msg) == (
        f"the load on master Abaqus node {NODE_TAG0 + TIP} at [1.0, 0.1] lies inside a PD substructure; "
        f"Abaqus element {ELEMENT_TAG0 + 5}: bad; 15 nodes"
    )
    assert mf.translate("element 99 of nothing") == "element 99 of nothing"  # not a master id: kept


def test_tag_list():
    assert tag_list([12, 3, 9, 7, 8, 8]) == "3, 7-9, 12"
    assert tag_list([5]) == "5" and tag_list([]) == ""


def test_repeated_quads_refused_by_tag(tmp_path: Path):
    # Gmsh 2.2 writes a surface's quads once per physical group: the repeats would double the stiffness
    q = quads()
    extra = [f"{60 + k} 3 2 7 1 " + " ".join(str(NODE_TAG0 + g) for g in q[k]) for k in (2, 5)]
    with pytest.raises(MeshError, match=f"Gmsh elements 62, 65 repeat the corners of Gmsh elements {ELEMENT_TAG0 + 2}, "
                       f"{ELEMENT_TAG0 + 5} "):
        read_mesh(msh22(tmp_path / "twice.msh", extra=extra))


def test_elements_crossed_by_a_segment_include_both_sides_of_an_edge():
    """A pre-crack's elements (issue 25 §3): a vertical slit along an element edge cuts the bonds
    between both columns, so both are crossed; a slit inside one column crosses that column only;
    ``reach`` adds the elements within it; a slit ending inside an element crosses it."""
    nodes, elements = grid_mesh([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 2.0])  # 3 x 2 unit squares
    cents = nodes[elements].mean(axis=1)

    def crossed(a, b, reach=1e-9):
        return sorted(tuple(np.round(cents[e], 3)) for e in elements_crossed(nodes, elements, a, b, reach))

    # along the edge x = 1 in the lower row (it ends at y = 0.5): both columns beside it
    assert crossed([1.0, 0.0], [1.0, 0.5]) == [(0.5, 0.5), (1.5, 0.5)]
    # inside the middle column, through both rows
    assert crossed([1.5, 0.0], [1.5, 2.0]) == [(1.5, 0.5), (1.5, 1.5)]
    # a short slit wholly inside one element: its ends are inside
    assert crossed([2.4, 1.2], [2.6, 1.4]) == [(2.5, 1.5)]
    # a diagonal from corner to corner touches the elements at the shared corner too
    assert (0.5, 0.5) in crossed([0.0, 0.0], [1.0, 1.0]) and (1.5, 1.5) in crossed([0.0, 0.0], [1.0, 1.0])
    # reach: the neighbours' edges at 0.5 from the slit are within 0.55, the upper row (0.7) is not
    assert crossed([1.5, 0.2], [1.5, 0.3], reach=0.55) == [(0.5, 0.5), (1.5, 0.5), (2.5, 0.5)]
    assert crossed([1.5, 0.2], [1.5, 0.3], reach=0.45) == [(1.5, 0.5)]
