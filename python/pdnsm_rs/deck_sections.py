"""A deck's sections validated one by one, and pydantic's errors read as deck lines.

Each section is validated on its own (:func:`views`), so that a type error in one section does not
hide a cross-check failure in another; the fields that did validate give a best-effort view of a
section for the cross-checks of :mod:`pdnsm_rs.deck`. Every pydantic error becomes one
``(<key.path>, <what is wrong>)`` pair in TOML's words (:func:`_pydantic_messages`).
"""

from __future__ import annotations

from typing import Annotated, Any, Optional

from pydantic import BaseModel, Field, TypeAdapter, ValidationError

from pdnsm_rs.deck_schema import (
    SECTION_CONFIG,
    Analysis,
    CrackDetection,
    Load,
    Material,
    Mesh,
    Observe,
    Output,
    Peridynamics,
    Precrack,
    Substructure,
    Support,
)

_SECTIONS: dict[str, tuple[Any, bool]] = {
    # name: (type, required)
    "title": (str, False),
    "material": (Material, True),
    "mesh": (Mesh, True),
    "support": (Annotated[list[Support], Field(min_length=1)], True),
    "load": (Annotated[list[Load], Field(min_length=1)], True),
    "peridynamics": (Peridynamics, False),
    "substructure": (list[Substructure], False),
    "precrack": (list[Precrack], False),
    "observe": (list[Observe], False),
    "crack_detection": (CrackDetection, False),
    "analysis": (Analysis, False),
    "output": (Output, False),
}
_ADAPTERS = {
    k: TypeAdapter(t) if isinstance(t, type) and issubclass(t, BaseModel) else TypeAdapter(t, config=SECTION_CONFIG)
    for k, (t, _) in _SECTIONS.items()
}
_ITEM_MODELS: dict[str, type[BaseModel]] = {
    "material": Material,
    "mesh": Mesh,
    "support": Support,
    "load": Load,
    "peridynamics": Peridynamics,
    "substructure": Substructure,
    "precrack": Precrack,
    "observe": Observe,
    "crack_detection": CrackDetection,
    "analysis": Analysis,
    "output": Output,
}
_TYPE_NAMES = {
    "float_type": "a number",
    "int_type": "an integer",
    "bool_type": "a boolean (true/false)",
    "string_type": "a string",
    "list_type": "an array",
    "model_type": "a table",
    "dict_type": "a table",
    "model_attributes_type": "a table",
}


def _path(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _toml_kind(v: Any) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "table"
    return type(v).__name__


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


#: Keys that decks used to accept, with why they are refused now and what to do (issue 24).
REMOVED_KEYS = {
    "analysis.delay": (
        "removed: it accepted only 0 and never reached the core; the paper's one-step lag of the "
        "boundary displacement is unstable with the explicit master (the lagged PD collar acts as "
        "a delayed spring, docs/physics.md §5.6), and every substructure receives D^n: delete the key"
    ),
}


def _dotted(loc: tuple) -> str:
    """``("analysis", "delay")`` → ``"analysis.delay"``; an item's index is left out
    (``("load", 0, "x")`` → ``"load.x"``)."""
    return ".".join(str(p) for p in loc if not isinstance(p, int))


def _allowed_keys(loc: tuple) -> list[str]:
    model = _ITEM_MODELS.get(str(loc[0])) if loc else None
    if model is None:
        return sorted(_SECTIONS)
    return [f.alias or n for n, f in model.model_fields.items()]


def _pydantic_messages(prefix: tuple, err: ValidationError) -> list[tuple[str, str]]:
    out = []
    for e in err.errors(include_url=False):
        loc = prefix + tuple(e["loc"])
        kind = e["type"]
        inp = e.get("input")
        if kind == "missing":
            msg = "required key is missing"
        elif kind == "extra_forbidden" and _dotted(loc) in REMOVED_KEYS:
            msg = REMOVED_KEYS[_dotted(loc)]
        elif kind == "extra_forbidden":
            parent = tuple(p for p in loc[:-1])
            msg = f"unknown key (allowed: {', '.join(_allowed_keys(parent))})"
        elif kind in _TYPE_NAMES:
            msg = f"expected {_TYPE_NAMES[kind]}, got {_toml_kind(inp)} {_short(inp)}"
        elif kind == "finite_number":
            msg = f"must be a finite number, got {_short(inp)}"
        elif kind == "value_error":
            msg = e["msg"].removeprefix("Value error, ")
        else:
            msg = f"{e['msg'][:1].lower()}{e['msg'][1:]} (got {_short(inp)})"
        out.append((_path(loc), msg))
    return out


def _partial(model: type[BaseModel], data: Any, failed: set[str]) -> Optional[BaseModel]:
    """The fields of ``data`` that validated, unvalidated otherwise (for cross-checks only)."""
    if not isinstance(data, dict):
        return None
    kw = {}
    for name, f in model.model_fields.items():
        key = f.alias or name
        if key in data and key not in failed:
            kw[name] = data[key]
    return model.model_construct(**kw)


def views(
    raw: dict, errors: list[tuple[str, str]], deck_model: type[BaseModel]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Validate section by section: (validated sections, best-effort views for cross-checks).

    A section that is absent gets ``deck_model``'s default for it (the :class:`~pdnsm_rs.deck.Deck`).
    """
    sec: dict[str, Any] = {}
    view: dict[str, Any] = {}
    for key in raw:
        if key not in _SECTIONS:
            errors.append((key, f"unknown key (allowed top-level keys: {', '.join(_SECTIONS)})"))
    for name, (_, required) in _SECTIONS.items():
        if name not in raw:
            if required:
                errors.append((name, f"required {'section' if name != 'title' else 'key'} is missing"))
            else:
                field = deck_model.model_fields[name]
                view[name] = field.get_default(call_default_factory=True)
            continue
        try:
            sec[name] = view[name] = _ADAPTERS[name].validate_python(raw[name])
            continue
        except ValidationError as exc:
            errs = exc.errors(include_url=False)
            errors.extend(_pydantic_messages((name,), exc))
        model = _ITEM_MODELS.get(name)
        data = raw[name]
        if model is None:
            continue
        if any(len(e["loc"]) == 0 for e in errs):
            continue  # the section as a whole is of the wrong kind
        if isinstance(data, list):
            items = []
            for i, item in enumerate(data):
                failed = {str(e["loc"][1]) for e in errs if len(e["loc"]) > 1 and e["loc"][0] == i}
                bad = any(e["loc"] == (i,) for e in errs)
                items.append(None if bad else _partial(model, item, failed))
            view[name] = items
        else:
            view[name] = _partial(model, data, {str(e["loc"][0]) for e in errs})
    return sec, view


def failed_keys(raw: dict, name: str) -> list[str]:
    """Keys of section ``name`` present in the deck but invalid (they count as given)."""
    data = raw.get(name)
    model = _ITEM_MODELS.get(name)
    if not isinstance(data, dict) or model is None:
        return []
    try:
        model.model_validate(data)
    except ValidationError as exc:
        return [str(e["loc"][0]) for e in exc.errors(include_url=False) if e["loc"]]
    return []


def failed_item_keys(raw: dict, name: str, i: int) -> list[str]:
    """As :func:`failed_keys` for item ``i`` of an array of tables."""
    data = raw.get(name)
    model = _ITEM_MODELS.get(name)
    if not isinstance(data, list) or i >= len(data) or not isinstance(data[i], dict) or model is None:
        return []
    try:
        model.model_validate(data[i])
    except ValidationError as exc:
        return [str(e["loc"][0]) for e in exc.errors(include_url=False) if e["loc"]]
    return []
