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
        raw = _deepcopy(self._raw)
        ana = raw.get("analysis")
        if not isinstance(ana, dict):
            ana = {}
            raw["analysis"] = ana
        ana["method"] = method
        return _build(raw, self._source, self._base_dir)

    def summary(self) -> str:
        """A one-paragraph description of the model (what ``pdnsm validate`` prints)."""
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


def load_deck(path: str | Path) -> Deck:
    """Read and validate a deck file; relative mesh paths are resolved against its folder."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DeckError(f"{p}: cannot read the deck ({exc.__class__.__name__}: {exc})") from None
    return parse_deck(text, source=str(p), base_dir=p.parent)


def parse_deck(text: str, source: str = "<string>", base_dir: str | Path | None = None) -> Deck:
    """Validate deck text; ``source`` names it in messages, ``base_dir`` anchors relative paths."""
    if not isinstance(text, str):
        raise DeckError(f"{source}: the deck must be text, got {type(text).__name__}")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DeckError(f"{source}: TOML syntax error: {exc}") from None
    base = Path(base_dir) if base_dir is not None else None
    return _build(raw, source, base)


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


def _build(raw: dict, source: str, base_dir: Optional[Path]) -> Deck:
    errors: list[tuple[str, str]] = []
    sec: dict[str, Any] = {}

    for key in raw:
        if key not in _SECTIONS:
            errors.append((key, f"unknown key (allowed top-level keys: {', '.join(_SECTIONS)})"))
    for name, (_, required) in _SECTIONS.items():
        if name not in raw:
            if required:
                what = "section" if name != "title" else "key"
                errors.append((name, f"required {what} is missing"))
            continue
        try:
            sec[name] = _ADAPTERS[name].validate_python(raw[name])
        except ValidationError as exc:
            errors.extend(_pydantic_messages((name,), exc))

    def get(name: str) -> Any:
        """The validated section, its default when left out, None when it failed to validate."""
        if name in sec:
            return sec[name]
        if name in raw:
            return None
        field = Deck.model_fields[name]
        return None if field.is_required() else field.get_default(call_default_factory=True)

    analysis: Optional[Analysis] = get("analysis")
    method = analysis.method if analysis is not None else None
    is_pd = method in PD_METHODS

    # ---- material: nu = 1/3 for the PD methods (PHYSICS.md §1.2)
    mat: Optional[Material] = sec.get("material")
    if mat is not None and is_pd and abs(mat.poissons_ratio - 1.0 / 3.0) > 1e-6 / 3.0:
        errors.append(
            (
                "material.poissons_ratio",
                f"{mat.poissons_ratio} is refused for method {method}: 2-D plane-stress bond-based "
                "PD implies nu = 1/3 (PHYSICS.md §1.2); use 0.3333333333, or method fe",
            )
        )

    # ---- mesh
    nodes = elements = None
    mesh: Optional[Mesh] = sec.get("mesh")
    if mesh is not None:
        has_grid = mesh.x is not None or mesh.y is not None
        if mesh.file is not None and has_grid:
            errors.append(("mesh.file", "give either file or grid lines x and y, not both"))
        elif mesh.file is not None:
            path = Path(mesh.file)
            if not path.is_absolute():
                path = (base_dir or Path.cwd()) / path
            try:
                nodes, elements = read_mesh_file(path)
            except DeckError as exc:
                errors.append(("mesh.file", str(exc)))
        elif mesh.x is None or mesh.y is None:
            missing = "y" if mesh.x is not None else ("x" if mesh.y is not None else "x")
            errors.append((f"mesh.{missing}", "required: grid lines x and y, or file"))
        else:
            nodes, elements = grid_mesh(mesh.x, mesh.y)

    tol = box_tolerance(nodes) if nodes is not None else 0.0

    # ---- supports and loads select at least one master node
    for name in ("support", "load"):
        for i, item in enumerate(sec.get(name, [])):
            if nodes is not None and nodes_in_box(nodes, item.box, tol).size == 0:
                errors.append(
                    (f"{name}[{i}].box", f"{item.box} selects no master node (tolerance {tol:.3g} m)")
                )
            if name == "load":
                if item.increment is not None and item.value is not None:
                    errors.append(
                        (f"load[{i}].value", "give exactly one of increment or value, not both")
                    )
                elif item.increment is None and item.value is None:
                    errors.append((f"load[{i}].increment", "required: increment (N/step) or value (N)"))

    # ---- peridynamics
    pd: Optional[Peridynamics] = sec.get("peridynamics")
    if is_pd and "peridynamics" not in raw:
        errors.append(("peridynamics", f"required section for method {method}"))
    if pd is not None:
        if pd.horizon is not None and pd.horizon < pd.spacing:
            errors.append(
                (
                    "peridynamics.horizon",
                    f"{pd.horizon} m is smaller than the spacing {pd.spacing} m "
                    "(a particle would have no neighbours; the paper uses 3 x spacing)",
                )
            )
        if pd.critical_stretch is not None and pd.fracture_energy is not None:
            errors.append(
                (
                    "peridynamics.fracture_energy",
                    "give exactly one of critical_stretch or fracture_energy, not both",
                )
            )
        elif is_pd and pd.critical_stretch is None and pd.fracture_energy is None:
            errors.append(
                (
                    "peridynamics.critical_stretch",
                    f"required for method {method}: critical_stretch or fracture_energy",
                )
            )
        if pd.adr_tolerance is not None and pd.adr_max_iterations < pd.adr_iterations:
            errors.append(
                (
                    "peridynamics.adr_max_iterations",
                    f"{pd.adr_max_iterations} is below adr_iterations = {pd.adr_iterations}",
                )
            )
        if nodes is not None:
            xmin, ymin, xmax, ymax = bounding_box(nodes)
            if pd.spacing > max(xmax - xmin, ymax - ymin):
                errors.append(
                    ("peridynamics.spacing", f"{pd.spacing} m is larger than the whole domain")
                )

    # ---- substructures
    subs = sec.get("substructure", [])
    selected: set[int] = set()
    for i, s in enumerate(subs):
        if elements is not None:
            ids = elements_in_box(nodes, elements, s.box, tol)
            if ids.size == 0:
                errors.append(
                    (f"substructure[{i}].box", f"{s.box} selects no element (by centroid)")
                )
            selected.update(ids.tolist())
    cd: Optional[CrackDetection] = get("crack_detection")
    detect = cd is not None and cd.enabled
    if method == "pdfem" and "substructure" in sec and not subs:
        errors.append(("substructure", "method pdfem needs at least one [[substructure]]"))
    elif method == "pdfem" and "substructure" not in raw:
        errors.append(("substructure", "method pdfem needs at least one [[substructure]]"))
    if method == "nsm" and "substructure" not in raw and cd is not None and not detect:
        errors.append(
            (
                "substructure",
                "method nsm needs [[substructure]] boxes or crack_detection.enabled = true "
                "(otherwise it is the fe method)",
            )
        )
    if detect and method in ("pdfem", "fullpd"):
        errors.append(
            (
                "crack_detection.enabled",
                f"adaptive crack detection is an nsm feature; method {method} has a fixed PD region",
            )
        )
    if elements is not None and selected and len(selected) == len(elements) and method == "nsm":
        errors.append(
            ("substructure", "the substructures cover every element; use method fullpd instead")
        )

    # ---- pre-cracks: inside the domain, non-zero length, through a PD region
    for i, c in enumerate(sec.get("precrack", [])):
        a, b = np.asarray(c.from_), np.asarray(c.to)
        if nodes is not None:
            xmin, ymin, xmax, ymax = bounding_box(nodes)
            for key, p in (("from", a), ("to", b)):
                if not (xmin - tol <= p[0] <= xmax + tol and ymin - tol <= p[1] <= ymax + tol):
                    errors.append(
                        (
                            f"precrack[{i}].{key}",
                            f"{p.tolist()} is outside the domain [{xmin:g}, {ymin:g}, {xmax:g}, "
                            f"{ymax:g}]",
                        )
                    )
        length = float(np.hypot(*(b - a)))
        scale = max(tol * 1e9, 1.0) if nodes is not None else 1.0
        if length <= 1e-12 * scale:
            errors.append((f"precrack[{i}].to", "zero length: from and to are the same point"))
        elif (
            method in ("nsm", "pdfem")
            and not detect
            and elements is not None
            and selected
            and not _segment_hits_elements(a, b, nodes, elements[sorted(selected)], tol)
        ):
            errors.append(
                (
                    f"precrack[{i}]",
                    "does not cross any substructure element: it would have no effect",
                )
            )

    if errors:
        raise DeckError("\n".join(f"{source}: {path}: {msg}" for path, msg in errors))

    deck = Deck.model_construct(**sec)
    # model_construct does not fill defaults for sections left out of the deck
    for name, field in Deck.model_fields.items():
        if name not in sec:
            object.__setattr__(deck, name, field.get_default(call_default_factory=True))
    deck._source = source
    deck._base_dir = base_dir
    deck._raw = _deepcopy(raw)
    deck._mesh_cache = (nodes, elements)
    return deck
