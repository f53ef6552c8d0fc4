"""Hostile input through the Python API (issue 7): the core's constructor
``_core.Model(nodes, elements, config)``, ``Model.restore`` and master-mesh files.

The property: a DeckError/PdnsmError with a message, or a model that then advances a few steps;
never a pyo3 PanicException (a BaseException, so it is not swallowed below), another exception
type, a hang or an out-of-memory kill. Bounded: PDNSM_FUZZ_EXAMPLES examples per property
(default 300, derandomized so CI time is stable), PDNSM_MEMORY_LIMIT lowered to 200 MB so that an
accepted PD body stays small. The committed corpus ``tests/fuzz_corpus/`` (explicit regression
inputs, one JSON file each, and hostile mesh files) runs every time.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pdnsm_rs import _core
from pdnsm_rs.errors import DeckError, PdnsmError

CORPUS = Path(__file__).resolve().parent / "fuzz_corpus"
EXAMPLES = int(os.environ.get("PDNSM_FUZZ_EXAMPLES", "300"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=os.environ.get("PDNSM_FUZZ_RANDOM", "") in ("", "0"),  # PDNSM_FUZZ_RANDOM=1 explores
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
STATS = {"inputs": 0, "accepted": 0, "refused": 0}


@pytest.fixture(autouse=True)
def small_memory_limit(monkeypatch):
    monkeypatch.setenv("PDNSM_MEMORY_LIMIT", "2e8")


def base() -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """A valid small NSM model: 4 x 2 elements of 0.05 m, column 0 as PD (spacing 1 cm)."""
    xs, ys = [0.0, 0.05, 0.1, 0.15, 0.2], [0.0, 0.05, 0.1]
    nodes = np.array([[x, y] for y in ys for x in xs], dtype=np.float64)
    elements = np.array([[j * 5 + i, j * 5 + i + 1, (j + 1) * 5 + i + 1, (j + 1) * 5 + i] for j in range(2) for i in range(4)], dtype=np.int64)
    cfg: dict[str, Any] = {
        "material": {"youngs_modulus": 22e9, "poissons_ratio": 1 / 3, "thickness": 0.2, "density": 2400.0},
        "method": "nsm",
        "supports": [(0, 0), (0, 1), (5, 0), (5, 1), (10, 0), (10, 1)],
        "loads": [{"nodes": [9], "direction": (0.0, -1.0), "increment": 50.0, "value": None}],
        "time_step": None,
        "damping": None,
        "crack_damage": 0.35,
        "collapse_factor": 10.0,
        "threads": 1,
        "substructures": [[0, 4]],
        "precracks": [(0.02, 0.1, 0.02, 0.07, 0.0)],
        "pd": {
            "spacing": 0.01,
            "horizon": 0.03,
            "kernel": "huang",
            "micromodulus": None,
            "critical_stretch": 8e-5,
            "fracture_energy": None,
            "surface_correction": "energy",
            "volume_correction": None,
            "surface_reference": None,
            "bond_factor": None,
            "notch": None,
            "boundary_bonds_breakable": True,
            "adr_mass_factor": 5.0,
        },
        "adr_iterations": 1,
        "adr_tolerance": None,
        "adr_max_iterations": 1000,
    }
    return nodes, elements, cfg


def attempt(nodes: Any, elements: Any, cfg: Any, steps: int = 3) -> str:
    """Build (and advance) a model: 'accepted' or 'refused'; anything else fails the test (a
    PanicException, a BaseException, becomes an AssertionError so that hypothesis shrinks it)."""
    try:
        return _attempt(nodes, elements, cfg, steps)
    except (PdnsmError, AssertionError):
        raise
    except BaseException as e:  # noqa: BLE001 - PanicException derives from BaseException
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        raise AssertionError(f"{type(e).__name__}: {e} on config {cfg!r}") from None


def _attempt(nodes: Any, elements: Any, cfg: Any, steps: int) -> str:
    STATS["inputs"] += 1
    t0 = time.perf_counter()
    try:
        m = _core.Model(nodes, elements, cfg)
    except PdnsmError as e:
        assert str(e), "an error without a message"
        STATS["refused"] += 1
        return "refused"
    try:
        m.advance(steps)
        m.pd_fields(), m.fe_u(), m.events(), m.element_strain(), m.element_stress(), m.growth_candidates()
        s = m.state()
        m.restore(s)
    except PdnsmError as e:
        assert str(e)
    assert time.perf_counter() - t0 < 60, "a single input took over a minute"
    STATS["accepted"] += 1
    return "accepted"


HOSTILE = st.sampled_from(
    [0, -1, 0.0, -0.0, -1.0, 1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf, 2**63, -(2**63), 2**70, "x", None, [], True, [1, 2], {}]
)
SMALLF = st.floats(allow_nan=True, allow_infinity=True, width=64) | HOSTILE

# (path into the config, strategy for the value)
LEAVES = [
    (("material", "youngs_modulus"), SMALLF),
    (("material", "poissons_ratio"), SMALLF | st.sampled_from([0.25, 0.49, 1.0])),
    (("material", "thickness"), SMALLF),
    (("material", "density"), SMALLF),
    (("method",), st.sampled_from(["nsm", "pdfem", "fullpd", "fe", "NSM", "", "x" * 1000]) | HOSTILE),
    (("time_step",), SMALLF | st.sampled_from([1e-30, 1e-3, 10.0])),
    (("unsafe_time_step",), st.booleans() | HOSTILE),
    (("damping",), SMALLF),
    (("crack_damage",), SMALLF),
    (("collapse_factor",), SMALLF),
    (("threads",), st.sampled_from([0, 1, 2, 1025, 10**6, 10**12, -1]) | HOSTILE),
    (("adr_iterations",), st.sampled_from([0, 1, 5, 10**6 + 1, 10**12, -1]) | HOSTILE),
    (("adr_tolerance",), SMALLF),
    (("adr_max_iterations",), st.sampled_from([0, 1, 50, 10**9, -3]) | HOSTILE),
    (("pd", "spacing"), SMALLF | st.sampled_from([1e-4, 1e-6, 1e-9, 0.2, 5.0])),
    (("pd", "horizon"), SMALLF | st.sampled_from([1e-4, 0.01, 0.2, 5.0])),
    (("pd", "kernel"), st.sampled_from(["constant", "conical", "huang", "gauss"]) | HOSTILE),
    (("pd", "micromodulus"), SMALLF),
    (("pd", "critical_stretch"), SMALLF),
    (("pd", "fracture_energy"), SMALLF),
    (("pd", "surface_correction"), st.sampled_from(["none", "energy", "volume"]) | HOSTILE),
    (("pd", "volume_correction"), st.sampled_from(["none", "mo14", "x"]) | HOSTILE),
    (("pd", "notch"), st.sampled_from(["cut", "removal_only", "x"]) | HOSTILE),
    (("pd", "adr_mass_factor"), SMALLF),
    (("pd",), st.sampled_from([None, {}, [], "pd"])),
    (("substructures",), st.lists(st.lists(st.integers(-3, 12) | st.sampled_from([10**9, 2**64]), max_size=5), max_size=3) | HOSTILE),
    (
        ("precracks",),
        st.lists(st.tuples(SMALLF, SMALLF, SMALLF, SMALLF, SMALLF) | st.sampled_from([(0.05, 0.05, 0.05, 0.05, 0.0), (5, 5, 6, 6, 0.0), (0, 0, 0.2, 0.1, 1.0)]), max_size=3)
        | HOSTILE,
    ),
    (("supports",), st.lists(st.tuples(st.integers(-2, 20) | st.just(10**9), st.integers(-1, 3)), max_size=6) | HOSTILE),
    (
        ("loads",),
        st.lists(
            st.fixed_dictionaries(
                {
                    "nodes": st.lists(st.integers(-1, 20) | st.just(10**9), max_size=3) | HOSTILE,
                    "direction": st.tuples(SMALLF, SMALLF) | HOSTILE,
                    "increment": SMALLF,
                    "value": SMALLF,
                }
            ),
            max_size=2,
        )
        | HOSTILE,
    ),
]


def set_path(cfg: dict, path: tuple, value: Any) -> None:
    d = cfg
    for k in path[:-1]:
        if not isinstance(d.get(k), dict):
            return
        d = d[k]
    d[path[-1]] = value


@st.composite
def mutated_config(draw):
    nodes, elements, cfg = base()
    for _ in range(draw(st.integers(1, 4))):
        path, strat = draw(st.sampled_from(LEAVES))
        set_path(cfg, path, draw(strat))
    if draw(st.booleans()):
        cfg["method"] = draw(st.sampled_from(["nsm", "pdfem", "fullpd", "fe"]))
    return nodes, elements, cfg


@FUZZ
@given(mutated_config())
def test_hostile_configs_never_panic(case):
    attempt(*case)


@st.composite
def mutated_mesh(draw):
    nodes, elements, cfg = base()
    kind = draw(st.sampled_from(["node_value", "collapse", "clockwise", "index", "repeat", "shape", "empty", "dtype", "huge"]))
    if kind == "node_value":
        i = draw(st.integers(0, len(nodes) - 1))
        nodes[i, draw(st.integers(0, 1))] = draw(st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e15]))
    elif kind == "collapse":  # a degenerate quad: two corners on top of each other, or collinear
        e = draw(st.integers(0, len(elements) - 1))
        a, b = draw(st.sampled_from([(0, 1), (0, 2), (1, 3)]))
        nodes[elements[e, b]] = nodes[elements[e, a]]
    elif kind == "clockwise":
        e = draw(st.integers(0, len(elements) - 1))
        elements[e] = elements[e][::-1]
    elif kind == "index":
        elements[draw(st.integers(0, len(elements) - 1)), draw(st.integers(0, 3))] = draw(st.sampled_from([-1, 15, 10**9, 2**62]))
    elif kind == "repeat":
        e = draw(st.integers(0, len(elements) - 1))
        elements[e, 1] = elements[e, 0]
    elif kind == "shape":
        nodes = draw(st.sampled_from([nodes[:, :1], np.zeros((0, 2)), np.zeros((3, 3)), nodes.reshape(-1)]))
    elif kind == "empty":
        elements = np.zeros((0, 4), dtype=np.int64)
    elif kind == "dtype":
        nodes = draw(st.sampled_from([nodes.astype(np.float32), nodes.astype(np.int64), nodes.tolist(), "nodes", None]))
    else:  # an enormous domain with the same PD spacing: refused on its memory estimate
        nodes = nodes * draw(st.sampled_from([1e3, 1e6]))
        cfg["method"] = draw(st.sampled_from(["fullpd", "nsm"]))
    return np.asarray(nodes) if isinstance(nodes, np.ndarray) else nodes, elements, cfg


@FUZZ
@given(mutated_mesh())
def test_hostile_meshes_never_panic(case):
    attempt(*case)


@st.composite
def mutated_state(draw):
    return draw(st.sampled_from(["u", "v", "f", "f_prev", "broken", "precut", "elements", "step", "displacements", "time_step", "time", "events", "substructures", "started"])), draw(
        st.sampled_from(["drop", "nan", "short", "long", "neg", "type", "huge"])
    )


@FUZZ
@given(mutated_state())
def test_hostile_states_are_refused(case):
    key, how = case
    nodes, elements, cfg = base()
    m = _core.Model(nodes, elements, cfg)
    m.advance(5)
    s = m.state()
    target = s["substructures"][0] if key in ("u", "v", "f", "f_prev", "broken", "precut", "elements", "started") else s
    v = target[key]
    if how == "drop":
        del target[key]
    elif how == "nan":
        target[key] = np.full_like(v, np.nan, dtype=np.float64) if isinstance(v, np.ndarray) else math.nan
    elif how == "short":
        if isinstance(v, dict):
            target[key] = dict(list(v.items())[:-1])
        else:
            target[key] = v[:-1] if hasattr(v, "__len__") and len(v) else -1
    elif how == "long":
        target[key] = np.concatenate([v, v[:1]]) if isinstance(v, np.ndarray) and len(v) else [v, v]
    elif how == "neg":
        target[key] = -np.abs(v) - 1 if isinstance(v, np.ndarray) else -1
    elif how == "type":
        target[key] = "x"
    else:
        target[key] = np.full_like(v, 2**62) if isinstance(v, np.ndarray) and v.dtype.kind == "i" else 1e300
    STATS["inputs"] += 1
    fresh = _core.Model(nodes, elements, cfg)
    try:
        fresh.restore(s)
    except PdnsmError as e:
        assert str(e)
        STATS["refused"] += 1
        return
    STATS["accepted"] += 1  # e.g. 1e300 as a damping value is legal; the model must still step
    try:
        fresh.advance(2)
    except PdnsmError:
        pass


def test_huge_particle_count_is_refused_before_allocating(monkeypatch):
    """Spacing 1 um on 0.2 x 0.1 m: 2e10 particles; refused at once, the message names the estimate."""
    monkeypatch.delenv("PDNSM_MEMORY_LIMIT")
    nodes, elements, cfg = base()
    cfg["pd"].update(spacing=1e-6, horizon=3e-6)
    cfg["method"] = "fullpd"
    t0 = time.perf_counter()
    with pytest.raises(DeckError) as e:
        _core.Model(nodes, elements, cfg)
    assert time.perf_counter() - t0 < 5
    msg = str(e.value)
    assert "memory estimate" in msg and "GB" in msg and "PDNSM_MEMORY_LIMIT" in msg
    # the documented default cap is 4 GiB, and the variable moves it
    monkeypatch.setenv("PDNSM_MEMORY_LIMIT", "1e4")
    nodes, elements, cfg = base()
    with pytest.raises(DeckError, match="memory estimate"):
        _core.Model(nodes, elements, cfg)
    monkeypatch.setenv("PDNSM_MEMORY_LIMIT", "lots")
    with pytest.raises(DeckError, match="PDNSM_MEMORY_LIMIT"):
        _core.Model(nodes, elements, cfg)


def test_thread_and_iteration_caps():
    nodes, elements, cfg = base()
    for key, value in (("threads", 10**6), ("adr_iterations", 10**7)):
        c = copy.deepcopy(cfg)
        c[key] = value
        with pytest.raises(DeckError, match="at most|above the limit"):
            _core.Model(nodes, elements, c)


# ------------------------------------------------------------------------------------------------
# the committed corpus
# ------------------------------------------------------------------------------------------------


def _decode(obj: Any) -> Any:
    """JSON has no NaN/inf/tuples: strings "nan", "inf", "-inf" stand for them."""
    if isinstance(obj, str) and obj in ("nan", "inf", "-inf"):
        return float(obj)
    if isinstance(obj, list):
        return [_decode(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _decode(v) for k, v in obj.items()}
    return obj


def corpus_cases() -> list[Path]:
    return sorted((CORPUS / "model").glob("*.json"))


@pytest.mark.parametrize("path", corpus_cases(), ids=lambda p: p.stem)
def test_corpus_model_inputs(path: Path):
    """Each file: {"patch": {config keys to replace}, "nodes": [...]?, "elements": [...]?,
    "expect": "refused" | "accepted" | "any"}."""
    spec = json.loads(path.read_text())
    nodes, elements, cfg = base()
    patch = _decode(spec.get("patch", {}))
    for key in ("precracks", "supports"):  # the core takes tuples here (JSON has only lists)
        if isinstance(patch.get(key), list):
            patch[key] = [tuple(v) if isinstance(v, list) else v for v in patch[key]]
    for ld in patch.get("loads", []) if isinstance(patch.get("loads"), list) else []:
        if isinstance(ld.get("direction"), list):
            ld["direction"] = tuple(ld["direction"])
    for k, v in patch.items():
        if isinstance(v, dict) and isinstance(cfg.get(k), dict):
            cfg[k].update(v)
        else:
            cfg[k] = v
    if "nodes" in spec:
        nodes = np.asarray(_decode(spec["nodes"]), dtype=np.float64)
    if "elements" in spec:
        elements = np.asarray(spec["elements"], dtype=np.int64).reshape(-1, 4)
    got = attempt(nodes, elements, cfg)
    if spec.get("expect", "any") != "any":
        assert got == spec["expect"], spec.get("why", "")


def mesh_files() -> list[Path]:
    return sorted(p for p in (CORPUS / "meshes").iterdir() if p.is_file())


@pytest.mark.parametrize("mesh", mesh_files(), ids=lambda p: p.name)
def test_corpus_malicious_mesh_files(tmp_path: Path, mesh: Path):
    """A deck pointing at each hostile mesh file: DeckError (or MeshError) with a message, in
    bounded time, never another exception."""
    from pdnsm_rs.build import build_model
    from pdnsm_rs.deck import parse_deck

    target = tmp_path / mesh.name
    target.write_bytes(mesh.read_bytes())
    text = f"""
[material]
youngs_modulus = 22e9
poissons_ratio = 0.3333333333
density = 2400.0
thickness = 0.2
[mesh]
file = "{mesh.name}"
[[support]]
box = [0.0, 0.0, 0.0, 0.2]
fix = ["x", "y"]
[[load]]
box = [1.0, 0.1, 1.0, 0.1]
direction = [0.0, -1.0]
increment = 0.03
[analysis]
method = "fe"
"""
    t0 = time.perf_counter()
    STATS["inputs"] += 1
    try:
        deck = parse_deck(text, source=str(tmp_path / "d.toml"), base_dir=tmp_path)
        build_model(deck)
    except DeckError as e:
        assert str(e)
        STATS["refused"] += 1
    else:  # pragma: no cover - every corpus mesh is hostile
        pytest.fail(f"{mesh.name} was accepted")
    assert time.perf_counter() - t0 < 30


def test_report_counts(capsys):
    """Prints how many inputs the fuzz tests tried (run last: -p no:randomly keeps file order)."""
    with capsys.disabled():
        print(f"\nfuzz: {STATS['inputs']} inputs, {STATS['accepted']} accepted, {STATS['refused']} refused")
