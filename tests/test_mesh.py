"""The master mesh (mesh.py): grid numbering, orientation, files through meshio, box selection."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import pytest

from pdnsm_rs.deck import load_deck
from pdnsm_rs.errors import DeckError, MeshError
from pdnsm_rs.mesh import (
    box_tolerance,
    element_centroids,
    elements_in_box,
    grid_mesh,
    mesh_from,
    nodes_in_box,
    read_mesh_file,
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
    meshio.write(f, meshio.Mesh(np.array(good + pts, float), [("quad", cells)]), file_format="gmsh22")
    with pytest.raises(MeshError, match=f"element 1 .*{msg}"):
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
