"""The sections of a deck as pydantic models, every default and range taken from the core's table.

The table of deck keys (``rust/src/deck_keys.rs``, read through ``_core.deck_keys()``) owns every
key's default, numeric range and allowed values; this module only says how each key is typed in
Python (a box, an optional float, ...) and adds the rules on one key that are not a range (a box's
corners in order, grid lines increasing, no repeated direction). Reading the table builds no model:
a deck validates without one. Rules between keys are in :mod:`pdnsm_rs.deck`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Optional

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator

from pdnsm_rs import _core

__all__ = [
    "DECK_KEYS",
    "PD_METHODS",
    "SOFTENING_LAWS",
    "deck_key",
    "Material",
    "Mesh",
    "Support",
    "Load",
    "Observe",
    "Peridynamics",
    "Substructure",
    "Precrack",
    "CrackDetection",
    "Analysis",
    "Output",
]

#: Methods with a PD body: they need [peridynamics] and nu = 1/3 (docs/physics.md §1.2).
PD_METHODS = ("nsm", "pdfem", "fullpd")
#: The bond laws that soften and take ``tensile_strength`` (docs/physics.md §1.7).
SOFTENING_LAWS = ("bilinear", "trilinear")

#: Every deck key by path (``"analysis.crack_damage"``): the dicts of ``_core.deck_keys()``.
DECK_KEYS: dict[str, dict[str, Any]] = {k["path"]: k for k in _core.deck_keys()}

_BOUNDS = ("gt", "ge", "lt", "le")


def deck_key(path: str) -> dict[str, Any]:
    """The table's entry of ``path`` (KeyError naming it if the deck has no such key)."""
    try:
        return DECK_KEYS[path]
    except KeyError:
        raise KeyError(f"no deck key {path!r} in the core's table") from None


def bounds(path: str) -> Any:
    """The numeric range of ``path`` as a pydantic constraint (for an annotation)."""
    k = deck_key(path)
    return Field(**{b: k[b] for b in _BOUNDS if k[b] is not None})


def field(path: str, ranged: bool = True, **extra: Any) -> Any:
    """The pydantic field of ``path``: required, or its default; with its range unless the range
    applies to each entry of an array (then use :func:`bounds` in the annotation) or ``ranged`` is
    false (a validator of its own checks it)."""
    k = deck_key(path)
    kw = dict(extra)
    if ranged and k["type"] != "floats":
        kw.update({b: k[b] for b in _BOUNDS if k[b] is not None})
    if k["required"]:
        return Field(**kw)
    if isinstance(k["default"], list):
        return Field(default_factory=list, **kw)
    return Field(default=k["default"], **kw)


def choices(path: str) -> Any:
    """``Literal[...]`` of the allowed values of ``path``, in the table's order."""
    return Literal.__getitem__(tuple(deck_key(path)["choices"]))


SECTION_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, populate_by_name=True)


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

Plane = choices("material.plane")
Method = choices("analysis.method")
Levels = choices("analysis.levels")
Kernel = choices("peridynamics.kernel")
SurfaceCorrection = choices("peridynamics.surface_correction")
VolumeCorrection = choices("peridynamics.volume_correction")
SurfaceReference = choices("peridynamics.surface_reference")
BondFactor = choices("peridynamics.bond_factor")
Notch = choices("peridynamics.notch")
BondLaw = choices("peridynamics.bond_law")
TensileStrengthOf = choices("peridynamics.tensile_strength_of")
Solver = choices("peridynamics.solver")
Criterion = choices("crack_detection.criterion")
StopAt = choices("analysis.stop_at")
Scheme = choices("analysis.scheme")


class _Section(BaseModel):
    model_config = SECTION_CONFIG


class Material(_Section):
    """[material]: linear-elastic constants of the master and the PD micromodulus (docs/physics.md §1.2)."""

    youngs_modulus: float = field("material.youngs_modulus")
    poissons_ratio: float = field("material.poissons_ratio")
    density: float = field("material.density")
    thickness: float = field("material.thickness")
    plane: Plane = field("material.plane")


class Mesh(_Section):
    """[mesh]: rectilinear grid lines ``x``/``y`` (m), or ``file`` (relative to the deck)."""

    x: Optional[list[float]] = field("mesh.x")
    y: Optional[list[float]] = field("mesh.y")
    file: Optional[Annotated[str, Field(min_length=1)]] = field("mesh.file")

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


#: The name of a node set of the mesh file (a Gmsh physical group, an Abaqus *NSET / *ELSET).
GroupName = Annotated[str, Field(min_length=1)]


class Support(_Section):
    """[[support]]: master nodes in ``box`` (or the mesh file's set ``group``) fixed along ``fix``."""

    box: Optional[Box] = field("support.box")
    group: Optional[GroupName] = field("support.group")
    fix: Annotated[list[Literal["x", "y"]], Field(min_length=1, max_length=2)] = field("support.fix")

    @field_validator("fix")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError(f"repeated direction in {v}")
        return v


class Load(_Section):
    """[[load]]: a total force over the master nodes in ``box`` (or the mesh file's set ``group``)
    along ``direction`` (normalised), or a displacement prescribed on each of them
    (docs/physics.md §5.9).

    Exactly one of ``increment`` (N per step, linear ramp, docs/physics.md §5.2), ``value`` (N,
    constant), ``displacement_increment`` (m per step) or ``displacement`` (m, constant).
    """

    box: Optional[Box] = field("load.box")
    group: Optional[GroupName] = field("load.group")
    direction: Point = field("load.direction")
    increment: Optional[float] = field("load.increment")
    value: Optional[float] = field("load.value")
    displacement_increment: Optional[float] = field("load.displacement_increment")
    displacement: Optional[float] = field("load.displacement")
    control: Optional[Annotated[str, Field(min_length=1)]] = field("load.control")
    plate: bool = field("load.plate")

    @property
    def is_displacement(self) -> bool:
        """Whether the load prescribes a displacement (its load is then the reaction)."""
        return self.displacement_increment is not None or self.displacement is not None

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


class Observe(_Section):
    """[[observe]]: a gauge's change of length between ``from`` and ``to`` (a CMOD), or the
    displacement of ``from`` along ``direction`` (a deflection); docs/physics.md §5.9."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = field("observe.name")
    from_: Point = field("observe.from", alias="from")
    to: Optional[Point] = field("observe.to")
    direction: Optional[Point] = field("observe.direction")

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v: Optional[list[float]]) -> Optional[list[float]]:
        if v is not None and math.hypot(v[0], v[1]) == 0.0:
            raise ValueError("direction must be a non-zero vector")
        return v


class Peridynamics(_Section):
    """[peridynamics]: the PD body (docs/physics.md §1–3, §5.3, §8.2)."""

    spacing: float = field("peridynamics.spacing")
    horizon: Optional[float] = field("peridynamics.horizon")
    kernel: Kernel = field("peridynamics.kernel")
    micromodulus: Optional[float] = field("peridynamics.micromodulus")
    critical_stretch: Optional[float] = field("peridynamics.critical_stretch")
    fracture_energy: Optional[float] = field("peridynamics.fracture_energy")
    bond_law: BondLaw = field("peridynamics.bond_law")
    tensile_strength: Optional[float] = field("peridynamics.tensile_strength")
    tensile_strength_of: TensileStrengthOf = field("peridynamics.tensile_strength_of")
    surface_correction: SurfaceCorrection = field("peridynamics.surface_correction")
    solver: Solver = field("peridynamics.solver")
    break_fraction: float = field("peridynamics.break_fraction")
    adr_iterations: int = field("peridynamics.adr_iterations")
    volume_correction: VolumeCorrection = field("peridynamics.volume_correction")
    surface_reference: SurfaceReference = field("peridynamics.surface_reference")
    bond_factor: BondFactor = field("peridynamics.bond_factor")
    notch: Notch = field("peridynamics.notch")
    boundary_bonds_breakable: bool = field("peridynamics.boundary_bonds_breakable")
    adr_tolerance: Optional[float] = field("peridynamics.adr_tolerance")
    adr_max_iterations: int = field("peridynamics.adr_max_iterations")
    adr_mass_factor: float = field("peridynamics.adr_mass_factor")

    @property
    def delta(self) -> float:
        """The horizon in m (default 3 x spacing, the paper's delta = 3 dx)."""
        return self.horizon if self.horizon is not None else 3.0 * self.spacing

    def softening_stretches(self, material: "Material") -> tuple[float, float]:
        """(s0, s1) of a softening ``bond_law`` with ``material``, as the core computes them
        (docs/physics.md §1.7); DeckError naming the keys when s1 <= s0."""
        return _core.softening_stretches(
            self.kernel,
            material.youngs_modulus,
            material.poissons_ratio,
            self.delta,
            self.tensile_strength,
            self.fracture_energy,
            micromodulus=self.micromodulus,
            bond_law=self.bond_law,
            tensile_strength_of=self.tensile_strength_of,
            spacing=self.spacing,
        )


class Substructure(_Section):
    """[[substructure]]: master elements whose centroid is in ``box`` become PD up front."""

    box: Box = field("substructure.box")


class Precrack(_Section):
    """[[precrack]]: a straight notch from ``from`` to ``to``; particles within width/2 removed."""

    from_: Point = field("precrack.from", alias="from")
    to: Point = field("precrack.to")
    width: float = field("precrack.width")


class CrackDetection(_Section):
    """[crack_detection]: adaptive NSM (docs/physics.md §5.4 step 5)."""

    enabled: bool = field("crack_detection.enabled")
    criterion: Optional[Criterion] = field("crack_detection.criterion")
    threshold: float = field("crack_detection.threshold")
    strength_fraction: float = field("crack_detection.strength_fraction")
    every: int = field("crack_detection.every")
    growth: bool = field("crack_detection.growth")
    buffer: int = field("crack_detection.buffer")
    along_support: bool = field("crack_detection.along_support")


class Analysis(_Section):
    """[analysis]: method, time stepping and stopping rules (docs/physics.md §5.2, §5.6)."""

    method: Method = field("analysis.method")
    scheme: Scheme = field("analysis.scheme")
    time_step: Optional[float] = field("analysis.time_step")
    damping: Optional[float] = field("analysis.damping")
    max_steps: int = field("analysis.max_steps")
    record_every: int = field("analysis.record_every")
    levels: Optional[Levels] = field("analysis.levels")
    level_tolerance: float = field("analysis.level_tolerance")
    record_interval: Optional[float] = field("analysis.record_interval")
    collapse_factor: float = field("analysis.collapse_factor")
    stop_fraction: float = field("analysis.stop_fraction")
    crack_damage: float = field("analysis.crack_damage")
    stop_at: StopAt = field("analysis.stop_at")
    threads: Optional[int] = field("analysis.threads")


class Output(_Section):
    """[output]: the results directory and what goes into it (docs/design.md §4.3)."""

    directory: Optional[Annotated[str, Field(min_length=1)]] = field("output.directory")
    vtk: bool = field("output.vtk")
    plots: bool = field("output.plots")
    checkpoint_every: int = field("output.checkpoint_every")
    snapshot_loads: list[Annotated[float, bounds("output.snapshot_loads")]] = field("output.snapshot_loads")
