"""The run loop: deck -> core model -> chunks of steps (GIL released in Rust) -> outputs.

Between chunks the loop applies the crack-detection policy (adaptive NSM), records every
``analysis.record_every`` steps, and stops as ``analysis.stop_at`` says. The core detects the
events of DESIGN.md §4.3 at the step (first bond failure, elastic limit, through-crack,
collapse) and guards the integration (non-finite values, kinetic energy above 10 x the external
work: :class:`InstabilityError` naming the step, the worst node or particle and the likely cause).

Reliability (issue 7):

- **Checkpoints** (:mod:`pdnsm_rs.checkpoint`): with ``output.checkpoint_every = K > 0`` the
  complete state is written atomically to ``<out>/checkpoint.npz`` at every K-th record step (just
  before that step's post-chunk work, which a restart redoes) and at the end of the run; on an
  interrupt it is always written. ``run(deck, resume=DIR)`` (CLI ``pdnsm run DECK --resume DIR``)
  continues from it; the results equal those of a run in one go, bit for bit.
- **Signals**: SIGINT and SIGTERM stop the run cleanly: during a chunk of steps the core checks
  for them every ``chunk`` steps (sized to ~0.5 s), otherwise at the end of the post-chunk work.
  What was recorded is written, valid, plus a last record of the interrupted step, with
  ``"interrupted": true`` and ``"signal"`` in summary.json, a checkpoint is written, and :class:`RunInterrupted` (a KeyboardInterrupt) is
  raised; the CLI exits 128 + signal number (130 SIGINT, 143 SIGTERM). A SIGKILL leaves the files
  of the last record (every one is atomic) and the last checkpoint.
- **Instability** (:class:`InstabilityError`, exit 1): the results up to the last good record are
  written (``final_state.npz`` is that record's state, summary.json holds ``error`` and
  ``instability``); the last periodic checkpoint is kept, the broken state is not saved.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from pdnsm_rs import _core
from pdnsm_rs import checkpoint as ckpt
from pdnsm_rs.build import build_model, model_config
from pdnsm_rs.errors import DeckError, InstabilityError, MeshError, PdnsmError, TimeStepError, UnsupportedError
from pdnsm_rs.output import ResultWriter
from pdnsm_rs.policy import MasterState, policy_from_deck

__all__ = ["Result", "RunInterrupted", "run"]

#: summary.json keys that describe how the run was executed, not its results (they may differ
#: between a run in one go and a resumed one).
EXECUTION_KEYS = ("wall_time_s", "threads", "resumed_from")


class RunInterrupted(KeyboardInterrupt):
    """The run was stopped by a signal (SIGINT or SIGTERM). ``exit_code`` = 128 + signal number."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        try:
            self.signame = signal.Signals(self.signum).name
        except ValueError:  # pragma: no cover
            self.signame = f"signal {self.signum}"
        super().__init__(self.signame)


@dataclass
class Result:
    """What :func:`run` returns: the summary dict, the history columns and the results path."""

    summary: dict[str, Any]
    history: dict[str, np.ndarray] = field(default_factory=dict)
    out: Optional[Path] = None


def _event_load(ev: Any) -> Optional[float]:
    return None if ev is None else float(ev[1])


def _stop_reached(ev: dict[str, Any], stop_at: str) -> bool:
    """The core's stop test (``analysis.stop_at``) on the events dict."""
    if stop_at == "through_crack":
        return ev["through_crack"] is not None or ev["collapse"] is not None
    if stop_at == "collapse":
        return ev["collapse"] is not None
    return False


def _record(writer: ResultWriter, model: "_core.Model") -> None:
    x, u, dmg = model.pd_fields()
    writer.record(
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
    )


def _progress_bar(total: int, enabled: bool, initial: int = 0):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, leave=True)


class _Signals:
    """SIGINT/SIGTERM handlers for the duration of a run (main thread only).

    While the core advances (``in_advance``) the handler raises :class:`RunInterrupted` at once:
    the core's ``check_signals`` turns it into an error between two chunks of steps, with the model
    in a consistent state. Elsewhere (recording, policy, writing) it only notes the signal, and the
    loop raises at the end of the post-chunk work, so that no file is left half-written."""

    def __init__(self) -> None:
        self.in_advance = False
        self.pending: Optional[int] = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum, frame) -> None:  # noqa: ARG002 - signal API
        if self.in_advance:
            self.in_advance = False
            raise RunInterrupted(signum)
        if self.pending is None:
            self.pending = signum

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signal.signal works only in the main thread; KeyboardInterrupt still works
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[s] = signal.signal(s, self._handler)
            except (ValueError, OSError):  # pragma: no cover - embedded interpreters
                pass

    def restore(self) -> None:
        for s, h in self._old.items():
            try:
                signal.signal(s, h)
            except (ValueError, OSError):  # pragma: no cover
                pass
        self._old.clear()

    def raise_pending(self) -> None:
        if self.pending is not None:
            s, self.pending = self.pending, None
            raise RunInterrupted(s)


def _build(deck, threads: Optional[int], overrides: Optional[dict[str, Any]]) -> "_core.Model":
    """:func:`build_model`, or with ``overrides`` merged into the core configuration (test hooks
    such as ``{"time_step": ..., "unsafe_time_step": True}``: see ``_core.Model``)."""
    if not overrides:
        return build_model(deck, threads)
    nodes, elements, cfg = model_config(deck, threads)
    cfg.update(overrides)
    try:
        return _core.Model(
            np.ascontiguousarray(nodes, dtype=np.float64), np.ascontiguousarray(elements, dtype=np.int64), cfg
        )
    except (TimeStepError, MeshError, UnsupportedError, DeckError) as e:
        raise type(e)(f"{deck.source}: {e}") from None


def _policy_state(policy: Any) -> Optional[dict[str, Any]]:
    """The policy's attributes (plain values), for the checkpoint."""
    if policy is None:
        return None
    out: dict[str, Any] = {}
    for k, v in vars(policy).items():
        if v is None or isinstance(v, (bool, int, float, str)):
            out[k] = v
        elif isinstance(v, (np.integer, np.floating)):
            out[k] = v.item()
    return out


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
    with tqdm only when ``progress`` and stderr is a terminal. ``resume`` is a results directory
    (or a checkpoint file) to continue from: it becomes the results directory unless ``out`` is
    given; the deck must be the one that wrote it (:func:`pdnsm_rs.checkpoint.deck_hash`), else
    :class:`DeckError`. ``config_overrides`` (tests only) is merged into the core configuration.

    Raises :class:`RunInterrupted` (after writing the results and a checkpoint) on SIGINT/SIGTERM
    and :class:`InstabilityError` (after writing the results up to the last good record).
    """
    a = deck.analysis
    steps_limit = int(max_steps if max_steps is not None else a.max_steps)
    every = int(a.record_every)
    ck_every = int(getattr(deck.output, "checkpoint_every", 0) or 0)
    dhash = ckpt.deck_hash(deck)
    chk: Optional[ckpt.Checkpoint] = None
    if resume is not None:
        chk = ckpt.load_checkpoint(resume)
        if chk.deck_hash != dhash:
            raise DeckError(
                f"{deck.source}: cannot resume from {chk.path}: the deck differs from the one that "
                f"wrote the checkpoint ({chk.deck or 'unknown deck'}; only output.directory and "
                f"analysis.threads may change); rerun from the start or restore the deck"
            )
        if chk.run.get("stopped"):
            raise DeckError(
                f"{chk.path}: nothing to resume: that run already stopped at step {chk.step} "
                f"(analysis.stop_at = {a.stop_at!r})"
            )
        out_dir = Path(out) if out is not None else chk.path.parent
    else:
        out_dir = Path(out) if out is not None else deck.output_dir()
    model = _build(deck, threads, config_overrides)
    policy = policy_from_deck(deck)
    s0 = deck.critical_stretch() or 0.0
    n_threads = int(threads or a.threads or os.cpu_count() or 1)
    check = policy.every if policy is not None else None
    wall_before = 0.0
    post_done = True
    if chk is not None:
        try:
            model.restore(chk.model)
        except PdnsmError as e:
            raise DeckError(f"{deck.source}: cannot resume from {chk.path}: {e}") from None
        if policy is not None and chk.run.get("policy"):
            vars(policy).update(chk.run["policy"])
        writer = ckpt.reopen_writer(
            out_dir,
            chk.writer,
            vtk=deck.output.vtk,
            fe_nodes=model.fe_nodes(),
            fe_elements=model.fe_elements(),
            title=deck.title,
        )
        wall_before = float(chk.run.get("wall_time_s", 0.0))
        post_done = bool(chk.run.get("post_done", True))
    else:
        writer = ResultWriter(
            out_dir,
            vtk=deck.output.vtk,
            fe_nodes=model.fe_nodes(),
            fe_elements=model.fe_elements(),
            title=deck.title,
        )
    resumed_from = None if chk is None else chk.step

    def chunk_end(step: int) -> bool:
        """Whether the loop of a run in one go ends a chunk at ``step`` (its post-chunk work)."""
        return step > 0 and (step % every == 0 or (check is not None and step % check == 0) or step >= steps_limit)

    def snapshot(post: bool, why: str) -> dict[str, Any]:
        return {
            "model": model.state(),
            "writer": ckpt.writer_state(writer),
            "run": {
                "post_done": post,
                "policy": _policy_state(policy),
                "reason": why,
                "wall_time_s": wall_before + (time.perf_counter() - t0),
                "steps_limit": steps_limit,
                "stopped": False,
            },
        }

    def save(snap: dict[str, Any]) -> Path:
        return ckpt.save_checkpoint(
            out_dir,
            deck_hash_=dhash,
            deck_source=str(deck.source),
            model_state=snap["model"],
            run_state=snap["run"],
            writer=snap["writer"],
        )

    fe_elements = model.fe_elements()
    # (N,) bool: master nodes with a fixed DOF (the policy's ``along_support`` rule)
    supported_nodes = np.asarray(model.fixed_dofs(), dtype=bool).reshape(-1, 2).any(axis=1)

    def post_chunk(stopped: bool) -> None:
        """After a chunk: crack-detection policy, then the record if one is due."""
        if policy is not None and not stopped:
            state = MasterState(
                step=model.step,
                load=model.load,
                element_strain=model.element_strain(),
                replaced=np.asarray(model.replaced(), dtype=bool),
                growth_candidates=np.asarray(model.growth_candidates(), dtype=np.int64),
                critical_stretch=s0,
                element_nodes=fe_elements,
                supported_nodes=supported_nodes,
            )
            chosen = policy.select(state)
            if chosen:
                model.isolate([int(e) for e in chosen])
        if model.step % every == 0 or stopped or model.step >= steps_limit:
            _record(writer, model)

    bar = _progress_bar(steps_limit, progress and sys.stderr.isatty(), initial=min(model.step, steps_limit))
    sig = _Signals()
    sig.install()
    t0 = time.perf_counter()
    interrupted: Optional[RunInterrupted] = None
    error: Optional[BaseException] = None
    stopped = False
    final_snap: Optional[dict[str, Any]] = None  # checkpoint to write at the end (pre post-chunk)
    chunk = 500
    # the step whose post-chunk work (policy, record) is done: a checkpoint taken at another step
    # makes the restart redo it
    step_at_post: Optional[int] = model.step if post_done else None

    def before_post(stopped: bool) -> None:
        """Checkpoints due at this chunk end, taken before its post-chunk work."""
        nonlocal final_snap
        if ck_every <= 0 or stopped:
            return
        if model.step % every == 0 and writer.records % ck_every == 0:
            save(snapshot(False, "periodic"))
        if model.step >= steps_limit:
            final_snap = snapshot(False, "end")

    try:
        if chk is None:
            _record(writer, model)
            step_at_post = model.step
        else:
            stopped = _stop_reached(model.events(), a.stop_at)
            if not post_done and (chunk_end(model.step) or stopped):
                before_post(stopped)
                post_chunk(stopped)
            step_at_post = model.step
        sig.raise_pending()
        while model.step < steps_limit and not stopped:
            step = model.step
            target = min(steps_limit, (step // every + 1) * every)
            if check is not None:
                target = min(target, (step // check + 1) * check)
            n = target - step
            t_adv = time.perf_counter()
            sig.in_advance = True
            try:
                done = model.advance(n, stop_at=a.stop_at, chunk=chunk)
            finally:
                sig.in_advance = False
            dt_adv = time.perf_counter() - t_adv
            if done > 0 and dt_adv > 0:  # ~0.5 s between signal checks, whatever the model size
                chunk = int(min(500, max(1, 0.5 * done / dt_adv)))
            stopped = done < n or _stop_reached(model.events(), a.stop_at)
            before_post(stopped)
            post_chunk(stopped)
            step_at_post = model.step
            if bar is not None:
                bar.update(model.step - bar.n)
                bar.set_postfix(
                    load=f"{model.load / 1e3:.3f}kN",
                    broken=model.broken_bonds,
                    subs=model.n_substructures,
                    refresh=False,
                )
            sig.raise_pending()
    except RunInterrupted as e:
        interrupted = e
        error = e
    except KeyboardInterrupt as e:  # a KeyboardInterrupt raised outside our handler
        interrupted = RunInterrupted(signal.SIGINT)
        error = e
    except PdnsmError as e:
        error = e
    finally:
        if bar is not None:
            bar.close()
    # Signals during the final writing are noted, not raised: the files must be complete.
    sig.in_advance = False
    try:
        return _finish(
            deck=deck,
            model=model,
            writer=writer,
            out_dir=out_dir,
            n_threads=n_threads,
            wall=wall_before + (time.perf_counter() - t0),
            interrupted=interrupted,
            error=error,
            stopped=stopped,
            ck_every=ck_every,
            final_snap=final_snap,
            post_done=step_at_post == model.step,
            snapshot=snapshot,
            save=save,
            resumed_from=resumed_from,
        )
    finally:
        sig.restore()


def _finish(
    *,
    deck,
    model,
    writer: ResultWriter,
    out_dir: Path,
    n_threads: int,
    wall: float,
    interrupted: Optional[RunInterrupted],
    error: Optional[BaseException],
    stopped: bool,
    ck_every: int,
    final_snap: Optional[dict[str, Any]],
    post_done: bool,
    snapshot,
    save,
    resumed_from: Optional[int],
) -> Result:
    """Write summary.json, final_state.npz, snapshots.npz, the checkpoint and the figures; re-raise
    the run's error."""
    unstable = isinstance(error, InstabilityError)
    checkpoint_path: Optional[Path] = None
    if interrupted is not None:
        # the model is consistent (the core stops between steps): resume from exactly here
        snap = snapshot(post_done, "interrupt")
        snap["run"]["signal"] = interrupted.signame
        checkpoint_path = save(snap)
        # a last record of the state at the interruption (a restart drops it: it is not in the
        # checkpoint, and the run in one go has no record at this step)
        if writer.records == 0 or int(writer.history["step"][-1]) != model.step:
            _record(writer, model)
    elif error is None and ck_every > 0:
        snap = final_snap if final_snap is not None else snapshot(post_done, "end")
        snap["run"]["stopped"] = bool(stopped)
        checkpoint_path = save(snap)
    ev = model.events()
    tc, col = ev["through_crack"], ev["collapse"]
    mode = None
    if tc is not None and (col is None or tc[0] <= col[0]):
        mode = "through_crack"
    elif col is not None:
        mode = "collapse"
    h = writer.history
    if unstable and writer.records:
        # the model's state is broken: report the last good record
        steps, final_load, final_disp = int(h["step"][-1]), float(h["load"][-1]), float(h["displacement"][-1])
        pd_nodes, broken = model.pd_nodes, int(h["broken_bonds"][-1])
    else:
        steps, final_load, final_disp = model.step, model.load, model.loaded_displacement
        pd_nodes, broken = model.pd_nodes, model.broken_bonds
    summary: dict[str, Any] = {
        "title": deck.title,
        "method": model.method,
        "steps": steps,
        "time_step": model.time_step,
        "critical_time_step": model.critical_time_step,
        "critical_time_step_fe": model.critical_time_step_fe,
        "damping": model.damping,
        "wall_time_s": wall,
        "threads": n_threads,
        "version": _core.__version__,
        "first_failure_load": _event_load(ev["first_failure"]),
        "elastic_limit_load": _event_load(ev["elastic_limit"]),
        "ultimate_load": _event_load(tc),
        "collapse_load": _event_load(col),
        "collapsed": col is not None,
        "failure_mode": mode,
        "final_load": final_load,
        "final_displacement": final_disp,
        "substructures": model.n_substructures,
        "pd_nodes": pd_nodes,
        "bonds": model.bonds,
        "broken_bonds": broken,
        "events": {k: (None if v is None else {"step": int(v[0]), "load": float(v[1])}) for k, v in ev.items()},
        "interrupted": interrupted is not None,
        "error": None if error is None or interrupted is not None else f"{type(error).__name__}: {error}",
        "deck": str(deck.source),
    }
    if interrupted is not None:
        summary["signal"] = interrupted.signame
    if unstable:
        summary["instability"] = {"step": _instability_step(error), "message": str(error)}
    if resumed_from is not None:
        summary["resumed_from"] = int(resumed_from)
    if checkpoint_path is not None:
        summary["checkpoint"] = checkpoint_path.name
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
    writer.finish(summary, final_state)
    if deck.output.plots:
        try:
            from pdnsm_rs.plot import plot_results

            plot_results(out_dir, deck.output.snapshot_loads or None)
        except Exception as e:  # a figure must never lose the results
            print(f"pdnsm: warning: plotting failed: {e}", file=sys.stderr)
    result = Result(summary=summary, history=writer.history, out=out_dir)
    if interrupted is not None:
        raise interrupted
    if error is not None:
        raise error
    return result


def _instability_step(error: BaseException) -> Optional[int]:
    """The step named by the core's message "instability at step N: ..."."""
    text = str(error)
    key = "at step "
    i = text.find(key)
    if i < 0:
        return None
    digits = ""
    for ch in text[i + len(key) :]:
        if not ch.isdigit():
            break
        digits += ch
    return int(digits) if digits else None

