"""The ParaView files of a results directory (docs/design.md §4.3): ``fields/*.vtu`` and ``fields.pvd``.

Pure numpy: the VTK XML formats written directly (the tests read them back with meshio).
:class:`pdnsm_rs.output.ResultWriter` decides what goes in them and when; this module only
knows the formats.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = ["points3", "pvd_bytes", "write_vtu"]


def points3(a: np.ndarray) -> np.ndarray:
    """(n,2) -> (n,3) with z = 0: ParaView wants 3-component points and vectors."""
    out = np.zeros((a.shape[0], 3), dtype=np.float64)
    out[:, :2] = a
    return out


#: meshio cell name -> (VTK type, nodes per cell)
_VTK_CELL = {"vertex": (1, 1), "quad": (9, 4)}


def write_vtu(
    path: Path,
    points: np.ndarray,
    cell_type: str,
    cells: np.ndarray,
    point_data: dict[str, np.ndarray],
    cell_data: Optional[dict[str, np.ndarray]] = None,
) -> None:
    """A VTK XML UnstructuredGrid with its arrays appended raw (uncompressed, little-endian, UInt64
    block headers), readable by ParaView and meshio. For 5,600 particles it took 1.6 ms against
    3.9 ms for meshio's binary writer, measured side by side; meshio with zlib takes about 17 ms.
    Case I writes two files at each of 181 records."""
    vtk_type, per = _VTK_CELL[cell_type]
    cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, per)
    blocks: list[bytes] = []
    offset = 0

    def array(name: Optional[str], a: np.ndarray, vtk: str, comps: int) -> str:
        nonlocal offset
        raw = np.ascontiguousarray(a).tobytes()
        blocks.append(np.uint64(len(raw)).tobytes() + raw)
        nm = f' Name="{name}"' if name else ""
        nc = f' NumberOfComponents="{comps}"' if comps > 1 or name is None else ""
        tag = f'<DataArray type="{vtk}"{nm}{nc} format="appended" offset="{offset}"/>'
        offset += 8 + len(raw)
        return tag

    def data(a: np.ndarray, name: str) -> str:
        a = np.asarray(a)
        if a.dtype.kind == "f":
            a, vtk = a.astype("<f8"), "Float64"
        else:
            a, vtk = a.astype("<i4"), "Int32"
        return array(name, a, vtk, 1 if a.ndim == 1 else a.shape[1])

    pts = array(None, np.asarray(points, dtype="<f8"), "Float64", 3)
    conn = array("connectivity", cells.astype("<i8"), "Int64", 1)
    offs = array("offsets", (np.arange(1, len(cells) + 1, dtype="<i8") * per), "Int64", 1)
    types = array("types", np.full(len(cells), vtk_type, dtype=np.uint8), "UInt8", 1)
    pdata = "".join(data(v, k) for k, v in point_data.items())
    cdata = "".join(data(v, k) for k, v in (cell_data or {}).items())
    head = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
        f'<UnstructuredGrid><Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(cells)}">\n'
        f"<Points>{pts}</Points>\n<Cells>{conn}{offs}{types}</Cells>\n"
        f"<PointData>{pdata}</PointData>\n<CellData>{cdata}</CellData>\n"
        '</Piece></UnstructuredGrid>\n<AppendedData encoding="raw">\n_'
    )
    with open(path, "wb") as f:
        f.write(head.encode("ascii"))
        for b in blocks:
            f.write(b)
        f.write(b"\n</AppendedData>\n</VTKFile>\n")


def pvd_bytes(entries: list[tuple[float, int, str]]) -> bytes:
    """The ParaView collection of ``entries`` (timestep = load, part 0 = PD, 1 = FE, file name)."""
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    for load, part, name in entries:
        lines.append(
            f'    <DataSet timestep={quoteattr(repr(load))} group="" part="{part}" file={quoteattr(name)}/>'
        )
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines).encode("utf-8")
