"""The two figures of a results directory (docs/design.md §4.3), redrawn from its files alone.

- ``load_displacement.png``: applied load (kN) against the mean displacement of the loaded nodes
  along the load direction (mm), with a softening run's first bond softening
  (``first_softening_load``), the first bond broken (``first_failure_load``), the paper's
  "ultimate elastic load" (``elastic_limit_load``), "ultimate plastic load" (``ultimate_load``, the
  peak under displacement control, labelled dynamic when it is, docs/physics.md §5.12) and, if
  any, the ``collapse_load`` of ``summary.json`` marked, each at the step where it happened.
- ``damage.png``: a grid of PD damage snapshots like the paper's Figs. 7-14 (docs/physics.md §8.4 lists the
  paper's loads), one panel per chosen record in time order, particles drawn as squares of the particle spacing
  coloured by damage (docs/physics.md §1.5, 0..1, one shared colour bar), the FE master mesh drawn lightly.

Inputs: ``history.csv`` (required), ``summary.json`` and ``snapshots.npz`` (optional: an interrupted
run may have neither). Without any PD particle (method ``fe``, or no snapshots) ``damage.png`` is
skipped, not drawn empty. Uses the Agg backend: no display needed.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from pdnsm_rs.output import HISTORY_COLUMNS, read_history, read_snapshots, read_summary  # noqa: E402

__all__ = ["choose_snapshots", "plot_damage", "plot_load_displacement", "plot_results"]

_DPI = 150
_CMAP = "jet"  # the paper's damage figures use a rainbow map; 0 = blue (intact), 1 = red


def _finite(v: Any) -> float | None:
    """A summary value as a finite float, or ``None`` (missing, null, NaN)."""
    if v is None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _displacement_at(load: np.ndarray, disp: np.ndarray, target: float) -> float | None:
    """Where the curve first reaches ``target`` (linear between records), for the marker; the last
    point if it never does, ``None`` without finite points."""
    ok = np.isfinite(load) & np.isfinite(disp)
    p, d = load[ok], disp[ok]
    if p.size == 0:
        return None
    idx = np.nonzero(p >= target)[0]
    if idx.size == 0:
        return float(d[-1])
    i = int(idx[0])
    if i == 0 or p[i] == p[i - 1]:
        return float(d[i])
    t = (target - p[i - 1]) / (p[i] - p[i - 1])
    return float(d[i - 1] + t * (d[i] - d[i - 1]))


def _event_steps(summary: dict[str, Any]) -> dict[str, int]:
    """The master step after which each marked load happened, by its summary key: an event is
    marked where it happened on the curve, not where the curve first reaches its load (after a
    peak, the elastic limit of a softening run lies on the falling branch). Under displacement
    or observation control the ``ultimate_load`` is the peak's."""
    events = summary.get("events") or {}
    controlled = summary.get("control") not in (None, "force")
    of = {
        "first_softening_load": events.get("first_softening"),
        "first_failure_load": events.get("first_failure"),
        "elastic_limit_load": events.get("elastic_limit"),
        "ultimate_load": (summary.get("peak") if controlled else events.get("through_crack")),
        "collapse_load": events.get("collapse"),
    }
    return {k: int(v["step"]) for k, v in of.items() if isinstance(v, dict) and v.get("step") is not None}


def _value_at_step(steps: np.ndarray, values: np.ndarray, step: int) -> float | None:
    """``values`` where the run stood right after master step ``step`` (the record of step + 1,
    linear between records), ``None`` without finite records."""
    ok = np.isfinite(steps) & np.isfinite(values)
    s, v = steps[ok], values[ok]
    if s.size == 0:
        return None
    order = np.argsort(s, kind="stable")
    return float(np.interp(step + 1, s[order], v[order]))


# --------------------------------------------------------------------------------------------------
# load-displacement curve
# --------------------------------------------------------------------------------------------------


def plot_load_displacement(
    history: dict[str, np.ndarray],
    summary: dict[str, Any] | None,
    path: str | os.PathLike[str],
    title: str = "",
    x: str = "displacement",
) -> Path:
    """Draw load (kN) vs loaded-node displacement (mm) with the summary's characteristic loads;
    ``x`` another history column for the abscissa (an observation, e.g. a CMOD, in mm)."""
    summary = summary or {}
    load = np.asarray(history.get("load", np.zeros(0)), dtype=np.float64)
    disp = np.asarray(history.get(x, np.zeros(0)), dtype=np.float64)
    fig, ax = plt.subplots(figsize=(7.0, 5.0), dpi=_DPI)
    if load.size:
        ax.plot(
            disp * 1e3,
            load / 1e3,
            "-",
            color="k",
            lw=1.5,
            marker="o" if load.size <= 30 else None,
            ms=3,
            label=str(summary.get("method") or "response"),
        )
    else:
        ax.text(0.5, 0.5, "no records", transform=ax.transAxes, ha="center", va="center")
    controlled = summary.get("control") == "displacement"
    peak = summary.get("peak") or {}
    # a dynamic peak (docs/physics.md §5.12) is marked as such: it is not the structure's
    peak_label = "dynamic peak (not at equilibrium)" if peak.get("dynamic") else "peak"
    marks = [
        ("first_softening_load", "first bond softening", "tab:green", "D"),
        ("first_failure_load", "first bond broken", "tab:orange", "v"),
        ("elastic_limit_load", "elastic limit", "tab:blue", "o"),
        ("ultimate_load", peak_label if controlled else "ultimate (through crack)", "tab:red", "s"),
        ("collapse_load", "collapse", "tab:purple", "^"),
    ]
    at_step = _event_steps(summary)
    steps = np.asarray(history.get("step", np.zeros(0)), dtype=np.float64)
    for key, label, color, marker in marks:
        value = _finite(summary.get(key))
        if value is None:
            continue
        ax.axhline(value / 1e3, color=color, ls="--", lw=1.0, label=f"{label}: {value / 1e3:.4g} kN")
        if key in at_step and steps.size == disp.size:
            d = _value_at_step(steps, disp, at_step[key])
        else:  # a summary without its events' steps: where the curve first reaches the load
            d = _displacement_at(load, disp, value)
        if d is not None:
            ax.plot([d * 1e3], [value / 1e3], marker=marker, color=color, ms=8, mfc="none", mew=1.8)
    if x == "displacement":
        ax.set_xlabel("displacement of the loaded node along the load (mm)")
    else:
        ax.set_xlabel(f"{x} (mm)")
    ax.set_ylabel("reaction (kN)" if controlled else "load (kN)")
    ax.set_title(title or str(summary.get("title") or "load-displacement"))
    ax.grid(True, alpha=0.3)
    ax.set_xlim(left=min(0.0, ax.get_xlim()[0]))
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------------
# damage snapshots
# --------------------------------------------------------------------------------------------------


def choose_snapshots(
    loads: np.ndarray,
    has_particles: np.ndarray,
    summary: dict[str, Any] | None,
    snapshot_loads: Sequence[float] | None = None,
    steps: np.ndarray | None = None,
) -> list[int]:
    """Record indices to draw, in time order, duplicates dropped: the records nearest to the target
    loads (N). Default targets (the paper's Figs. 7-14): the elastic limit, two loads evenly
    between, and the ultimate load (or the last record's load when there is none). Under
    displacement or observation control (the load rises, peaks and falls) the default targets are
    master steps instead, given the records' ``steps``: from the first of the first failure, the
    elastic limit and the peak to the last record, evenly. Only records that have PD particles are
    candidates."""
    loads = np.asarray(loads, dtype=np.float64)
    cand = np.nonzero(np.asarray(has_particles, dtype=bool) & np.isfinite(loads))[0]
    if cand.size == 0:
        return []
    summary = summary or {}
    if snapshot_loads is None and steps is not None and summary.get("control") not in (None, "force"):
        s = np.asarray(steps, dtype=np.float64)
        # damage frames: from the first bond broken on (a softening bond is not yet damage)
        ev = _event_steps(summary)
        first = min((v for k, v in ev.items() if k != "first_softening_load"), default=None)
        lo = float(s[cand[0]]) if first is None else float(first + 1)
        hi = float(s[cand[-1]])
        picks = []
        for t in np.linspace(min(lo, hi), hi, 4):
            k = int(cand[np.argmin(np.abs(s[cand] - t))])
            if k not in picks:
                picks.append(k)
        return sorted(picks)
    if snapshot_loads is not None:
        targets = [float(t) for t in snapshot_loads if math.isfinite(float(t))]
    else:
        last = float(loads[cand[-1]])
        lo = _finite(summary.get("elastic_limit_load"))
        hi = _finite(summary.get("ultimate_load"))
        if hi is None:
            hi = last
        if lo is None:
            lo = float(loads[cand[0]])
        lo, hi = min(lo, hi), max(lo, hi)
        targets = list(np.linspace(lo, hi, 4))
    picks: list[int] = []
    for t in targets:
        k = int(cand[np.argmin(np.abs(loads[cand] - t))])
        if k not in picks:
            picks.append(k)
    return sorted(picks)


def _spacing(x: np.ndarray) -> float:
    """Particle spacing dx: the median nearest distance along each axis of the grid (the particles
    of a substructure sit on a regular grid, docs/physics.md §8.1)."""
    best = math.inf
    for c in range(2):
        u = np.unique(np.round(x[:, c].astype(np.float64), 12))
        du = np.diff(u)
        du = du[du > 0]
        if du.size:
            best = min(best, float(np.median(du)))
    if not math.isfinite(best):
        return 1e-3
    return best


def _squares(x: np.ndarray, h: float) -> np.ndarray:
    """(N,4,2) vertices of the squares of side ``h`` centred on the particles."""
    off = 0.5 * h * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
    return x[:, None, :].astype(np.float64) + off[None, :, :]


def _lattice_image(x: np.ndarray, vals: np.ndarray, h: float, max_cells: int = 4_000_000):
    """(grid, extent) when every particle sits on one square lattice of spacing ``h`` (cells without
    a particle are NaN, drawn transparent), else None (the caller draws squares)."""
    if x.size == 0 or not (np.isfinite(h) and h > 0) or not np.all(np.isfinite(x)):
        return None
    lo = x.min(axis=0)
    k = (x - lo) / h
    ki = np.rint(k)
    if np.max(np.abs(k - ki)) > 1e-6:
        return None
    ki = ki.astype(np.int64)
    nx, ny = int(ki[:, 0].max()) + 1, int(ki[:, 1].max()) + 1
    if nx * ny > max_cells:
        return None
    grid = np.full((ny, nx), np.nan)
    grid[ki[:, 1], ki[:, 0]] = vals
    extent = (lo[0] - 0.5 * h, lo[0] + (nx - 0.5) * h, lo[1] - 0.5 * h, lo[1] + (ny - 0.5) * h)
    return grid, extent


def _grid_shape(n: int, aspect: float) -> tuple[int, int]:
    """(rows, cols) for ``n`` panels of width/height ``aspect``: tall panels side by side, wide ones
    stacked, so the figure stays roughly 2:1 with few empty slots."""
    best = (1, n)
    best_cost = math.inf
    for cols in range(1, n + 1):
        rows = math.ceil(n / cols)
        fig_aspect = cols * aspect / rows
        cost = abs(math.log(fig_aspect / 2.0)) + 0.6 * (rows * cols - n)
        if cost < best_cost:
            best, best_cost = (rows, cols), cost
    return best


def plot_damage(
    snapshots: dict[str, Any],
    picks: Sequence[int],
    path: str | os.PathLike[str],
    title: str = "",
) -> Path:
    """Draw the damage grid of the records ``picks`` (indices into ``snapshots``)."""
    xs = [np.asarray(snapshots["x"][k], dtype=np.float64) for k in picks]
    ds = [np.asarray(snapshots["damage"][k], dtype=np.float64) for k in picks]
    loads = [float(snapshots["load"][k]) for k in picks]
    steps = [int(snapshots["step"][k]) if np.isfinite(snapshots["step"][k]) else k for k in picks]
    nodes = np.asarray(snapshots["fe_nodes"], dtype=np.float64).reshape(-1, 2)
    elems = np.asarray(snapshots["fe_elements"]).reshape(-1, 4).astype(np.int64)

    # One view for every panel: the particles' extent plus a margin of master mesh around them.
    allx = np.concatenate([x for x in xs if x.size] or [np.zeros((1, 2))])
    allx = allx[np.all(np.isfinite(allx), axis=1)]
    if allx.size == 0:
        allx = np.zeros((1, 2))
    h = _spacing(allx)
    lo, hi = allx.min(axis=0) - h, allx.max(axis=0) + h
    size = hi - lo
    # Show some master mesh around the particles, but never beyond the body (+2 %).
    margin = 0.15 * float(size.max())
    body = np.vstack([allx, nodes]) if nodes.size else allx
    lo = np.maximum(lo - margin, body.min(axis=0) - 0.02 * float(size.max()))
    hi = np.minimum(hi + margin, body.max(axis=0) + 0.02 * float(size.max()))
    aspect = float((hi[0] - lo[0]) / max(hi[1] - lo[1], 1e-300))
    rows, cols = _grid_shape(len(picks), aspect)
    panel_w = min(max(3.6 * aspect, 2.0), 9.0)
    panel_h = panel_w / aspect + 0.4  # + the panel title
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(cols * panel_w + 1.2, rows * panel_h + 0.8),
        dpi=_DPI,
        squeeze=False,
        sharex=True,
        sharey=True,
        layout="constrained",
    )
    cmap = matplotlib.colormaps[_CMAP].with_extremes(bad="lightgray")
    norm = Normalize(vmin=0.0, vmax=1.0)
    mesh_lines = None
    if nodes.size and elems.size:
        quads = nodes[elems]  # (E,4,2)
        mesh_lines = np.concatenate([quads, quads[:, :1]], axis=1)
    mappable = None
    for i, ax in enumerate(axes.flat):
        if i >= len(picks):
            ax.set_visible(False)
            continue
        x, d = xs[i], ds[i]
        if mesh_lines is not None:
            ax.add_collection(LineCollection(list(mesh_lines), colors="0.6", linewidths=0.6, zorder=1))
        vals = d if d.size == x.shape[0] else np.full(x.shape[0], np.nan)
        img = _lattice_image(x, vals, h)
        if img is not None:  # particles on one lattice: an image is ~10x faster to draw than squares
            grid, extent = img
            pc = ax.imshow(grid, origin="lower", extent=extent, cmap=cmap.with_extremes(bad=(0, 0, 0, 0)),
                           norm=norm, interpolation="nearest", zorder=2)
        else:
            pc = PolyCollection(list(_squares(x, h)) if x.size else [], cmap=cmap, norm=norm,
                                edgecolors="none", zorder=2)
            pc.set_array(vals)
            ax.add_collection(pc)
        if mesh_lines is not None:  # element edges over the particles too, faintly, like the paper
            ax.add_collection(
                LineCollection(list(mesh_lines), colors="k", linewidths=0.4, alpha=0.25, zorder=3)
            )
        mappable = pc
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"P = {loads[i] / 1e3:.4g} kN (step {steps[i]})", fontsize=9)
        ax.tick_params(labelsize=7)
        if i // cols == rows - 1 or i + cols >= len(picks):
            ax.set_xlabel("x (m)", fontsize=8)
            ax.tick_params(labelbottom=True)
        if i % cols == 0:
            ax.set_ylabel("y (m)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    if mappable is not None:
        cb = fig.colorbar(mappable, ax=axes, shrink=0.9)
        cb.set_label("damage")
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------------
# entry point
# --------------------------------------------------------------------------------------------------


def plot_results(
    out_dir: str | os.PathLike[str],
    snapshot_loads: Sequence[float] | None = None,
    x: Sequence[str] | None = None,
) -> list[Path]:
    """(Re)draw ``load_displacement.png``, ``load_<name>.png`` for every observation of the
    history (docs/physics.md §5.9, e.g. ``load_cmod.png``) and ``damage.png`` in ``out_dir`` from
    its files; return the paths written. ``x`` lists the history columns to draw the load
    against instead (``displacement`` or observation names; ValueError naming an unknown one).

    ``snapshot_loads`` (N, like ``summary.json``) overrides the default damage panels (elastic limit,
    two intermediate loads, ultimate or last load); each maps to the nearest record. ``damage.png`` is
    skipped when no record has PD particles (method ``fe``) or ``snapshots.npz`` is missing. Raises
    ``FileNotFoundError`` if ``out_dir`` has no ``history.csv``.
    """
    out = Path(out_dir)
    hist_path = out / "history.csv"
    if not hist_path.exists():
        raise FileNotFoundError(f"{out}: not a results directory (no history.csv)")
    history = read_history(hist_path)
    summary = read_summary(out)
    snaps = read_snapshots(out)
    title = str((summary or {}).get("title") or (snaps or {}).get("title") or out.name)
    observed = [c for c in history if c not in HISTORY_COLUMNS]
    axes = list(x) if x else ["displacement", *observed]
    unknown = [c for c in axes if c not in ("displacement", *observed)]
    if unknown:
        raise ValueError(
            f"{out}: no history column {', '.join(map(repr, unknown))} to plot against "
            f"(columns: {', '.join(['displacement', *observed])})"
        )
    written = [plot_load_displacement(history, summary, out / f"load_{c}.png", title, x=c) for c in axes]
    if snaps is not None:
        has = np.array([x.shape[0] > 0 for x in snaps["x"]], dtype=bool)
        picks = choose_snapshots(snaps["load"], has, summary, snapshot_loads, snaps.get("step"))
        if picks:
            written.append(plot_damage(snaps, picks, out / "damage.png", title))
    return written
