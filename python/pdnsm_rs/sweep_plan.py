"""A sweep's plan: the ``--set`` keys and values, and the validated deck of every run (issue 16).

:func:`parse_set` reads the CLI's ``--set KEY=V1,V2`` (dotted deck keys with ``[i]`` for arrays of
tables, e.g. ``load[0].increment``; values are TOML values, a bare word a string) and checks every
key against the core's key table (:data:`pdnsm_rs.deck_schema.DECK_KEYS`); :func:`plan` builds the
deck of every combination and validates it as ``pdnsm validate`` does
(:func:`pdnsm_rs.deck.build_deck`); :func:`run_deck_text` is a run's ``deck.toml``.
"""

from __future__ import annotations

import copy
import itertools
import re
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import tomli_w

from pdnsm_rs.deck import Deck, build_deck
from pdnsm_rs.deck_schema import DECK_KEYS
from pdnsm_rs.errors import DeckError

__all__ = [
    "KeyPath",
    "Run",
    "format_value",
    "parse_key",
    "parse_set",
    "parse_values",
    "plan",
    "run_deck_text",
    "toml_text",
]

_ARRAY_SECTIONS = frozenset(
    name for name, f in Deck.model_fields.items() if typing.get_origin(f.annotation) is list
)
_KEY_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?(?:\.([A-Za-z_][A-Za-z0-9_]*))?$")
_BARE_WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_.+\-]*$")


# --------------------------------------------------------------------------------------------------
# keys and values


@dataclass(frozen=True)
class KeyPath:
    """A deck key: ``section.key``, ``section[i].key`` or a top-level ``key``."""

    text: str
    section: str
    index: Optional[int]
    key: Optional[str]

    @property
    def table_path(self) -> str:
        """The path in the core's key table (no index): ``load.increment``."""
        return self.section if self.key is None else f"{self.section}.{self.key}"


def parse_key(text: str, source: str = "--set") -> KeyPath:
    """Check ``text`` against the deck's key table; :class:`DeckError` naming it if unknown."""
    t = text.strip()
    m = _KEY_RE.match(t)
    if not m:
        raise DeckError(f"{source}: {text!r}: not a deck key (section.key, or section[i].key for an array of tables)")
    sec, idx, key = m.group(1), m.group(2), m.group(3)
    kp = KeyPath(t, sec, None if idx is None else int(idx), key)
    if kp.table_path not in DECK_KEYS:
        import difflib

        near = difflib.get_close_matches(kp.table_path, list(DECK_KEYS), n=1)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise DeckError(f"{source}: {t}: unknown deck key{hint}; the keys are in docs/deck.md")
    if sec in _ARRAY_SECTIONS and kp.index is None:
        raise DeckError(f"{source}: {t}: [[{sec}]] is an array of tables: give its index, e.g. {sec}[0].{key}")
    if sec not in _ARRAY_SECTIONS and kp.index is not None:
        raise DeckError(f"{source}: {t}: [{sec}] is a table, not an array of tables: drop the [{kp.index}]")
    return kp


def _split_top(text: str) -> list[str]:
    """Split at the commas outside brackets and quotes."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def parse_values(key: str, text: str) -> list[Any]:
    """``V1,V2,...`` as TOML values (a bare word such as ``nsm`` is a string); DeckError naming
    ``key`` for an empty list or an empty value."""
    if not text.strip():
        raise DeckError(f"--set {key}: no values (give KEY=V1,V2,...)")
    values = []
    for tok in _split_top(text):
        tok = tok.strip()
        if not tok:
            raise DeckError(f"--set {key}={text}: an empty value in the list")
        try:
            values.append(tomllib.loads(f"v = {tok}")["v"])
        except tomllib.TOMLDecodeError:
            if _BARE_WORD.match(tok):
                values.append(tok)
            else:
                raise DeckError(f"--set {key}: {tok!r} is not a TOML value") from None
    return values


def parse_set(items: list[str]) -> dict[str, list[Any]]:
    """The CLI's ``--set KEY=V1,V2`` items as ``{key: [values]}`` (keys checked, in order given)."""
    out: dict[str, list[Any]] = {}
    for item in items:
        if "=" not in item:
            raise DeckError(f"--set {item}: expected KEY=V1,V2,...")
        key, _, text = item.partition("=")
        kp = parse_key(key, "--set")
        if kp.text in out:
            raise DeckError(f"--set {kp.text}: given twice")
        out[kp.text] = parse_values(kp.text, text)
    return out


def _set(raw: dict, kp: KeyPath, value: Any, source: str) -> None:
    """Set ``kp`` to ``value`` in the deck dict ``raw``."""
    if kp.key is None:
        raw[kp.section] = value
        return
    if kp.section in _ARRAY_SECTIONS:
        items = raw.get(kp.section)
        n = len(items) if isinstance(items, list) else 0
        if kp.index is None or kp.index >= n:
            raise DeckError(f"{source}: {kp.text}: the deck has {n} [[{kp.section}]] table(s)")
        table = items[kp.index]
    else:
        table = raw.setdefault(kp.section, {})
    if not isinstance(table, dict):
        raise DeckError(f"{source}: {kp.text}: [{kp.section}] is not a table in the deck")
    table[kp.key] = value


# --------------------------------------------------------------------------------------------------
# the runs


def format_value(v: Any) -> str:
    """A varied key's value as a run name and the figure write it (``8e-05``, ``true``, ``[1,2]``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(format_value(x) for x in v) + "]"
    return str(v)


def _short_names(keys: list[str]) -> list[str]:
    """The last component of each key (``critical_stretch``), or the whole path where two keys
    share it."""
    last = [k.split(".")[-1] for k in keys]
    return [ls if last.count(ls) == 1 else k for k, ls in zip(keys, last)]


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+\-]", "_", text)


@dataclass
class Run:
    """One run of a sweep: its name (the results directory's), its values, its deck."""

    name: str
    values: dict[str, Any]
    deck: Deck
    raw: dict = field(repr=False, default_factory=dict)


def _checked_params(params: dict[str, list[Any]]) -> list[tuple[KeyPath, list[Any]]]:
    """``params`` as (key, values) pairs; DeckError for no key, a bad key or an empty list."""
    if not params:
        raise DeckError("sweep: no parameter to vary (give --set KEY=V1,V2,...)")
    keys = []
    for k, vals in params.items():
        kp = parse_key(k, "sweep")
        if isinstance(vals, (str, bytes)) or not hasattr(vals, "__iter__"):
            raise DeckError(f"sweep: {kp.text}: expected a list of values, got {vals!r}")
        vals = list(vals)
        if not vals:
            raise DeckError(f"sweep: {kp.text}: an empty list of values")
        keys.append((kp, vals))
    return keys


def plan(deck: Deck, params: dict[str, list[Any]]) -> list[Run]:
    """The runs of ``deck`` over the product of ``params`` (``{key: [values]}``), each deck
    validated as ``pdnsm validate`` does. Every problem of every run is collected into one
    :class:`DeckError`, one line each, naming the run and the key; nothing is run."""
    keys = _checked_params(params)
    short = _short_names([kp.text for kp, _ in keys])
    runs: list[Run] = []
    errors: list[str] = []
    seen: dict[str, int] = {}
    for combo in itertools.product(*[vals for _, vals in keys]):
        values = {kp.text: v for (kp, _), v in zip(keys, combo)}
        name = _safe("__".join(f"{s}={format_value(v)}" for s, v in zip(short, combo)))
        if name in seen:
            seen[name] += 1
            name = f"{name}__{seen[name]}"
        else:
            seen[name] = 1
        raw = deck.toml_dict()
        label = f"sweep run {name}"
        try:
            for (kp, _), v in zip(keys, combo):
                _set(raw, kp, v, f"{label}: {deck.source}")
            run_deck = build_deck(raw, deck.source, deck.base_dir)
        except DeckError as e:
            errors += [f"{label}: {line}" for line in str(e).splitlines()]
            continue
        runs.append(Run(name, values, run_deck, raw))
    if errors:
        raise DeckError("\n".join(dict.fromkeys(errors)))
    return runs


# --------------------------------------------------------------------------------------------------
# a deck as TOML (the run's deck.toml)


def toml_text(raw: dict) -> str:
    """A deck dict (top-level values, tables, arrays of tables) as TOML text (:mod:`tomli_w`)
    that :func:`tomllib.loads` reads back to the same dict."""
    try:
        return tomli_w.dumps(raw)
    except TypeError as e:  # a value TOML has no type for
        raise DeckError(f"a deck value cannot be written as TOML: {e}") from None


def run_deck_text(run: Run) -> str:
    """The ``deck.toml`` of ``run``: its deck dict, a relative mesh file anchored where the
    original deck is (the run's deck lives elsewhere)."""
    raw = copy.deepcopy(run.raw)
    mesh = raw.get("mesh")
    if isinstance(mesh, dict) and isinstance(mesh.get("file"), str):
        p = Path(mesh["file"])
        if not p.is_absolute():
            mesh["file"] = str(((run.deck.base_dir or Path.cwd()) / p).resolve())
    return toml_text(raw)
