"""The master model end to end through the CLI (issue 2): a uniform 20 x 4 Q4 cantilever under a
1000 N tip load spread over the 5 end nodes settles to the static Q4 answer."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DECK = """
title = "Uniform 20 x 4 cantilever, fe"
[material]
youngs_modulus = 22e9
poissons_ratio = 0.3333333333333333
density = 2400.0
thickness = 0.2
[mesh]
x = [{x}]
y = [0.0, 0.05, 0.1, 0.15, 0.2]
[[support]]
box = [0.0, 0.0, 0.0, 0.2]
fix = ["x", "y"]
[[load]]
box = [1.0, 0.0, 1.0, 0.2]
direction = [0.0, -1.0]
value = 1000.0
[analysis]
method = "fe"
max_steps = {steps}
record_every = 1000
stop_at = "max_steps"
[output]
vtk = false
plots = false
"""


def _static_q4_tip(nu: float = 1.0 / 3.0, plane: str = "stress") -> float:
    """Independent static answer: assemble the dense Q4 stiffness in numpy and solve K d = f
    (plane strain with its own formula, not the core's equivalent plane-stress constants)."""
    E, t = 22e9, 0.2
    xs = np.linspace(0.0, 1.0, 21)
    ys = np.linspace(0.0, 0.2, 5)
    nx = len(xs)
    nodes = np.array([[x, y] for y in ys for x in xs])
    if plane == "stress":
        D = E / (1 - nu**2) * np.array([[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]])
    else:
        D = E / ((1 + nu) * (1 - 2 * nu)) * np.array([[1 - nu, nu, 0], [nu, 1 - nu, 0], [0, 0, (1 - 2 * nu) / 2]])
    g = 1 / np.sqrt(3)
    K = np.zeros((2 * len(nodes),) * 2)
    for j in range(4):
        for i in range(20):
            en = [j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i]
            xy = nodes[en]
            ke = np.zeros((8, 8))
            for xi, eta in [(-g, -g), (g, -g), (g, g), (-g, g)]:
                dn = 0.25 * np.array(
                    [[-(1 - eta), (1 - eta), (1 + eta), -(1 + eta)], [-(1 - xi), -(1 + xi), (1 + xi), (1 - xi)]]
                )
                J = dn @ xy
                dxy = np.linalg.solve(J, dn)
                B = np.zeros((3, 8))
                B[0, 0::2] = dxy[0]
                B[1, 1::2] = dxy[1]
                B[2, 0::2] = dxy[1]
                B[2, 1::2] = dxy[0]
                ke += B.T @ D @ B * np.linalg.det(J) * t
            dofs = np.array([[2 * n, 2 * n + 1] for n in en]).ravel()
            K[np.ix_(dofs, dofs)] += ke
    f = np.zeros(2 * len(nodes))
    tip = [j * nx + nx - 1 for j in range(5)]
    for n in tip:
        f[2 * n + 1] = -1000.0 / 5
    fixed = np.array([[2 * j * nx, 2 * j * nx + 1] for j in range(5)]).ravel()
    free = np.setdiff1d(np.arange(2 * len(nodes)), fixed)
    d = np.zeros_like(f)
    d[free] = np.linalg.solve(K[np.ix_(free, free)], f[free])
    return float(-np.mean(d[[2 * n + 1 for n in tip]]))


def _run(text: str, tmp_path: Path) -> tuple[Path, dict]:
    """``pdnsm run`` of deck ``text`` in ``tmp_path``: its results directory and summary."""
    deck = tmp_path / "cantilever.toml"
    deck.write_text(text)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return out, json.loads((out / "summary.json").read_text())


def test_static_reference_is_the_issue_number():
    assert abs(_static_q4_tip() / 1.1281e-4 - 1) < 1e-3


def test_damped_explicit_cantilever_settles_to_the_static_q4_answer(tmp_path: Path):
    xs = ", ".join(f"{0.05 * i:.2f}" for i in range(21))
    out, summary = _run(DECK.format(x=xs, steps=20000), tmp_path)
    assert summary["method"] == "fe"
    assert summary["steps"] == 20000
    tip = summary["final_displacement"]
    assert abs(tip / _static_q4_tip() - 1) < 1e-3, tip
    assert abs(tip / 1.1281e-4 - 1) < 1e-3, tip
    hist = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert len(hist) == 21
    # Settled: the last two records agree to 1e-4.
    assert abs(hist["displacement"][-1] / hist["displacement"][-2] - 1) < 1e-4


def test_plane_strain_cantilever_settles_to_the_static_plane_strain_answer(tmp_path: Path):
    """``material.plane = "strain"`` with nu = 0.2 (method fe): the settled tip is the numpy
    plane-strain Q4 answer, stiffer than plane stress by about 1/(1 - nu^2) in bending."""
    xs = ", ".join(f"{0.05 * i:.2f}" for i in range(21))
    text = DECK.format(x=xs, steps=20000).replace("poissons_ratio = 0.3333333333333333", 'poissons_ratio = 0.2\nplane = "strain"')
    assert 'plane = "strain"' in text
    tip = _run(text, tmp_path)[1]["final_displacement"]
    strain, stress = _static_q4_tip(0.2, "strain"), _static_q4_tip(0.2, "stress")
    assert abs(tip / strain - 1) < 1e-3, (tip, strain)
    assert 0.9 < strain / stress < 0.99  # bending: (1 - nu^2) = 0.96, less shear's share


def test_plane_strain_is_refused_for_the_pd_methods(tmp_path: Path):
    """Bond-based PD here is plane stress: a PD method with ``plane = "strain"`` exits 2 naming
    the key and what to use."""
    case1 = (Path(__file__).resolve().parents[1] / "examples" / "case1.toml").read_text()
    deck = tmp_path / "strain.toml"
    deck.write_text(case1.replace("[material]", '[material]\nplane = "strain"', 1))
    proc = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "validate", str(deck)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    assert "material.plane" in proc.stderr and "method fe" in proc.stderr and "Traceback" not in proc.stderr
    # one owner: the core refuses a PD method's plane strain with the same words when built directly
    from pdnsm_rs import _core
    from pdnsm_rs.build import model_config
    from pdnsm_rs.deck import parse_deck
    from pdnsm_rs.errors import DeckError

    why = _core.plane_refusal_of("nsm", "strain")
    assert why and why in proc.stderr and _core.plane_refusal_of("fe", "strain") is None
    assert _core.plane_refusal_of("nsm", "stress") is None
    nodes, elements, cfg = model_config(parse_deck(case1))
    with pytest.raises(DeckError, match="material.plane"):
        _core.Model(nodes, elements, {**cfg, "material": {**cfg["material"], "plane": "strain"}})
