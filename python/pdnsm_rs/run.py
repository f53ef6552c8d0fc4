"""The run loop: deck -> core model -> chunks of steps (GIL released in Rust) -> outputs.

:func:`run` is the API (``pdnsm_rs.run``, CLI ``pdnsm run``); :class:`RunLoop` is the loop, one
method per step of it, in the order a run takes them:

1. **build or resume** (:class:`RunLoop` construction): the core model from the deck, the
   crack-detection policy, the results writer; or all three restored from a checkpoint;
2. **start** (:meth:`RunLoop.start`): the first record (step 0), or on a resume the post-chunk
   work the checkpoint left undone;
3. **one chunk** (:meth:`RunLoop.run_chunk`), until ``analysis.max_steps`` or the stop:
   :meth:`~RunLoop.advance_chunk` (the core steps to the next record or policy step, GIL
   released, checking signals every ``chunk`` steps), :meth:`~RunLoop.stop_reached` (asks the
   core: it stops ``advance`` at ``analysis.stop_at``), :meth:`~RunLoop.checkpoint_before_post`,
   :meth:`~RunLoop.post_chunk` (:meth:`~RunLoop.apply_policy`, then :meth:`~RunLoop.record` if
   one is due);
4. **finish** (:meth:`RunLoop.finish`): the last checkpoint, summary.json
   (:func:`pdnsm_rs.summary.run_summary`), final_state.npz, snapshots.npz, the figures; the
   run's error or signal re-raised (:meth:`RunLoop.execute` catches them).

The core detects the events of docs/design.md §4.3 at the step (first bond failure, elastic limit,
through-crack, collapse) and guards the integration (non-finite values, kinetic energy above 10 x
the external work: :class:`InstabilityError` naming the step, the worst node or particle and the
likely cause).

Reliability (issue 7):

- **Checkpoints** (:mod:`pdnsm_rs.checkpoint`): with ``output.checkpoint_every = K > 0`` the
  complete state is written atomically to ``<out>/checkpoint.npz`` at every K-th record step (just
  before that step's post-chunk work, which a restart redoes) and at the end of the run; on an
  interrupt it is always written. ``run(deck, resume=DIR)`` (CLI ``pdnsm run DECK --resume DIR``)
  continues from it; the results equal those of a run in one go, bit for bit.
- **Signals** (:mod:`pdnsm_rs.signals`): SIGINT and SIGTERM stop the run cleanly: during a
  chunk of steps the core checks for them every ``chunk`` steps (sized to ~0.5 s), otherwise at
  the end of the post-chunk work. What was recorded is written, valid, plus a last record of the
  interrupted step, with ``"interrupted": true`` and ``"signal"`` in summary.json, a checkpoint is
  written, and :class:`RunInterrupted` (a KeyboardInterrupt) is raised; the CLI exits 128 + signal
  number (130 SIGINT, 143 SIGTERM). A SIGKILL leaves the files of the last record (every one is
  atomic) and the last checkpoint.
- **Instability** (:class:`InstabilityError`, exit 1): the results up to the last good record are
  written (``final_state.npz`` is that record's state, summary.json holds ``error`` and
  ``instability``); the last periodic checkpoint is kept, the broken state is not saved.
"""

from __future__ import annotations

import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from pdnsm_rs import checkpoint as ckpt
from pdnsm_rs import mpi
from pdnsm_rs.build import build_model, in_file_tags
from pdnsm_rs.errors import DeckError, InstabilityError, OutputError, PdnsmError
from pdnsm_rs.files import check_output_dir
from pdnsm_rs.observe import Observer
from pdnsm_rs.output import ResultWriter, write_summary
from pdnsm_rs.records import Records
from pdnsm_rs.policy import MasterState, policy_from_deck
from pdnsm_rs.progress import progress_bar, show_steps
from pdnsm_rs.signals import RunInterrupted, SignalGuard
from pdnsm_rs.summary import dynamic_peak_warning, run_summary

__all__ = ["Result", "RunInterrupted", "RunLoop", "check_output_dir", "run"]

#: summary.json keys that describe how the run was executed, not its results (they may differ
#: between a run in one go and a resumed one).
EXECUTION_KEYS = ("wall_time_s", "threads", "resumed_from", "ranks")

#: Steps per call into the core at the start of a run, between two signal checks; adapted to
#: ~0.5 s of stepping after every chunk (:meth:`RunLoop.advance_chunk`).
FIRST_SIGNAL_CHUNK = 500


@dataclass
class Result:
    """What :func:`run` returns: the summary dict, the history columns and the results path."""

    summary: dict[str, Any]
    history: dict[str, np.ndarray] = field(default_factory=dict)
    out: Optional[Path] = None


def run(
    deck,
    out: str | os.PathLike[str] | None = None,
    progress: bool = True,
    threads: Optional[int] = None,
    max_steps: Optional[int] = None,
    resume: str | os.PathLike[str] | None = None,
    config_overrides: Optional[dict[str, Any]] = None,
) -> Result:
    """Run a deck; write the results directory; return a :class:`Result`.

    ``out`` overrides ``output.directory``; ``threads`` overrides ``analysis.threads``;
    ``max_steps`` overrides ``analysis.max_steps`` (examples as tests). Progress goes to stderr
    with tqdm only when ``progress`` and stderr is a terminal, or in a notebook
    (:mod:`pdnsm_rs.progress`). ``resume`` is a results directory
    (or a checkpoint file) to continue from: it becomes the results directory unless ``out`` is
    given; the deck must be the one that wrote it (:func:`pdnsm_rs.checkpoint.deck_hash`), else
    :class:`DeckError`. ``config_overrides`` (tests only) is merged into the core configuration.

    Raises :class:`RunInterrupted` (after writing the results and a checkpoint) on SIGINT/SIGTERM
    and :class:`InstabilityError` (after writing the results up to the last good record).
    """
    loop = RunLoop(
        deck, out=out, threads=threads, max_steps=max_steps, resume=resume, config_overrides=config_overrides
    )
    return loop.execute(progress=progress)


class RunLoop(Records):
    """One run of a deck, its steps as methods (see the module docstring for their order).

    Construction builds the model, the policy and the results writer (or restores them from the
    checkpoint ``resume``) and writes nothing but the empty results directory; :meth:`execute`
    runs the whole loop. A test can instead call :meth:`start`, :meth:`run_chunk`,
    :meth:`record`, :meth:`stop_reached` ... one by one and look at :attr:`model` and
    :attr:`writer` in between (then :meth:`finish` to close the files).

    State the loop keeps between its steps: :attr:`stopped` (the stop ``analysis.stop_at`` was
    reached), :attr:`step_at_post` (the step whose post-chunk work, policy and record, is done: a
    checkpoint taken at another step makes the restart redo it), :attr:`final_snapshot` (the
    end-of-run checkpoint, taken before the last post-chunk work) and :attr:`chunk` (steps between
    two signal checks)."""

    def __init__(
        self,
        deck,
        *,
        out: str | os.PathLike[str] | None = None,
        threads: Optional[int] = None,
        max_steps: Optional[int] = None,
        resume: str | os.PathLike[str] | None = None,
        config_overrides: Optional[dict[str, Any]] = None,
    ) -> None:
        a = deck.analysis
        self.deck = deck
        self.stop_at: str = a.stop_at
        self.steps_limit = int(max_steps if max_steps is not None else a.max_steps)
        self.record_every = int(a.record_every)
        #: self-sized quasi-static levels (docs/physics.md §5.8): every level is a chunk, records at
        #: the levels that reach a multiple of ``record_steps`` (None: every level), at the peak
        #: and at the stop
        self.self_sized = bool(deck.self_sized_levels)
        self.record_steps: Optional[float] = deck.record_steps if self.self_sized else None
        #: self-sized levels: the step the last level started from (whether it reached a record
        #: or a policy step), the record held while its level is the peak so far, and the counts
        #: of levels (accepted, solved again)
        self.level_from = 0
        self.held: Optional[dict[str, Any]] = None
        self.level_counts = [0, 0]
        self.checkpoint_every = int(getattr(deck.output, "checkpoint_every", 0) or 0)
        self.deck_hash = ckpt.deck_hash(deck)
        self.resumed: Optional[ckpt.Checkpoint] = None if resume is None else ckpt.to_resume(resume, deck, self.deck_hash)
        if out is not None:
            self.out_dir = Path(out)
        elif self.resumed is not None:
            self.out_dir = self.resumed.path.parent
        else:
            self.out_dir = deck.output_dir()
        # MPI (issue 15): every rank runs this loop; rank 0 writes into out_dir, the others into a
        # scratch directory removed by finish(); each rank defaults to one thread.
        self.world = mpi.init()
        self.root = self.world is None or self.world.root
        self.scratch: Optional[Path] = None
        if not self.root:
            self.scratch = Path(tempfile.mkdtemp(prefix=f"pdnsm-rank{self.world.rank}-"))
            self.out_dir = self.scratch
        if self.world is not None and threads is None and not a.threads:
            threads = 1
        self.model = build_model(deck, threads, config_overrides)
        if self.world is not None and self.world.size > 1:
            self.model.distribute()
        self.policy = policy_from_deck(deck)
        self.critical_stretch = deck.critical_stretch() or 0.0
        self.threads = int(threads or a.threads or os.cpu_count() or 1)
        #: steps between two calls of the policy (``crack_detection.every``), None without one
        self.policy_every: Optional[int] = self.policy.every if self.policy is not None else None
        self.wall_before = 0.0  # wall time of the run before its checkpoint
        #: the largest (linearised, nonlinear) substructure residual over the records so far
        self.residual_max: Optional[list[float]] = None
        #: the deck's ``[[observe]]`` entries (history columns of their own)
        self.observer = Observer(deck.observe)
        post_done = True
        if self.resumed is not None:
            post_done = self._restore(self.resumed)
        else:
            self.writer = ResultWriter(
                self.out_dir,
                vtk=deck.output.vtk and self.root,
                fe_nodes=self.model.fe_nodes(),
                fe_elements=self.model.fe_elements(),
                title=deck.title,
                extra_columns=self.observer.names,
            )
        self.resumed_from: Optional[int] = None if self.resumed is None else self.resumed.step
        self.fe_elements = self.model.fe_elements()
        # (N,) bool: master nodes with a fixed DOF (the policy's ``along_support`` rule)
        self.supported_nodes = np.asarray(self.model.fixed_dofs(), dtype=bool).reshape(-1, 2).any(axis=1)
        self.signals = SignalGuard()
        self.bar: Any = None
        self.chunk = FIRST_SIGNAL_CHUNK
        self.stopped = False
        self.final_snapshot: Optional[dict[str, Any]] = None
        self.step_at_post: Optional[int] = self.model.step if post_done else None
        self.t0 = time.perf_counter()  # reset by execute()

    # ---- build or resume -------------------------------------------------------------------------

    def _restore(self, chk: ckpt.Checkpoint) -> bool:
        """Restore the model, the policy, the writer and the wall time from ``chk``; returns
        whether the post-chunk work of the checkpoint's step was done."""
        try:
            self.model.restore(chk.model)
        except PdnsmError as e:
            raise DeckError(f"{self.deck.source}: cannot resume from {chk.path}: {e}") from None
        if self.policy is not None and chk.run.get("policy"):
            vars(self.policy).update(chk.run["policy"])
        if chk.run.get("level_from") is not None:
            self.level_from = int(chk.run["level_from"])
        if chk.run.get("level_counts") is not None:
            self.level_counts = [int(v) for v in chk.run["level_counts"]]
        if chk.run.get("residual_max") is not None:
            self.residual_max = [float(v) for v in chk.run["residual_max"]]
        self.writer = ckpt.reopen_writer(
            self.out_dir,
            chk.writer,
            vtk=self.deck.output.vtk and self.root,
            fe_nodes=self.model.fe_nodes(),
            fe_elements=self.model.fe_elements(),
            title=self.deck.title,
            extra_columns=self.observer.names,
        )
        self.wall_before = float(chk.run.get("wall_time_s", 0.0))
        return bool(chk.run.get("post_done", True))

    # ---- where chunks end ------------------------------------------------------------------------

    @property
    def post_done(self) -> bool:
        """Whether the post-chunk work (policy, record) of the model's current step is done."""
        return self.step_at_post == self.model.step

    def chunk_end(self, step: int) -> bool:
        """Whether the loop of a run in one go ends a chunk at ``step`` (its post-chunk work)."""
        if self.self_sized:
            return step > 0 and (
                self.crossed(self.record_steps, step)
                or (self.policy_every is not None and self.crossed(self.policy_every, step))
                or step >= self.steps_limit
            )
        every, check = self.record_every, self.policy_every
        return step > 0 and (
            step % every == 0 or (check is not None and step % check == 0) or step >= self.steps_limit
        )

    def next_target(self) -> int:
        """The step the next chunk ends at: the next record step, the next policy step or
        ``max_steps``, whichever comes first."""
        step, every, check = self.model.step, self.record_every, self.policy_every
        target = min(self.steps_limit, (step // every + 1) * every)
        if check is not None:
            target = min(target, (step // check + 1) * check)
        return target

    def advance_chunk(self) -> tuple[int, int]:
        """Advance the core to :meth:`next_target` (GIL released in Rust; signals checked every
        :attr:`chunk` steps, which is then re-sized to ~0.5 s of stepping). The core stops early at
        ``analysis.stop_at``. Returns (steps asked, steps done)."""
        if self.self_sized:
            # one level of the controller's size (the core is not split into signal chunks:
            # a level's size must not depend on the machine's speed)
            self.level_from = self.model.step
            redone = self.model.levels_redone
            done = int(self.model.advance_level(self.steps_limit))
            self.level_counts[0] += 1
            self.level_counts[1] += int(self.model.levels_redone - redone)
            return done, done
        n = self.next_target() - self.model.step
        t_adv = time.perf_counter()
        if self.world is not None and self.world.size > 1:
            done = self._advance_ranks(n)
        else:
            self.signals.in_advance = True
            try:
                done = self.model.advance(n, stop_at=self.stop_at, chunk=self.chunk)
            finally:
                self.signals.in_advance = False
        dt_adv = time.perf_counter() - t_adv
        if done > 0 and dt_adv > 0:  # ~0.5 s between signal checks, whatever the model size
            self.chunk = int(min(500, max(1, 0.5 * done / dt_adv)))
            if self.world is not None and self.world.size > 1:
                self.chunk = int(self.world.from_root(self.chunk))  # the same checks on every rank
        return n, done

    def _advance_ranks(self, n: int) -> int:
        """:meth:`advance_chunk` over MPI ranks: the core advances ``chunk`` steps at a time with
        signals only noted, then the ranks agree whether any of them got one (so that every rank
        stops after the same step: the exchange of each step needs all of them) and stop together,
        raising :class:`RunInterrupted` for it. Returns the steps done."""
        assert self.world is not None
        done = 0
        while done < n:
            k = min(self.chunk, n - done)
            did = int(self.model.advance(k, stop_at=self.stop_at, chunk=k))
            done += did
            if did < k:
                break
            pending = [p for p in self.world.all_gather(self.signals.pending) if p is not None]
            if pending:
                self.signals.pending = None
                raise RunInterrupted(pending[0])
            if self.model.stop_reached(self.stop_at):
                break
        return done

    def stop_reached(self, asked: int = 0, done: int = 0) -> bool:
        """Whether the run has reached ``analysis.stop_at``: the core's answer.

        The core stops ``Model.advance`` at the step of the stop, so fewer steps done than asked
        is its answer; when the stop fell on the last step asked (or on a resumed state, where
        nothing was asked) ``Model.stop_reached`` applies the same test (``Events::reached``)."""
        return done < asked or self.model.stop_reached(self.stop_at)

    def checkpoint_before_post(self) -> None:
        """Checkpoints due at this chunk end, taken before its post-chunk work: every
        ``output.checkpoint_every``-th record, and at ``max_steps`` the end-of-run one (written by
        :meth:`finish`). None at the stop: that run is over."""
        if self.checkpoint_every <= 0 or self.stopped:
            return
        due = self.crossed(self.record_steps, self.model.step) if self.self_sized else self.model.step % self.record_every == 0
        if due and self.writer.records % self.checkpoint_every == 0:
            self.save(self.snapshot(False, "periodic"))
        if self.model.step >= self.steps_limit:
            self.final_snapshot = self.snapshot(False, "end")

    def apply_policy(self) -> list[int]:
        """The crack-detection policy on the master's state (docs/physics.md §5.4 step 5): isolate the
        elements it selects into substructures; returns them.

        In the quasi-static scheme a level at which elements were isolated is solved again with
        them (``Model.resolve_level``), and the policy asked again (its growth proposals: the
        strain criterion is checked once per step), until it selects nothing: a crack that ran
        into a collar during the level goes on into the new PD elements within the same level,
        so that every record is an equilibrium that no linear element holds back
        (docs/physics.md §5.8, "Growth within a level")."""
        model = self.model
        assert self.policy is not None
        isolated: list[int] = []
        while True:
            state = MasterState.of(
                model, self.critical_stretch, self.fe_elements, self.supported_nodes,
                stress=getattr(self.policy, "needs_stress", False),
            )
            chosen = self.policy.select(state)
            if not chosen or model.isolate([int(e) for e in chosen]) == 0:
                return isolated
            isolated.extend(chosen)
            if model.scheme != "quasistatic":
                return isolated
            model.resolve_level()
            self.stopped = self.stopped or bool(model.stop_reached(self.stop_at))

    def post_chunk(self) -> None:
        """After a chunk: the crack-detection policy (not after the stop), then the record if one
        is due."""
        if self.policy is not None and not self.stopped:
            self.apply_policy()
        if self.record_due(self.model.step):
            self.record()

    def end_chunk(self) -> None:
        """The work at a chunk end: checkpoints, then the post-chunk work, which is then done."""
        self.checkpoint_before_post()
        self.post_chunk()
        self.step_at_post = self.model.step

    def start(self) -> None:
        """Before the first chunk: the record of step 0, or on a resume the post-chunk work that
        the checkpoint's step still needs (and the stop test of the restored state)."""
        if self.resumed is None:
            self.record()
            self.step_at_post = self.model.step
            return
        self.stopped = self.stop_reached()
        if self.self_sized and not self.post_done:
            self.end_level()
        elif not self.post_done and (self.chunk_end(self.model.step) or self.stopped):
            self.end_chunk()
        self.step_at_post = self.model.step

    def run_chunk(self) -> None:
        """One chunk: advance, the stop test, the chunk-end work, the progress bar, and a signal
        noted meanwhile raised."""
        asked, done = self.advance_chunk()
        self.stopped = self.stop_reached(asked, done)
        if self.self_sized:
            self.end_level()
        else:
            self.end_chunk()
        self.show_progress()
        self.raise_pending()

    def raise_pending(self) -> None:
        """Raise :class:`RunInterrupted` for a signal noted outside the core's advance; over MPI
        ranks when any rank noted one, so that all of them stop after the same step."""
        if self.world is not None and self.world.size > 1:
            pending = [p for p in self.world.all_gather(self.signals.pending) if p is not None]
            if pending:
                self.signals.pending = pending[0]
        self.signals.raise_pending()

    def run_chunks(self) -> None:
        """:meth:`start`, then chunks until ``max_steps`` or the stop."""
        self.start()
        self.raise_pending()
        while self.model.step < self.steps_limit and not self.stopped:
            self.run_chunk()

    def show_progress(self) -> None:
        """Update the tqdm bar, if there is one."""
        show_steps(self.bar, self.model)

    # ---- checkpoints -----------------------------------------------------------------------------

    def wall_time(self) -> float:
        """Wall time of the run so far (before the checkpoint it resumed from, plus since then)."""
        return self.wall_before + (time.perf_counter() - self.t0)

    def snapshot(self, post: bool, why: str) -> dict[str, Any]:
        """The state to checkpoint now: model, results written so far, the loop's own state."""
        return {
            "model": self.model.state(),
            "writer": ckpt.writer_state(self.writer),
            "run": {
                "post_done": post,
                "policy": ckpt.policy_state(self.policy),
                "reason": why,
                "wall_time_s": self.wall_time(),
                "steps_limit": self.steps_limit,
                "stopped": False,
                "residual_max": self.residual_max,
                **(
                    {"level_from": self.level_from, "level_counts": list(self.level_counts)}
                    if self.self_sized
                    else {}
                ),
            },
        }

    def save(self, snap: dict[str, Any]) -> Path:
        """Write ``snap`` (from :meth:`snapshot`) to ``<out>/checkpoint.npz`` (rank 0 only: every
        rank holds the whole state between two advances)."""
        if not self.root:
            return self.out_dir / "checkpoint.npz"
        return ckpt.save_checkpoint(
            self.out_dir,
            deck_hash_=self.deck_hash,
            deck_source=str(self.deck.source),
            model_state=snap["model"],
            run_state=snap["run"],
            writer=snap["writer"],
        )

    # ---- the whole run ---------------------------------------------------------------------------

    def execute(self, progress: bool = True) -> Result:
        """Run the loop with the signal handlers and the progress bar, then :meth:`finish`.

        A signal (:class:`RunInterrupted`, or a KeyboardInterrupt from elsewhere) or a core error
        (:class:`PdnsmError`, e.g. an instability) ends the loop; :meth:`finish` writes the
        results and re-raises it."""
        m = self.model
        self.bar = progress_bar(self.steps_limit, progress, initial=min(m.step, self.steps_limit))
        self.signals.install()
        self.t0 = time.perf_counter()
        interrupted: Optional[RunInterrupted] = None
        error: Optional[BaseException] = None
        try:
            self.run_chunks()
        except RunInterrupted as e:
            interrupted = e
            error = e
        except KeyboardInterrupt as e:  # a KeyboardInterrupt raised outside our handler
            interrupted = RunInterrupted(signal.SIGINT)
            error = e
        except PdnsmError as e:
            error = in_file_tags(e, self.deck)
        except OSError as e:  # a results file could not be written (a full disk): stop cleanly
            error = OutputError(e.filename, self.model.step, e)
        finally:
            if self.bar is not None:
                self.bar.close()
        # Signals during the final writing are noted, not raised: the files must be complete.
        self.signals.in_advance = False
        try:
            return self.finish(interrupted, error)
        finally:
            self.signals.restore()

    def finish(self, interrupted: Optional[RunInterrupted] = None, error: Optional[BaseException] = None) -> Result:
        """Write the checkpoint, summary.json, final_state.npz, snapshots.npz and the figures;
        re-raise the run's error (``interrupted`` first).

        After a failed write (:class:`OutputError`, e.g. a full disk) no checkpoint is written
        (the last good one stays: the state at the failed write is half recorded), the other files
        are written when there is room, and at least summary.json with the error is tried; a
        write that fails here turns the run's outcome into that :class:`OutputError`."""
        model, writer = self.model, self.writer
        wall = self.wall_time()
        post_done = self.post_done
        checkpoint_path: Optional[Path] = None
        try:
            if isinstance(error, OutputError):
                pass
            elif interrupted is not None:
                # the model is consistent (the core stops between steps): resume from exactly here
                self.flush_held()
                snap = self.snapshot(post_done, "interrupt")
                snap["run"]["signal"] = interrupted.signame
                checkpoint_path = self.save(snap)
                # a last record of the state at the interruption (a restart drops it: it is not in
                # the checkpoint, and the run in one go has no record at this step)
                if writer.records == 0 or int(writer.history["step"][-1]) != model.step:
                    self.record()
            elif error is None and self.checkpoint_every > 0:
                snap = self.final_snapshot if self.final_snapshot is not None else self.snapshot(post_done, "end")
                snap["run"]["stopped"] = bool(self.stopped)
                checkpoint_path = self.save(snap)
        except OSError as e:
            error, interrupted = OutputError(e.filename, model.step, e), None
        unstable = isinstance(error, InstabilityError)

        def summary_now() -> dict[str, Any]:
            s = run_summary(
                deck=self.deck,
                model=model,
                history=writer.history,
                records=writer.records,
                threads=self.threads,
                wall=wall,
                interrupted=interrupted,
                error=error,
                resumed_from=self.resumed_from,
                checkpoint_name=None if checkpoint_path is None else checkpoint_path.name,
                residual_max=self.residual_max,
            )
            if self.self_sized:
                s["levels"] = {
                    "mode": "self-sized",
                    "tolerance": float(self.deck.analysis.level_tolerance),
                    "levels": int(self.level_counts[0]),
                    "redone": int(self.level_counts[1]),
                }
            if self.world is not None:
                s["ranks"] = self.world.size
            return s

        summary = summary_now()
        if (why := dynamic_peak_warning(summary)) is not None:
            print(f"pdnsm: warning: {why}", file=sys.stderr)
        if unstable:
            final_state = None  # the writer falls back to the last record
        else:
            x, u, dmg = model.pd_fields()
            final_state = {
                "pd_x": x,
                "pd_u": u,
                "pd_damage": dmg,
                "fe_nodes": model.fe_nodes(),
                "fe_u": model.fe_u(),
                "fe_elements": model.fe_elements(),
            }
        try:
            writer.finish(summary, final_state)
        except OSError as e:
            writer.close()
            if not isinstance(error, OutputError):
                error, interrupted = OutputError(e.filename, model.step, e), None
                summary = summary_now()
            self._write_summary_only(summary)
        if self.scratch is not None:
            import shutil

            shutil.rmtree(self.scratch, ignore_errors=True)
        elif self.deck.output.plots and not isinstance(error, OutputError):
            try:
                from pdnsm_rs.plot import plot_results

                plot_results(self.out_dir, self.deck.output.snapshot_loads or None)
            except Exception as e:  # a figure must never lose the results
                print(f"pdnsm: warning: plotting failed: {e}", file=sys.stderr)
        result = Result(summary=summary, history=writer.history, out=self.out_dir)
        if interrupted is not None:
            raise interrupted
        if error is not None:
            raise error
        return result

    def _write_summary_only(self, summary: dict[str, Any]) -> None:
        """summary.json alone (after a failed write at the end), if there is room for it."""
        try:
            write_summary(self.out_dir, summary)
        except OSError as e:
            print(f"pdnsm: warning: summary.json not written either: {e.strerror or e}", file=sys.stderr)
