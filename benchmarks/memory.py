"""Peak resident memory (issue 6, Performance 4): case I as PD-NSM and as full PD.

Each measurement is a child process whose peak RSS comes from ``os.wait4`` (the kernel's
``ru_maxrss`` of that child alone):

* ``interpreter_core``: Python importing pdnsm_rs and its deck reader (the floor of ``model_*``);
* ``interpreter_all``: ... plus the run loop, meshio and matplotlib (the floor of ``run_*``);
* ``model_<method>``: the core model alone, ``build_model`` + ``advance(--model-steps)``, no outputs;
  ``model_nsm`` with the default solver (substructures at equilibrium: a sparse factor, G and S per
  substructure, docs/physics.md §5.7), ``model_nsm_adr`` with ``solver = "adr"``; the
  equilibrium substructures' own sizes (``Model.equilibrium_stats``: factor non-zeros and bytes,
  G/S/bounds bytes) go into ``details``;
* ``run_<method>``: ``pdnsm run DECK --method M --quiet`` end to end (records, VTK, snapshots,
  plots), to the deck's stop unless ``--max-steps`` caps it.

Prints one JSON object. ``--smoke``: 200-step runs (tests/test_benchmarks.py).

    .venv/bin/python benchmarks/memory.py [--methods nsm,fullpd] [--max-steps N] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import PYTHON, ROOT, emit, machine, run_child, run_cli, write_deck  # noqa: E402

_IMPORTS_CORE = "import pdnsm_rs, pdnsm_rs.deck"
_IMPORTS_ALL = "import pdnsm_rs, pdnsm_rs.deck, pdnsm_rs.run, pdnsm_rs.plot, matplotlib.pyplot, meshio"

_MODEL = """
import sys, pdnsm_rs
from pdnsm_rs.deck import load_deck
m = pdnsm_rs.build_model(load_deck(sys.argv[1], method=sys.argv[2]), threads=int(sys.argv[3]))
m.advance(int(sys.argv[4]))
import json
print(m.pd_nodes, m.bonds, json.dumps(m.equilibrium_stats()))
"""


def adr_copy(deck: Path, where: Path) -> Path:
    """A copy of ``deck`` with ``solver = "adr"`` in [peridynamics]."""
    text = deck.read_text()
    i = text.index("[peridynamics]")
    j = text.index("\n", i) + 1
    p = where / f"{deck.stem}_adr.toml"
    p.write_text(text[:j] + 'solver = "adr"\n' + text[j:])
    return p


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--deck", type=Path, default=ROOT / "examples" / "case1.toml")
    ap.add_argument("--methods", default="nsm,fullpd")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-steps", type=int, default=None, help="cap analysis.max_steps of the runs")
    ap.add_argument("--model-steps", type=int, default=100)
    ap.add_argument("--smoke", action="store_true")
    a = ap.parse_args(argv)
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    if a.smoke:
        a.max_steps, a.model_steps = 200, 5
    if a.threads < 1 or a.model_steps < 0:
        raise SystemExit("--threads must be positive, --model-steps non-negative")
    env = machine()
    res: dict = {
        "benchmark": "memory",
        "smoke": a.smoke,
        "machine": env,
        "deck": str(a.deck),
        "threads": a.threads,
        "max_steps_override": a.max_steps,
        "peak_rss_mb": {},
        "details": {},
    }
    for name, code in (("interpreter_core", _IMPORTS_CORE), ("interpreter_all", _IMPORTS_ALL)):
        res["peak_rss_mb"][name] = run_child([PYTHON, "-c", code])["max_rss_mb"]
    with tempfile.TemporaryDirectory(prefix="pdnsm_mem_") as tmp:
        tmpd = Path(tmp)
        deck = write_deck(a.deck.resolve(), tmpd, max_steps=a.max_steps)
        models = [(m, deck, m) for m in methods]
        if "nsm" in methods:
            models.append(("nsm_adr", adr_copy(deck, tmpd), "nsm"))
        for name, d, m in models:
            r = run_child([PYTHON, "-c", _MODEL, str(d), m, str(a.threads), str(a.model_steps)])
            nodes, bonds, eq = r["stdout"].split(maxsplit=2)
            res["peak_rss_mb"][f"model_{name}"] = r["max_rss_mb"]
            res["details"][f"model_{name}"] = {
                "pd_nodes": int(nodes),
                "bonds": int(bonds),
                "wall_s": r["wall_s"],
                "equilibrium_substructures": json.loads(eq),
            }
        for m in methods:
            r = run_cli(deck, tmpd / f"out_{m}", a.threads, method=m)
            res["peak_rss_mb"][f"run_{m}"] = r["max_rss_mb"]
            s = r["summary"]
            res["details"][f"run_{m}"] = {
                "wall_s": r["wall_s"],
                "steps": s["steps"],
                "pd_nodes": s["pd_nodes"],
                "bonds": s["bonds"],
                "records": len((tmpd / f"out_{m}" / "history.csv").read_text().splitlines()) - 1,
            }
    if "model_nsm" in res["peak_rss_mb"] and "model_fullpd" in res["peak_rss_mb"]:
        p = res["peak_rss_mb"]
        base = p["interpreter_core"]
        res["model_above_interpreter_mb"] = {m: p[f"model_{m}"] - base for m in methods}
        res["model_ratio_above_interpreter"] = (p["model_fullpd"] - base) / max(1e-9, p["model_nsm"] - base)
        if "run_nsm" in p and "run_fullpd" in p:
            res["run_ratio"] = p["run_fullpd"] / p["run_nsm"]
    res["machine"]["loadavg_end"] = list(os.getloadavg())
    emit(res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
