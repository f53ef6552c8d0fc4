"""Issue 13's validation: the paper's cases at equilibrium, explicit against quasi-static, both
solvers side by side, and the crack paths (docs/validation.md §7).

For each case (examples/case1, case2, case3, case1_adaptive) it runs, each as ``pdnsm run`` in a
child with one thread:

- ``explicit``: the example deck as shipped (default solver: substructures at equilibrium every
  master step, docs/physics.md §5.7);
- ``quasistatic``: the same deck with ``analysis.scheme = "quasistatic"`` (docs/physics.md §5.8);
- ``adr``: the same deck with ``peridynamics.solver = "adr"`` (the paper's scheme), unless
  ``--no-adr``;

and for case I also full PD in the quasi-static scheme (``--fullpd``) and both schemes with
``boundary_bonds_breakable = false``. Loads are compared with the quasi-static run of the same
deck (1 % or one 15 N record); crack paths as the share of cracked particles (run damage ≥
crack_damage) of a run that lie within one horizon of a cracked particle of the quasi-static run.

    python benchmarks/equilibrium_validation.py [--cases case1,case2,case3,case1_adaptive]
        [--fullpd] [--no-adr] [--smoke] > docs/equilibrium_validation.json
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CLI, EXAMPLES, emit, machine, progress  # noqa: E402

LOAD_KEYS = ("first_failure_load", "elastic_limit_load", "ultimate_load", "collapse_load")


def edit(text: str, *, scheme: Optional[str] = None, solver: Optional[str] = None,
         method: Optional[str] = None, breakable: Optional[bool] = None,
         max_steps: Optional[int] = None) -> str:
    """The deck text with the given keys set (each inserted after its section header)."""
    def put(t: str, section: str, line: str) -> str:
        head = f"[{section}]"
        assert t.count(head) == 1, f"one [{section}] expected"
        i = t.index(head)
        j = t.index("\n", i) + 1
        return t[:j] + line + "\n" + t[j:]

    if method is not None:
        text, n = re.subn(r'(?m)^method\s*=\s*"[a-z]+"', f'method = "{method}"', text)
        assert n == 1
    if max_steps is not None:
        text, n = re.subn(r"(?m)^max_steps\s*=.*$", f"max_steps = {max_steps}", text)
        assert n == 1
    if scheme is not None:
        text = put(text, "analysis", f'scheme = "{scheme}"')
    if solver is not None:
        text = put(text, "peridynamics", f'solver = "{solver}"')
    if breakable is not None:
        text = put(text, "peridynamics", f"boundary_bonds_breakable = {'true' if breakable else 'false'}")
    return text


def run(text: str, tmp: Path, name: str) -> dict[str, Any]:
    deck = tmp / f"{name}.toml"
    deck.write_text(text)
    out = tmp / name
    t0 = time.perf_counter()
    p = subprocess.run(CLI + ["run", str(deck), "--out", str(out), "--quiet", "--threads", "1"],
                       capture_output=True, text=True)
    row: dict[str, Any] = {"run": name, "exit": p.returncode, "wall_s": time.perf_counter() - t0}
    try:
        s = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        row["stderr"] = p.stderr[-800:]
        return row
    for k in LOAD_KEYS + ("steps", "broken_bonds", "solver", "scheme", "failure_mode",
                          "substructure_residual_max", "substructure_nonlinear_residual_max",
                          "critical_time_step", "critical_time_step_fe"):
        row[k] = s.get(k)
    with np.load(out / "final_state.npz") as z:
        row["_x"] = z["pd_x"].copy()
        row["_damage"] = z["pd_damage"].copy()
    return row


def reference(text: str, tmp: Path, case: str) -> dict[str, Any]:
    """The independent quasi-static reference (`pdnsm_rs.quasistatic`, scipy) on the deck's NSM
    model, 15 N levels, to the through-crack."""
    from pdnsm_rs import build_model
    from pdnsm_rs.deck import parse_deck
    from pdnsm_rs.quasistatic import QuasiStatic

    deck = parse_deck(text, source=str(tmp / f"{case}_reference.toml"))
    model = build_model(deck, threads=1)
    pd = deck.peridynamics
    qs = QuasiStatic(model, s0=deck.critical_stretch(), crack_damage=deck.analysis.crack_damage,
                     breakable_boundary=pd.boundary_bonds_breakable)
    t0 = time.perf_counter()
    r = qs.run(15.0, 0.03 * deck.analysis.max_steps)
    row = {"run": f"{case}_reference", "wall_s": time.perf_counter() - t0, **r.summary()}
    return row


def path_agreement(a: dict[str, Any], ref: dict[str, Any], horizon: float, cd: float) -> Optional[float]:
    """Share of a's cracked particles within one horizon of a cracked particle of ref."""
    if "_x" not in a or "_x" not in ref:
        return None
    xa = a["_x"][a["_damage"] >= cd]
    xr = ref["_x"][ref["_damage"] >= cd]
    if len(xa) == 0 or len(xr) == 0:
        return None
    near = 0
    for p in xa:
        if np.min(np.hypot(*(xr - p).T)) <= horizon * (1 + 1e-9):
            near += 1
    return near / len(xa)


def compare(row: dict[str, Any], ref: dict[str, Any], level: float) -> dict[str, Any]:
    """Each load's difference from the reference: relative, and whether within 1 % or one level."""
    out = {}
    for k in LOAD_KEYS:
        a, b = row.get(k), ref.get(k)
        if a is None or b is None:
            out[k] = None if a is None and b is None else "missing in one"
            continue
        out[k] = {"rel": a / b - 1.0, "ok": abs(a - b) <= max(0.01 * abs(b), level + 1e-6)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="case1,case2,case3,case1_adaptive")
    ap.add_argument("--fullpd", action="store_true", help="case I in full PD, quasi-static")
    ap.add_argument("--no-adr", action="store_true")
    ap.add_argument("--smoke", action="store_true", help="case I to 2,000 steps only (tests)")
    ap.add_argument("--reference", action="store_true",
                    help="also run the independent scipy reference pdnsm_rs.quasistatic (minutes per case)")
    a = ap.parse_args()
    report: dict[str, Any] = {"machine": machine(), "cases": {}}
    horizon, cd, level = 0.006, 0.35, 15.0
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        for case in a.cases.split(","):
            base = (EXAMPLES / f"{case}.toml").read_text()
            if a.smoke:
                base = edit(base, max_steps=2000)
            rows: dict[str, dict[str, Any]] = {}
            variants: dict[str, str] = {
                "explicit": base,
                "quasistatic": edit(base, scheme="quasistatic"),
            }
            if not a.no_adr:
                variants["adr"] = edit(base, solver="adr")
            if case == "case1" and not a.smoke:
                variants["explicit_unbreakable_boundary"] = edit(base, breakable=False)
                variants["quasistatic_unbreakable_boundary"] = edit(base, scheme="quasistatic", breakable=False)
                if a.fullpd:
                    variants["fullpd_quasistatic"] = edit(base, scheme="quasistatic", method="fullpd")
            for name, text in variants.items():
                rows[name] = run(text, tmp, f"{case}_{name}")
                progress({k: v for k, v in rows[name].items() if not k.startswith("_")})
            if a.reference and case != "case1_adaptive":
                rows["reference"] = reference(base, tmp, case)
                progress({k: v for k, v in rows["reference"].items() if not k.startswith("_")})
                rows["quasistatic"]["vs_reference"] = compare(rows["quasistatic"], rows["reference"], level)
            ref = rows["quasistatic"]
            for name, row in rows.items():
                if name in ("quasistatic", "reference"):
                    continue
                r = ref
                if name == "explicit_unbreakable_boundary":
                    r = rows["quasistatic_unbreakable_boundary"]
                row["vs_quasistatic"] = compare(row, r, level)
                row["path_within_horizon_of_quasistatic"] = path_agreement(row, r, horizon, cd)
            for row in rows.values():
                row.pop("_x", None)
                row.pop("_damage", None)
            report["cases"][case] = rows
    emit(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
