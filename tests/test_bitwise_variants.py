"""The default solver and the quasi-static scheme give bitwise the results hashed on main before
issue 24 moved any code (tests/bitwise.py :data:`VARIANTS` says which runs and how they were made).

The fast tier runs every variant's short prefix (``NAME@STEPS``, seconds each) and the ADR decks'
prefixes; the full tier (``-m full``, `.ci/run`) runs every variant to its end. Each on 1 and 2
threads: a change that moves one floating-point operation of any of these paths fails here."""

from __future__ import annotations

import json

import pytest

from bitwise import PREFIX_ONLY, PREFIXES, THREADS, VARIANT_HASHES, VARIANTS, variant_hashes

STORED = json.loads(VARIANT_HASHES.read_text())
PREFIX_RUNS = [f"{n}@{PREFIXES[n]}" for n in VARIANTS]
FULL_RUNS = [n for n in VARIANTS if n not in PREFIX_ONLY]


def check(run: str, threads: int, tmp) -> None:
    got = variant_hashes(run, tmp, threads)
    want = STORED[run]
    assert got["final_state"].keys() == want["final_state"].keys()
    changed = [k for k in want["final_state"] if got["final_state"][k] != want["final_state"][k]]
    assert not changed, f"{run}, {threads} thread(s): final_state arrays changed: {changed}"
    assert got["summary"] == want["summary"], f"{run}, {threads} thread(s): summary.json changed"


def test_every_variant_has_stored_hashes_of_its_prefix_and_its_end():
    assert sorted(STORED) == sorted(PREFIX_RUNS + FULL_RUNS)


@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("run", PREFIX_RUNS)
def test_variant_prefix_is_bitwise_unchanged(run: str, threads: int, tmp_path):
    check(run, threads, tmp_path)


@pytest.mark.full
@pytest.mark.parametrize("threads", THREADS)
@pytest.mark.parametrize("run", FULL_RUNS)
def test_variant_is_bitwise_unchanged_to_its_end(run: str, threads: int, tmp_path):
    check(run, threads, tmp_path)
