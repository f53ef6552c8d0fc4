"""Smoke runs of the validation scripts (issue 6), so that they do not rot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def script_json(name: str, *args: str) -> dict:
    """Run benchmarks/NAME with ARGS in a child process; its JSON report."""
    p = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / name), *args],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_validate_paper_smoke_and_tables(tmp_path: Path):
    script = ROOT / "benchmarks" / "validate_paper.py"
    p = subprocess.run(
        [sys.executable, str(script), "--smoke", "--cases", "case1", "--methods", "nsm,pdfem", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    assert [r["method"] for r in report["table"]] == ["nsm", "pdfem"]
    for r in report["table"]:
        assert r["steps"] == 300 and r["case"] == "case1"
        assert r["paper_elastic_limit"] == 1545.0
    rep = tmp_path / "report.json"
    rep.write_text(p.stdout)
    q = subprocess.run(
        [sys.executable, str(script), "--postprocess", str(rep), "--out", str(tmp_path), "--figures", str(tmp_path / "fig")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert q.returncode == 0, q.stderr
    merged = json.loads(q.stdout)
    assert len(merged["paths"]) == 4  # the four paper frames of case I
    assert (tmp_path / "fig" / "paths_case1.png").stat().st_size > 10_000
    t = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "validation_tables.py"), str(rep)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert t.returncode == 0, t.stderr
    assert "| case1 | nsm |" in t.stdout and "| case1 | pdfem |" in t.stdout


def test_fullpd_elastic_smoke():
    r = script_json("fullpd_elastic.py", "--smoke")
    assert set(r["runs"]) == {"fe", "nsm", "fullpd"}
    assert r["runs"]["fullpd"]["pd_nodes"] == 50300
    assert all(v["tip_deflection_m"] > 0 for v in r["runs"].values())


def test_case1_step_probe_smoke():
    p = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "case1_step_probe.py"), "--steps", "20", "--repeats", "1"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["us_per_step_1_thread"] > 0 and r["us_per_step_2_threads"] > 0


def test_adaptive_case1_smoke(tmp_path: Path):
    r = script_json("adaptive_case1.py", "--smoke", "--out", str(tmp_path))
    assert len(r["runs"]) == 6
    given, adaptive = r["runs"][0], r["runs"][-1]
    assert given["first_region_load"] == 0.0  # the region exists from step 0
    assert given["pd_nodes"] == 5600
    # At 3 N per step the root trips within the run, so the adaptive one has a region too.
    assert adaptive["first_region_load"] is not None and adaptive["first_region_load"] > 0


@pytest.mark.full
def test_adaptive_ultimate_smoke(tmp_path: Path):
    r = script_json("adaptive_ultimate.py", "--smoke", "--out", str(tmp_path), "--figure", str(tmp_path / "f.png"),
                    "--far-steps", "400000")
    groups = [run["group"] for run in r["runs"]]
    assert groups.count("column") == len(r["perturbations"]) == 2
    col = [run for run in r["runs"] if run["group"] == "column"]
    assert col[0]["pd_nodes"] == 5600  # the root column from step 0
    # The perturbation is on the load increment, and the ramp is linear in the step: at a common
    # step the perturbed run's load is larger by the relative perturbation.
    h0, h1 = (np.genfromtxt(tmp_path / c["out"] / "history.csv", delimiter=",", names=True) for c in col)
    step = np.intersect1d(h0["step"], h1["step"]).max()
    load0, load1 = h0["load"][h0["step"] == step][0], h1["load"][h1["step"] == step][0]
    assert load0 > 0 and abs(load1 / load0 - 1 - r["perturbations"][1]) < 1e-14
    assert r["column"]["runs"] == 2 and r["column_growth"]["runs"] == r["adaptive"]["runs"] >= 1
    far = [run for run in r["runs"] if run["group"] == "far"]
    assert [run["name"] for run in far] == ["adaptive", "root column given, same growth"]
    assert r["far_steps"] == 1500 and all(run["steps"] == 1500 for run in far)  # smoke caps them
    assert (tmp_path / "f.png").stat().st_size > 5000


def test_crack_depth_follows_the_crack_from_the_top_only():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from adaptive_ultimate import lowest_connected_to_top

    dx = 0.002
    # A crack two particles wide from the top (y = 0.199) down to y = 0.051, and a separate
    # damaged patch at the bottom, as the crushed corner of case I.
    ys = 0.001 + dx * np.arange(25, 100)
    crack = [(x, y) for y in ys for x in (0.011, 0.013)]
    patch = [(x, 0.001 + dx * k) for k in range(3) for x in (0.011, 0.013, 0.015)]
    p = np.array(crack + patch, dtype=np.float32)  # snapshots store float32
    assert abs(lowest_connected_to_top(p, dx) - 0.051) < 1e-6
    # Joined to the patch through a diagonal step, the crack reaches the bottom.
    link = [(0.015, 0.049 - dx * k) for k in range(22)]
    q = np.array(crack + link + patch, dtype=np.float32)
    assert abs(lowest_connected_to_top(q, dx) - 0.001) < 1e-6
    # Without a cracked particle at the top surface there is no crack from the top.
    assert lowest_connected_to_top(np.array(patch, dtype=np.float32), dx) is None


@pytest.mark.full
def test_quasistatic_case1_smoke(tmp_path: Path):
    pytest = __import__("pytest")
    pytest.importorskip("scipy")
    r = script_json("quasistatic_case1.py", "--smoke", "--figure", str(tmp_path / "f.png"))
    for m in ("nsm", "fullpd"):
        run = r["runs"][m]
        assert 0 < run["first_failure_load"] <= run["elastic_limit_load"]
        assert run["tip_deflection_1kN_m"] > 0
    assert (tmp_path / "f.png").stat().st_size > 5000


def test_top_fibre_strain_is_one_for_the_beam_theory_field(tmp_path: Path):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from adaptive_ultimate import TOP_FIBRE_X, top_fibre_strain

    deck = {"peridynamics": {"spacing": 0.002}, "material": {"youngs_modulus": 22e9, "thickness": 0.2}}
    length, h, load = 1.0, 0.2, 3000.0
    xs = 0.001 + 0.002 * np.arange(500)
    x = np.stack([xs, np.full_like(xs, h - 0.001)], axis=1)
    c = 6.0 * load / (22e9 * 0.2 * h * h)
    u = np.zeros_like(x)
    u[:, 0] = c * (length * xs - xs**2 / 2)  # ε_xx = du/dx = 6 P (L - x) / (E b h²)
    nodes = np.array([[0.0, 0.0], [length, 0.0], [length, h], [0.0, h]])
    np.savez(tmp_path / "final_state.npz", pd_x=x, pd_u=u, fe_nodes=nodes)
    r = top_fibre_strain(tmp_path, load, deck)
    assert set(r) == {f"{v:.3f}" for v in TOP_FIBRE_X}
    for v in r.values():
        assert abs(v - 1.0) < 1e-9
    # Half the strain reads as one half: the check is not a tautology.
    np.savez(tmp_path / "final_state.npz", pd_x=x, pd_u=u / 2, fe_nodes=nodes)
    assert all(abs(v - 0.5) < 1e-9 for v in top_fibre_strain(tmp_path, load, deck).values())


def test_strip_relaxation_smoke():
    r = script_json("strip_relaxation.py", "--smoke")
    fe, column = r["runs"][0], r["runs"][1]
    assert fe["method"] == "fe" and fe["pd_nodes"] == 0 and fe["tip_deflection"][-1] > 0
    assert column["pd_nodes"] == 5600  # the paper's 50 x 100 particles plus the layers
    # With one step size throughout (no region changes here), the simulated time is steps x step.
    for run in r["runs"]:
        assert run["steps"] == r["steps"]
        assert abs(run["time_s"] / (run["steps"] * run["time_step"]) - 1) < 1e-12
    # The coupled step is below the master's with the ADR collar (docs/physics.md §5.6).
    assert r["solver"] == "adr" and column["time_step"] < fe["time_step"]


def test_strip_relaxation_smoke_equilibrium():
    r = script_json("strip_relaxation.py", "--smoke", "--solver", "equilibrium")
    fe, column = r["runs"][0], r["runs"][1]
    # at equilibrium the region is a superelement: the master's own step (docs/physics.md §5.7)
    assert column["solver"] == "equilibrium" and abs(column["time_step"] / fe["time_step"] - 1) < 1e-6
    # the quasi-static deflection of the same region is the reference, and the run is near it
    assert column["equilibrium_tip"] > fe["tip_deflection"][-1] > 0
    assert abs(column["tip_deflection"][-1] / column["equilibrium_tip"] - 1) < 0.2
