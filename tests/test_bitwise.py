"""The example decks, run with the paper's scheme (`solver = "adr"`), give bitwise the results stored
before issue 12 moved the code (tests/bitwise.py says how the hashes were made). This must go on
holding: a change that moves a floating-point operation of that scheme fails here.

The whole decks are the full tier (``-m full``); the fast tier guards their prefixes
(tests/test_bitwise_variants.py, ``*_adr@3000``)."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from bitwise import DECKS, HASHES, ROOT, THREADS, adr_deck, array_hashes, run_hashes

STORED = json.loads(HASHES.read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[tuple[str, int], dict]:
    """Every deck on every thread count, run once for the module. The one-thread runs go two at a
    time (one per core); a two-thread run goes alone, because the thread team's workers spin and a
    second process on the same cores would only slow it down."""
    tmp = tmp_path_factory.mktemp("bitwise")

    def one(job: tuple[str, int]) -> dict:
        deck, threads = job
        path = adr_deck(ROOT / "examples" / f"{deck}.toml", tmp / f"decks-{deck}-{threads}")
        return run_hashes(path, tmp / f"{deck}-{threads}", threads)

    out: dict[tuple[str, int], dict] = {}
    for threads in THREADS:
        jobs = [(d, threads) for d in DECKS]
        with ThreadPoolExecutor(max_workers=2 if threads == 1 else 1) as pool:
            out.update(zip(jobs, pool.map(one, jobs)))
    return out


@pytest.mark.full
@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("deck", DECKS)
def test_example_results_are_bitwise_unchanged(runs, deck: str, threads: int):
    got = runs[(deck, threads)]
    want = STORED[deck]
    assert got["final_state"].keys() == want["final_state"].keys()
    changed = [k for k in want["final_state"] if got["final_state"][k] != want["final_state"][k]]
    assert not changed, f"{deck}, {threads} thread(s): final_state arrays changed: {changed}"
    assert got["summary"] == want["summary"], f"{deck}, {threads} thread(s): summary.json changed"


def test_hashes_see_a_changed_result(tmp_path: Path):
    """The hash is of the results: one changed bit of one array changes it, the zip's time stamp does not."""
    a = np.arange(6.0).reshape(3, 2)
    np.savez(tmp_path / "a.npz", pd_u=a)
    b = a.copy()
    b.view(np.uint64)[0, 0] ^= 1
    np.savez(tmp_path / "b.npz", pd_u=b)
    np.savez(tmp_path / "c.npz", pd_u=a.copy())
    assert array_hashes(tmp_path / "a.npz") != array_hashes(tmp_path / "b.npz")
    assert array_hashes(tmp_path / "a.npz") == array_hashes(tmp_path / "c.npz")
