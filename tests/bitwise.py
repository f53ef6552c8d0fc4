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
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
HASHES = Path(__file__).resolve().parent / "data" / "example_hashes.json"
DECKS = ("case1", "case2", "case3", "case1_adaptive")
THREADS = (1, 2)
#: summary.json keys that describe how a run was executed (kept here as well as in
#: pdnsm_rs.run so that this file can hash results of any version of the package).
EXECUTION_KEYS = ("wall_time_s", "threads", "resumed_from", "ranks")
#: summary.json keys added after the hashes were made (issues 13 and 14).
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
)
#: summary.json events added after the hashes were made (issue 14: displacement control); they are
#: null under force control, the only control of the hashed decks.
ADDED_EVENTS = ("peak", "load_drop")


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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write tests/data/example_hashes.json")
    ap.add_argument("--decks", default=",".join(DECKS))
    a = ap.parse_args()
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
    if a.write:
        HASHES.parent.mkdir(exist_ok=True)
        HASHES.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    else:
        stored = json.loads(HASHES.read_text())
        bad = [n for n in result if stored.get(n) != result[n]]
        if bad:
            print("differ from the stored hashes:", ", ".join(bad), file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
