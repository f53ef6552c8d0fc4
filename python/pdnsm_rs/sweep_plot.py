"""A sweep's figure, ``sweep.png``: the runs' loads against the varied parameter, and their
load-displacement curves.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pdnsm_rs.output import atomic_write, read_history
from pdnsm_rs.sweep_plan import format_value
from pdnsm_rs.sweep_table import LOAD_KEYS

__all__ = ["plot_sweep"]


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_sweep(out_dir: str | os.PathLike[str], keys: list[str], rows: list[dict[str, Any]]) -> Path:
    """``sweep.png``: left, each load of :data:`LOAD_KEYS` against the first varied key (one line
    per combination of the other keys; categories when the values are not numbers); right, the
    load-displacement curves of every run (from its history.csv), labelled by their values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    key = keys[0]
    xs_all = list(dict.fromkeys(r.get(key) for r in rows))
    numeric = _numeric(xs_all)
    pos = {v: i for i, v in enumerate(xs_all)}
    others = keys[1:]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(format_value(r.get(k)) for k in others), []).append(r)
    markers = {
        "first_softening_load": "D",
        "first_failure_load": "v",
        "elastic_limit_load": "o",
        "ultimate_load": "s",
        "collapse_load": "x",
        "final_load": "^",
    }
    for gi, (g, rs) in enumerate(groups.items()):
        tag = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in zip(others, g))
        for li, lk in enumerate(LOAD_KEYS):
            pts = [(r.get(key), r.get(lk)) for r in rs if isinstance(r.get(lk), (int, float))]
            if not pts:
                continue
            pts.sort(key=lambda p: p[0] if numeric else pos[p[0]])
            x = [p[0] if numeric else pos[p[0]] for p in pts]
            y = [p[1] / 1e3 for p in pts]
            ax.plot(x, y, marker=markers[lk], color=f"C{li}", linestyle="-" if gi == 0 else "--",
                    label=lk.replace("_", " ") + (f" ({tag})" if tag else ""))
    if not numeric:
        ax.set_xticks(range(len(xs_all)), [format_value(v) for v in xs_all])
    ax.set_xlabel(key)
    ax.set_ylabel("load (kN)")
    ax.set_title("loads of the runs")
    if ax.lines:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    for i, r in enumerate(rows):
        try:
            h = read_history(out_dir / str(r["run"]))
        except (OSError, ValueError):
            continue
        if len(h.get("load", [])) == 0:
            continue
        label = ", ".join(f"{k.split('.')[-1]}={format_value(r.get(k))}" for k in keys)
        if r.get("status") != "ok":
            label += f" ({r.get('status')})"
        ax2.plot(h["displacement"] * 1e3, h["load"] / 1e3, color=f"C{i % 10}", label=label)
    ax2.set_xlabel("loaded displacement (mm)")
    ax2.set_ylabel("load (kN)")
    ax2.set_title("load-displacement curves")
    if ax2.lines:
        ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "sweep.png"
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
    return path
