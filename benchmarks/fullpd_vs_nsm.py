"""The method's payoff (issue 6, Performance 3): full PD of the case I beam vs PD-NSM.

Both models come from the same deck (``examples/case1.toml``), the full-PD one with
``analysis.method = "fullpd"`` (the whole 1.0 x 0.2 m beam as one PD body, 50,000 particles plus
the clamp's fixed layer), at equal settings: the same load increment per step (0.03 N), one ADR
iteration per step, the same time step (the NSM one, written into both decks; full PD's ADR does
not use it), the same stop rule and failure criteria. Because both apply the same load per step,
"the same load level" is "the same step".

* per-step cost: ``build_model(deck, threads)`` then ``Model.advance(n)`` timed, for 1 and 2
  threads, ``--repeats`` times interleaved (no Python in the loop, no records);
* ``--full``: both decks run end to end with the CLI (``pdnsm run``, records, VTK and plots as the
  deck says) to the deck's stop, side by side; wall times, events and the crack result compared:
  the final damage of the PD-NSM substructure against the full-PD particles at the same places.
  Without ``--full`` the full-PD end-to-end time is the per-step cost times the steps, labelled
  ``extrapolated``.

Prints one JSON object. ``--smoke``: a few steps of each (tests/test_benchmarks.py).

    .venv/bin/python benchmarks/fullpd_vs_nsm.py [--repeats 3] [--full] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Optional

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import ROOT, deck_text, emit, interleaved, machine, run_cli, stats  # noqa: E402

import numpy as np  # noqa: E402

import pdnsm_rs  # noqa: E402
from pdnsm_rs.deck import parse_deck  # noqa: E402


def equal_deck_text(deck: Path, method: str, dt: float, max_steps: Optional[int] = None) -> str:
    """The deck as ``method`` with ``analysis.time_step = dt`` (equal settings for both)."""
    text = deck_text(deck, max_steps=max_steps, method=method)
    text, n = re.subn(r"(?m)^\[analysis\]\s*$", f"[analysis]\ntime_step = {dt!r}", text)
    if n != 1:
        raise SystemExit(f"{deck}: no [analysis] table")
    return text


def per_step(text: str, source: str, threads: int, steps: int, warm: int) -> dict[str, Any]:
    """Build the model, advance ``warm`` steps, then time ``steps`` steps of ``Model.advance``."""
    t0 = time.perf_counter()
    model = pdnsm_rs.build_model(parse_deck(text, source=source, base_dir=ROOT / "examples"), threads=threads)
    build = time.perf_counter() - t0
    model.advance(warm)
    t1 = time.perf_counter()
    model.advance(steps)
    dt = time.perf_counter() - t1
    return {
        "build_s": build,
        "seconds_per_step": dt / steps,
        "pd_nodes": model.pd_nodes,
        "bonds": model.bonds,
        "time_step": model.time_step,
        "method": model.method,
    }


def converged_per_step(text: str, source: str, tol: float, steps: int, threads: int) -> dict[str, Any]:
    """Seconds per load step when every step's ADR runs to ``tol`` (docs/physics.md §5.5): the cost of
    a converged (quasi-static) answer. The first step (from rest) is excluded."""
    t = text.replace(
        "adr_iterations = 1",
        f"adr_iterations = 1\nadr_tolerance = {tol!r}\nadr_max_iterations = 1000000",
        1,
    )
    model = pdnsm_rs.build_model(parse_deck(t, source=source, base_dir=ROOT / "examples"), threads=threads)
    model.advance(2)
    t0 = time.perf_counter()
    model.advance(steps)
    return {"tolerance": tol, "steps": steps, "seconds_per_load_step": (time.perf_counter() - t0) / steps}


def crack_comparison(nsm_dir: Path, full_dir: Path, thresholds=(0.2, 0.35, 0.5)) -> dict[str, Any]:
    """Final damage of the NSM substructure vs the full-PD particles at the same positions."""
    a = np.load(nsm_dir / "final_state.npz")
    b = np.load(full_dir / "final_state.npz")
    xa, da, xb, db = a["pd_x"], a["pd_damage"], b["pd_x"], b["pd_damage"]
    if len(xa) == 0 or len(xb) == 0:
        return {"available": False}
    h = float(np.min(np.abs(np.diff(np.unique(np.round(xa[:, 0], 12))))))
    def key(x: np.ndarray) -> zip:
        return zip(np.round(x[:, 0] / h).astype(np.int64), np.round(x[:, 1] / h).astype(np.int64))

    ka = dict(zip(key(xa), range(len(xa))))
    ib, ia = [], []
    for j, k in enumerate(key(xb)):
        i = ka.get(k)
        if i is not None:
            ib.append(j)
            ia.append(i)
    ia_, ib_ = np.array(ia), np.array(ib)
    out: dict[str, Any] = {
        "available": True,
        "matched_particles": len(ia),
        "nsm_particles": len(xa),
        "fullpd_particles": len(xb),
        "by_threshold": {},
    }
    outside = np.ones(len(xb), dtype=bool)
    outside[ib_] = False
    for t in thresholds:
        ma, mb = da[ia_] >= t, db[ib_] >= t
        union = int(np.sum(ma | mb))
        out["by_threshold"][str(t)] = {
            "damaged_nsm": int(ma.sum()),
            "damaged_fullpd_same_region": int(mb.sum()),
            "damaged_fullpd_outside_region": int(np.sum(db[outside] >= t)),
            "in_one_not_other": int(np.sum(ma ^ mb)),
            "disagreement_over_union": (float(np.sum(ma ^ mb)) / union) if union else 0.0,
        }
    return out


def figure(result: dict[str, Any], path: Path) -> None:
    """Left: milliseconds per step by method and threads; right: end-to-end wall (measured or
    extrapolated)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(8.0, 3.6), dpi=120)
    ps = result["per_step"]
    threads = list(ps["nsm"])
    w = 0.38
    for k, m in enumerate(("nsm", "fullpd")):
        med = [ps[m][t]["seconds_per_step"]["median"] * 1e3 for t in threads]
        xs = [i + (k - 0.5) * w for i in range(len(threads))]
        ax1.bar(xs, med, w, label="PD-NSM" if m == "nsm" else "full PD")
        for x, v in zip(xs, med):
            ax1.text(x, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
    ax1.set_xticks(range(len(threads)), [f"{t} thread{'s' if t != '1' else ''}" for t in threads])
    ax1.set_ylabel("ms per step")
    ax1.set_title(f"per step (ratio {result['per_step_ratio_best']:.1f}x)", fontsize=9)
    ax1.legend(fontsize=8)
    if "end_to_end" in result:
        e = result["end_to_end"]["runs"]
        vals, lab = [e["nsm"]["wall_s"], e["fullpd"]["wall_s"]], "measured, pdnsm run"
    else:
        x = result["extrapolated_to_deck_steps"]
        vals, lab = [x["nsm_s"], x["fullpd_s"]], "extrapolated"
    ax2.bar(["PD-NSM", "full PD"], vals, color=["tab:blue", "tab:orange"])
    for i, v in enumerate(vals):
        ax2.text(i, v, f"{v:.1f} s", ha="center", va="bottom", fontsize=8)
    ax2.set_ylabel("wall time [s]")
    ax2.set_title(f"case I end to end ({lab}): {vals[1] / vals[0]:.1f}x", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--deck", type=Path, default=ROOT / "examples" / "case1.toml")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--nsm-steps", type=int, default=3000, help="timed steps per NSM measurement")
    ap.add_argument("--fullpd-steps", type=int, default=300, help="timed steps per full-PD measurement")
    ap.add_argument("--full", action="store_true", help="also run both decks end to end (CLI)")
    ap.add_argument("--full-threads", type=int, default=None, help="threads of the end-to-end runs")
    ap.add_argument("--max-steps", type=int, default=None, help="cap analysis.max_steps of the full runs")
    ap.add_argument("--keep", type=Path, default=None, help="keep the end-to-end results here")
    ap.add_argument("--converged", type=float, default=None, metavar="TOL",
                    help="also time load steps with ADR to this tolerance (both methods)")
    ap.add_argument("--converged-steps", type=int, default=3)
    ap.add_argument("--figure", type=Path, default=None, help="write the comparison figure (PNG)")
    ap.add_argument("--smoke", action="store_true")
    a = ap.parse_args(argv)
    threads = [int(t) for t in a.threads.split(",") if t.strip()]
    warm = 50
    if a.smoke:
        a.repeats, a.nsm_steps, a.fullpd_steps, threads, warm = 1, 20, 3, [1], 2
        if a.full and a.max_steps is None:
            a.max_steps = 20
    if a.repeats < 1 or a.nsm_steps < 1 or a.fullpd_steps < 1 or any(t < 1 for t in threads):
        raise SystemExit("--repeats, --*-steps and --threads must be positive")
    env = machine()
    deck = a.deck.resolve()
    base_deck = parse_deck(deck_text(deck), source=str(deck), base_dir=deck.parent)
    nsm_model = pdnsm_rs.build_model(base_deck, threads=1)
    dt = float(nsm_model.time_step)
    deck_steps = int(base_deck.analysis.max_steps)
    del nsm_model
    texts = {m: equal_deck_text(deck, m, dt) for m in ("nsm", "fullpd")}
    n_steps = {"nsm": a.nsm_steps, "fullpd": a.fullpd_steps}
    by_config = interleaved(  # threads, then method
        a.repeats,
        [(t, m) for t in threads for m in ("nsm", "fullpd")],
        lambda c: per_step(texts[c[1]], str(deck), c[0], n_steps[c[1]], warm),
    )
    raw = {m: {t: by_config[(t, m)] for t in threads} for m in texts}
    result: dict[str, Any] = {
        "benchmark": "fullpd_vs_nsm",
        "smoke": a.smoke,
        "repeats": a.repeats,
        "machine": env,
        "deck": str(a.deck),
        "equal_settings": {
            "time_step": dt,
            "load_increment_N_per_step": "from the deck (same for both)",
            "adr_iterations_per_step": "from the deck (same for both)",
            "stop_at": "from the deck (same for both)",
        },
        "per_step": {},
    }
    for m in texts:
        result["per_step"][m] = {}
        for t in threads:
            rs = raw[m][t]
            result["per_step"][m][str(t)] = {
                "seconds_per_step": stats([r["seconds_per_step"] for r in rs]),
                "build_s": stats([r["build_s"] for r in rs]),
                "timed_steps": n_steps[m],
                "pd_nodes": rs[0]["pd_nodes"],
                "bonds": rs[0]["bonds"],
            }
    best = {
        m: min(result["per_step"][m][str(t)]["seconds_per_step"]["median"] for t in threads) for m in texts
    }
    result["per_step_ratio_best"] = best["fullpd"] / best["nsm"]
    result["per_step_ratio_by_threads"] = {
        str(t): result["per_step"]["fullpd"][str(t)]["seconds_per_step"]["median"]
        / result["per_step"]["nsm"][str(t)]["seconds_per_step"]["median"]
        for t in threads
    }
    steps_total = a.max_steps or deck_steps
    result["extrapolated_to_deck_steps"] = {
        "label": "extrapolated: per-step median x steps (stepping only, no records/VTK/plots)",
        "steps": steps_total,
        "nsm_s": best["nsm"] * steps_total,
        "fullpd_s": best["fullpd"] * steps_total,
    }
    if a.converged is not None:
        ct = min(threads, key=lambda t: result["per_step"]["fullpd"][str(t)]["seconds_per_step"]["median"])
        conv = {m: converged_per_step(texts[m], str(deck), a.converged, a.converged_steps, ct) for m in texts}
        for m in conv:
            one = result["per_step"][m][str(ct)]["seconds_per_step"]["median"]
            conv[m]["adr_iterations_per_load_step_approx"] = conv[m]["seconds_per_load_step"] / one
        conv["ratio"] = conv["fullpd"]["seconds_per_load_step"] / conv["nsm"]["seconds_per_load_step"]
        conv["threads"] = ct
        conv["label"] = "measured: ADR to tolerance every load step, elastic range, first step excluded"
        result["converged"] = conv
    if a.full:
        fp = result["per_step"]["fullpd"]
        ft = a.full_threads or min(threads, key=lambda t: fp[str(t)]["seconds_per_step"]["median"])
        with tempfile.TemporaryDirectory(prefix="pdnsm_fullpd_") as tmp:
            base = a.keep.resolve() if a.keep else Path(tmp)
            base.mkdir(parents=True, exist_ok=True)
            runs = {}
            for m in ("nsm", "fullpd"):
                p = base / f"deck_{m}.toml"
                p.write_text(equal_deck_text(deck, m, dt, max_steps=a.max_steps), encoding="utf-8")
                runs[m] = run_cli(p, base / f"out_{m}", ft)
            e2e = {
                m: {
                    "wall_s": r["wall_s"],
                    "loop_s": r["summary"]["wall_time_s"],
                    "max_rss_mb": r["max_rss_mb"],
                    "user_s": r["user_s"],
                    "summary": r["summary"],
                }
                for m, r in runs.items()
            }
            result["end_to_end"] = {
                "label": "measured: pdnsm run, one run each, side by side",
                "threads": ft,
                "runs": e2e,
                "wall_ratio": runs["fullpd"]["wall_s"] / runs["nsm"]["wall_s"],
                "loop_ratio": e2e["fullpd"]["loop_s"] / e2e["nsm"]["loop_s"],
                "same_final_load": e2e["fullpd"]["summary"]["final_load"]
                == e2e["nsm"]["summary"]["final_load"],
                "crack": crack_comparison(base / "out_nsm", base / "out_fullpd"),
            }
    result["target_ratio"] = 8.0
    if a.figure is not None:
        figure(result, a.figure)
        result["figure"] = str(a.figure)
    result["machine"]["loadavg_end"] = list(os.getloadavg())
    emit(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
