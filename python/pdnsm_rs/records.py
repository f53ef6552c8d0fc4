"""The records of a run and when they are due, with the quasi-static scheme's self-sized levels
(docs/physics.md §5.8, "Self-sized levels"): :class:`Records`, a part of
:class:`pdnsm_rs.run.RunLoop`.

A record (:meth:`Records.record`) is a history.csv row, a snapshot and the .vtu files of the
model's state. With fixed levels and in the explicit scheme it is due every ``record_every`` steps,
at the stop and at ``max_steps``. With self-sized levels every level is a chunk of the run loop (``Model.advance_level``): a level
gets a record when it reaches a multiple of ``record_steps`` (``analysis.record_interval`` over the
first load's rate), when an event of the run happened in it, at the stop and at ``max_steps``; the
policy of adaptive NSM runs when it reaches a multiple of ``crack_detection.every`` steps (or a
record); and the level that is the peak so far is held (its record taken, not written) until a
later level does not pass it, then written: every run records its peak, wherever it falls.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

__all__ = ["Records"]


class Records:
    """The records' part of the run loop (module docs); the loop sets the attributes below and
    provides :meth:`chunk_end`, :meth:`checkpoint_before_post` and :meth:`post_chunk`."""

    model: Any
    writer: Any
    observer: Any
    residual_max: Optional[list[float]]
    record_every: int
    steps_limit: int
    self_sized: bool
    record_steps: Optional[float]
    level_from: int
    held: Optional[dict[str, Any]]
    stopped: bool
    step_at_post: Optional[int]

    def record(self) -> None:
        """One record of the model's state: a history.csv row, the snapshot, the .vtu files; and
        the substructures' equilibrium residuals (every free particle) into ``residual_max``."""
        self.write_record(self.record_fields())

    def write_record(self, fields: dict[str, Any]) -> None:
        """Write a record taken by :meth:`record_fields`."""
        r = fields.pop("residuals")
        if r is not None:
            if self.residual_max is None:
                self.residual_max = [float(r[0]), float(r[1])]
            else:
                self.residual_max = [max(self.residual_max[0], r[0]), max(self.residual_max[1], r[1])]
        self.writer.record(**fields)

    def record_fields(self) -> dict[str, Any]:
        """The record of the model's state now (:meth:`record`), not yet written."""
        model = self.model
        r = model.substructure_residuals()
        x, u, dmg = model.pd_fields()
        return dict(
            residuals=r,
            step=model.step,
            time=model.time,
            load=model.load,
            displacement=model.loaded_displacement,
            broken_bonds=model.broken_bonds,
            max_damage=float(dmg.max()) if len(dmg) else 0.0,
            substructures=model.n_substructures,
            pd_x=x,
            pd_u=u,
            pd_damage=dmg,
            fe_u=model.fe_u(),
            replaced=np.asarray(model.replaced(), dtype=bool),
            extra=self.observer.values(model),
        )

    def record_due(self, step: int) -> bool:
        """Whether ``step`` gets a record: every ``analysis.record_every`` steps (self-sized
        levels: the level that reaches a multiple of ``record_steps``), at the stop and at
        ``max_steps``."""
        if self.self_sized:
            return (
                self.crossed(self.record_steps, step) or self.stopped or step >= self.steps_limit or self.event_level()
            )
        return step % self.record_every == 0 or self.stopped or step >= self.steps_limit

    # ---- one chunk -------------------------------------------------------------------------------

    def chunk_end(self, step: int) -> bool:  # pragma: no cover - the loop's
        raise NotImplementedError

    def checkpoint_before_post(self) -> None:  # pragma: no cover - the loop's
        raise NotImplementedError

    def post_chunk(self) -> None:  # pragma: no cover - the loop's
        raise NotImplementedError

    def crossed(self, every: Optional[float], step: int) -> bool:
        """Self-sized levels: whether the level from :attr:`level_from` to ``step`` reached a
        multiple of ``every`` steps (every level when ``every`` is None)."""
        if every is None:
            return True
        return int(step // every) > int(self.level_from // every)

    def event_level(self) -> bool:
        """Self-sized levels: whether the level just solved is where an event of the run happened
        (first failure, elastic limit, through-crack, collapse, load drop; the peak is held,
        :meth:`end_level`)."""
        step = self.model.step - 1
        return any(
            v is not None and int(v[0]) == step for k, v in self.model.events().items() if k != "peak"
        )

    def is_new_peak(self) -> bool:
        """Whether the level just solved set the run's peak so far (the core's ``peak`` event)."""
        peak = self.model.events().get("peak")
        return peak is not None and int(peak[0]) == self.model.step - 1

    def flush_held(self) -> None:
        """Write the held peak record (:meth:`end_level`), if any."""
        if self.held is not None:
            held, self.held = self.held, None
            self.write_record(held)

    def end_level(self) -> None:
        """Self-sized levels, after every level: the record held at the peak so far is written
        once a level does not pass it (before a checkpoint, so that a restart needs nothing
        held), then the work of a chunk end when the level reached a record or a policy step,
        the stop or ``max_steps``, and a record of this level held while it is the peak so far
        and was not recorded: every run records its peak, at whatever level it falls."""
        new_peak = self.is_new_peak()
        if not new_peak:
            self.flush_held()
        recorded = False
        if self.chunk_end(self.model.step) or self.stopped or self.event_level():
            recorded = self.record_due(self.model.step)
            self.checkpoint_before_post()
            self.post_chunk()
        self.step_at_post = self.model.step
        self.held = None
        if self.is_new_peak() and not recorded:
            self.held = self.record_fields()

