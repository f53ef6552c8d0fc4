"""Shared pytest fixtures (keep this small; add fixtures others need here)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root."""
    return ROOT


@pytest.fixture(scope="session")
def examples_dir() -> Path:
    """examples/ (the paper's three cantilever decks)."""
    return ROOT / "examples"


@pytest.fixture(scope="session")
def decks_dir() -> Path:
    """tests/decks/ (good/, bad/ and meshes/)."""
    return ROOT / "tests" / "decks"


@pytest.fixture()
def results_dir(tmp_path: Path) -> Path:
    """A fresh, not yet existing results directory under tmp_path."""
    return tmp_path / "results"
