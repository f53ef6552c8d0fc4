"""The master FE mesh of a deck: rectilinear grid lines or a quad mesh file read with meshio.

Conventions (docs/design.md §4.2, docs/physics.md §4.1):

- nodes: float64 array (M, 2); elements: int64 array (E, 4) of node ids, counter-clockwise
  (natural coordinates (-1,-1), (1,-1), (1,1), (-1,1)).
- Grid lines ``x`` (nx values), ``y`` (ny values): node id = j*nx + i at (x[i], y[j]); element id =
  row-major over (j, i), i.e. ``j*(nx-1) + i``, nodes (n0, n0+1, n0+1+nx, n0+nx) with n0 = j*nx + i.
- Files (Gmsh ``.msh``, Abaqus ``.inp``, anything meshio reads): only 4-node ``quad`` cells are used;
  vertex and line cells (boundary groups) are ignored; any other 2-D/3-D cell type is refused. The z
  coordinate is dropped, nodes used by no quad are removed (ids renumbered in file order), clockwise
  quads are reordered counter-clockwise, degenerate or non-convex quads are refused with their number.

This module is pure numpy (+ meshio for files); it never imports the Rust core, and it knows nothing
of decks: a deck hands it plain data (``Deck.master_mesh()`` calls :func:`mesh_from`).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from pdnsm_rs.errors import MeshError

__all__ = [
    "mesh_from",
    "grid_mesh",
    "read_mesh_file",
    "nodes_in_box",
    "elements_in_box",
    "element_centroids",
    "bounding_box",
    "box_tolerance",
]

# Cells that may sit in a quad mesh file without being part of the 2-D model (Gmsh physical groups).
_IGNORED_CELLS = {"vertex", "line", "line3"}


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


def _orient(nodes: np.ndarray, elements: np.ndarray, name: str) -> np.ndarray:
    """Reorder clockwise quads, refuse degenerate / non-convex ones (a Q4 needs det J > 0)."""
    if elements.size == 0:
        return elements
    ext = np.ptp(nodes, axis=0).max() if nodes.size else 0.0
    area = _signed_area(nodes, elements)
    small = np.abs(area) <= 1e-12 * max(ext, 1e-300) ** 2
    if np.any(small):
        k = int(np.flatnonzero(small)[0])
        raise MeshError(f"{name}: element {k} is degenerate (area {area[k]:.3g})")
    cw = area < 0
    elements = elements.copy()
    elements[cw] = elements[cw][:, ::-1]
    p = nodes[elements]
    e = np.roll(p, -1, axis=1) - p  # edge vectors
    cross = e[..., 0] * np.roll(e, -1, axis=1)[..., 1] - e[..., 1] * np.roll(e, -1, axis=1)[..., 0]
    bad = np.any(cross <= 0, axis=1)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise MeshError(f"{name}: element {k} is not a convex quadrilateral")
    return elements


def read_mesh_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a quad4 mesh with meshio; every failure is a MeshError (a DeckError) naming the file."""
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
    quads = []
    others = set()
    for block in m.cells:
        if block.type == "quad":
            quads.append(np.asarray(block.data, dtype=np.int64))
        elif block.type not in _IGNORED_CELLS:
            others.add(block.type)
    if others:
        raise MeshError(f"{name}: only 4-node quad cells are supported, the file also has {sorted(others)}")
    if not quads:
        raise MeshError(f"{name}: the file has no 4-node quad cells")
    elements = np.concatenate(quads, axis=0)
    xy = points[:, :2]
    if not np.all(np.isfinite(xy)):
        raise MeshError(f"{name}: the mesh has non-finite coordinates")
    if elements.min() < 0 or elements.max() >= len(xy):
        raise MeshError(f"{name}: a quad refers to a node that does not exist")
    used = np.unique(elements)
    renumber = -np.ones(len(xy), dtype=np.int64)
    renumber[used] = np.arange(used.size)
    nodes = xy[used].copy()
    elements = renumber[elements]
    elements = _orient(nodes, elements, name)
    return nodes, elements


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
