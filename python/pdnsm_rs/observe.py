"""Observations of a run (deck ``[[observe]]``, docs/physics.md §5.9): gauges and deflections.

An observation is a history.csv column of its own, named by the deck:

- a **gauge** (``from`` and ``to``): the change of the distance between two points of the
  structure, |x_to + u_to − x_from − u_from| − |x_to − x_from| (m), positive when they move apart:
  a crack-mouth opening displacement (CMOD) or a clip gauge;
- a **deflection** (``from`` and ``direction``): the displacement of one point along the unit
  direction (m).

The displacement at a point is the core's (``Model.displacements_at``): the PD field where a PD
region holds the point (the nearest free particle, so that a gauge across a crack sees the
crack), else the master's field.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Observer"]


class Observer:
    """The deck's observations, evaluated on a model: :attr:`names` in deck order and
    :meth:`values` at the model's current state."""

    def __init__(self, observe: list[Any]) -> None:
        self.names: tuple[str, ...] = tuple(ob.name for ob in observe)
        pts: list[list[float]] = []
        self._rows: list[tuple[int, int, np.ndarray]] = []  # (row of from, row of to or -1, dir)
        for ob in observe:
            pts.append([float(c) for c in ob.from_])
            i = len(pts) - 1
            if ob.to is not None:
                pts.append([float(c) for c in ob.to])
                self._rows.append((i, len(pts) - 1, np.zeros(2)))
            else:
                d = np.asarray(ob.direction, dtype=np.float64)
                self._rows.append((i, -1, d / np.hypot(d[0], d[1])))
        self._points = np.asarray(pts, dtype=np.float64).reshape(-1, 2)

    def values(self, model: Any) -> dict[str, float]:
        """Every observation at the model's current state (m), by name."""
        if not self.names:
            return {}
        u = np.asarray(model.displacements_at(self._points), dtype=np.float64)
        x = self._points
        out: dict[str, float] = {}
        for name, (i, j, d) in zip(self.names, self._rows):
            if j >= 0:
                out[name] = float(np.hypot(*(x[j] + u[j] - x[i] - u[i])) - np.hypot(*(x[j] - x[i])))
            else:
                out[name] = float(u[i] @ d)
        return out
