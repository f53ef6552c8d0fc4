"""Smoke runs of the benchmark scripts (benchmarks/*.py --smoke), so that none of them rots.

Each script runs in a child process with tiny sizes and must print one JSON object whose numbers
are consistent with independent counts (bond pairs counted by brute force, the load ramp of the
deck, particle counts of the two methods). No timing is asserted: speed belongs to the reports.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def run_script(name: str, *args: str) -> dict:
    p = subprocess.run(
        [sys.executable, str(BENCH / name), *args],
        cwd=str(ROOT),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def pairs_within(n: int, radius: float) -> int:
    """Unique particle pairs of an n x n unit grid closer than ``radius`` (brute force)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = np.stack([i.ravel(), j.ravel()], axis=1).astype(float)
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    return int((np.triu(d <= radius * (1 + 1e-12), k=1)).sum())


def test_throughput_smoke(tmp_path: Path) -> None:
    fig = tmp_path / "perf_throughput.png"
    d = run_script("throughput.py", "--smoke", "--figure", str(fig))
    assert d["benchmark"] == "throughput"
    assert set(d["by_threads"]) == {"1", "2"}
    for rows in d["by_threads"].values():
        assert [r["particles"] for r in rows] == [400, 1600]
        for r in rows:
            n = int(r["grid"].split("x")[0])
            assert r["bonds"] == pairs_within(n, 3.0)  # horizon 3 dx, |xi| <= delta (docs/design.md §4.1)
            s = r["seconds_per_step"]
            assert 0 < s["min"] <= s["median"] <= s["max"]
            rate = r["bond_updates_per_second"]["median"]
            assert rate == pytest.approx(r["bonds"] / s["median"], rel=0.5)
    assert fig.stat().st_size > 1000
    assert d["machine"]["cpus"] >= 1


@pytest.mark.full
def test_case1_timing_smoke(tmp_path: Path) -> None:
    d = run_script("case1_timing.py", "--smoke", "--solvers", "adr,equilibrium", "--figure", str(tmp_path / "p.png"))
    assert d["solvers"] == ["adr", "equilibrium"]
    eq = d["by_solver"]["equilibrium"]["1"]["summary"]
    assert eq["steps"] == 600 and eq["final_load"] == pytest.approx(18.0, abs=0.031)
    assert d["by_solver"]["adr"]["1"]["summary"]["steps"] == 600
    assert d["speedup_vs_adr"]["equilibrium"]["1"]["loop_s"] > 0
    r = d["by_threads"]["1"]  # the first solver listed (adr) is profiled
    s = r["summary"]
    assert s["steps"] == 600 and s["method"] == "nsm"
    assert s["final_load"] == pytest.approx(0.03 * s["steps"], abs=0.031)  # 0.03 N per step
    assert s["pd_nodes"] == 5600  # 50 x 100 free particles + the 3-layer collar (docs/physics.md §5.3)
    assert r["wall_s"]["median"] >= r["loop_s"]["median"] > 0
    assert r["max_rss_mb"]["median"] > 10
    py = d["profile_python"]
    assert py["steps"] == 600
    parts = sum(
        py[k]
        for k in ("build_model_s", "rust_advance_s", "records_s", "finish_s", "plots_s", "plots_import_s")
    )
    assert parts <= py["run_total_s"] * 1.05
    perf = d["profile_perf"]
    if perf["available"]:
        shares = sum(c["share"] for c in perf["categories"].values())
        assert shares == pytest.approx(1.0, abs=1e-9)
        assert "bond_loop" in perf["categories"]
    bd = d["wall_breakdown_s"]
    rust = sum(v for k, v in bd.items() if k.startswith("rust"))
    assert rust == pytest.approx(py["rust_advance_s"], rel=1e-9)
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_fullpd_vs_nsm_smoke(tmp_path: Path) -> None:
    d = run_script("fullpd_vs_nsm.py", "--smoke", "--full", "--figure", str(tmp_path / "f.png"))
    ps = d["per_step"]
    assert ps["nsm"]["1"]["pd_nodes"] == 5600
    assert ps["fullpd"]["1"]["pd_nodes"] == 50300  # 500 x 100 free + 3 x 100 clamp layer
    assert ps["fullpd"]["1"]["bonds"] > 9 * ps["nsm"]["1"]["bonds"]
    e = d["end_to_end"]
    assert e["same_final_load"]
    assert e["runs"]["nsm"]["summary"]["steps"] == e["runs"]["fullpd"]["summary"]["steps"] == 20
    c = e["crack"]
    assert c["matched_particles"] == c["nsm_particles"] == 5000
    assert c["fullpd_particles"] == 50000
    assert c["by_threshold"]["0.35"]["in_one_not_other"] == 0  # no bond breaks in 20 steps
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_memory_smoke() -> None:
    d = run_script("memory.py", "--smoke")
    p = d["peak_rss_mb"]
    # same solver (ADR): full PD holds ~10x the bonds
    assert p["model_fullpd"] > p["model_nsm_adr"] >= p["interpreter_core"] > 0
    assert p["model_nsm"] > p["interpreter_core"]
    assert d["details"]["run_nsm"]["steps"] == 200
    assert d["details"]["model_fullpd"]["bonds"] > 9 * d["details"]["model_nsm"]["bonds"]
    # the equilibrium substructure reports its factor and dense blocks; the ADR one has none
    (eq,) = d["details"]["model_nsm"]["equilibrium_substructures"]
    assert eq["factor_nnz"] > eq["free_dofs"] > 0 and eq["dense_bytes"] >= 8 * eq["free_dofs"] * eq["columns"]
    assert d["details"]["model_nsm_adr"]["equilibrium_substructures"] == []


def test_parallel_substructures_smoke() -> None:
    d = run_script("parallel_substructures.py", "--steps", "20", "--repeats", "1")
    assert d["substructures"] == 2
    assert d["seconds_per_step_1_thread"] > 0 and d["seconds_per_step_2_threads"] > 0
    assert len(d["all_runs"]["1"]) == len(d["all_runs"]["2"]) == 1


@pytest.mark.full
def test_busy_machine_smoke():
    d = run_script("busy_machine.py", "--smoke")
    assert d["benchmark"] == "busy_machine" and d["steps"] == 600
    assert set(d["by_hogs"]) == {"0", "1"}
    for level in d["by_hogs"].values():
        runs = level["runs"]["1"] + level["runs"]["default"]
        assert all(r["steps"] == 600 for r in runs)
        assert {r["threads_used"] for r in level["runs"]["1"]} == {1}
        assert level["default_threads"] == d["cores"]
        # the results do not depend on the thread count or the load beside the run
        assert level["same_final_load"]
        assert level["default_over_one"] == pytest.approx(
            level["default_loop_s"]["median"] / level["one_thread_loop_s"]["median"]
        )
    assert d["checks"]["idle_speedup"] == pytest.approx(1 / d["by_hogs"]["0"]["default_over_one"])


def test_observation_control_smoke() -> None:
    """fe, explicit, the tip deflection on a ramp: after 3.3 time constants of the slowest pole the
    lag is within 10 % of the integral law's r / (k_i dt) (docs/physics.md §5.10)."""
    d = run_script("observation_control.py", "--smoke")
    (row,) = d["runs"]
    assert row["scheme"] == "explicit" and row["method"] == "fe" and row["steps"] == 2000
    # the default damping is 2 omega_1, so k_i = omega_1 / 8 = alpha / 16
    assert row["feedback_rate"] == pytest.approx(row["damping"] / 16, rel=1e-12)
    assert row["lag_at_largest_load"] == pytest.approx(row["integral_lag"], rel=0.1)
    assert row["final_load"] > 0


def test_softening_levels_smoke():
    """benchmarks/softening_levels.py (docs/performance.md §13) to the first softening levels of
    the bilinear beam: the elastic levels' loads are proportional to their displacement (the deck's
    ramp), and the first levels past s0 take secant rounds, at most one factorisation each and
    fewer than one a level in all (the secant terms carry over from one level to the next:
    docs/decisions.md "Softening bonds"), and carry less than the linear load."""
    d = run_script("softening_levels.py", "--levels", "22", "--every", "22")
    rows = d["rows"]
    assert d["levels"] == 22 and [r["level"] for r in rows] == list(range(1, 23))
    elastic = [r for r in rows if r["rounds"] == 0 and r["level"] >= 2]
    slope = rows[2]["load_N"] - rows[1]["load_N"]
    for r in elastic:
        assert r["load_N"] == pytest.approx(slope * (r["level"] - 1), rel=1e-9)
    soft = [r for r in rows if r["rounds"] > 0]
    assert soft, "level 22 must soften bonds"
    assert all(r["factorisations"] <= 1 for r in soft)
    assert sum(r["factorisations"] for r in soft) < len(soft), [r["factorisations"] for r in soft]
    assert all(r["load_N"] < slope * (r["level"] - 1) for r in soft)


def test_adaptive_concrete_smoke():
    """benchmarks/adaptive_concrete.py (docs/validation.md §9.2) at 5 mm: to 6 um at the load point
    (elastic) adaptive NSM from its defaults holds only its start (the notch's elements and 2
    horizons); to 30 um (5.2 kN, softening) the stress criterion has isolated more, still fewer
    particles than the given region, and the load is the given region's within 2 % at both."""
    start = run_script("adaptive_concrete.py", "--smoke")["rows"]
    later = run_script("adaptive_concrete.py", "--smoke", "--max-steps", "30000")["rows"]
    for rows, steps in ((start, 6000), (later, 30000)):
        given, adaptive = rows
        assert (given["variant"], adaptive["variant"]) == ("given", "adaptive@0.9")
        assert given["peak_step"] == adaptive["peak_step"] == steps  # still rising
        assert adaptive["peak_vs_given"] == pytest.approx(0.0, abs=0.02)
        assert adaptive["cracked"] > 0 and adaptive["cracked_within_delta_of_given"] == 1.0
    assert start[1]["pd_particles"] < later[1]["pd_particles"] < later[0]["pd_particles"]


def test_mixed_mode_beam_explicit_variants_smoke():
    """benchmarks/mixed_mode_beam.py's explicit variants (docs/validation.md §9.4), 400 steps each
    (``--cost-steps``): each runs the explicit scheme with the solver its name says, and its load
    point follows the deck's ramp (rate x steps)."""
    d = run_script("mixed_mode_beam.py", "--only", "nsm_explicit_equilibrium,nsm_explicit_adr",
                   "--explicit-rates", "1e-8", "--cost-steps", "400")
    rows = {r["variant"]: r for r in d["rows"]}
    assert set(rows) == {"nsm_explicit_equilibrium", "nsm_explicit_adr"}
    for name, r in rows.items():
        assert r["scheme"] == "explicit" and r["solver"] == name.rsplit("_", 1)[1]
        assert r["steps"] == 400 and r["rate_m_per_step"] == 1e-8
        # the reaction rises while elastic, so its peak is the last step's, on the ramp (within a step)
        assert abs(r["peak_displacement"] - 400 * 1e-8) <= 1e-8 * (1 + 1e-9)
        assert r["peak_load"] > 0 and r["first_period_steps"] > 100 and r["loop_us_per_step"] > 0
    assert d["explicit_extrapolation"] is None
