"""The run loop: deck -> core model -> chunks of steps (GIL released in Rust) -> outputs.

Between chunks the loop applies the crack-detection policy (adaptive NSM), records every
``analysis.record_every`` steps, and stops as ``analysis.stop_at`` says. The core detects the
events of DESIGN.md §4.3 at the step (first bond failure, elastic limit, through-crack,
collapse). Ctrl-C (KeyboardInterrupt) stops at the next chunk boundary: what was recorded is
written, valid, with ``"interrupted": true`` in summary.json, and the exception propagates (the
CLI exits 130). An :class:`InstabilityError` is handled the same way and re-raised (exit 1).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from pdnsm_rs import _core
from pdnsm_rs.build import build_model
from pdnsm_rs.errors import PdnsmError
from pdnsm_rs.output import ResultWriter
from pdnsm_rs.policy import MasterState, policy_from_deck


@dataclass
class Result:
    """What :func:`run` returns: the summary dict, the history columns and the results path."""

    summary: dict[str, Any]
    history: dict[str, np.ndarray] = field(default_factory=dict)
    out: Optional[Path] = None


def _event_load(ev: Any) -> Optional[float]:
    return None if ev is None else float(ev[1])


def _record(writer: ResultWriter, model: "_core.Model") -> None:
    x, u, dmg = model.pd_fields()
    writer.record(
        step=model.step,
        time=model.step * model.time_step,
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


def _progress_bar(total: int, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, unit="step", dynamic_ncols=True, leave=True)


def run(
    deck,
    out: str | os.PathLike[str] | None = None,
    progress: bool = True,
    threads: Optional[int] = None,
    max_steps: Optional[int] = None,
) -> Result:
    """Run a deck; write the results directory; return a :class:`Result`.

    ``out`` overrides ``output.directory``; ``threads`` overrides ``analysis.threads``;
    ``max_steps`` overrides ``analysis.max_steps`` (examples as tests). Progress goes to stderr
    with tqdm only when ``progress`` and stderr is a terminal.
    """
    a = deck.analysis
    out_dir = Path(out) if out is not None else deck.output_dir()
    steps_limit = int(max_steps if max_steps is not None else a.max_steps)
    model = build_model(deck, threads)
    policy = policy_from_deck(deck)
    s0 = deck.critical_stretch() or 0.0
    n_threads = int(threads or a.threads or os.cpu_count() or 1)
    writer = ResultWriter(
        out_dir,
        vtk=deck.output.vtk,
        fe_nodes=model.fe_nodes(),
        fe_elements=model.fe_elements(),
        title=deck.title,
    )
    every = a.record_every
    check = policy.every if policy is not None else None
    bar = _progress_bar(steps_limit, progress and sys.stderr.isatty())
    t0 = time.perf_counter()
    interrupted = False
    error: Optional[BaseException] = None
    stopped = False
    try:
        _record(writer, model)
        while model.step < steps_limit and not stopped:
            step = model.step
            target = min(steps_limit, (step // every + 1) * every)
            if check is not None:
                target = min(target, (step // check + 1) * check)
            n = target - step
            done = model.advance(n, stop_at=a.stop_at)
            stopped = done < n
            if policy is not None and not stopped:
                state = MasterState(
                    step=model.step,
                    load=model.load,
                    element_strain=model.element_strain(),
                    replaced=np.asarray(model.replaced(), dtype=bool),
                    growth_candidates=np.asarray(model.growth_candidates(), dtype=np.int64),
                    critical_stretch=s0,
                )
                chosen = policy.select(state)
                if chosen:
                    model.isolate([int(e) for e in chosen])
            if model.step % every == 0 or stopped or model.step >= steps_limit:
                _record(writer, model)
            if bar is not None:
                bar.update(model.step - bar.n)
                bar.set_postfix(
                    load=f"{model.load / 1e3:.3f}kN",
                    broken=model.broken_bonds,
                    subs=model.n_substructures,
                    refresh=False,
                )
    except KeyboardInterrupt as e:
        interrupted = True
        error = e
    except PdnsmError as e:
        error = e
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    ev = model.events()
    tc, col = ev["through_crack"], ev["collapse"]
    mode = None
    if tc is not None and (col is None or tc[0] <= col[0]):
        mode = "through_crack"
    elif col is not None:
        mode = "collapse"
    summary: dict[str, Any] = {
        "title": deck.title,
        "method": model.method,
        "steps": model.step,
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
        "final_load": model.load,
        "final_displacement": model.loaded_displacement,
        "substructures": model.n_substructures,
        "pd_nodes": model.pd_nodes,
        "bonds": model.bonds,
        "broken_bonds": model.broken_bonds,
        "events": {k: (None if v is None else {"step": int(v[0]), "load": float(v[1])}) for k, v in ev.items()},
        "interrupted": interrupted,
        "error": None if error is None or interrupted else f"{type(error).__name__}: {error}",
        "deck": str(deck.source),
    }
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
    if error is not None:
        raise error
    return result
