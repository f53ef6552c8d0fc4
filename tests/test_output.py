"""The results directory (docs/design.md §4.3): write a synthetic run, read every file back.

The arrays are made up (no Rust core): the paper's 76-element master mesh (docs/physics.md §8.1) and PD
particle grids whose number changes between records, as in an adaptive NSM run.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

from pdnsm_rs.output import HISTORY_COLUMNS, ResultWriter, json_safe, read_history, read_snapshots

HEADER = "step,time,load,displacement,broken_bonds,max_damage,substructures"


def paper_mesh() -> tuple[np.ndarray, np.ndarray]:
    """The 76-element, 100-node cantilever mesh of docs/physics.md §8.1."""
    xs = np.concatenate([[0.0], np.round(np.arange(0.1, 1.0001, 0.05), 10)])
    ys = np.linspace(0.0, 0.2, 5)
    nodes = np.array([[x, y] for y in ys for x in xs])
    nx = xs.size
    elems = np.array(
        [
            [j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i]
            for j in range(4)
            for i in range(nx - 1)
        ],
        dtype=np.int64,
    )
    return nodes, elems


def particle_grid(x0: float, x1: float, dx: float = 0.004) -> np.ndarray:
    """Cell-centred particles over [x0, x1] x [0, 0.2] (docs/physics.md §8.1)."""
    xi = np.arange(x0 + dx / 2, x1, dx)
    yj = np.arange(dx / 2, 0.2, dx)
    gx, gy = np.meshgrid(xi, yj)
    return np.column_stack([gx.ravel(), gy.ravel()])


def synthetic_records(nodes: np.ndarray, elems: np.ndarray, n_records: int = 4) -> list[dict]:
    """Records of a made-up run: no PD first, then one substructure, then a second (N grows)."""
    out = []
    grid1 = particle_grid(0.0, 0.1)
    grid2 = np.vstack([grid1, particle_grid(0.45, 0.55)])
    for k in range(n_records):
        load = 300.0 * (k + 1) + 0.1 + 0.2  # not exactly representable: tests full precision
        x = np.zeros((0, 2)) if k == 0 else (grid1 if k < 3 else grid2)
        depth = 0.05 * k
        dmg = np.clip((x[:, 1] - (0.2 - depth)) / 0.02, 0.0, 1.0) * (np.abs(x[:, 0] - 0.01) < 0.01)
        rep = np.zeros(elems.shape[0], dtype=bool)
        if k >= 1:
            rep[[0, 19, 38, 57]] = True
        out.append(
            dict(
                step=500 * (k + 1),
                time=500 * (k + 1) * 8e-6,
                load=load,
                displacement=1e-4 * (k + 1) ** 1.5,
                broken_bonds=np.int64(37 * k),
                max_damage=float(dmg.max()) if dmg.size else 0.0,
                substructures=0 if k == 0 else (1 if k < 3 else 2),
                pd_x=x,
                pd_u=np.column_stack([np.zeros(len(x)), -1e-5 * (k + 1) * x[:, 0]]) if len(x) else None,
                pd_damage=dmg if len(x) else None,
                fe_u=np.column_stack([np.zeros(len(nodes)), -1e-4 * (k + 1) * nodes[:, 0] ** 2]),
                replaced=rep,
            )
        )
    return out


def parse_pvd(path: Path) -> list[dict[str, str]]:
    root = ET.parse(path).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    return [ds.attrib for ds in root.iter("DataSet")]


@pytest.fixture()
def run_dir(tmp_path: Path) -> tuple[Path, list[dict], ResultWriter]:
    nodes, elems = paper_mesh()
    recs = synthetic_records(nodes, elems)
    w = ResultWriter(tmp_path / "res", vtk=True, fe_nodes=nodes, fe_elements=elems, title="Case I")
    for r in recs:
        w.record(**r)
    last = recs[-1]
    summary = {
        "title": "Case I",
        "method": "nsm",
        "steps": np.int64(2000),
        "time_step": np.float64(8e-6),
        "elastic_limit_load": np.float32(900.0),
        "ultimate_load": float("nan"),
        "collapse_load": None,
        "collapsed": np.bool_(False),
        "substructures": 2,
        "loads": np.array([1.0, 2.0]),
    }
    final = {
        "pd_x": last["pd_x"],
        "pd_u": last["pd_u"],
        "pd_damage": last["pd_damage"],
        "fe_nodes": nodes,
        "fe_u": last["fe_u"],
        "fe_elements": elems,
    }
    w.finish(summary, final)
    return tmp_path / "res", recs, w


def test_paper_mesh_counts() -> None:
    nodes, elems = paper_mesh()
    assert nodes.shape == (100, 2) and elems.shape == (76, 4)  # docs/physics.md §8.1


def test_history_csv_exact_header_and_values(run_dir) -> None:
    out, recs, w = run_dir
    text = (out / "history.csv").read_text()
    assert text.splitlines()[0] == HEADER
    data = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1, ndmin=2)
    assert data.shape == (len(recs), len(HISTORY_COLUMNS))
    for i, c in enumerate(HISTORY_COLUMNS):
        expect = np.array([float(r[c]) for r in recs])
        # exact equality: repr round-trips every float (full precision)
        np.testing.assert_array_equal(data[:, i], expect, err_msg=c)
        np.testing.assert_array_equal(w.history[c], expect, err_msg=c)
        np.testing.assert_array_equal(read_history(out)[c], expect, err_msg=c)
    assert w.history["step"].dtype == np.int64
    # genfromtxt with names agrees with the header
    g = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert g.dtype.names == HISTORY_COLUMNS


def test_history_flushed_at_every_record(tmp_path: Path) -> None:
    nodes, elems = paper_mesh()
    w = ResultWriter(tmp_path, vtk=False, fe_nodes=nodes, fe_elements=elems)
    assert (tmp_path / "history.csv").read_text() == HEADER + "\n"
    for k, r in enumerate(synthetic_records(nodes, elems), start=1):
        w.record(**r)
        # read through a separate handle while the writer still holds the file open
        with open(tmp_path / "history.csv") as f:
            rows = list(csv.reader(f))
        assert len(rows) == k + 1 and len(rows[-1]) == 7
    w.close()


def test_every_vtu_reads_back(run_dir) -> None:
    out, recs, _ = run_dir
    nodes, elems = paper_mesh()
    for k, r in enumerate(recs):
        pd = out / "fields" / f"pd_{k:06d}.vtu"
        fe = out / "fields" / f"fe_{k:06d}.vtu"
        n = len(r["pd_x"])
        if n == 0:
            assert not pd.exists()  # PD files skipped when N == 0
        else:
            m = meshio.read(pd)
            assert m.points.shape == (n, 3)
            np.testing.assert_allclose(m.points[:, :2], r["pd_x"])
            assert m.cells[0].type == "vertex" and m.cells[0].data.shape == (n, 1)
            np.testing.assert_allclose(m.point_data["damage"], r["pd_damage"])
            assert m.point_data["displacement"].shape == (n, 3)
            np.testing.assert_allclose(m.point_data["displacement"][:, :2], r["pd_u"])
            np.testing.assert_array_equal(m.point_data["displacement"][:, 2], 0.0)
        m = meshio.read(fe)
        np.testing.assert_allclose(m.points[:, :2], nodes)
        assert m.cells[0].type == "quad"
        np.testing.assert_array_equal(m.cells[0].data, elems)
        np.testing.assert_allclose(m.point_data["displacement"][:, :2], r["fe_u"])
        np.testing.assert_array_equal(m.cell_data["replaced"][0], r["replaced"].astype(int))


def test_pvd_lists_every_record(run_dir) -> None:
    out, recs, _ = run_dir
    entries = parse_pvd(out / "fields.pvd")
    expected = []
    for k, r in enumerate(recs):
        if len(r["pd_x"]):
            expected.append((r["load"], "0", f"fields/pd_{k:06d}.vtu"))
        expected.append((r["load"], "1", f"fields/fe_{k:06d}.vtu"))
    got = [(float(e["timestep"]), e["part"], e["file"]) for e in entries]
    assert got == expected
    for e in entries:
        assert (out / e["file"]).is_file()


def test_pvd_valid_after_each_record(tmp_path: Path) -> None:
    nodes, elems = paper_mesh()
    w = ResultWriter(tmp_path, vtk=True, fe_nodes=nodes, fe_elements=elems)
    count = 0
    for r in synthetic_records(nodes, elems, n_records=5):
        w.record(**r)
        count += 1 + (len(r["pd_x"]) > 0)
        entries = parse_pvd(tmp_path / "fields.pvd")  # raises if not valid XML
        assert len(entries) == count
        assert all((tmp_path / e["file"]).is_file() for e in entries)
    w.close()
    # no temporary files left behind by the atomic rewrites
    assert not [p for p in tmp_path.rglob("*.tmp")]


def test_final_state_shapes(run_dir) -> None:
    out, recs, _ = run_dir
    nodes, elems = paper_mesh()
    n = len(recs[-1]["pd_x"])
    with np.load(out / "final_state.npz") as z:
        assert z["pd_x"].shape == (n, 2)
        assert z["pd_u"].shape == (n, 2)
        assert z["pd_damage"].shape == (n,)
        assert z["fe_nodes"].shape == (100, 2)
        assert z["fe_u"].shape == (100, 2)
        assert z["fe_elements"].shape == (76, 4)
        np.testing.assert_array_equal(z["fe_elements"], elems)
        np.testing.assert_array_equal(z["pd_damage"], recs[-1]["pd_damage"])


@pytest.mark.parametrize("method", ["fe", "fullpd"])
def test_final_state_empty_arrays_keep_their_rank(tmp_path: Path, method: str) -> None:
    nodes, elems = paper_mesh()
    if method == "fe":  # master only: no PD particles
        w = ResultWriter(tmp_path, vtk=True, fe_nodes=nodes, fe_elements=elems)
        w.record(
            step=1,
            time=1e-6,
            load=0.03,
            displacement=1e-9,
            broken_bonds=0,
            max_damage=0.0,
            substructures=0,
            fe_u=np.zeros((100, 2)),
        )
        w.finish({"method": "fe"}, {"fe_nodes": nodes, "fe_u": np.zeros((100, 2)), "fe_elements": elems})
    else:  # whole body PD: no master mesh
        x = particle_grid(0.0, 0.1)
        w = ResultWriter(tmp_path, vtk=True)
        w.record(
            step=1,
            time=1e-6,
            load=0.03,
            displacement=1e-9,
            broken_bonds=0,
            max_damage=0.0,
            substructures=1,
            pd_x=x,
            pd_u=np.zeros_like(x),
            pd_damage=np.zeros(len(x)),
        )
        w.finish({"method": "fullpd"}, {})  # falls back to the last record
    with np.load(tmp_path / "final_state.npz") as z:
        n = 0 if method == "fe" else len(particle_grid(0.0, 0.1))
        m, e = (100, 76) if method == "fe" else (0, 0)
        assert z["pd_x"].shape == (n, 2) and z["pd_u"].shape == (n, 2) and z["pd_damage"].shape == (n,)
        assert (
            z["fe_nodes"].shape == (m, 2) and z["fe_u"].shape == (m, 2) and z["fe_elements"].shape == (e, 4)
        )
    entries = parse_pvd(tmp_path / "fields.pvd")
    assert [e["part"] for e in entries] == (["1"] if method == "fe" else ["0"])


def test_summary_round_trips_json_safe(run_dir) -> None:
    out, _, _ = run_dir
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    s = json.loads(text)
    assert s["title"] == "Case I" and s["method"] == "nsm"
    assert s["steps"] == 2000 and isinstance(s["steps"], int)
    assert s["time_step"] == 8e-6
    assert s["elastic_limit_load"] == 900.0
    assert s["ultimate_load"] is None  # NaN -> null
    assert s["collapse_load"] is None
    assert s["collapsed"] is False
    assert s["loads"] == [1.0, 2.0]


def test_json_safe_conversions() -> None:
    got = json_safe({1: np.int32(3), "a": (np.float64(-np.inf), np.float16(0.5)), "p": Path("x/y")})
    assert got == {"1": 3, "a": [None, 0.5], "p": "x/y"}
    with pytest.raises(TypeError):
        json_safe({"bad": object()})


def test_snapshots_npz(run_dir) -> None:
    out, recs, _ = run_dir
    with np.load(out / "snapshots.npz", allow_pickle=False) as z:
        np.testing.assert_allclose(z["load"], [r["load"] for r in recs])
        np.testing.assert_array_equal(z["step"], [r["step"] for r in recs])
        assert z["fe_nodes"].shape == (100, 2) and z["fe_elements"].shape == (76, 4)
        for k, r in enumerate(recs):
            n = len(r["pd_x"])
            assert z[f"x_{k}"].shape == (n, 2)
            assert z[f"damage_{k}"].shape == (n,)
            np.testing.assert_allclose(z[f"x_{k}"], r["pd_x"], rtol=1e-6)  # float32
        assert str(z["title"]) == "Case I"
    s = read_snapshots(out)
    assert s is not None and [x.shape[0] for x in s["x"]] == [len(r["pd_x"]) for r in recs]


def test_checkpoint_writes_snapshots_mid_run(tmp_path: Path) -> None:
    nodes, elems = paper_mesh()
    recs = synthetic_records(nodes, elems)
    w = ResultWriter(tmp_path, vtk=False, fe_nodes=nodes, fe_elements=elems)
    for k, r in enumerate(recs[:3], start=1):
        w.record(**r)
        w.checkpoint()
        with np.load(tmp_path / "snapshots.npz") as z:
            assert z["load"].shape == (k,)
            assert f"x_{k - 1}" in z and f"x_{k}" not in z
    assert not (tmp_path / "fields.pvd").exists()  # vtk=False
    w.close()


def test_bad_shapes_raise_and_leave_files_untouched(tmp_path: Path) -> None:
    nodes, elems = paper_mesh()
    w = ResultWriter(tmp_path, vtk=True, fe_nodes=nodes, fe_elements=elems)
    good = synthetic_records(nodes, elems)[1]
    w.record(**good)
    before = (tmp_path / "history.csv").read_text()
    bad_cases = [
        dict(good, pd_damage=good["pd_damage"][:-1]),
        dict(good, pd_u=None),
        dict(good, pd_x=good["pd_x"][:, :1]),
        dict(good, fe_u=None),
        dict(good, fe_u=np.zeros((99, 2))),
        dict(good, replaced=np.zeros(75, dtype=bool)),
        dict(good, step=1.5),
    ]
    for bad in bad_cases:
        with pytest.raises(ValueError):
            w.record(**bad)
    assert (tmp_path / "history.csv").read_text() == before
    assert w.records == 1
    with pytest.raises(ValueError):
        ResultWriter(tmp_path / "b", fe_nodes=nodes, fe_elements=elems + 100)
    w.finish({})
    with pytest.raises(RuntimeError):
        w.record(**good)


def test_stale_files_of_a_previous_run_are_removed(tmp_path: Path) -> None:
    nodes, elems = paper_mesh()
    recs = synthetic_records(nodes, elems)
    w = ResultWriter(tmp_path, fe_nodes=nodes, fe_elements=elems)
    for r in recs:
        w.record(**r)
    w.finish({"title": "old"})
    (tmp_path / "damage.png").write_bytes(b"old")
    w2 = ResultWriter(tmp_path, fe_nodes=nodes, fe_elements=elems)
    assert not (tmp_path / "summary.json").exists() and not (tmp_path / "damage.png").exists()
    assert not list((tmp_path / "fields").glob("*.vtu"))
    w2.record(**recs[0])
    assert len(parse_pvd(tmp_path / "fields.pvd")) == 1
    w2.close()


def test_sigkilled_run_stays_readable(tmp_path: Path) -> None:
    """A writer killed with SIGKILL between records leaves history.csv, fields.pvd and the .vtu
    files it lists valid."""
    out = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_output import paper_mesh, synthetic_records
        from pdnsm_rs.output import ResultWriter
        nodes, elems = paper_mesh()
        w = ResultWriter({str(out)!r}, fe_nodes=nodes, fe_elements=elems)
        for r in synthetic_records(nodes, elems, n_records=3):
            w.record(**r)
        w.checkpoint()
        os.kill(os.getpid(), signal.SIGKILL)
        """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    if os.name == "posix":
        assert proc.returncode == -signal.SIGKILL, proc.stderr
    h = read_history(out)
    assert h["step"].tolist() == [500, 1000, 1500]
    entries = parse_pvd(out / "fields.pvd")
    assert len(entries) == 5
    for e in entries:
        meshio.read(out / e["file"])
    with np.load(out / "snapshots.npz") as z:
        assert z["load"].shape == (3,)
    assert not (out / "summary.json").exists()
    assert math.isfinite(h["load"][-1])


def test_the_writer_checks_its_directory_before_the_first_file(tmp_path: Path):
    """check_output_dir runs where the files are written: a directory that cannot be made is a
    DeckError (CLI exit 2) naming it, and nothing is left behind."""
    from pdnsm_rs.errors import DeckError

    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(DeckError, match="the output directory is a file"):
        ResultWriter(blocker)
    with pytest.raises(DeckError, match=f"{blocker / 'out'}: cannot create the output directory"):
        ResultWriter(blocker / "out")
    w = ResultWriter(tmp_path / "ok")
    w.close()
    assert sorted(p.name for p in (tmp_path / "ok").iterdir()) == ["fields", "history.csv"], "the probe removed"
