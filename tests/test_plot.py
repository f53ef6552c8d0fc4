"""Figures of a results directory (docs/design.md §4.3): drawn from the files alone, non-trivial, robust.

The run is synthetic (no Rust core): the paper's 76-element mesh (docs/physics.md §8.1), a PD region that
appears after the first record and grows, a crack that runs down from the top, and the paper's case I
loads (docs/physics.md §8.4: elastic limit 1.545 kN, ultimate 1.995 kN).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest

from pdnsm_rs import plot
from pdnsm_rs.output import ResultWriter

ELASTIC, ULTIMATE = 1545.0, 1995.0  # N, docs/physics.md §8.4 case I


def paper_mesh() -> tuple[np.ndarray, np.ndarray]:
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


def grid(x0: float, x1: float, dx: float = 0.004) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(x0 + dx / 2, x1, dx), np.arange(dx / 2, 0.2, dx))
    return np.column_stack([gx.ravel(), gy.ravel()])


def write_run(
    out: Path,
    loads: list[float],
    *,
    with_pd: bool = True,
    summary: dict | None = None,
    finish: bool = True,
    nan_damage: bool = False,
) -> ResultWriter:
    nodes, elems = paper_mesh()
    w = ResultWriter(out, vtk=False, fe_nodes=nodes, fe_elements=elems, title="Case I: synthetic")
    for k, p in enumerate(loads):
        x = np.zeros((0, 2))
        if with_pd and (k > 0 or len(loads) == 1):
            x = grid(0.0, 0.1) if k < len(loads) - 1 else np.vstack([grid(0.0, 0.1), grid(0.1, 0.15)])
        depth = 0.2 * np.clip((p - ELASTIC) / (ULTIMATE - ELASTIC), 0.0, 1.0)
        d = np.where((np.abs(x[:, 0] - 0.006) < 0.004) & (x[:, 1] > 0.2 - depth), 1.0, 0.05 * p / ULTIMATE)
        if nan_damage and len(d):
            d[::7] = np.nan
        w.record(
            step=500 * (k + 1),
            time=4e-3 * (k + 1),
            load=p,
            displacement=p * 1e-7 * (1 + max(0, p - ELASTIC) / 300),
            broken_bonds=10 * k,
            max_damage=float(d.max()) if len(d) else 0.0,
            substructures=int(len(x) > 0),
            pd_x=x,
            pd_u=np.zeros_like(x) if len(x) else None,
            pd_damage=d if len(x) else None,
            fe_u=np.zeros((len(nodes), 2)),
        )
    if finish:
        s = {
            "title": "Case I: synthetic",
            "method": "nsm",
            "elastic_limit_load": ELASTIC,
            "ultimate_load": ULTIMATE,
        }
        if summary is not None:
            s = summary
        w.finish(s, {})
    else:
        w.checkpoint()
        w.close()
    return w


def assert_nontrivial_png(path: Path) -> None:
    assert path.is_file()
    assert path.stat().st_size > 10_000, path.stat().st_size
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(img[..., :3].var()) > 1e-3  # not a single colour


LOADS = [300.0 * k for k in range(1, 8)]  # 0.3 .. 2.1 kN


def test_plot_results_writes_both_figures(tmp_path: Path) -> None:
    write_run(tmp_path, LOADS)
    paths = plot.plot_results(tmp_path)
    assert paths == [tmp_path / "load_displacement.png", tmp_path / "damage.png"]
    for p in paths:
        assert_nontrivial_png(p)


def test_default_snapshots_are_nearest_to_paper_loads() -> None:
    loads = np.array(LOADS)
    has = np.array([False] + [True] * 6)
    summary = {"elastic_limit_load": ELASTIC, "ultimate_load": ULTIMATE}
    picks = plot.choose_snapshots(loads, has, summary)
    # targets 1545, 1695, 1845, 1995 N -> nearest records 1500, 1800, 1800 (dropped), 2100
    assert [loads[k] for k in picks] == [1500.0, 1800.0, 2100.0]
    # no summary: from the first record with particles (600 N) to the last: targets 600, 1100,
    # 1600, 2100 N -> records 600, 1200, 1500, 2100
    picks = plot.choose_snapshots(loads, has, {})
    assert [loads[k] for k in picks] == [600.0, 1200.0, 1500.0, 2100.0]
    # explicit loads override; records without particles are never picked
    picks = plot.choose_snapshots(loads, has, summary, snapshot_loads=[0.0, 1200.0])
    assert [loads[k] for k in picks] == [600.0, 1200.0]
    assert plot.choose_snapshots(loads, np.zeros(7, bool), summary) == []


def test_events_are_marked_where_they_happened_and_frames_are_in_time_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A softening run under displacement control (docs/physics.md §1.7, §5.9): the load peaks at
    the third record, and its elastic limit (a particle at damage 0.35) happens on the falling
    branch, at the fifth. The marker sits at that record's displacement, not where the rising
    branch first carries the same load, and the damage frames run in time, not in load. The first
    bond softening is marked too (issue 25 §4)."""
    loads = [1000.0, 2000.0, 3000.0, 2500.0, 1500.0, 1000.0]  # records at steps 500, 1000, ... 3000
    events = {
        "first_softening": {"step": 499, "load": 1000.0},
        "first_failure": {"step": 1999, "load": 2500.0},
        "elastic_limit": {"step": 2499, "load": 1500.0},
    }
    summary = {
        "title": "softening",
        "control": "displacement",
        "elastic_limit_load": 1500.0,
        "first_softening_load": 1000.0,
        "first_failure_load": 2500.0,
        "ultimate_load": 3000.0,
        "peak": {"load": 3000.0, "step": 1499},
        "events": events,
    }
    write_run(tmp_path, loads, summary=summary)
    captured = _capture_figures(monkeypatch)
    plot.plot_results(tmp_path)
    curve, damage = captured
    ax = curve.axes[0]
    disp_mm = ax.get_lines()[0].get_xdata()
    marker = {
        line.get_marker(): float(line.get_xdata()[0])
        for line in ax.get_lines()[1:]
        if line.get_marker() not in (None, "None", "")
    }
    assert marker["o"] == pytest.approx(disp_mm[4])  # the elastic limit: the record of step 2500
    assert marker["v"] == pytest.approx(disp_mm[3])  # first bond broken: step 2000
    assert marker["D"] == pytest.approx(disp_mm[0])  # first bond softening: step 500
    assert marker["s"] == pytest.approx(disp_mm[2])  # the peak: step 1500
    # the old rule (where the curve first reaches 1.5 kN) is on the rising branch, elsewhere
    assert abs(marker["o"] - disp_mm[0]) > 1e-9 and marker["o"] != pytest.approx(disp_mm[1])
    panels = [a for a in damage.axes if a.get_visible() and a.get_title()]
    frame_steps = [int(a.get_title().split("step ")[1].split(")")[0]) for a in panels]
    assert frame_steps == sorted(frame_steps) and frame_steps[0] == 1500 and frame_steps[-1] == 3000
    monkeypatch.undo()
    for f in (curve, damage):
        plt.close(f)


def _capture_figures(monkeypatch: pytest.MonkeyPatch) -> list:
    """Make plot.py's ``plt.close`` keep its figures (in the returned list) for inspection."""
    figs: list = []
    monkeypatch.setattr(plot.plt, "close", figs.append)
    return figs


def test_characteristic_loads_marked_and_panels_titled(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_run(
        tmp_path,
        LOADS,
        summary={
            "title": "T",
            "elastic_limit_load": ELASTIC,
            "ultimate_load": ULTIMATE,
            "collapse_load": 2050.0,
        },
    )
    captured = _capture_figures(monkeypatch)
    plot.plot_results(tmp_path)
    curve, damage = captured
    ax = curve.axes[0]
    hlines = sorted(
        line.get_ydata()[0]
        for line in ax.get_lines()
        if len(set(np.asarray(line.get_ydata(), float))) == 1 and line.get_linestyle() == "--"
    )
    assert hlines == pytest.approx([1.545, 1.995, 2.05])  # kN
    labels = ax.get_legend_handles_labels()[1]
    assert any("elastic limit" in s and "1.545" in s for s in labels)
    assert any("ultimate" in s and "1.995" in s for s in labels)
    assert any("collapse" in s for s in labels)
    assert ax.get_title() == "T"
    # the curve itself: kN against mm
    main = ax.get_lines()[0]
    np.testing.assert_allclose(main.get_ydata(), np.array(LOADS) / 1e3)
    panels = [a for a in damage.axes if a.get_visible() and a.get_title()]
    assert [a.get_title().split(" kN")[0] for a in panels] == ["P = 1.5", "P = 1.8", "P = 2.1"]
    assert len(damage.axes) - len([a for a in damage.axes if a.get_title()]) == 1  # one shared colour bar
    monkeypatch.undo()
    for f in (curve, damage):
        plt.close(f)


def test_single_record(tmp_path: Path) -> None:
    write_run(tmp_path, [1000.0])
    paths = plot.plot_results(tmp_path)
    assert len(paths) == 2
    for p in paths:
        assert_nontrivial_png(p)


def test_fe_method_draws_only_the_curve(tmp_path: Path) -> None:
    write_run(
        tmp_path, LOADS, with_pd=False, summary={"title": "fe", "method": "fe", "elastic_limit_load": None}
    )
    paths = plot.plot_results(tmp_path)
    assert paths == [tmp_path / "load_displacement.png"]
    assert not (tmp_path / "damage.png").exists()
    assert_nontrivial_png(paths[0])


def test_nan_values_do_not_break_plots(tmp_path: Path) -> None:
    write_run(
        tmp_path,
        LOADS[:3] + [float("nan")] + LOADS[4:],
        nan_damage=True,
        summary={"title": "nan", "elastic_limit_load": float("nan"), "ultimate_load": None},
    )
    paths = plot.plot_results(tmp_path)
    assert len(paths) == 2
    for p in paths:
        assert_nontrivial_png(p)


def test_interrupted_run_without_summary(tmp_path: Path) -> None:
    write_run(tmp_path, LOADS[:4], finish=False)  # only history.csv + checkpointed snapshots.npz
    assert not (tmp_path / "summary.json").exists()
    paths = plot.plot_results(tmp_path, snapshot_loads=[900.0])
    assert len(paths) == 2
    assert_nontrivial_png(paths[0])
    assert_nontrivial_png(paths[1])


def test_not_a_results_directory(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        plot.plot_results(tmp_path)


def test_lattice_image_places_every_particle_and_refuses_off_lattice_points():
    from pdnsm_rs.plot import _lattice_image

    h = 0.002
    keys = np.array([[0, 0], [1, 0], [3, 2], [0, 2]])
    x = keys * h + np.array([0.1, -0.05])
    vals = np.array([0.1, 0.2, 0.3, 0.4])
    grid, extent = _lattice_image(x, vals, h)
    assert grid.shape == (3, 4)
    for (i, j), v in zip(keys, vals):
        assert grid[j, i] == v
    assert np.isnan(grid).sum() == 12 - 4  # the cells without a particle stay empty
    assert np.allclose(extent, (0.1 - h / 2, 0.1 + 3.5 * h, -0.05 - h / 2, -0.05 + 2.5 * h))
    jittered = x.copy()
    jittered[2, 0] += 0.3 * h
    assert _lattice_image(jittered, vals, h) is None
