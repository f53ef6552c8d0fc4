"""summary.py: the peak of an explicit run and how dynamic it is (docs/physics.md §5.12).

The reference of every explicit load is the equilibrium solution: case I under displacement
control peaks at 1536.45 N in the quasi-static scheme (docs/validation.md), the mixed-mode beam
at 20.05 kN (docs/validation.md §9.2, §9.4)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import tomli_w

from pdnsm_rs import _core

sys.path.insert(0, str(Path(__file__).parent))
from bitwise import merge  # noqa: E402

CASE1_EQUILIBRIUM_PEAK = 1536.45  # N, examples/case1_displacement.toml as shipped (quasi-static)
BEAM_EQUILIBRIUM_PEAK = 20.05e3  # N, examples/mixed_mode_beam.toml as shipped (quasi-static)


def run(examples_dir: Path, tmp_path: Path, example: str, changes: dict) -> tuple[dict, str]:
    deck = merge(tomllib.loads((examples_dir / f"{example}.toml").read_text()), changes)
    deck = merge(deck, {"output": {"vtk": False}})
    path = tmp_path / f"{example}.toml"
    path.write_text(tomli_w.dumps(deck))
    out = tmp_path / "out"
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(path), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert p.returncode == 0, p.stderr
    return json.loads((out / "summary.json").read_text()), p.stderr


def test_the_explicit_peak_of_case1_under_displacement_control_is_dynamic_and_says_so(
    examples_dir: Path, tmp_path: Path
):
    s, err = run(examples_dir, tmp_path, "case1_displacement", {"analysis": {"scheme": "explicit"}})
    peak = s["peak"]
    # the spike of the crack's release: far above the equilibrium peak, with the master in motion
    assert peak["load"] > 2.5 * CASE1_EQUILIBRIUM_PEAK
    assert peak["kinetic_energy_ratio"] > 10 * _core.DYNAMIC_PEAK_RATIO
    assert peak["dynamic"] is True
    assert "is dynamic" in err and 'analysis.scheme = "quasistatic"' in err, err
    assert (tmp_path / "out" / "load_displacement.png").stat().st_size > 0


def test_a_quasistatic_peak_has_no_kinetic_energy(examples_dir: Path, tmp_path: Path):
    s, err = run(
        examples_dir, tmp_path, "case1_displacement", {"analysis": {"max_steps": 3000, "record_every": 500}}
    )
    assert s["scheme"] == "quasistatic" and s["peak"] is not None
    assert s["peak"]["kinetic_energy_ratio"] is None and s["peak"]["dynamic"] is None
    assert "is dynamic" not in err


@pytest.mark.full
def test_the_slow_explicit_peak_of_the_mixed_mode_beam_is_not_dynamic(examples_dir: Path, tmp_path: Path):
    rate = 1e-9  # m per master step, docs/validation.md §9.4: +0.48 % against equilibrium
    load = {"box": [0.125, 0.08, 0.125, 0.08], "direction": [0.0, -1.0], "displacement_increment": rate}
    s, err = run(
        examples_dir,
        tmp_path,
        "mixed_mode_beam",
        {
            "load": [load],
            "peridynamics": {"solver": "equilibrium"},
            "analysis": {"scheme": "explicit", "max_steps": 180000, "record_every": 300},
        },
    )
    peak = s["peak"]
    assert peak["load"] == pytest.approx(BEAM_EQUILIBRIUM_PEAK, rel=0.01)
    assert peak["kinetic_energy_ratio"] < _core.DYNAMIC_PEAK_RATIO / 5
    assert peak["dynamic"] is False and "is dynamic" not in err
