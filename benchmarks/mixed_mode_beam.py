"""The mixed-mode beam (examples/mixed_mode_beam.toml; issue 14 item 5, docs/validation.md §9): the
variants of one deck, their peak loads against the tests' band, their crack paths against each
other, and the load-CMOD figure with the band drawn.

    python benchmarks/mixed_mode_beam.py [--figure docs/figures/mixed_mode_beam.png]   # hours: the bilinear ones ~40 min each
    python benchmarks/mixed_mode_beam.py --smoke                                        # ~20 s
    python benchmarks/mixed_mode_beam.py --only nsm_bilinear --levels 260               # softening bonds
    python benchmarks/mixed_mode_beam.py --only nsm,nsm_explicit_equilibrium,nsm_explicit_adr \
        --explicit-rates 1e-8,3e-9,1e-9,3e-10                                          # both solvers

Variants (each a `pdnsm run` of the example with some keys changed, in a child process):

- ``nsm``: the example (NSM, PD region given up front, quasi-static levels of load-point
  displacement, the default equilibrium solver);
- ``nsm_cmod``: the same controlled by its CMOD (1e-7 m per level) instead of the load point;
- ``nsm_fine``: the same at half the spacing (0.625 mm, horizon 3 dx): the convergence check;
- ``pdfem``: the conventional PD-FE coupling on the same region;
- ``nsm_adaptive``: only the elements the notch crosses are PD at the start (only PD can hold a
  notch); the master's strain criterion isolates the rest as the crack comes (adaptive NSM);
- ``*_bilinear``: the same with softening bonds (``bond_law = "bilinear"``, ft = 3.5 MPa), when the
  core has them;
- ``nsm_full_depth``, ``pdfem_full_depth``: the PD region taken up to the top face, so that the
  load point is a punch of PD particles (the particles within a horizon of the load node, held
  at the prescribed displacement) as in full PD;
- ``nsm_pd_supports``: the same with the pin and the roller in small PD regions of their own, held
  on the same particles as full PD holds them (only the bulk, FE or PD, differs);
- ``nsm_pd_supports_cmod``: the same controlled by its CMOD, the load a force through a rigid
  plate (``plate = true``) on the load point's particles;
- ``fullpd``: full PD over the beam, its pin, roller and load point held on the particles within
  a horizon of their nodes (docs/physics.md §5.11);
- ``fullpd_cmod``: the same controlled by its CMOD, the load a force through a rigid plate;
- ``nsm_levels_1e-7``: the example on levels of 1e-7 m instead of 3e-7 m (the quasi-static peak
  is the last level that holds, so finer levels bracket the equilibrium peak more tightly);
- ``nsm_explicit_equilibrium``, ``nsm_explicit_adr``, ``pdfem_explicit_equilibrium``: the explicit
  scheme (``analysis.scheme = "explicit"``, the default damping 2 omega_1) with the load point
  pushed down by ``--explicit-rates`` m per master step (default 1e-9: 259 first periods to the
  quasi-static peak, docs/validation.md §9.4), the substructure at equilibrium every step or the
  paper's one ADR iteration per step; ``nsm_explicit_adr_converged``: ADR iterated every step to
  ``adr_tolerance = 1e-3`` (at most 300 iterations, docs/physics.md §5.5);
  ``nsm_adaptive_explicit_equilibrium``, ``nsm_adaptive_explicit_adr``: adaptive NSM (as
  ``nsm_adaptive``) in the explicit scheme with each solver; ``nsm_explicit_*_bilinear``: the
  same with softening bonds. With several rates
  every explicit variant runs at each, and the report adds, per variant, the straight line
  through the two slowest rates' peaks taken to rate 0 (an extrapolation, labelled so).
  ``--cost-steps N`` instead runs each explicit variant for N steps only (before the first
  bond breaks at the default rate) and reports its run loop's time per master step.
  ``nsm_explicit_adr_converged`` (~4 min at 1e-8, 45 min at 1e-9) and
  ``nsm_explicit_equilibrium_bilinear`` (hours) run only when ``--only`` names them.

The tests' band of peak loads, 4.89-5.41 kN, is the envelope of the experimental load-CMOD curves of
Garcia-Alvarez, Gettu & Carol (2012, Sadhana 37(1) 187-205), typed in here from the paper.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any, Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import CLI, apply, deck_dict, dump_toml, emit, machine, near_fraction, progress, run_child  # noqa: E402

from pdnsm_rs.output import read_history, read_snapshots  # noqa: E402
from pdnsm_rs.deck_schema import DECK_KEYS  # noqa: E402

#: The tests' band of peak loads (N): Garcia-Alvarez, Gettu & Carol (2012), Sadhana 37(1) 187-205.
BAND = (4890.0, 5410.0)

HAS_BILINEAR = "peridynamics.bond_law" in DECK_KEYS
HAS_MATERIAL_STRENGTH = "peridynamics.tensile_strength_of" in DECK_KEYS
#: The softening laws compared, by variant suffix: the issue's bilinear law (s0 = ft/E), the same
#: with ft the material's strength, and the concrete law (Petersson's two branches, ft the
#: material's strength; docs/physics.md §1.7, docs/decisions.md "Softening bonds").
SOFT_LAWS: dict[str, dict] = {
    "_bilinear": {"bond_law": "bilinear", "tensile_strength": 3.5e6},
    "_bilinear_material": {"bond_law": "bilinear", "tensile_strength": 3.5e6, "tensile_strength_of": "material"},
    "_concrete": {"bond_law": "trilinear", "tensile_strength": 3.5e6, "tensile_strength_of": "material"},
}
#: Variant suffixes of the bond laws, longest first (each variant is compared within its law).
LAW_SUFFIXES = tuple(sorted({f"{law}{c}" for law in SOFT_LAWS for c in ("_coarse", "")}, key=len, reverse=True))

#: The example's load, controlled by its CMOD gauge instead of the load point (docs/physics.md §5.10).
CMOD_LOAD = {"box": [0.125, 0.08, 0.125, 0.08], "direction": [0.0, -1.0], "displacement_increment": 1e-7,
             "control": "cmod"}

#: The explicit variants' load-point rate (m per master step) unless ``--explicit-rates`` says
#: otherwise: 1e-9 m at dt = 1.398e-6 s is 0.72 mm/s, 106,500 steps (259 first periods) to the
#: quasi-static peak's 1.065e-4 m (docs/validation.md §9.4).
EXPLICIT_RATE = 1e-9

#: The explicit variants' travel of the load point (m) before ``max_steps`` stops them: past the
#: example's 0.18 mm, since a slow ADR region peaks later (docs/validation.md §9.4).
EXPLICIT_TRAVEL = 3e-4

#: The explicit variants' record interval as travel of the load point (m): the quasi-static levels'.
EXPLICIT_RECORD = 3e-7

#: Explicit variants too long for the default set: they run only when ``--only`` names them.
OPT_IN = ("nsm_explicit_adr_converged", "nsm_explicit_equilibrium_bilinear")

#: Adaptive NSM's start: only the elements the notch crosses are PD (only PD can hold a notch).
NOTCH_ONLY = {"substructure": [{"box": [0.0625, 0.0, 0.0875, 0.02]}],
              "crack_detection": {"enabled": True, "growth": True}}

#: The explicit variants by name: method, solver, further [peridynamics] keys, further changes.
EXPLICIT: dict[str, tuple[str, str, dict, dict]] = {
    "nsm_explicit_equilibrium": ("nsm", "equilibrium", {}, {}),
    "nsm_explicit_adr": ("nsm", "adr", {}, {}),
    "nsm_explicit_adr_converged": ("nsm", "adr", {"adr_tolerance": 1e-3, "adr_max_iterations": 300}, {}),
    "pdfem_explicit_equilibrium": ("pdfem", "equilibrium", {}, {}),
    "nsm_adaptive_explicit_equilibrium": ("nsm", "equilibrium", {}, NOTCH_ONLY),
    "nsm_adaptive_explicit_adr": ("nsm", "adr", {}, NOTCH_ONLY),
}
if HAS_BILINEAR:
    # softening bonds: with the equilibrium solver every step past s0 runs the secant iteration
    # (~0.2 s a step once the process zone forms: hours to the peak, docs/validation.md §9.4)
    _SOFT = SOFT_LAWS["_bilinear"]
    EXPLICIT["nsm_explicit_equilibrium_bilinear"] = ("nsm", "equilibrium", _SOFT, {})
    EXPLICIT["nsm_explicit_adr_bilinear"] = ("nsm", "adr", _SOFT, {})


def explicit_changes(name: str, rate: float, steps: Optional[int] = None) -> dict:
    """Deck changes of explicit variant ``name`` at ``rate`` m per master step: the example's load
    point pushed down by ``rate`` every step to ``EXPLICIT_TRAVEL`` (or for ``steps`` steps), a
    record every ``EXPLICIT_RECORD`` of travel."""
    method, solver, pd, more = EXPLICIT[name]
    load = {"box": [0.125, 0.08, 0.125, 0.08], "direction": [0.0, -1.0], "displacement_increment": rate}
    return {
        **json.loads(json.dumps(more)),
        "load": [load],
        "peridynamics": {"solver": solver, **pd},
        "analysis": {
            "method": method,
            "scheme": "explicit",
            "max_steps": steps or int(round(EXPLICIT_TRAVEL / rate)),
            "record_every": max(1, int(round(EXPLICIT_RECORD / rate))) if steps is None else steps,
        },
    }


def variants(smoke: bool, rates: tuple[float, ...] = (EXPLICIT_RATE,),
             cost_steps: Optional[int] = None) -> dict[str, dict]:
    """Deck changes of every variant, by name (explicit variants once per rate, named
    ``NAME@RATE`` when there are several rates)."""
    v: dict[str, dict] = {
        "nsm": {},
        "pdfem": {"analysis": {"method": "pdfem"}},
        "nsm_adaptive": json.loads(json.dumps(NOTCH_ONLY)),
        "nsm_fine": {"peridynamics": {"spacing": 0.000625, "horizon": 0.001875}},
        # the lab's control: the CMOD follows a ramp of 1e-7 m per level, the load is the unknown
        "nsm_cmod": {"load": [dict(CMOD_LOAD)], "analysis": {"max_steps": 3000}},
        # the PD region to the top face: the load point's punch on PD particles (held, as full
        # PD holds it; docs/physics.md §5.11), so that NSM and full PD load the beam alike
        "nsm_full_depth": {"substructure": [{"box": [0.06, 0.0, 0.13, 0.08]}]},
        "pdfem_full_depth": {"substructure": [{"box": [0.06, 0.0, 0.13, 0.08]}],
                             "analysis": {"method": "pdfem"}},
        # ... and the supports in PD regions too: pin, roller and punch held on the same
        # particles as full PD holds them, so that only the bulk (FE or PD) differs
        "nsm_pd_supports": {"substructure": [{"box": [0.0125, 0.0, 0.0375, 0.02]},
                                             {"box": [0.06, 0.0, 0.13, 0.08]},
                                             {"box": [0.2125, 0.0, 0.2375, 0.02]}]},
        # ... controlled by its CMOD, the load a force through a rigid plate on the PD particles
        "nsm_pd_supports_cmod": {"substructure": [{"box": [0.0125, 0.0, 0.0375, 0.02]},
                                                  {"box": [0.06, 0.0, 0.13, 0.08]},
                                                  {"box": [0.2125, 0.0, 0.2375, 0.02]}],
                                 "load": [dict(CMOD_LOAD, plate=True)], "analysis": {"max_steps": 3000}},
        # adaptive NSM with the pin and roller in PD regions of their own (held as full PD holds
        # them): only the notch's elements and the supports start as PD, the strain criterion is
        # checked at every level, a level pauses at a collar and is solved again with the grown
        # region (docs/physics.md §5.8, "Growth within a level")
        "nsm_adaptive_pd_supports": {"substructure": [{"box": [0.0125, 0.0, 0.0375, 0.02]},
                                                      dict(NOTCH_ONLY["substructure"][0]),
                                                      {"box": [0.2125, 0.0, 0.2375, 0.02]}],
                                     "crack_detection": {"enabled": True, "growth": True, "every": 1}},
        "fullpd": {"analysis": {"method": "fullpd"}},
        # ... controlled by its CMOD, the load a force through a rigid plate: the plate's
        # displacement and the force are unknowns of every quasi-static round (physics §5.11)
        "fullpd_cmod": {"analysis": {"method": "fullpd", "max_steps": 3000},
                        "load": [dict(CMOD_LOAD, plate=True)]},
        "nsm_levels_1e-7": {"load": [{"box": [0.125, 0.08, 0.125, 0.08], "direction": [0.0, -1.0],
                                      "displacement_increment": 1e-7}],
                            "analysis": {"max_steps": 1800}},
    }
    for name in EXPLICIT:
        for rate in rates:
            key = name if len(rates) == 1 else f"{name}@{rate:g}"
            v[key] = explicit_changes(name, rate, cost_steps)
    if HAS_BILINEAR:
        soft = SOFT_LAWS["_bilinear"]
        for name in ("nsm", "pdfem", "nsm_adaptive", "nsm_cmod", "nsm_pd_supports", "fullpd"):
            ch = json.loads(json.dumps(v[name]))
            ch.setdefault("peridynamics", {}).update(soft)
            v[f"{name}_bilinear"] = ch
        # the softening comparisons at twice the spacing and horizon (docs/validation.md §9.2): the
        # bilinear peak moves by 0.17 % from the example's spacing, at a quarter of the particles
        for law in ("_bilinear", "_bilinear_material", "_concrete"):
            if law != "_bilinear" and not HAS_MATERIAL_STRENGTH:
                continue
            coarse = {"spacing": 0.0025, "horizon": 0.0075, **SOFT_LAWS[law]}
            for name in ("nsm", "nsm_pd_supports", "fullpd"):
                ch = json.loads(json.dumps(v[name]))
                ch.setdefault("peridynamics", {}).update(coarse)
                ch.setdefault("analysis", {})["max_steps"] = 260
                v[f"{name}{law}_coarse"] = ch
            ad = json.loads(json.dumps(NOTCH_ONLY))
            ad["crack_detection"]["every"] = 1
            v[f"nsm_adaptive{law}_coarse"] = {**ad, "peridynamics": dict(coarse), "analysis": {"max_steps": 260}}
        if HAS_MATERIAL_STRENGTH:
            # the level size: the coarse concrete run on levels of 1e-7 m instead of 3e-7 m
            ch = json.loads(json.dumps(v["nsm_concrete_coarse"]))
            ch["load"] = [{"box": [0.125, 0.08, 0.125, 0.08], "direction": [0.0, -1.0],
                           "displacement_increment": 1e-7}]
            ch["analysis"]["max_steps"] = 600
            v["nsm_concrete_coarse_levels_1e-7"] = ch
            # the concrete law at the example's spacing: NSM (predefined and adaptive), PD-FEM
            for name in ("nsm", "pdfem", "nsm_adaptive", "nsm_pd_supports", "fullpd"):
                ch = json.loads(json.dumps(v[name]))
                ch.setdefault("peridynamics", {}).update(SOFT_LAWS["_concrete"])
                v[f"{name}_concrete"] = ch
    if smoke:
        v = {"nsm": {"analysis": {"max_steps": 40}}}
    return v


def run_variant(name: str, changes: dict, where: Path, plots: bool = True) -> dict[str, Any]:
    """One variant: its deck written into ``where``, run with ``pdnsm run``; its summary, timings,
    history and the damage of the records at its peak and at its end. ``plots = False``: without
    the run's own figures (``output.plots``), whose drawing is part of the wall time otherwise."""
    d = apply(deck_dict("mixed_mode_beam"), changes)
    d.setdefault("output", {})["directory"] = str(where / name)
    if not plots:
        d["output"]["plots"] = False
    deck = where / f"{name}.toml"
    deck.write_text(dump_toml(d), encoding="utf-8")
    out = where / name
    try:
        r = run_child(CLI + ["run", str(deck), "--out", str(out), "--quiet", "--threads", "1"])
    except SystemExit as e:  # refused or failed: keep the reason
        lines = [ln for ln in str(e).splitlines() if ln.strip()]
        why = lines[-1] if lines else "?"
        why = why.replace(f"{where}/", "")
        if (out / "history.csv").exists():  # failed during the run: keep its curve and its peak so far
            h = read_history(out)
            if len(h["load"]):
                k = int(np.argmax(h["load"]))
                return {
                    "variant": name,
                    "failed": why,
                    "peak_load": float(h["load"][k]),
                    "peak_cmod": float(h["cmod"][k]),
                    "records": int(len(h["load"])),
                    "_curve": {"cmod": h["cmod"].tolist(), "load": h["load"].tolist(),
                               "displacement": h["displacement"].tolist()},
                }
        return {"variant": name, "refused": why}
    row: dict[str, Any] = {"variant": name, "wall_s": r["wall_s"], "max_rss_mb": r.get("max_rss_mb")}
    s = json.loads((out / "summary.json").read_text())
    h = read_history(out)
    a = d["analysis"]
    if a.get("scheme", "explicit") == "explicit":
        # the explicit scheme's settings and what they mean for this beam: the default damping is
        # 2 omega_1 (docs/physics.md §5.2), so the first period is 4 pi / alpha
        rate = d["load"][0]["displacement_increment"]
        row.update(
            scheme="explicit",
            solver=s["solver"],
            rate_m_per_step=rate,
            time_step=s["time_step"],
            damping=s["damping"],
            first_period_steps=4.0 * np.pi / s["damping"] / s["time_step"] if "damping" not in a else None,
            loop_s=s["wall_time_s"],
            loop_us_per_step=1e6 * s["wall_time_s"] / max(1, s["steps"]),
            broken_bonds=s["broken_bonds"],
            substructure_residual_max=s.get("substructure_residual_max"),
            elastic_limit_load=s.get("elastic_limit_load"),
            load_drop_load=s.get("load_drop_load"),
        )
        if s["peak"] is not None:
            # summary.json's peak observations are the record's after the peak, where a running
            # crack may already have opened the notch: the last record at or before it instead
            k = np.flatnonzero(h["step"] <= s["peak"]["step"])
            if len(k):
                row["cmod_record_before_peak"] = float(h["cmod"][k[-1]])
                row["step_record_before_peak"] = int(h["step"][k[-1]])
    else:
        row.update(scheme=a.get("scheme", "explicit"), solver=s["solver"], loop_s=s["wall_time_s"])
    row.update(
        peak_load=s["peak_load"],
        peak_displacement=s["peak_displacement"],
        peak_cmod=(s["peak"] or {}).get("observations", {}).get("cmod"),
        first_failure_load=s["first_failure_load"],
        final_load=s["final_load"],
        steps=s["steps"],
        pd_nodes=s["pd_nodes"],
        substructures=s["substructures"],
        in_band=bool(s["peak_load"] is not None and BAND[0] <= s["peak_load"] <= BAND[1]),
        off_band=None if s["peak_load"] is None else band_distance(s["peak_load"]),
    )
    snaps = read_snapshots(out)
    row["_curve"] = {"cmod": h["cmod"].tolist(), "load": h["load"].tolist(),
                     "displacement": h["displacement"].tolist()}
    if snaps is not None and s["peak"] is not None:
        k_peak = int(np.argmin(abs(snaps["step"] - s["peak"]["record_step"])))
        row["_cracked"] = {
            "peak": cracked(snaps, k_peak),
            "end": cracked(snaps, len(snaps["step"]) - 1),
        }
    return row


def band_distance(p: float) -> float:
    """Relative distance of a peak load from the band: 0 inside, else to its nearest edge."""
    lo, hi = BAND
    return 0.0 if lo <= p <= hi else (lo - p) / lo if p < lo else (p - hi) / hi


def cracked(snaps: dict, k: int, threshold: float = 0.35) -> list[list[float]]:
    """Positions of the particles of record ``k`` with damage >= ``threshold``."""
    x, dmg = np.asarray(snaps["x"][k], np.float64), np.asarray(snaps["damage"][k], np.float64)
    return x[dmg >= threshold].tolist()


def figure(rows: list[dict], path: Path, axis: str = "cmod") -> None:
    """The load of every row against its CMOD (``axis = "cmod"``) or its load-point displacement
    (``"displacement"``), with the tests' band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=150)
    ax.axhspan(BAND[0] / 1e3, BAND[1] / 1e3, color="0.85", label="tests' peak loads, 4.89-5.41 kN [GGC12]")
    for r in rows:
        c = r.get("_curve")
        if c and c.get(axis) is not None:
            ax.plot(np.asarray(c[axis]) * 1e3, np.asarray(c["load"]) / 1e3, lw=1.2, label=r["variant"])
    ax.set_xlabel("CMOD (mm)" if axis == "cmod" else "load-point displacement (mm)")
    ax.set_ylabel("load (kN)")
    ax.set_title(f"Mixed-mode beam: load against {'CMOD' if axis == 'cmod' else 'load-point displacement'}")
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="one short run (for the test suite)")
    ap.add_argument("--only", help="comma-separated variant names")
    ap.add_argument("--figure", type=Path, help="write the load-CMOD figure here")
    ap.add_argument("--figure-displacement", type=Path,
                    help="write the load against load-point displacement figure here")
    ap.add_argument("--levels", type=int,
                    help="analysis.max_steps of every quasi-static variant (its levels; explicit variants keep theirs)")
    ap.add_argument("--explicit-rates", default=str(EXPLICIT_RATE),
                    help="comma-separated load-point rates (m per master step) of the explicit variants")
    ap.add_argument("--with-cracked", action="store_true",
                    help="keep each row's cracked particles (at the peak and at the end) in the report, "
                         "to compare runs made by separate invocations (near_fraction)")
    ap.add_argument("--no-plots", action="store_true",
                    help="runs without their own figures (output.plots = false): wall times of the model alone")
    ap.add_argument("--cost-steps", type=int,
                    help="run the explicit variants for this many steps only (cost per step)")
    args = ap.parse_args()
    rates = tuple(float(x) for x in args.explicit_rates.split(","))
    vs = variants(args.smoke, rates, args.cost_steps)
    if args.levels:
        for ch in vs.values():
            if ch.get("analysis", {}).get("scheme") != "explicit":
                ch.setdefault("analysis", {})["max_steps"] = args.levels
    if args.only:
        only = args.only.split(",")
        vs = {k: v for k, v in vs.items() if k in only or k.split("@")[0] in only}
    else:
        vs = {k: v for k, v in vs.items() if k.split("@")[0] not in OPT_IN}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, ch in vs.items():
            row = run_variant(name, ch, Path(tmp), plots=not args.no_plots)
            progress({k: v for k, v in row.items() if not k.startswith("_")})
            rows.append(row)
    # crack paths against the reference of each bond law (full PD when it ran, else predefined NSM)
    delta = 0.00375
    for r in rows:
        law = next((x for x in LAW_SUFFIXES if r["variant"].endswith(x)), "")
        ref = next((q for q in rows if q["variant"] == f"fullpd{law}" and "_cracked" in q), None) or next(
            (q for q in rows if q["variant"] == f"nsm{law}" and "_cracked" in q), None
        )
        if ref is not None and "_cracked" in r and ref is not r:
            r["crack_path_vs"] = ref["variant"]
            for when in ("peak", "end"):
                r[f"crack_within_horizon_{when}"] = near_fraction(
                    r["_cracked"][when], ref["_cracked"][when], delta
                )
    # every peak against the equilibrium reference of its bond law (the quasi-static NSM run)
    for r in rows:
        law = next((x for x in LAW_SUFFIXES if r["variant"].endswith(x)), "")
        ref = next((q for q in rows if q["variant"] == f"nsm{law}" and q.get("peak_load")), None)
        if ref is not None and r.get("peak_load") and args.cost_steps is None:
            r["peak_vs_nsm_quasistatic"] = r["peak_load"] / ref["peak_load"] - 1.0
    if args.figure:
        figure(rows, args.figure)
    if args.figure_displacement:
        figure(rows, args.figure_displacement, axis="displacement")
    emit(
        {
            "benchmark": "mixed_mode_beam",
            "machine": machine(),
            "band_N": list(BAND),
            "source": "Garcia-Alvarez, Gettu & Carol (2012), Sadhana 37(1) 187-205",
            "rows": [{k: v for k, v in r.items() if not k.startswith("_") or (args.with_cracked and k == "_cracked")}
                     for r in rows],
            "explicit_extrapolation": None if args.cost_steps else extrapolate(rows),
        }
    )


def extrapolate(rows: list[dict]) -> dict[str, dict]:
    """Per explicit variant run at two rates or more: the straight line through the peaks (and
    first failures) of its two slowest rates, taken to rate 0. An extrapolation, not a run: the
    excess over equilibrium is linear in the rate where the damping's drag and the first mode's lag
    make it (both proportional to the load point's velocity); where it is not, the two slowest
    rates' line says how far from linear the variant is (docs/validation.md §9.4)."""
    out: dict[str, dict] = {}
    for name in EXPLICIT:
        rs = sorted((r for r in rows if r["variant"].split("@")[0] == name and r.get("peak_load")
                     and r.get("rate_m_per_step")), key=lambda r: r["rate_m_per_step"])
        if len(rs) < 2:
            continue
        (r0, r1) = rs[0], rs[1]
        x0, x1 = r0["rate_m_per_step"], r1["rate_m_per_step"]

        def at_zero(key: str) -> Optional[float]:
            y0, y1 = r0.get(key), r1.get(key)
            if y0 is None or y1 is None:
                return None
            return y0 - (y1 - y0) / (x1 - x0) * x0

        out[name] = {
            "rates": [x0, x1],
            "peak_load_at_rate_0": at_zero("peak_load"),
            "peak_displacement_at_rate_0": at_zero("peak_displacement"),
            "first_failure_load_at_rate_0": at_zero("first_failure_load"),
            "peak_slope_N_per_m_per_step": (r1["peak_load"] - r0["peak_load"]) / (x1 - x0),
        }
    return out


if __name__ == "__main__":
    main()
