"""The master FE mesh of a deck: rectilinear grid lines or a quad mesh file read with meshio.

Conventions (docs/design.md §4.2, docs/physics.md §4.1):

- nodes: float64 array (M, 2); elements: int64 array (E, 4) of node ids, counter-clockwise
  (natural coordinates (-1,-1), (1,-1), (1,1), (-1,1)).
- Grid lines ``x`` (nx values), ``y`` (ny values): node id = j*nx + i at (x[i], y[j]); element id =
  row-major over (j, i), i.e. ``j*(nx-1) + i``, nodes (n0, n0+1, n0+1+nx, n0+nx) with n0 = j*nx + i.
- Files (Gmsh ``.msh``, Abaqus ``.inp``, anything meshio reads): only 4-node ``quad`` cells are used;
  vertex and line cells (boundary groups) are ignored; any other 2-D/3-D cell type is refused. The z
  coordinate is dropped, nodes used by no quad are removed (ids renumbered in file order), clockwise
  quads are reordered counter-clockwise, degenerate or non-convex quads are refused.
- :func:`read_mesh` also keeps the file's own numbering (Gmsh node and element tags, Abaqus node and
  element ids; meshio keeps neither, so the tag columns are read from the ASCII file here) and its
  named node groups (Gmsh physical groups with a name, Abaqus ``*NSET``/``*ELSET``): messages name
  elements and nodes by those tags and list every bad one, and a deck's ``group`` selects a group.

This module is pure numpy (+ meshio for files); it never imports the Rust core, and it knows nothing
of decks: a deck hands it plain data (``Deck.master_mesh()`` calls :func:`mesh_from`).
"""

from __future__ import annotations

import contextlib
import io
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from pdnsm_rs.errors import MeshError

__all__ = [
    "MeshFile",
    "mesh_from",
    "grid_mesh",
    "read_mesh",
    "read_mesh_file",
    "select_nodes",
    "group_names",
    "tag_list",
    "nodes_in_box",
    "elements_in_box",
    "element_centroids",
    "bounding_box",
    "box_tolerance",
]

# Cells that may sit in a quad mesh file without being part of the 2-D model (Gmsh physical groups).
_IGNORED_CELLS = {"vertex", "line", "line3"}
# The dimension of the cells a node group may be made of (a Gmsh physical group has one dimension).
_CELL_DIM = {"vertex": 0, "line": 1, "line3": 1, "quad": 2}


@dataclass(frozen=True)
class MeshFile:
    """A quad mesh read from a file, with the file's own numbering and its named node groups.

    ``nodes``/``elements`` are the master mesh (module conventions); ``node_tags[i]`` is the file's
    tag of node ``i`` (a Gmsh node tag, an Abaqus node id) and ``element_tags[e]`` the file's tag of
    quad ``e`` (a Gmsh element tag, an Abaqus element id). ``groups`` maps each named set of the file
    (a Gmsh physical group with a name, an Abaqus ``*NSET``, or the nodes of an ``*ELSET``) to the
    ascending ids of its nodes that belong to a quad. ``kind`` is ``"Gmsh"``, ``"Abaqus"`` or
    ``"file"``; ``tagged`` is False when the file's tags could not be read (binary Gmsh, another
    format, an ``*INCLUDE``): the tags are then the 1-based positions in the file.
    """

    path: str
    nodes: np.ndarray
    elements: np.ndarray
    node_tags: np.ndarray
    element_tags: np.ndarray
    groups: dict[str, np.ndarray] = field(default_factory=dict)
    kind: str = "file"
    tagged: bool = True

    def element_label(self, ids: Sequence[int]) -> str:
        """``"Gmsh element 18"`` / ``"Gmsh elements 18, 20-25"`` for master element ids."""
        return _label(self.kind, "element", self.element_tags[np.asarray(ids, dtype=np.int64)], self.tagged)

    def node_label(self, ids: Sequence[int]) -> str:
        """``"Abaqus node 7"`` / ``"Abaqus nodes 7-9"`` for master node ids."""
        return _label(self.kind, "node", self.node_tags[np.asarray(ids, dtype=np.int64)], self.tagged)

    def translate(self, message: str) -> str:
        """A core message with master ids (``element 10``, ``node 3``: 0-based positions) rewritten
        in the file's tags (``Gmsh element 18``)."""

        def sub(m: re.Match) -> str:
            word, k = m.group(1), int(m.group(2))
            if word == "element" and k < len(self.element_tags):
                return self.element_label([k])
            if word == "node" and k < len(self.node_tags):
                return self.node_label([k])
            return m.group(0)

        return re.sub(r"\b(element|node) (\d+)\b", sub, message)


def tag_list(tags: Sequence[int]) -> str:
    """Every tag, ascending, runs of consecutive tags written ``a-b``: ``"3, 7-9, 12"``."""
    t = sorted({int(v) for v in tags})
    out: list[str] = []
    i = 0
    while i < len(t):
        j = i
        while j + 1 < len(t) and t[j + 1] == t[j] + 1:
            j += 1
        out.append(str(t[i]) if j == i else f"{t[i]}-{t[j]}")
        i = j + 1
    return ", ".join(out)


def _label(kind: str, what: str, tags: np.ndarray, tagged: bool) -> str:
    plural = what + ("s" if len(set(tags.tolist())) != 1 else "")
    if not tagged:
        return f"{plural} {tag_list(tags)} (positions in the file, from 1)"
    return f"{kind} {plural} {tag_list(tags)}" if kind != "file" else f"{plural} {tag_list(tags)}"


def grid_mesh(x: Sequence[float], y: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Rectilinear Q4 mesh from strictly increasing grid lines (node id j*nx+i, CCW elements)."""
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    if xs.ndim != 1 or ys.ndim != 1 or xs.size < 2 or ys.size < 2:
        raise MeshError("grid lines need at least two values in x and in y")
    if np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) <= 0):
        raise MeshError("grid lines must be strictly increasing")
    nx, ny = xs.size, ys.size
    gx, gy = np.meshgrid(xs, ys)  # (ny, nx): row j, column i
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    j, i = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
    n0 = (j * nx + i).ravel()
    elements = np.column_stack([n0, n0 + 1, n0 + 1 + nx, n0 + nx]).astype(np.int64)
    return nodes, elements


def _signed_area(nodes: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """Shoelace area of each quad (positive = counter-clockwise)."""
    p = nodes[elements]  # (E, 4, 2)
    q = np.roll(p, -1, axis=1)
    return 0.5 * np.sum(p[..., 0] * q[..., 1] - q[..., 0] * p[..., 1], axis=1)


def _orient(
    nodes: np.ndarray, elements: np.ndarray, name: str, label: Optional[Callable[[np.ndarray], str]] = None
) -> np.ndarray:
    """Reorder clockwise quads, refuse degenerate / non-convex ones (a Q4 needs det J > 0), every
    bad one named (``label`` names element ids; default ``element <id>``)."""
    if elements.size == 0:
        return elements
    label = label or (lambda ids: _label("file", "element", ids, True))
    ext = np.ptp(nodes, axis=0).max() if nodes.size else 0.0
    area = _signed_area(nodes, elements)
    small = np.abs(area) <= 1e-12 * max(ext, 1e-300) ** 2
    cw = area < 0
    elements = elements.copy()
    elements[cw] = elements[cw][:, ::-1]
    p = nodes[elements]
    e = np.roll(p, -1, axis=1) - p  # edge vectors
    cross = e[..., 0] * np.roll(e, -1, axis=1)[..., 1] - e[..., 1] * np.roll(e, -1, axis=1)[..., 0]
    bad = np.any(cross <= 0, axis=1) & ~small
    problems = []
    if np.any(small):
        ids = np.flatnonzero(small)
        problems.append(f"{label(ids)} {'is' if ids.size == 1 else 'are'} degenerate (zero area)")
    if np.any(bad):
        ids = np.flatnonzero(bad)
        what = "is not a convex quadrilateral" if ids.size == 1 else "are not convex quadrilaterals"
        problems.append(f"{label(ids)} {what}")
    if problems:
        raise MeshError(f"{name}: " + "; ".join(problems))
    return elements


def _refuse_repeated(elements: np.ndarray, name: str, label: Callable[[np.ndarray], str]) -> None:
    """Refuse quads written twice (the same four corners), every repeat named: a Gmsh 2.2 file writes
    the elements of a surface once per physical group it belongs to, which would double its stiffness."""
    _, first, inverse = np.unique(np.sort(elements, axis=1), axis=0, return_index=True, return_inverse=True)
    repeat = np.flatnonzero(first[inverse.ravel()] != np.arange(len(elements)))
    if repeat.size:
        raise MeshError(
            f"{name}: {label(repeat)} {'repeats' if repeat.size == 1 else 'repeat'} the corners of {label(np.unique(first[inverse.ravel()][repeat]))} "
            "(each quad must be written once; Gmsh 2.2 writes a surface once per physical group: "
            "use one physical surface, or the 4.1 format)"
        )


def _ints(line: str) -> list[int]:
    return [int(float(v)) for v in line.split()]


def _gmsh_ascii_tags(lines: list[str]) -> Optional[tuple[list[int], list[int]]]:
    """(node tags, element tags) in file order of an ASCII Gmsh 2.2 or 4.1 file; None otherwise.

    meshio keeps neither (it numbers nodes and cells by their position): this reads only the tag
    column of ``$Nodes`` and ``$Elements``.
    """
    try:
        k = lines.index("$MeshFormat")
        version, ftype = lines[k + 1].split()[:2]
        if ftype != "0" or version not in ("2.2", "4.1"):
            return None
        nodes: list[int] = []
        elements: list[int] = []
        k = lines.index("$Nodes") + 1
        if version == "2.2":
            n = int(lines[k])
            nodes = [int(lines[k + 1 + i].split()[0]) for i in range(n)]
            k = lines.index("$Elements") + 1
            n = int(lines[k])
            elements = [int(lines[k + 1 + i].split()[0]) for i in range(n)]
            return nodes, elements
        blocks = _ints(lines[k])[0]
        k += 1
        for _ in range(blocks):
            n = _ints(lines[k])[3]
            nodes += [int(lines[k + 1 + i]) for i in range(n)]
            k += 1 + 2 * n
        k = lines.index("$Elements") + 1
        blocks = _ints(lines[k])[0]
        k += 1
        for _ in range(blocks):
            n = _ints(lines[k])[3]
            elements += [int(lines[k + 1 + i].split()[0]) for i in range(n)]
            k += 1 + n
        return nodes, elements
    except (ValueError, IndexError):
        return None


def _abaqus_ids(lines: list[str]) -> Optional[tuple[list[int], list[list[int]]]]:
    """(node ids of the last ``*NODE`` block, the integers of each ``*ELEMENT`` block) of an
    Abaqus file, in file order (as meshio reads it: a new ``*NODE`` block replaces the nodes);
    None with an ``*INCLUDE``, which meshio merges."""
    nodes: list[int] = []
    blocks: list[list[int]] = []
    mode = None
    try:
        for line in lines:
            if line.startswith("**"):
                continue
            if line.startswith("*"):
                kw = line.partition(",")[0].strip().lstrip("*").upper()
                if kw == "INCLUDE":
                    return None
                mode = kw if kw in ("NODE", "ELEMENT") else None
                if mode == "NODE":
                    nodes = []
                elif mode == "ELEMENT":
                    blocks.append([])
                continue
            if not line.strip():
                continue
            if mode == "NODE":
                nodes.append(int(line.split(",")[0]))
            elif mode == "ELEMENT":
                blocks[-1] += [int(v) for v in line.split(",") if v.strip()]
    except ValueError:
        return None
    return nodes, blocks


def _file_tags(path: Path, m: Any) -> tuple[str, Optional[np.ndarray], Optional[list[np.ndarray]]]:
    """(kind, node tag per meshio point, element tags per meshio cell block) from the file itself;
    the tags are None where they cannot be read or do not match what meshio read."""
    suffix = path.suffix.lower()
    kind = "Gmsh" if suffix == ".msh" else "Abaqus" if suffix == ".inp" else "file"
    if kind == "file":
        return kind, None, None
    try:
        lines = [ln.rstrip("\r\n") for ln in path.read_text(encoding="utf-8").splitlines()]
    except (OSError, UnicodeDecodeError):  # a binary .msh
        return kind, None, None
    sizes = [len(b.data) for b in m.cells]
    if kind == "Gmsh":
        got = _gmsh_ascii_tags([ln.strip() for ln in lines])
        if got is None or len(got[0]) != len(m.points) or len(got[1]) != sum(sizes):
            return kind, None, None
        tags = np.asarray(got[1], dtype=np.int64)
        return kind, np.asarray(got[0], dtype=np.int64), np.split(tags, np.cumsum(sizes)[:-1])
    got_inp = _abaqus_ids(lines)
    if got_inp is None or len(got_inp[0]) != len(m.points) or len(got_inp[1]) != len(m.cells):
        return kind, None, None
    per_block = []
    for ints, b in zip(got_inp[1], m.cells):
        width = 1 + np.asarray(b.data).shape[1]
        if len(ints) != width * len(b.data):
            return kind, None, None
        per_block.append(np.asarray(ints, dtype=np.int64).reshape(-1, width)[:, 0])
    return kind, np.asarray(got_inp[0], dtype=np.int64), per_block


def _named_groups(m: Any) -> dict[str, np.ndarray]:
    """Named node groups of a meshio mesh, as meshio point indices: Gmsh physical groups with a name
    (``field_data`` name -> (tag, dim); the cells from ``cell_sets`` (4.1) or ``gmsh:physical``
    (2.2)), Abaqus ``*NSET`` (``point_sets``), and the nodes of Abaqus ``*ELSET`` (``cell_sets``; a
    node set of the same name wins)."""
    groups: dict[str, np.ndarray] = {}
    physical = m.cell_data.get("gmsh:physical")
    for name, value in (m.field_data or {}).items():
        v = np.asarray(value).ravel()
        if v.size < 2:
            continue
        tag, dim = int(v[0]), int(v[1])
        sets = m.cell_sets.get(name)
        ids = []
        for b, block in enumerate(m.cells):
            if _CELL_DIM.get(block.type, -1) != dim:
                continue
            data = np.asarray(block.data, dtype=np.int64)
            if sets is not None and b < len(sets) and sets[b] is not None:
                ids.append(data[np.asarray(sets[b], dtype=np.int64)].ravel())
            elif physical is not None and b < len(physical):
                ids.append(data[np.asarray(physical[b]) == tag].ravel())
        groups[str(name)] = np.unique(np.concatenate(ids)) if ids else np.zeros(0, np.int64)
    for name, cell_set in (m.cell_sets or {}).items():
        if name in groups or str(name).startswith("gmsh:"):
            continue
        ids = []
        try:
            for block, sel in zip(m.cells, cell_set):
                sel = np.asarray(sel, dtype=np.int64)
                if sel.ndim != 1:
                    raise ValueError
                ids.append(np.asarray(block.data, dtype=np.int64)[sel].ravel())
        except (ValueError, TypeError, IndexError):
            continue  # a set meshio could not resolve to cells of one block
        groups[str(name)] = np.unique(np.concatenate(ids)) if ids else np.zeros(0, np.int64)
    for name, point_set in (m.point_sets or {}).items():
        groups[str(name)] = np.unique(np.asarray(point_set, dtype=np.int64))
    return groups


def read_mesh(path: str | Path) -> MeshFile:
    """Read a quad4 mesh with meshio, with the file's tags and named groups (:class:`MeshFile`);
    every failure is a MeshError (a DeckError) naming the file and every bad element by its tag."""
    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise MeshError(f"{name}: mesh file not found")
    buf = io.StringIO()
    try:
        import meshio

        # meshio prints warnings, and on some unreadable files prints an error and calls sys.exit
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            m = meshio.read(path)
    except (Exception, SystemExit) as exc:  # ReadError, ValueError, KeyError, ..., SystemExit
        text = " ".join((str(exc) if not isinstance(exc, SystemExit) else buf.getvalue()).split())
        text = text.removeprefix("Error: ") or type(exc).__name__
        raise MeshError(f"{name}: cannot read the mesh file ({text[:200]})") from None
    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] < 2 or points.shape[0] == 0:
        raise MeshError(f"{name}: the mesh has no 2-D points")
    kind, point_tags, block_tags = _file_tags(path, m)
    tagged = point_tags is not None and block_tags is not None
    if not tagged:
        sizes = [len(b.data) for b in m.cells]
        point_tags = np.arange(1, len(points) + 1, dtype=np.int64)
        block_tags = np.split(np.arange(1, sum(sizes) + 1, dtype=np.int64), np.cumsum(sizes)[:-1])
    assert point_tags is not None and block_tags is not None
    quads, quad_tags = [], []
    others: dict[str, list[np.ndarray]] = {}
    for block, tags in zip(m.cells, block_tags):
        if block.type == "quad":
            quads.append(np.asarray(block.data, dtype=np.int64))
            quad_tags.append(tags)
        elif block.type not in _IGNORED_CELLS:
            others.setdefault(block.type, []).append(tags)
    if others:
        listed = "; ".join(
            f"{t}: {_label(kind, 'element', np.concatenate(v), tagged)}" for t, v in sorted(others.items())
        )
        raise MeshError(f"{name}: only 4-node quad cells are supported, the file also has {listed}")
    if not quads:
        raise MeshError(f"{name}: the file has no 4-node quad cells")
    elements = np.concatenate(quads, axis=0)
    element_tags = np.concatenate(quad_tags).astype(np.int64)
    xy = points[:, :2]
    if not np.all(np.isfinite(xy)):
        bad = np.flatnonzero(~np.all(np.isfinite(xy), axis=1))
        raise MeshError(f"{name}: {_label(kind, 'node', point_tags[bad], tagged)} have non-finite coordinates")
    if elements.min() < 0 or elements.max() >= len(xy):
        raise MeshError(f"{name}: a quad refers to a node that does not exist")
    used = np.unique(elements)
    renumber = -np.ones(len(xy), dtype=np.int64)
    renumber[used] = np.arange(used.size)
    nodes = xy[used].copy()
    elements = renumber[elements]
    elements = _orient(nodes, elements, name, lambda ids: _label(kind, "element", element_tags[ids], tagged))
    _refuse_repeated(elements, name, lambda ids: _label(kind, "element", element_tags[ids], tagged))
    groups = {}
    for gname, ids in _named_groups(m).items():
        ids = ids[(ids >= 0) & (ids < len(xy))]
        new = renumber[ids]
        groups[gname] = np.unique(new[new >= 0])
    return MeshFile(name, nodes, elements, point_tags[used].copy(), element_tags, groups, kind, tagged)


def read_mesh_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, elements) of a quad4 mesh file (:func:`read_mesh` without the tags and groups)."""
    mf = read_mesh(path)
    return mf.nodes, mf.elements


def group_names(groups: dict[str, np.ndarray]) -> str:
    """The names of the groups for a message: ``"LOAD", "SUPPORT"`` or a note that there are none."""
    if not groups:
        return "none (no Gmsh physical group with a name, no Abaqus *NSET or *ELSET)"
    return ", ".join(f'"{g}"' for g in sorted(groups))


def select_nodes(
    nodes: np.ndarray,
    box: Optional[Sequence[float]] = None,
    group: Optional[str] = None,
    mesh_file: Optional[MeshFile] = None,
    tol: float = 0.0,
) -> np.ndarray:
    """Ids (int64, ascending) of the master nodes a deck entry selects: in ``box`` (with ``tol``), or
    the named set ``group`` of ``mesh_file``. A MeshError says why when the group is unknown; the
    caller names the deck key and checks for an empty selection."""
    if group is not None:
        if mesh_file is None:
            raise MeshError("a group needs a mesh file ([mesh] file); a grid mesh has no named sets")
        if group not in mesh_file.groups:
            raise MeshError(
                f'"{group}" is not a named set of {mesh_file.path}; the file has: {group_names(mesh_file.groups)}'
            )
        return mesh_file.groups[group].astype(np.int64)
    if box is None:
        raise MeshError("needs a box or a group")
    return nodes_in_box(nodes, box, tol)


def mesh_from(
    x: Optional[Sequence[float]] = None,
    y: Optional[Sequence[float]] = None,
    file: Optional[str | Path] = None,
    base_dir: Optional[str | Path] = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(nodes (M,2) float64, elements (E,4) int64) from grid lines ``x``, ``y`` or a mesh ``file``
    (relative to ``base_dir``, default the current directory): a deck's ``[mesh]`` as plain data."""
    if file is not None:
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        return read_mesh_file(base / file)
    if x is None or y is None:
        raise MeshError("mesh: needs x and y grid lines, or file")
    return grid_mesh(x, y)


def bounding_box(nodes: np.ndarray) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) of the nodes."""
    lo = nodes.min(axis=0)
    hi = nodes.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def box_tolerance(nodes: np.ndarray) -> float:
    """The box tolerance of decks: 1e-9 x the domain size (largest bounding-box extent)."""
    xmin, ymin, xmax, ymax = bounding_box(nodes)
    return 1e-9 * max(xmax - xmin, ymax - ymin)


def nodes_in_box(nodes: np.ndarray, box: Sequence[float], tol: float = 0.0) -> np.ndarray:
    """Ids (int64, ascending) of nodes with xmin-tol <= x <= xmax+tol and ymin-tol <= y <= ymax+tol."""
    xmin, ymin, xmax, ymax = (float(v) for v in box)
    x, y = nodes[:, 0], nodes[:, 1]
    inside = (x >= xmin - tol) & (x <= xmax + tol) & (y >= ymin - tol) & (y <= ymax + tol)
    return np.flatnonzero(inside).astype(np.int64)


def element_centroids(nodes: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """Mean of the four corner nodes of each element, (E, 2)."""
    return nodes[elements].mean(axis=1)


def elements_in_box(
    nodes: np.ndarray, elements: np.ndarray, box: Sequence[float], tol: float = 0.0
) -> np.ndarray:
    """Ids (int64, ascending) of elements whose centroid lies in the box (inclusive, with tol)."""
    return nodes_in_box(element_centroids(nodes, elements), box, tol)


def _segment_distances(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances between the segments p-q (arrays (N, 2)) and the one segment a-b: zero where they
    cross, else the least of the four point-to-segment distances."""

    def point_segment(x: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
        d = s1 - s0
        dd = np.einsum("...i,...i->...", d, d)
        t = np.clip(np.einsum("...i,...i->...", x - s0, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        return np.linalg.norm(x - (s0 + t[..., None] * d), axis=-1)

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    r, s = q - p, b - a
    den = cross(r, np.broadcast_to(s, r.shape))
    ok = np.abs(den) > 0
    safe = np.where(ok, den, 1.0)
    t = cross(a - p, np.broadcast_to(s, r.shape)) / safe
    u = cross(a - p, r) / safe
    crossing = ok & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    dist = np.minimum.reduce(
        [
            point_segment(p, a, b),
            point_segment(q, a, b),
            point_segment(np.broadcast_to(a, p.shape), p, q),
            point_segment(np.broadcast_to(b, p.shape), p, q),
        ]
    )
    return np.where(crossing, 0.0, dist)


def elements_crossed(
    nodes: np.ndarray, elements: np.ndarray, a: Sequence[float], b: Sequence[float], reach: float
) -> np.ndarray:
    """Ids (int64, ascending) of the elements that the segment a-b crosses or comes within ``reach``
    of (a pre-crack: its half width plus the box tolerance), an element that the segment only
    touches along an edge included: the bonds a slit on an element edge cuts join both sides.
    An element holds the segment when an end lies inside it or the segment meets an edge."""
    a_, b_ = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    corners = nodes[elements]  # (E, 4, 2), counter-clockwise
    nxt = np.roll(corners, -1, axis=1)
    edge = _segment_distances(corners.reshape(-1, 2), nxt.reshape(-1, 2), a_, b_).reshape(-1, 4)
    near = edge.min(axis=1) <= reach

    def inside(x: np.ndarray) -> np.ndarray:
        e = nxt - corners
        w = x[None, None, :] - corners
        return np.all(e[..., 0] * w[..., 1] - e[..., 1] * w[..., 0] >= 0, axis=1)

    return np.flatnonzero(near | inside(a_) | inside(b_)).astype(np.int64)
