"""Input decks: TOML (tomllib) validated with pydantic v2 (DESIGN.md §4.2, reference in docs/deck.md).

A deck is pure data: it is read and checked here without the Rust core. Every problem of a deck is
collected and reported at once in one :class:`~pdnsm_rs.errors.DeckError`, one line per problem, each
line ``<file>: <key.path>: <what is wrong>``. Sections are validated one by one, so a type error in one
section does not hide a cross-check failure in another.

Checks that need the core (the critical time step of the coupled model, PHYSICS.md §5.6) are done
when the model is built and raise :class:`~pdnsm_rs.errors.TimeStepError` (also a DeckError).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    TypeAdapter,
    ValidationError,
    field_validator,
)

from pdnsm_rs.errors import DeckError
from pdnsm_rs.mesh import (
    bounding_box,
    box_tolerance,
    elements_in_box,
    grid_mesh,
    nodes_in_box,
    read_mesh_file,
)

__all__ = [
    "Deck",
    "load_deck",
    "parse_deck",
    "METHODS",
    "PD_METHODS",
    "Material",
    "Mesh",
    "Support",
    "Load",
    "Peridynamics",
    "Substructure",
    "Precrack",
    "CrackDetection",
    "Analysis",
    "Output",
]

METHODS = ("nsm", "pdfem", "fullpd", "fe")
#: Methods with a PD body: they need [peridynamics] and nu = 1/3 (PHYSICS.md §1.2).
PD_METHODS = ("nsm", "pdfem", "fullpd")
Method = Literal["nsm", "pdfem", "fullpd", "fe"]

_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, populate_by_name=True)


def _check_box(v: list[float]) -> list[float]:
    if v[0] > v[2]:
        raise ValueError(f"xmin {v[0]} > xmax {v[2]} (a box is [xmin, ymin, xmax, ymax])")
    if v[1] > v[3]:
        raise ValueError(f"ymin {v[1]} > ymax {v[3]} (a box is [xmin, ymin, xmax, ymax])")
    return v


#: [xmin, ymin, xmax, ymax] in m, inclusive.
Box = Annotated[list[float], Field(min_length=4, max_length=4), AfterValidator(_check_box)]
#: [x, y] in m.
Point = Annotated[list[float], Field(min_length=2, max_length=2)]
Pos = Annotated[float, Field(gt=0)]


class _Section(BaseModel):
    model_config = _CONFIG


class Material(_Section):
    """[material]: linear-elastic constants of the master and the PD micromodulus (PHYSICS.md §1.2)."""

    youngs_modulus: Pos
    poissons_ratio: Annotated[float, Field(gt=-1.0, lt=0.5)] = 1.0 / 3.0
    density: Pos = 2400.0
    thickness: Pos


class Mesh(_Section):
    """[mesh]: rectilinear grid lines ``x``/``y`` (m), or ``file`` (relative to the deck)."""

    x: Optional[list[float]] = None
    y: Optional[list[float]] = None
    file: Optional[Annotated[str, Field(min_length=1)]] = None

    @field_validator("x", "y")
    @classmethod
    def _increasing(cls, v: Optional[list[float]]) -> Optional[list[float]]:
        if v is None:
            return v
        if len(v) < 2:
            raise ValueError("needs at least two grid lines")
        d = np.diff(np.asarray(v))
        if np.any(d <= 0):
            k = int(np.flatnonzero(d <= 0)[0])
            raise ValueError(
                f"grid lines must be strictly increasing (element sizes > 0): "
                f"entry {k + 1} = {v[k + 1]} after {v[k]}"
            )
        return v


class Support(_Section):
    """[[support]]: master nodes in ``box`` fixed along the directions in ``fix``."""

    box: Box
    fix: Annotated[list[Literal["x", "y"]], Field(min_length=1, max_length=2)]

    @field_validator("fix")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError(f"repeated direction in {v}")
        return v


class Load(_Section):
    """[[load]]: a total force over the master nodes in ``box`` along ``direction`` (normalised).

    Exactly one of ``increment`` (N per step, linear ramp, PHYSICS.md §5.2) or ``value`` (N, constant).
    """

    box: Box
    direction: Point
    increment: Optional[Pos] = None
    value: Optional[Pos] = None

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v: list[float]) -> list[float]:
        if math.hypot(v[0], v[1]) == 0.0:
            raise ValueError("direction must be a non-zero vector")
        return v

    @property
    def unit_direction(self) -> tuple[float, float]:
        """The direction scaled to length 1."""
        n = math.hypot(*self.direction)
        return self.direction[0] / n, self.direction[1] / n


class Peridynamics(_Section):
    """[peridynamics]: the PD body (PHYSICS.md §1–3, §5.3, §8.2)."""

    spacing: Pos
    horizon: Optional[Pos] = None
    kernel: Literal["constant", "conical", "huang"] = "huang"
    micromodulus: Optional[Pos] = None
    critical_stretch: Optional[Pos] = None
    fracture_energy: Optional[Pos] = None
    surface_correction: Literal["none", "energy"] = "energy"
    adr_iterations: Annotated[int, Field(ge=1)] = 1
    volume_correction: Literal["mo14", "none"] = "mo14"
    surface_reference: Literal["bulk", "classical"] = "bulk"
    bond_factor: Literal["mo14", "paper"] = "mo14"
    notch: Literal["cut", "removal_only"] = "cut"
    boundary_bonds_breakable: bool = True
    adr_tolerance: Optional[Annotated[float, Field(gt=0.0, lt=1.0)]] = None
    adr_max_iterations: Annotated[int, Field(ge=1)] = 1000
    adr_mass_factor: Pos = 5.0

    @property
    def delta(self) -> float:
        """The horizon in m (default 3 x spacing, the paper's delta = 3 dx)."""
        return self.horizon if self.horizon is not None else 3.0 * self.spacing


class Substructure(_Section):
    """[[substructure]]: master elements whose centroid is in ``box`` become PD up front."""

    box: Box


class Precrack(_Section):
    """[[precrack]]: a straight notch from ``from`` to ``to``; particles within width/2 removed."""

    from_: Point = Field(alias="from")
    to: Point
    width: Annotated[float, Field(ge=0.0)] = 0.0


class CrackDetection(_Section):
    """[crack_detection]: adaptive NSM (PHYSICS.md §5.4 step 5)."""

    enabled: bool = False
    criterion: Literal["max_principal_strain"] = "max_principal_strain"
    threshold: Annotated[float, Field(gt=0.0, le=1.0)] = 0.4
    every: Annotated[int, Field(ge=1)] = 100
    growth: bool = True
    buffer: Annotated[int, Field(ge=0, le=5)] = 0
    along_support: bool = True


def _only_zero_delay(v: int) -> int:
    if v != 0:
        raise ValueError(
            "only 0 is accepted: the paper's one-step lag of the boundary displacement is unstable "
            "with the explicit master (the lagged PD collar acts as a delayed spring, stable only if "
            "dt*k/m < alpha, i.e. at no practical step; PHYSICS.md §5.6)"
        )
    return v


class Analysis(_Section):
    """[analysis]: method, time stepping and stopping rules (PHYSICS.md §5.2, §5.6)."""

    method: Method = "nsm"
    time_step: Optional[Pos] = None
    damping: Optional[Annotated[float, Field(ge=0.0)]] = None
    delay: Annotated[int, AfterValidator(_only_zero_delay)] = 0
    max_steps: Annotated[int, Field(ge=1)] = 80000
    record_every: Annotated[int, Field(ge=1)] = 500
    collapse_factor: Annotated[float, Field(gt=1.0)] = 10.0
    crack_damage: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.35
    stop_at: Literal["through_crack", "collapse", "max_steps"] = "collapse"
    threads: Optional[Annotated[int, Field(ge=1)]] = None


class Output(_Section):
    """[output]: the results directory and what goes into it (DESIGN.md §4.3)."""

    directory: Optional[Annotated[str, Field(min_length=1)]] = None
    vtk: bool = True
    plots: bool = True
    checkpoint_every: Annotated[int, Field(ge=0)] = 0
    snapshot_loads: list[Pos] = Field(default_factory=list)


class Deck(BaseModel):
    """A validated deck. Build it with :func:`load_deck` or :func:`parse_deck`, not directly.

    ``source`` is the deck's path (or ``"<string>"``), ``base_dir`` the directory that relative
    mesh paths are resolved against.
    """

    model_config = _CONFIG

    title: str = ""
    material: Material
    mesh: Mesh
    support: list[Support]
    load: list[Load]
    peridynamics: Optional[Peridynamics] = None
    substructure: list[Substructure] = Field(default_factory=list)
    precrack: list[Precrack] = Field(default_factory=list)
    crack_detection: CrackDetection = Field(default_factory=CrackDetection)
    analysis: Analysis = Field(default_factory=Analysis)
    output: Output = Field(default_factory=Output)

    _source: str = PrivateAttr(default="<string>")
    _base_dir: Optional[Path] = PrivateAttr(default=None)
    _raw: dict = PrivateAttr(default_factory=dict)
    _mesh_cache: Any = PrivateAttr(default=None)

    @property
    def source(self) -> str:
        """Path of the deck file as given, or ``"<string>"``."""
        return self._source

    @property
    def base_dir(self) -> Optional[Path]:
        """Directory for relative paths in the deck (the deck's folder); None = current directory."""
        return self._base_dir

    @property
    def stem(self) -> str:
        """The deck file name without extension (``"deck"`` for a string deck)."""
        return Path(self._source).stem if self._source != "<string>" else "deck"

    @property
    def method(self) -> str:
        """``analysis.method``."""
        return self.analysis.method

    @property
    def is_pd(self) -> bool:
        """True for the methods with a PD body (nsm, pdfem, fullpd)."""
        return self.analysis.method in PD_METHODS

    def output_dir(self) -> Path:
        """``output.directory`` (relative to the current directory) or ``results/<deck stem>``."""
        if self.output.directory is not None:
            return Path(self.output.directory)
        return Path("results") / self.stem

    def critical_stretch(self) -> Optional[float]:
        """s0: ``critical_stretch``, or from ``fracture_energy`` G0 = c0 s0^2 delta^4 I3 (PHYSICS §1.4).

        c0 is the areal micromodulus (``micromodulus``, or 2E/((1-nu) pi delta^3 I2) from E).
        None when the deck has no [peridynamics].
        """
        pd = self.peridynamics
        if pd is None:
            return None
        if pd.critical_stretch is not None:
            return pd.critical_stretch
        if pd.fracture_energy is None:
            return None
        i2, i3 = {"constant": (1 / 3, 1 / 4), "conical": (1 / 12, 1 / 20), "huang": (8 / 105, 1 / 24)}[
            pd.kernel
        ]
        d = pd.delta
        e, nu = self.material.youngs_modulus, self.material.poissons_ratio
        c0 = pd.micromodulus or 2.0 * e / ((1.0 - nu) * math.pi * d**3 * i2)
        return math.sqrt(pd.fracture_energy / (c0 * d**4 * i3))

    def with_method(self, method: str) -> "Deck":
        """A re-validated copy with ``analysis.method`` replaced (the CLI's ``--method``)."""
        return _build(_with_method(self._raw, method), self._source, self._base_dir)

    def summary(self) -> str:
        """A one-paragraph description of the model (what ``pdnsm validate`` prints)."""
        if self._mesh_cache is None:
            from pdnsm_rs.mesh import master_mesh

            self._mesh_cache = master_mesh(self)
        nodes, elements = self._mesh_cache
        xmin, ymin, xmax, ymax = bounding_box(nodes)
        parts = [
            f"{self.title or self.stem}: method {self.method}",
            f"master mesh {len(nodes)} nodes / {len(elements)} Q4 elements over "
            f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}] m",
            f"E = {self.material.youngs_modulus:g} Pa, nu = {self.material.poissons_ratio:.6g}, "
            f"rho = {self.material.density:g} kg/m^3, t = {self.material.thickness:g} m",
            f"{len(self.support)} support(s), {len(self.load)} load(s)",
        ]
        tol = box_tolerance(nodes)
        for ld in self.load:
            n = len(nodes_in_box(nodes, ld.box, tol))
            mag = f"{ld.increment:g} N/step" if ld.increment is not None else f"{ld.value:g} N"
            parts.append(f"load {mag} along {ld.direction} on {n} node(s)")
        if self.is_pd and self.peridynamics is not None:
            pd = self.peridynamics
            parts.append(
                f"PD dx = {pd.spacing:g} m, delta = {pd.delta:g} m, kernel {pd.kernel}, "
                f"s0 = {self.critical_stretch():.4g}, surface correction {pd.surface_correction}, "
                f"{pd.adr_iterations} ADR iteration(s)/step"
                + (f" (to tolerance {pd.adr_tolerance:g})" if pd.adr_tolerance else "")
            )
            if self.method != "fullpd":
                sel = set()
                for s in self.substructure:
                    sel.update(elements_in_box(nodes, elements, s.box, tol).tolist())
                parts.append(f"{len(self.substructure)} substructure box(es) = {len(sel)} element(s)")
            if self.precrack:
                parts.append(f"{len(self.precrack)} pre-crack(s)")
            if self.crack_detection.enabled:
                cd = self.crack_detection
                parts.append(
                    f"crack detection on (max principal strain >= {cd.threshold:g} s0, every "
                    f"{cd.every} steps, growth {'on' if cd.growth else 'off'})"
                )
        a = self.analysis
        dt = f"{a.time_step:g} s" if a.time_step else "0.9 x critical"
        parts.append(
            f"up to {a.max_steps} steps (dt {dt}), record every {a.record_every}, stop at {a.stop_at}"
        )
        parts.append(f"output to {self.output_dir()}")
        return "; ".join(parts) + "."


# --------------------------------------------------------------------------------------------------
# Reading and validation


def load_deck(path: str | Path, method: Optional[str] = None) -> Deck:
    """Read and validate a deck file; relative mesh paths are resolved against its folder.

    ``method`` replaces ``analysis.method`` before validation (the CLI's ``--method``).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DeckError(f"{p}: cannot read the deck ({exc.__class__.__name__}: {exc})") from None
    return parse_deck(text, source=str(p), base_dir=p.parent, method=method)


def parse_deck(
    text: str,
    source: str = "<string>",
    base_dir: str | Path | None = None,
    method: Optional[str] = None,
) -> Deck:
    """Validate deck text; ``source`` names it in messages, ``base_dir`` anchors relative paths.

    ``method`` replaces ``analysis.method`` before validation (the CLI's ``--method``).
    """
    if not isinstance(text, str):
        raise DeckError(f"{source}: the deck must be text, got {type(text).__name__}")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DeckError(f"{source}: TOML syntax error: {exc}") from None
    base = Path(base_dir) if base_dir is not None else None
    if method is not None:
        return _build(_with_method(raw, method), source, base)
    return _build(raw, source, base)


def _with_method(raw: dict, method: str) -> dict:
    raw = _deepcopy(raw)
    if not isinstance(raw.get("analysis"), dict):
        raw["analysis"] = {} if "analysis" not in raw else raw["analysis"]
    if isinstance(raw["analysis"], dict):
        raw["analysis"]["method"] = method
    return raw


def _deepcopy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _deepcopy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_deepcopy(x) for x in v]
    return v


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
    "crack_detection": (CrackDetection, False),
    "analysis": (Analysis, False),
    "output": (Output, False),
}
_ADAPTERS = {
    k: TypeAdapter(t) if isinstance(t, type) and issubclass(t, BaseModel) else TypeAdapter(t, config=_CONFIG)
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


def _segment_hits_elements(
    a: np.ndarray, b: np.ndarray, nodes: np.ndarray, elements: np.ndarray, tol: float
) -> bool:
    """True if the segment a-b passes through any of the (convex) elements (sampled, with tol)."""
    if elements.size == 0:
        return False
    pts = a + np.linspace(0.0, 1.0, 201)[:, None] * (b - a)  # (P, 2)
    quad = nodes[elements]  # (E, 4, 2)
    e = np.roll(quad, -1, axis=1) - quad  # (E, 4, 2)
    r = pts[:, None, None, :] - quad[None]  # (P, E, 4, 2)
    cross = e[None, ..., 0] * r[..., 1] - e[None, ..., 1] * r[..., 0]
    elen = np.linalg.norm(e, axis=-1)[None]
    inside = np.all(cross >= -tol * elen, axis=-1)  # (P, E)
    return bool(np.any(inside))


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


def _views(raw: dict, errors: list[tuple[str, str]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Validate section by section: (validated sections, best-effort views for cross-checks)."""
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
                field = Deck.model_fields[name]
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


class _Checks:
    """Collects cross-checks; a check that trips over a field that failed validation is skipped."""

    def __init__(self, errors: list[tuple[str, str]]) -> None:
        self.errors = errors

    def add(self, path: str, msg: str) -> None:
        self.errors.append((path, msg))

    def run(self, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except (AttributeError, TypeError, IndexError, KeyError, ValueError):
            return None


def _build(raw: dict, source: str, base_dir: Optional[Path]) -> Deck:
    errors: list[tuple[str, str]] = []
    sec, view = _views(raw, errors)
    chk = _Checks(errors)

    analysis = view.get("analysis")
    method = getattr(analysis, "method", None) if analysis is not None else None
    if "method" in _failed_keys(raw, "analysis"):
        method = None  # unknown: no method-specific checks
    is_pd = method in PD_METHODS

    def check_material(mat: Material) -> None:
        # nu = 1/3 for the PD methods (PHYSICS.md §1.2)
        if is_pd and abs(mat.poissons_ratio - 1.0 / 3.0) > 1e-6 / 3.0:
            chk.add(
                "material.poissons_ratio",
                f"{mat.poissons_ratio} is refused for method {method}: 2-D plane-stress bond-based "
                "PD implies nu = 1/3 (PHYSICS.md §1.2); use 0.3333333333, or method fe",
            )

    def build_mesh(mesh: Mesh) -> Optional[tuple[np.ndarray, np.ndarray]]:
        x, y = mesh.__dict__.get("x"), mesh.__dict__.get("y")
        has_grid = x is not None or y is not None
        file = mesh.__dict__.get("file")
        if file is not None and has_grid:
            chk.add("mesh.file", "give either file or grid lines x and y, not both")
        elif file is not None:
            path = Path(file)
            if not path.is_absolute():
                path = (base_dir or Path.cwd()) / path
            try:
                return read_mesh_file(path)
            except DeckError as exc:
                chk.add("mesh.file", str(exc))
        elif x is None or y is None:
            if not ({"x", "y"} & set(_failed_keys(raw, "mesh"))):
                chk.add(f"mesh.{'y' if x is not None else 'x'}", "required: grid lines x and y, or file")
        else:
            return grid_mesh(x, y)
        return None

    chk.run(check_material, view.get("material"))
    m = chk.run(build_mesh, view.get("mesh")) if view.get("mesh") is not None else None
    nodes, elements = m if m is not None else (None, None)
    tol = box_tolerance(nodes) if nodes is not None else 0.0

    # ---- supports and loads select at least one master node
    def check_boxed(name: str, i: int, item: Any) -> None:
        if nodes is not None and nodes_in_box(nodes, item.box, tol).size == 0:
            chk.add(f"{name}[{i}].box", f"{item.box} selects no master node (tolerance {tol:.3g} m)")

    def check_load_value(i: int, item: Load) -> None:
        has_inc = item.__dict__.get("increment") is not None or "increment" in _failed_item_keys(
            raw, "load", i
        )
        has_val = item.__dict__.get("value") is not None or "value" in _failed_item_keys(raw, "load", i)
        if has_inc and has_val:
            chk.add(f"load[{i}].value", "give exactly one of increment or value, not both")
        elif not has_inc and not has_val:
            chk.add(f"load[{i}].increment", "required: increment (N/step) or value (N)")

    for name in ("support", "load"):
        for i, item in enumerate(view.get(name) or []):
            if item is None:
                continue
            chk.run(check_boxed, name, i, item)
            if name == "load":
                chk.run(check_load_value, i, item)

    # ---- peridynamics
    if is_pd and "peridynamics" not in raw:
        chk.add("peridynamics", f"required section for method {method}")

    def check_pd(pd: Peridynamics) -> None:
        d = pd.__dict__
        if d.get("horizon") is not None and "spacing" in d and d["horizon"] < d["spacing"]:
            chk.add(
                "peridynamics.horizon",
                f"{d['horizon']} m is smaller than the spacing {d['spacing']} m "
                "(a particle would have no neighbours; the paper uses 3 x spacing)",
            )
        failed = set(_failed_keys(raw, "peridynamics"))
        has_s0 = d.get("critical_stretch") is not None or "critical_stretch" in failed
        has_g0 = d.get("fracture_energy") is not None or "fracture_energy" in failed
        if has_s0 and has_g0:
            chk.add(
                "peridynamics.fracture_energy",
                "give exactly one of critical_stretch or fracture_energy, not both",
            )
        elif is_pd and not has_s0 and not has_g0:
            chk.add(
                "peridynamics.critical_stretch",
                f"required for method {method}: critical_stretch or fracture_energy",
            )
        if d.get("adr_tolerance") is not None and pd.adr_max_iterations < pd.adr_iterations:
            chk.add(
                "peridynamics.adr_max_iterations",
                f"{pd.adr_max_iterations} is below adr_iterations = {pd.adr_iterations}",
            )
        if nodes is not None and "spacing" in d:
            xmin, ymin, xmax, ymax = bounding_box(nodes)
            if pd.spacing > max(xmax - xmin, ymax - ymin):
                chk.add("peridynamics.spacing", f"{pd.spacing} m is larger than the whole domain")

    if view.get("peridynamics") is not None:
        chk.run(check_pd, view["peridynamics"])

    # ---- substructures
    selected: set[int] = set()

    def check_sub(i: int, s: Substructure) -> None:
        ids = elements_in_box(nodes, elements, s.box, tol)
        if ids.size == 0:
            chk.add(f"substructure[{i}].box", f"{s.box} selects no element (by centroid)")
        selected.update(ids.tolist())

    subs = view.get("substructure") or []
    if elements is not None:
        for i, s in enumerate(subs):
            if s is not None:
                chk.run(check_sub, i, s)
    cd = view.get("crack_detection")
    detect = bool(getattr(cd, "enabled", False)) if cd is not None else False
    if method in ("nsm", "pdfem") and "substructure" not in raw:
        if method == "pdfem":
            chk.add("substructure", "method pdfem needs at least one [[substructure]] (its PD region)")
        elif cd is not None and "enabled" not in _failed_keys(raw, "crack_detection") and not detect:
            chk.add(
                "substructure",
                "method nsm needs [[substructure]] boxes or crack_detection.enabled = true "
                "(without either it is the fe method)",
            )
    if detect and method in ("pdfem", "fullpd"):
        chk.add(
            "crack_detection.enabled",
            f"adaptive crack detection is an nsm feature; method {method} has a fixed PD region",
        )
    if elements is not None and method == "nsm" and len(selected) == len(elements):
        chk.add("substructure", "the substructures cover every element; use method fullpd instead")

    # ---- pre-cracks: inside the domain, non-zero length, through a PD region
    def check_crack(i: int, c: Precrack) -> None:
        a, b = np.asarray(c.from_, dtype=float), np.asarray(c.to, dtype=float)
        if nodes is not None:
            xmin, ymin, xmax, ymax = bounding_box(nodes)
            for key, p in (("from", a), ("to", b)):
                if not (xmin - tol <= p[0] <= xmax + tol and ymin - tol <= p[1] <= ymax + tol):
                    chk.add(
                        f"precrack[{i}].{key}",
                        f"{p.tolist()} is outside the domain [{xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}]",
                    )
        scale = tol * 1e9 if nodes is not None else 1.0
        if float(np.hypot(*(b - a))) <= 1e-12 * max(scale, 1e-300):
            chk.add(f"precrack[{i}].to", "zero length: from and to are the same point")
        elif (
            method in ("nsm", "pdfem")
            and not detect
            and elements is not None
            and selected
            and not _segment_hits_elements(a, b, nodes, elements[sorted(selected)], tol)
        ):
            chk.add(f"precrack[{i}]", "does not cross any substructure element: it would have no effect")

    for i, c in enumerate(view.get("precrack") or []):
        if c is not None:
            chk.run(check_crack, i, c)

    if errors:
        raise DeckError("\n".join(f"{source}: {path}: {msg}" for path, msg in errors))

    deck = Deck.model_construct(**sec)  # every section validated; defaults filled for the rest
    deck._source = source
    deck._base_dir = base_dir
    deck._raw = _deepcopy(raw)
    deck._mesh_cache = (nodes, elements)
    return deck


def _failed_keys(raw: dict, name: str) -> list[str]:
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


def _failed_item_keys(raw: dict, name: str, i: int) -> list[str]:
    """As :func:`_failed_keys` for item ``i`` of an array of tables."""
    data = raw.get(name)
    model = _ITEM_MODELS.get(name)
    if not isinstance(data, list) or i >= len(data) or not isinstance(data[i], dict) or model is None:
        return []
    try:
        model.model_validate(data[i])
    except ValidationError as exc:
        return [str(e["loc"][0]) for e in exc.errors(include_url=False) if e["loc"]]
    return []
