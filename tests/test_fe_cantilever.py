"""The master model end to end through the CLI (issue 2): a uniform 20 x 4 Q4 cantilever under a
1000 N tip load spread over the 5 end nodes settles to the static Q4 answer."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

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


def _static_q4_tip() -> float:
    """Independent static answer: assemble the dense Q4 stiffness in numpy and solve K d = f."""
    E, nu, t = 22e9, 1.0 / 3.0, 0.2
    xs = np.linspace(0.0, 1.0, 21)
    ys = np.linspace(0.0, 0.2, 5)
    nx = len(xs)
    nodes = np.array([[x, y] for y in ys for x in xs])
    D = E / (1 - nu**2) * np.array([[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]])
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


def test_static_reference_is_the_issue_number():
    assert abs(_static_q4_tip() / 1.1281e-4 - 1) < 1e-3


def test_damped_explicit_cantilever_settles_to_the_static_q4_answer(tmp_path: Path):
    xs = ", ".join(f"{0.05 * i:.2f}" for i in range(21))
    deck = tmp_path / "cantilever.toml"
    deck.write_text(DECK.format(x=xs, steps=20000))
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", "run", str(deck), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "fe"
    assert summary["steps"] == 20000
    tip = summary["final_displacement"]
    assert abs(tip / _static_q4_tip() - 1) < 1e-3, tip
    assert abs(tip / 1.1281e-4 - 1) < 1e-3, tip
    hist = np.genfromtxt(out / "history.csv", delimiter=",", names=True)
    assert len(hist) == 21
    # Settled: the last two records agree to 1e-4.
    assert abs(hist["displacement"][-1] / hist["displacement"][-2] - 1) < 1e-4
