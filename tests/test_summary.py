"""summary.py: the peak of an explicit run and how dynamic it is (docs/physics.md §5.12), and the
first bond softening of a softening run (docs/physics.md §1.7).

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


def run_deck(deck: dict, where: Path, name: str = "deck") -> tuple[dict, str]:
    """``pdnsm run`` of deck dict ``deck`` (written to ``where/<name>.toml``) into ``where/out``:
    its summary and stderr."""
    where.mkdir(parents=True, exist_ok=True)
    path = where / f"{name}.toml"
    path.write_text(tomli_w.dumps(deck))
    out = where / "out"
    p = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(path), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert p.returncode == 0, p.stderr
    return json.loads((out / "summary.json").read_text()), p.stderr


def run(examples_dir: Path, tmp_path: Path, example: str, changes: dict) -> tuple[dict, str]:
    """``examples/<example>.toml`` with ``changes`` merged in, without VTU files, run in ``tmp_path``."""
    deck = merge(tomllib.loads((examples_dir / f"{example}.toml").read_text()), changes)
    return run_deck(merge(deck, {"output": {"vtk": False}}), tmp_path, example)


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


@pytest.mark.parametrize(
    "scheme, changes, increment",
    [
        # ADR, 3 N per step: the first bond reaches s0 at step ~1200
        ("explicit", {"peridynamics": {"solver": "adr"}, "analysis": {"max_steps": 1300}}, 3.0),
        # the equilibrium solver's levels of 15 N (500 steps of the shipped 0.03 N): at level ~95
        ("quasistatic", {"analysis": {"scheme": "quasistatic", "max_steps": 48500}}, None),
    ],
)
def test_the_first_bond_softening_is_where_a_brittle_bond_of_strength_s0_breaks(
    examples_dir: Path, tmp_path: Path, scheme: str, changes: dict, increment: float | None
):
    """Case I with the bilinear law (f_t = 1.76 MPa: s0 = f_t/E = 8e-5, the deck's critical
    stretch) and as shipped (brittle at 8e-5): up to the first bond past s0 the two runs are the
    same elastic run, so the softening run's first bond softening is the brittle run's first
    failure, at the same step and load, in both schemes; the softening run breaks no bond there
    (s1 is far away) and the brittle run has no softening event."""
    base = merge(tomllib.loads((examples_dir / "case1.toml").read_text()), changes)
    base = merge(base, {"output": {"vtk": False, "plots": False}})
    if increment is not None:
        base["load"][0]["increment"] = increment
    soft = merge(base, {"peridynamics": {"bond_law": "bilinear", "tensile_strength": 1.76e6, "fracture_energy": 2.0}})
    del soft["peridynamics"]["critical_stretch"]
    b, _ = run_deck(base, tmp_path / "brittle")
    s, _ = run_deck(soft, tmp_path / "softening")
    assert b["scheme"] == s["scheme"] == scheme
    failure = b["events"]["first_failure"]
    assert failure is not None, "the brittle run must break a bond"
    assert s["events"]["first_softening"] == failure
    assert s["first_softening_load"] == b["first_failure_load"]
    assert s["events"]["first_failure"] is None or s["events"]["first_failure"]["step"] > failure["step"]
    assert b["events"]["first_softening"] is None and b["first_softening_load"] is None
