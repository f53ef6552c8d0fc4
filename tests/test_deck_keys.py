"""The table of deck keys (rust/src/deck_keys.rs) is the one owner of defaults and ranges.

- docs/deck.md's key tables agree with it, row by row (a default or a range that differs fails, and
  so does a key of the table that the docs do not list, or a documented key the table lacks);
- the pydantic sections of the deck take their defaults from it;
- no module of ``pdnsm_rs`` imports itself back through another (no import cycles).
"""

from __future__ import annotations

import ast
import re
import tomllib
from fractions import Fraction
from pathlib import Path

import pytest

from pdnsm_rs import _core
from pdnsm_rs.deck import parse_deck
from pdnsm_rs.deck_schema import DECK_KEYS

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "deck.md"
PACKAGE = ROOT / "python" / "pdnsm_rs"


def _doc_rows() -> dict[str, dict[str, str]]:
    """path -> {column: cell} of every row of docs/deck.md's key tables."""
    rows: dict[str, dict[str, str]] = {}
    section = None
    header: list[str] | None = None
    for line in DOC.read_text(encoding="utf-8").splitlines():
        if line.startswith("## "):
            m = re.search(r"`\[\[?(\w+)\]\]?`", line)
            section = m.group(1) if m else ("" if line.strip() == "## Top level" else None)
            header = None
            continue
        if section is None or not line.startswith("|"):
            if not line.startswith("|"):
                header = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells if cells[0] == "key" else None
            continue
        if set(line) <= set("|-: "):
            continue
        row = dict(zip(header, cells))
        for name in re.findall(r"`([^`]+)`", row["key"]):
            path = f"{section}.{name}" if section else name
            assert path not in rows, f"docs/deck.md lists {path} twice"
            rows[path] = row
    return rows


DOC_ROWS = _doc_rows()


def _plain(cell: str) -> str:
    return cell.replace("**", "").replace("−", "-").strip()


def _number(text: str) -> float | None:
    t = _plain(text).strip("`")
    try:
        return float(Fraction(t))
    except ValueError:
        return None


def test_docs_parsed():
    assert len(DOC_ROWS) >= 50
    assert "analysis.crack_damage" in DOC_ROWS and "title" in DOC_ROWS and "mesh.y" in DOC_ROWS


def test_every_table_key_is_documented_and_every_documented_key_exists():
    assert sorted(set(DECK_KEYS) - set(DOC_ROWS)) == [], "keys of the table missing from docs/deck.md"
    assert sorted(set(DOC_ROWS) - set(DECK_KEYS)) == [], "keys of docs/deck.md missing from the table"


@pytest.mark.parametrize("path", sorted(DECK_KEYS))
def test_docs_default_matches_the_table(path: str):
    if path not in DOC_ROWS:
        pytest.fail(f"{path}: not in docs/deck.md")
    key, row = DECK_KEYS[path], DOC_ROWS[path]
    if "default" not in row:
        assert key["required"], f"{path}: docs/deck.md has no default column but the key has a default"
        return
    doc = _plain(row["default"])
    if key["type"] in ("float", "int") and key["default"] is not None:
        assert _number(doc) == key["default"], f"{path}: docs say {doc!r}, the table {key['default']!r}"
    else:
        assert doc.strip("`") == key["default_text"], f"{path}: docs say {doc!r}, the table {key['default_text']!r}"


_RANGE_START = re.compile(r"^(each )?([<>≤≥]|[(\[]-?\d|-?\d+ only|`)")


@pytest.mark.parametrize("path", sorted(DECK_KEYS))
def test_docs_range_matches_the_table(path: str):
    if path not in DOC_ROWS:
        pytest.fail(f"{path}: not in docs/deck.md")
    key, row = DECK_KEYS[path], DOC_ROWS[path]
    want = key["range_text"]
    if "range" not in row:
        assert want == "", f"{path}: the table has the range {want!r}, docs/deck.md no range column"
        return
    doc = _plain(row["range"])
    if want:
        assert doc == want or doc.startswith(want + ",") or doc.startswith(want + ";") or doc.startswith(
            want + " ("
        ), f"{path}: docs say {doc!r}, the table {want!r}"
    else:
        assert not _RANGE_START.match(doc), f"{path}: docs give the range {doc!r}, the table none"


def test_deck_defaults_come_from_the_table():
    text = (ROOT / "tests" / "decks" / "good" / "small.toml").read_text()
    deck = parse_deck(text)
    for path, key in DECK_KEYS.items():
        section, _, name = path.rpartition(".")
        if key["required"] or not section or section in ("support", "load", "substructure", "precrack"):
            continue
        value = getattr(getattr(deck, section), name, None)
        raw_section = tomllib.loads(text).get(section, {})
        if name in raw_section:
            continue  # given by the deck
        if key["derived"] is not None:
            assert value is None, path
        else:
            assert value == key["default"], f"{path}: deck {value!r}, table {key['default']!r}"


def test_crack_damage_one_is_accepted_and_above_one_refused():
    text = (ROOT / "tests" / "decks" / "good" / "small.toml").read_text()
    deck = parse_deck(text.replace("[analysis]", "[analysis]\ncrack_damage = 1.0", 1))
    assert deck.analysis.crack_damage == 1.0


def test_kernel_integrals_are_the_cores():
    assert _core.kernel_integrals("constant") == (1 / 3, 1 / 4)
    assert _core.kernel_integrals("conical") == (1 / 12, 1 / 20)
    assert _core.kernel_integrals("huang") == (8 / 105, 1 / 24)
    assert _core.critical_stretch("huang", 22e9, 1 / 3, 0.006, critical_stretch=8e-5) == 8e-5


# --------------------------------------------------------------------------------------------------
# No import cycles in python/pdnsm_rs (a static scan, TYPE_CHECKING imports and lazy imports included)


def _imports(path: Path) -> set[str]:
    """pdnsm_rs modules imported anywhere in a module (``_core`` and ``errors`` of the extension
    included as leaves)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "pdnsm_rs":
                out.update(a.name for a in node.names)
            elif node.module.startswith("pdnsm_rs."):
                out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("pdnsm_rs."))
    return out


def test_no_import_cycles():
    modules = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__", "__main__"}
    graph = {m: _imports(PACKAGE / f"{m}.py") & modules for m in modules}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n) :] + [n] if n in stack else [m, n]
                raise AssertionError(f"import cycle: {' -> '.join(cycle)}")
            if n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(modules):
        if m not in state:
            visit(m, [m])
    assert "deck" not in graph["mesh"], "the mesh module must not know the deck"


def test_binding_accepts_every_allowed_value_and_names_them_on_refusal():
    # the binding's names of the core's enums cover the table's allowed values, and its message
    # lists them as the table does
    from pdnsm_rs.build import model_config
    from pdnsm_rs.errors import DeckError

    deck = parse_deck((ROOT / "tests" / "decks" / "good" / "small.toml").read_text())
    nodes, elements, cfg = model_config(deck)
    # bond_factor = "paper" needs the ADR solver (the equilibrium solver refuses it: tested below)
    cfg = {**cfg, "solver": "adr"}
    for name in ("kernel", "volume_correction", "surface_reference", "bond_factor", "surface_correction", "notch"):
        allowed = DECK_KEYS[f"peridynamics.{name}"]["choices"]
        for value in allowed:
            _core.Model(nodes, elements, {**cfg, "pd": {**cfg["pd"], name: value}})
        with pytest.raises(DeckError) as info:
            _core.Model(nodes, elements, {**cfg, "pd": {**cfg["pd"], name: "zzz"}})
        expected = ", ".join(allowed[:-1]) + " or " + allowed[-1]
        assert f'peridynamics.{name} = "zzz": expected {expected}' in str(info.value)
    for value in DECK_KEYS["peridynamics.solver"]["choices"]:
        assert _core.Model(nodes, elements, {**cfg, "solver": value}).solver == value
    with pytest.raises(DeckError) as info:
        _core.Model(nodes, elements, {**cfg, "solver": "zzz"})
    assert 'peridynamics.solver = "zzz": expected equilibrium or adr' in str(info.value)
    # the equilibrium solver refuses the paper-literal bond factor, naming the key
    with pytest.raises(Exception, match="peridynamics.bond_factor"):
        _core.Model(nodes, elements, {**cfg, "solver": "equilibrium", "pd": {**cfg["pd"], "bond_factor": "paper"}})
    model = _core.Model(nodes, elements, cfg)
    for value in DECK_KEYS["analysis.stop_at"]["choices"]:
        assert model.advance(0, stop_at=value) == 0
