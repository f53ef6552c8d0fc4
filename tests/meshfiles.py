"""Small mesh files written by the tests: a 4 x 2 quad cantilever over [0, 1] x [0, 0.2] m (the grid of
tests/decks/meshes/beam_quads.*) in Gmsh 4.1 / 2.2 ASCII and Abaqus, with its own numbering and named sets.

- grid node g = j*5 + i at (x[i], y[j]), x = 0, 0.25, ..., 1, y = 0, 0.1, 0.2; the file's node tag is
  ``NODE_TAG0 + g`` (the nodes are written in reverse order, so tags and positions differ);
- quad e = j*4 + i (counter-clockwise from its lower-left node), file tag ``ELEMENT_TAG0 + e``;
- named sets: "fixed" = the left edge x = 0 (two line cells / an *NSET), "tip" = the node at (1, 0.1)
  (a vertex cell / an *NSET), "body" = every quad (a physical surface / an *ELSET), and in the Gmsh
  files "top" = the top edge (a physical curve with a name) and one physical curve without a name.
"""

from __future__ import annotations

from pathlib import Path

X = [0.0, 0.25, 0.5, 0.75, 1.0]
Y = [0.0, 0.1, 0.2]
NODE_TAG0 = 101
ELEMENT_TAG0 = 18
FIXED = [0, 5, 10]  # grid nodes of the left edge
TIP = 9  # grid node at (1, 0.1)
TOP = [10, 11, 12, 13, 14]


def grid_nodes() -> list[tuple[int, float, float]]:
    """(grid id, x, y), written last node first."""
    out = [(j * 5 + i, x, y) for j, y in enumerate(Y) for i, x in enumerate(X)]
    return out[::-1]


def quads() -> list[list[int]]:
    """The grid ids of each quad, counter-clockwise."""
    out = []
    for j in range(2):
        for i in range(4):
            n0 = j * 5 + i
            out.append([n0, n0 + 1, n0 + 6, n0 + 5])
    return out


def tag(g: int) -> int:
    return NODE_TAG0 + g


def msh41(path: Path, quad_rows: list[list[int]] | None = None) -> Path:
    """The cantilever as Gmsh 4.1 ASCII (physical groups 1 "tip" point, 2 "fixed" curve, 4 "top"
    curve, 3 "body" surface, and 5 an unnamed curve = the bottom edge)."""
    rows = quad_rows if quad_rows is not None else quads()
    nodes = grid_nodes()
    lines = ["$MeshFormat", "4.1 0 8", "$EndMeshFormat"]
    lines += ["$PhysicalNames", "4", '0 1 "tip"', '1 2 "fixed"', '1 4 "top"', '2 3 "body"', "$EndPhysicalNames"]
    lines += ["$Entities", "1 3 1 0", "1 1 0.1 0 1 1"]
    lines += ["1 0 0 0 0 0.2 0 1 2 0", "2 0 0.2 0 1 0.2 0 1 4 0", "3 0 0 0 1 0 0 1 5 0"]
    lines += ["1 0 0 0 1 0.2 0 1 3 0", "$EndEntities"]
    lines += ["$Nodes", f"1 {len(nodes)} {NODE_TAG0} {NODE_TAG0 + len(nodes) - 1}", f"2 1 0 {len(nodes)}"]
    lines += [str(tag(g)) for g, _, _ in nodes]
    lines += [f"{x!r} {y!r} 0" for _, x, y in nodes]
    lines += ["$EndNodes"]
    n_el = 1 + 2 + 4 + 4 + len(rows)
    lines += ["$Elements", f"5 {n_el} 1 {ELEMENT_TAG0 + len(rows) - 1}"]
    lines += ["0 1 15 1", f"1 {tag(TIP)}"]
    lines += ["1 1 1 2", f"2 {tag(0)} {tag(5)}", f"3 {tag(5)} {tag(10)}"]
    lines += ["1 2 1 4"] + [f"{4 + k} {tag(TOP[k])} {tag(TOP[k + 1])}" for k in range(4)]
    lines += ["1 3 1 4"] + [f"{8 + k} {tag(k)} {tag(k + 1)}" for k in range(4)]
    lines += [f"2 1 3 {len(rows)}"]
    lines += [f"{ELEMENT_TAG0 + e} " + " ".join(str(tag(g)) for g in q) for e, q in enumerate(rows)]
    lines += ["$EndElements"]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


def msh22(path: Path, quad_rows: list[list[int]] | None = None, extra: list[str] | None = None) -> Path:
    """The cantilever as Gmsh 2.2 ASCII (the same groups; ``extra`` element lines appended)."""
    rows = quad_rows if quad_rows is not None else quads()
    nodes = grid_nodes()
    lines = ["$MeshFormat", "2.2 0 8", "$EndMeshFormat"]
    lines += ["$PhysicalNames", "4", '0 1 "tip"', '1 2 "fixed"', '1 4 "top"', '2 3 "body"', "$EndPhysicalNames"]
    lines += ["$Nodes", str(len(nodes))] + [f"{tag(g)} {x!r} {y!r} 0" for g, x, y in nodes] + ["$EndNodes"]
    els = [f"1 15 2 1 1 {tag(TIP)}", f"2 1 2 2 1 {tag(0)} {tag(5)}", f"3 1 2 2 1 {tag(5)} {tag(10)}"]
    els += [f"{4 + k} 1 2 4 2 {tag(TOP[k])} {tag(TOP[k + 1])}" for k in range(4)]
    els += [f"{8 + k} 1 2 5 3 {tag(k)} {tag(k + 1)}" for k in range(4)]
    els += [f"{ELEMENT_TAG0 + e} 3 2 3 1 " + " ".join(str(tag(g)) for g in q) for e, q in enumerate(rows)]
    els += extra or []
    lines += ["$Elements", str(len(els))] + els + ["$EndElements"]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


def inp(path: Path, quad_rows: list[list[int]] | None = None) -> Path:
    """The cantilever as Abaqus input: element ids ELEMENT_TAG0 + e, sets FIXED/TIP (*NSET), BODY (*ELSET)."""
    rows = quad_rows if quad_rows is not None else quads()
    lines = ["*HEADING", "small cantilever", "*NODE"]
    lines += [f"{tag(g)}, {x!r}, {y!r}, 0.0" for g, x, y in grid_nodes()]
    lines += ["*ELEMENT, TYPE=CPS4"]
    lines += [f"{ELEMENT_TAG0 + e}, " + ", ".join(str(tag(g)) for g in q) for e, q in enumerate(rows)]
    lines += ["*NSET, NSET=FIXED", ", ".join(str(tag(g)) for g in FIXED)]
    lines += ["*NSET, NSET=TIP", str(tag(TIP))]
    lines += ["*ELSET, ELSET=BODY", ", ".join(str(ELEMENT_TAG0 + e) for e in range(len(rows)))]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path
