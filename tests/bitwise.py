"""Hashes of the example decks' results, the guard of "results bitwise unchanged" (issue 12).

The hash of a run is made of its *results*, never of the files' bytes (a .npz holds zip time
stamps, summary.json its wall time):

* ``summary``: SHA-256 of summary.json with the execution keys (``pdnsm_rs.run.EXECUTION_KEYS``:
  wall time, threads, resume) removed and the ``deck`` path cut to its file name (the checkout's
  place is not a result), dumped as canonical JSON (sorted keys, ``repr`` floats);
* ``final_state``: for every array of final_state.npz, SHA-256 of its dtype, its shape and its
  C-order bytes.

Since issue 13 the examples use the default solver (substructures at equilibrium); the stored
hashes are of the paper's scheme, so every deck is run with ``[peridynamics] solver = "adr"`` added
(:func:`adr_deck`, the file keeps its name; it also switches the VTU files and figures off, which
no hash covers), and the summary keys that the hashes' version did not
have (:data:`ADDED_KEYS`: the solver's name and residual diagnostics, tested on their own) are left
out of the hash.

``python tests/bitwise.py --write`` runs every deck of :data:`DECKS` through ``pdnsm run`` with 1
and 2 threads, checks that both give the same hashes and writes them to
``tests/data/example_hashes.json``. The stored file was made on main at commit 3819697, before
issue 12 moved any code; ``tests/test_bitwise.py`` re-runs the decks and compares. Every result
in the file comes from the paper's scheme as the examples ran it then (one ADR iteration per master
step); it must go on holding for that scheme whatever else is added.

Issue 24 (the equilibrium solver split by job) added :data:`VARIANTS`: the default solver and the
quasi-static scheme, each an example with some keys changed (:func:`variant_deck`), hashed to its
end (``tests/data/variant_hashes.json``, the full tier) and over a short prefix (``NAME@STEPS``:
``max_steps`` cut to STEPS, the fast tier), together with prefixes of the ADR decks above. They were
made by ``python tests/bitwise.py --variants --write`` on main at 7cb4818, before any code of issue
24 moved, with 1 and 2 threads (equal).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
HASHES = Path(__file__).resolve().parent / "data" / "example_hashes.json"
DECKS = ("case1", "case2", "case3", "case1_adaptive")
THREADS = (1, 2)
#: summary.json keys that describe how a run was executed (kept here as well as in
#: pdnsm_rs.run so that this file can hash results of any version of the package).
EXECUTION_KEYS = ("wall_time_s", "threads", "resumed_from", "ranks")
#: summary.json keys added after the hashes were made (issues 13, 14 and 25).
ADDED_KEYS = (
    "solver",
    "scheme",
    "substructure_residual_max",
    "substructure_nonlinear_residual_max",
    "control",
    "control_observation",
    "through_crack_load",
    "peak_load",
    "peak_displacement",
    "peak",
    "load_drop_load",
    "first_softening_load",
)
#: summary.json events added after the hashes were made (issue 14: displacement control); they are
#: null under force control, the only control of the hashed decks.
ADDED_EVENTS = ("peak", "load_drop")
#: summary.json events added after the variants' hashes were made (issue 25 §4): not in any
#: hash, null or not (the concrete variant softens); tests/test_summary.py checks the event.
NEWER_EVENTS = ("first_softening",)


#: [output] lines of the example decks that :func:`adr_deck` switches off: the VTU files and the
#: figures are in no hash (neither summary.json nor final_state.npz depends on them), and writing
#: them (~180 records of 5,600 particles per deck) was a tenth of each guarded run.
NO_FILES = (("vtk = true", "vtk = false"), ("plots = true", "plots = false"))


def adr_deck(deck: Path, tmp: Path) -> Path:
    """A copy of ``deck`` in ``tmp`` (same file name) with ``solver = "adr"`` in [peridynamics] and
    without VTU files or figures (:data:`NO_FILES`)."""
    text = deck.read_text()
    head = "[peridynamics]"
    assert text.count(head) == 1, f"{deck}: one [peridynamics] section expected"
    for on, off in NO_FILES:
        assert text.count(on) == 1, f"{deck}: one '{on}' line expected"
        text = text.replace(on, off)
    i = text.index(head)
    j = text.index("\n", i) + 1
    tmp.mkdir(parents=True, exist_ok=True)
    out = tmp / deck.name
    out.write_text(text[:j] + 'solver = "adr"                 # the stored hashes are of this scheme\n' + text[j:])
    return out


def summary_hash(path: Path) -> str:
    s = json.loads(path.read_text())
    for k in EXECUTION_KEYS + ADDED_KEYS:
        s.pop(k, None)
    for k in ADDED_EVENTS:
        if isinstance(s.get("events"), dict) and s["events"].get(k, 0) is None:
            s["events"].pop(k)
    for k in NEWER_EVENTS:
        if isinstance(s.get("events"), dict):
            s["events"].pop(k, None)
    if isinstance(s.get("deck"), str):  # the deck's path as given: only its name is a result
        s["deck"] = Path(s["deck"]).name
    return hashlib.sha256(json.dumps(s, sort_keys=True).encode()).hexdigest()


def array_hashes(path: Path) -> dict[str, str]:
    out = {}
    with np.load(path) as z:
        for name in sorted(z.files):
            a = np.ascontiguousarray(z[name])
            h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
            out[name] = h.hexdigest()
    return out


def run_hashes(deck: Path, out: Path, threads: int, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """`pdnsm run DECK --out OUT --threads T --quiet`, then the hashes of its results."""
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--threads", str(threads),
         "--quiet", *extra],
        capture_output=True, text=True, timeout=1800,
    )
    if p.returncode != 0:
        raise RuntimeError(f"pdnsm run {deck} failed ({p.returncode}): {p.stderr[-2000:]}")
    return {"summary": summary_hash(out / "summary.json"), "final_state": array_hashes(out / "final_state.npz")}


VARIANT_HASHES = Path(__file__).resolve().parent / "data" / "variant_hashes.json"

#: The examples' concrete lines (examples/mixed_mode_beam.toml, docs/validation.md §9.2).
CONCRETE = {"bond_law": "trilinear", "tensile_strength": 3.5e6, "tensile_strength_of": "material"}

#: Hashed runs of issue 24, by name: (example, changes). ``changes`` is merged into the deck section
#: by section (a table merges, any other value replaces; :func:`variant_deck`).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    # the four examples with the default solver (substructures at equilibrium every master step)
    "case1_eq": ("case1", {}),
    "case2_eq": ("case2", {}),
    "case3_eq": ("case3", {}),
    "case1_adaptive_eq": ("case1_adaptive", {}),
    # case I in the quasi-static scheme (levels of 15 N)
    "case1_quasistatic": ("case1", {"analysis": {"scheme": "quasistatic"}}),
    # the mixed-mode beam as shipped, to its load drop: brittle breaks from 14.65 kN
    "mixed_mode_beam": ("mixed_mode_beam", {}),
    # the concrete lines into the process zone (secant rounds, Woodbury terms): 16 bonds soften by
    # level 30, 253 by level 60 (the peak is near level 131)
    "mixed_mode_beam_concrete": ("mixed_mode_beam", {"peridynamics": CONCRETE, "analysis": {"max_steps": 60}}),
    # full PD at 2.5 mm under CMOD control through a rigid plate: the load and the plate's
    # displacement are unknown columns of every level (coupling::model::quasistatic::solve_small)
    "mixed_mode_beam_fullpd_cmod": ("mixed_mode_beam", {
        "peridynamics": {"spacing": 0.0025, "horizon": 0.0075},
        "analysis": {"method": "fullpd", "max_steps": 120},
        "load": [{"box": [0.125, 0.08, 0.125, 0.08], "direction": [0.0, -1.0], "displacement_increment": 1e-7,
                  "control": "cmod", "plate": True}],
    }),
    # the paper's scheme: the stored decks above, for their prefixes only
    "case1_adr": ("case1", {"peridynamics": {"solver": "adr"}}),
    "case2_adr": ("case2", {"peridynamics": {"solver": "adr"}}),
    "case3_adr": ("case3", {"peridynamics": {"solver": "adr"}}),
    "case1_adaptive_adr": ("case1_adaptive", {"peridynamics": {"solver": "adr"}}),
}
#: Variants hashed over a prefix only (their full runs are the stored hashes of :data:`HASHES`).
PREFIX_ONLY = ("case1_adr", "case2_adr", "case3_adr", "case1_adaptive_adr")
#: The fast tier's prefixes (``max_steps``) of each variant: past the first bond failure (case I at
#: step 46,742, case II 16,621, case III 29,096, the quasi-static case I at 46,499, the beam at level
#: 259), into the softening of the concrete prefix (16 bonds soften by level 30); the explicit ADR
#: prefixes and the full-PD plate run before any break (their breaks are in the full tier).
PREFIXES: dict[str, int] = {
    "case1_eq": 47000,
    "case2_eq": 16800,
    "case3_eq": 29200,
    "case1_adaptive_eq": 47000,
    "case1_quasistatic": 47000,
    "mixed_mode_beam": 262,
    "mixed_mode_beam_concrete": 30,
    "mixed_mode_beam_fullpd_cmod": 10,
    "case1_adr": 3000,
    "case2_adr": 3000,
    "case3_adr": 3000,
    "case1_adaptive_adr": 3000,
}


def merge(deck: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    """``deck`` with ``changes`` merged in: a table into a table, key by key; any other value replaces."""
    out = dict(deck)
    for k, v in changes.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def variant_deck(name: str, tmp: Path, max_steps: int | None = None) -> Path:
    """The deck of variant ``name`` (:data:`VARIANTS`) in ``tmp``, under its example's file name,
    without VTU files or figures, with ``max_steps`` cut to ``max_steps`` if given."""
    example, changes = VARIANTS[name]
    src = ROOT / "examples" / f"{example}.toml"
    deck = merge(tomllib.loads(src.read_text()), changes)
    deck = merge(deck, {"output": {"vtk": False, "plots": False}})
    if max_steps is not None:
        deck = merge(deck, {"analysis": {"max_steps": max_steps}})
    tmp.mkdir(parents=True, exist_ok=True)
    out = tmp / src.name
    out.write_text(tomli_w.dumps(deck))
    return out


def variant_runs(tmp: Path) -> list[str]:
    """The names of every hashed variant run: ``NAME`` (full) and ``NAME@STEPS`` (prefix)."""
    names = [n for n in VARIANTS if n not in PREFIX_ONLY]
    return names + [f"{n}@{PREFIXES[n]}" for n in VARIANTS]


def variant_hashes(run: str, tmp: Path, threads: int) -> dict[str, Any]:
    """The hashes of the variant run ``run`` (``NAME`` or ``NAME@STEPS``) on ``threads`` threads."""
    name, _, steps = run.partition("@")
    where = tmp / f"{run}-{threads}"
    deck = variant_deck(name, where / "deck", int(steps) if steps else None)
    return run_hashes(deck, where / "out", threads)


def variants_main(write: bool, only: str | None) -> int:
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        runs = variant_runs(Path(tmp))
        if only:
            runs = [r for r in runs if r in only.split(",")]
        for run in runs:
            t0 = time.perf_counter()
            per = {t: variant_hashes(run, Path(tmp), t) for t in THREADS}
            if per[1] != per[2]:
                print(f"{run}: 1 and 2 threads differ", file=sys.stderr)
                return 1
            result[run] = per[1]
            print(run, per[1]["summary"][:16], f"{time.perf_counter() - t0:.1f} s", flush=True)
    if write:  # runs named by --only are added to (or replace theirs in) the stored file
        if only and VARIANT_HASHES.exists():
            result = {**json.loads(VARIANT_HASHES.read_text()), **result}
        VARIANT_HASHES.parent.mkdir(exist_ok=True)
        VARIANT_HASHES.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
        return 0
    return compare(result, VARIANT_HASHES)


def compare(result: dict[str, Any], path: Path) -> int:
    """0 if every run of ``result`` has the hashes stored in ``path``, else 1 (naming them)."""
    stored = json.loads(path.read_text())
    bad = [n for n in result if stored.get(n) != result[n]]
    if bad:
        print("differ from the stored hashes:", ", ".join(bad), file=sys.stderr)
        return 1
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write tests/data/example_hashes.json")
    ap.add_argument("--decks", default=",".join(DECKS))
    ap.add_argument("--variants", action="store_true", help="the variants of issue 24 instead of DECKS")
    ap.add_argument("--only", default=None, help="with --variants: these runs only (comma-separated)")
    a = ap.parse_args()
    if a.variants:
        return variants_main(a.write, a.only)
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.decks.split(","):
            per = {}
            for t in THREADS:
                deck = adr_deck(ROOT / "examples" / f"{name}.toml", Path(tmp) / "decks")
                per[t] = run_hashes(deck, Path(tmp) / f"{name}-{t}", t)
            if per[1] != per[2]:
                print(f"{name}: 1 and 2 threads differ", file=sys.stderr)
                return 1
            result[name] = per[1]
            print(name, per[1]["summary"][:16], flush=True)
    if not a.write:
        return compare(result, HASHES)
    HASHES.parent.mkdir(exist_ok=True)
    HASHES.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
