"""What a run reports: ``summary.json`` (docs/design.md §4.3), and the run loop's one reading of the
core's failure events.

The core detects the events of docs/design.md §4.3 at the step (first bond failure, elastic limit,
through-crack, collapse) and stops ``Model.advance`` at ``analysis.stop_at``. Python does not
re-derive those events; it only *names* them: :class:`Failure` says which failure mode the events
show (the summary's ``failure_mode`` and ``collapsed``). Whether the run has ended at ``stop_at``
is the core's answer (``Model.stop_reached``; see :meth:`pdnsm_rs.run.RunLoop.stop_reached`).
(:mod:`pdnsm_rs.quasistatic` keeps its own through-crack test on purpose: it is the independent
reference the core is checked against.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from pdnsm_rs import _core
from pdnsm_rs.errors import InstabilityError

__all__ = ["Failure", "brief", "dynamic_peak_warning", "event_load", "format_quantity", "instability_step", "peak_summary", "run_summary"]


@dataclass(frozen=True)
class Failure:
    """The failure the core's events show: ``mode`` is ``"through_crack"`` (a crack through the
    section first, or at the same step as a collapse), ``"collapse"`` (a collapse without a
    through-crack before it) or ``None``; ``collapsed`` whether a collapse happened at all."""

    mode: Optional[str]
    collapsed: bool

    @classmethod
    def from_events(cls, ev: dict[str, Any]) -> Failure:
        """Read ``Model.events()`` (each event ``None`` or ``(step, load)``)."""
        tc, col = ev["through_crack"], ev["collapse"]
        mode = None
        if tc is not None and (col is None or tc[0] <= col[0]):
            mode = "through_crack"
        elif col is not None:
            mode = "collapse"
        return cls(mode=mode, collapsed=col is not None)


def event_load(ev: Any) -> Optional[float]:
    """The load of an event ``(step, load)``, or ``None`` if it did not happen."""
    return None if ev is None else float(ev[1])


def instability_step(error: BaseException) -> Optional[int]:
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


def peak_summary(model, peak: Any, history: dict[str, Any], names: list[str]) -> Optional[dict[str, Any]]:
    """The peak of a displacement-controlled run (docs/physics.md §5.9): its reaction (N), step,
    prescribed displacement (m), and the observations of the record that holds it (the record
    written right after the peak's step, else the nearest one; ``record_step`` says which)."""
    if peak is None:
        return None
    step, load = int(peak[0]), float(peak[1])
    out: dict[str, Any] = {
        "load": load,
        "step": step,
        "displacement": model.prescribed_displacement(step),
        "record_step": None,
        "observations": {},
    }
    # how dynamic the state was at the peak's step (explicit scheme; docs/physics.md §5.12)
    ratio = model.peak_kinetic_energy_ratio
    out["kinetic_energy_ratio"] = ratio
    out["dynamic"] = None if ratio is None else bool(ratio > _core.DYNAMIC_PEAK_RATIO)
    steps = history.get("step")
    if steps is not None and len(steps):
        k = int(abs(steps.astype("int64") - (step + 1)).argmin())
        out["record_step"] = int(steps[k])
        out["observations"] = {n: float(history[n][k]) for n in names if n in history}
    return out


def run_summary(
    *,
    deck,
    model,
    history: dict[str, Any],
    records: int,
    threads: int,
    wall: float,
    interrupted: Optional[BaseException],
    error: Optional[BaseException],
    resumed_from: Optional[int],
    checkpoint_name: Optional[str],
    residual_max: Optional[list[float]] = None,
) -> dict[str, Any]:
    """The summary.json dict of a run that ended (docs/design.md §4.3), key order as written.

    After an instability (``error`` an :class:`InstabilityError`) the model's state is broken, so
    ``steps``, ``final_load``, ``final_displacement`` and ``broken_bonds`` come from the last good
    record (``history``); ``interrupted`` is the :class:`~pdnsm_rs.signals.RunInterrupted` of a
    signal, if one stopped the run. ``residual_max`` is the largest (linearised, nonlinear)
    substructure residual over the records (docs/physics.md §5.7), None without substructures."""
    unstable = isinstance(error, InstabilityError)
    ev = model.events()
    tc, col = ev["through_crack"], ev["collapse"]
    failure = Failure.from_events(ev)
    h = history
    if unstable and records:
        # the model's state is broken: report the last good record
        steps, final_load, final_disp = int(h["step"][-1]), float(h["load"][-1]), float(h["displacement"][-1])
        pd_nodes, broken = model.pd_nodes, int(h["broken_bonds"][-1])
    else:
        steps, final_load, final_disp = model.step, model.load, model.loaded_displacement
        pd_nodes, broken = model.pd_nodes, model.broken_bonds
    control = str(model.control)
    controlled = control != "force"
    peak = peak_summary(model, ev.get("peak"), history, [ob.name for ob in deck.observe]) if controlled else None
    summary: dict[str, Any] = {
        "title": deck.title,
        "method": model.method,
        "solver": model.solver if model.n_substructures else None,
        "scheme": model.scheme,
        "steps": steps,
        "time_step": model.time_step,
        "critical_time_step": model.critical_time_step,
        "critical_time_step_fe": model.critical_time_step_fe,
        "damping": model.damping,
        "wall_time_s": wall,
        "threads": threads,
        "version": _core.__version__,
        "first_softening_load": event_load(ev.get("first_softening")),
        "first_failure_load": event_load(ev["first_failure"]),
        "elastic_limit_load": event_load(ev["elastic_limit"]),
        "control": control,
        "control_observation": deck.load[0].control if control == "observation" else None,
        # under displacement or observation control the peak load (docs/deck.md, [[load]])
        "ultimate_load": peak["load"] if peak is not None else event_load(tc),
        "through_crack_load": event_load(tc),
        "peak_load": None if peak is None else peak["load"],
        "peak_displacement": None if peak is None else peak["displacement"],
        "peak": peak,
        "load_drop_load": event_load(ev.get("load_drop")),
        "collapse_load": event_load(col),
        "collapsed": failure.collapsed,
        "failure_mode": failure.mode,
        "final_load": final_load,
        "final_displacement": final_disp,
        "substructures": model.n_substructures,
        "pd_nodes": pd_nodes,
        "bonds": model.bonds,
        "broken_bonds": broken,
        "substructure_residual_max": None if residual_max is None else residual_max[0],
        "substructure_nonlinear_residual_max": None if residual_max is None else residual_max[1],
        "events": {k: (None if v is None else {"step": int(v[0]), "load": float(v[1])}) for k, v in ev.items()},
        "interrupted": interrupted is not None,
        "error": None if error is None or interrupted is not None else f"{type(error).__name__}: {error}",
        "deck": str(deck.source),
    }
    if interrupted is not None:
        summary["signal"] = interrupted.signame  # type: ignore[attr-defined]
    if unstable:
        summary["instability"] = {"step": instability_step(error), "message": str(error)}  # type: ignore[arg-type]
    if resumed_from is not None:
        summary["resumed_from"] = int(resumed_from)
    if checkpoint_name is not None:
        summary["checkpoint"] = checkpoint_name
    return summary


# --------------------------------------------------------------------------------------------------
# the summary as a person reads it

#: The unit of a summary key, by how the key ends (loads in N, displacements in m, times in s).
_UNITS = (("_load", "N"), ("_displacement", "m"), ("_s", "s"))


def format_quantity(key: str, value: Any) -> str:
    """A summary value as a person reads it (``pdnsm run``'s line, a sweep's lines): a float to six
    significant digits with its unit, ``1549.41 N`` for a load of 1549.4099999999999; an integer
    or a word as it is. summary.json and sweep.csv keep the full precision."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    unit = next((u for end, u in _UNITS if key.endswith(end)), "")
    text = f"{value:.6g}" if isinstance(value, float) else str(value)
    return f"{text} {unit}" if unit else text


def dynamic_peak_warning(summary: dict[str, Any]) -> Optional[str]:
    """The warning of a run whose peak is dynamic (docs/physics.md §5.12): the master's kinetic
    energy at the peak's step above ``_core.DYNAMIC_PEAK_RATIO`` of the loads' work, so that the
    peak is the spike of a running crack, not the structure's; None otherwise."""
    peak = summary.get("peak")
    if not peak or not peak.get("dynamic"):
        return None
    return (
        f"the peak ({format_quantity('peak_load', peak['load'])} at step {peak['step']}) is dynamic: the "
        f"master's kinetic energy there is {peak['kinetic_energy_ratio']:.1%} of the loads' work "
        f"(above {_core.DYNAMIC_PEAK_RATIO:.0%}), so it is not the structure's peak; "
        'analysis.scheme = "quasistatic" gives the equilibrium one'
    )


def brief(summary: dict[str, Any], keys: tuple[str, ...]) -> str:
    """``key = value`` of each of ``keys`` the summary has (not None), by :func:`format_quantity`,
    joined by commas: ``steps = 1200, final_load = 1549.41 N``."""
    return ", ".join(f"{k} = {format_quantity(k, summary[k])}" for k in keys if summary.get(k) is not None)
