"""Input decks: TOML (tomllib) validated with pydantic v2 (docs/design.md §4.2, reference in docs/deck.md).

A deck is pure data: it is read and checked here without building a model. Every key's default and
range come from the core's table of deck keys (``rust/src/deck_keys.rs``, through
:mod:`pdnsm_rs.deck_schema`); this module loads the TOML and checks the rules between keys. Every
problem of a deck is collected and reported at once in one :class:`~pdnsm_rs.errors.DeckError`, one
line per problem, each line ``<file>: <key.path>: <what is wrong>``. Sections are validated one by one
(:mod:`pdnsm_rs.deck_sections`), so a type error in one section does not hide a cross-check failure in
another; the cross-checks are :mod:`pdnsm_rs.deck_checks`, one function per section of docs/deck.md.

Checks that need the core (the critical time step of the coupled model, docs/physics.md §5.6) are done
when the model is built and raise :class:`~pdnsm_rs.errors.TimeStepError` (also a DeckError).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Optional

import numpy as np
from pydantic import BaseModel, Field, PrivateAttr

from pdnsm_rs import _core
from pdnsm_rs.deck_checks import check_deck
from pdnsm_rs.deck_schema import (
    PD_METHODS,
    SECTION_CONFIG,
    SOFTENING_LAWS,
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
    deck_key,
    field,
)
from pdnsm_rs.deck_sections import views
from pdnsm_rs.errors import DeckError
from pdnsm_rs.mesh import (
    MeshFile,
    bounding_box,
    box_tolerance,
    elements_in_box,
    mesh_from,
    read_mesh,
    select_nodes,
)

__all__ = [
    "Deck",
    "build_deck",
    "load_deck",
    "parse_deck",
    "METHODS",
    "PD_METHODS",
    "SOFTENING_LAWS",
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

#: The analysis methods, in the table's order.
METHODS = tuple(deck_key("analysis.method")["choices"])


class Deck(BaseModel):
    """A validated deck. Build it with :func:`load_deck` or :func:`parse_deck`, not directly.

    ``source`` is the deck's path (or ``"<string>"``), ``base_dir`` the directory that relative
    mesh paths are resolved against.
    """

    model_config = SECTION_CONFIG

    title: str = field("title")
    material: Material
    mesh: Mesh
    support: list[Support]
    load: list[Load]
    peridynamics: Optional[Peridynamics] = None
    substructure: list[Substructure] = Field(default_factory=list)
    precrack: list[Precrack] = Field(default_factory=list)
    observe: list[Observe] = Field(default_factory=list)
    crack_detection: CrackDetection = Field(default_factory=CrackDetection)
    analysis: Analysis = Field(default_factory=Analysis)
    output: Output = Field(default_factory=Output)

    _source: str = PrivateAttr(default="<string>")
    _base_dir: Optional[Path] = PrivateAttr(default=None)
    _raw: dict = PrivateAttr(default_factory=dict)
    _mesh_cache: Any = PrivateAttr(default=None)
    _mesh_file: Optional[MeshFile] = PrivateAttr(default=None)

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

    @property
    def solver(self) -> Optional[str]:
        """The substructure solver that runs: ``peridynamics.solver`` for nsm and pdfem; full PD's
        explicit scheme is ADR whatever the key says, and the quasi-static scheme is equilibrium
        (docs/physics.md §5.7, §5.8; the core's rule, ``_core.effective_solver_of``); None
        without PD."""
        if not self.is_pd or self.peridynamics is None:
            return None
        return _core.effective_solver_of(self.method, self.analysis.scheme, self.peridynamics.solver)

    @property
    def self_sized_levels(self) -> bool:
        """Whether the quasi-static levels size themselves (docs/physics.md §5.8): the scheme is
        quasi-static and ``analysis.levels`` is ``"self-sized"``, or unset in a deck that does not
        state ``record_every`` (a deck that states it keeps its fixed levels)."""
        a = self.analysis
        if a.scheme != "quasistatic":
            return False
        if a.levels is not None:
            return a.levels == "self-sized"
        raw = self._raw.get("analysis")
        return not (isinstance(raw, dict) and "record_every" in raw)

    @property
    def crack_check_every(self) -> int:
        """Master steps between the crack-detection policy's checks: ``crack_detection.every``
        when the deck states it; else every level in the quasi-static scheme (``record_every``
        steps with fixed levels, 1 with self-sized ones: a level is where the load moves on, the
        check after each is what lets the region grow with the crack, and it costs one strain
        evaluation of the master), the table's default (100) in the explicit scheme."""
        raw = self._raw.get("crack_detection")
        if (isinstance(raw, dict) and "every" in raw) or self.analysis.scheme != "quasistatic":
            return int(self.crack_detection.every)
        return 1 if self.self_sized_levels else int(self.analysis.record_every)

    @property
    def crack_criterion(self) -> str:
        """The crack-detection criterion (docs/physics.md §5.4 step 5): ``crack_detection.criterion``
        when the deck states it; else ``max_principal_stress`` with softening bonds (Rankine's
        measure: a softening bond starts where the material reaches f_t, so the master must hand
        an element over before its stress gets there) and ``max_principal_strain`` otherwise (the
        criterion of the paper's brittle bonds, against s0)."""
        cd = self.crack_detection
        if cd.criterion is not None:
            return cd.criterion
        pd = self.peridynamics
        return "max_principal_stress" if pd is not None and pd.bond_law in SOFTENING_LAWS else "max_principal_strain"

    def crack_strength(self) -> float:
        """f_t of the stress criterion (Pa): ``peridynamics.tensile_strength``, else E × s0 (the
        stress of a uniaxial state whose bonds along it stretch to s0: brittle bonds)."""
        pd = self.peridynamics
        if pd is not None and pd.tensile_strength is not None:
            return float(pd.tensile_strength)
        return float(self.material.youngs_modulus) * float(self.critical_stretch() or 0.0)

    @property
    def load_rate(self) -> float:
        """|Magnitude per step| of the first load's ramp (N, or m for a displacement or an
        observation); 0 for a constant load or none."""
        if not self.load:
            return 0.0
        ld = self.load[0]
        v = ld.increment if ld.increment is not None else ld.displacement_increment
        return abs(float(v)) if v is not None else 0.0

    @property
    def record_steps(self) -> Optional[float]:
        """Self-sized levels: the steps of the ramp between two records (``analysis.record_interval``
        over the first load's rate; by default ``max_steps`` / 100); None without a ramp (every
        level is recorded)."""
        rate = self.load_rate
        if rate <= 0.0:
            return None
        a = self.analysis
        if a.record_interval is None:
            return a.max_steps / 100.0
        return a.record_interval / rate

    def warnings(self) -> list[str]:
        """Keys that are valid but have no effect in this deck, one line each
        (``<file>: <key>: <why>``): the ``adr_*`` keys under the equilibrium solver, so that one
        deck can switch solvers without an error; ``solver`` where the scheme or the method
        overrides it; ``break_fraction`` under ADR."""
        out: list[str] = []
        pd_raw = self._raw.get("peridynamics")
        if isinstance(pd_raw, dict) and self.solver is not None:
            asked = pd_raw.get("solver")
            if asked is not None and asked != self.solver:
                why = (
                    "the quasi-static scheme always solves at equilibrium"
                    if self.analysis.scheme == "quasistatic"
                    else "full PD's explicit scheme has no master to condense to: it always runs ADR"
                )
                out.append(f'{self._source}: peridynamics.solver: "{asked}" is overridden: {why}')
            if "break_fraction" in pd_raw and self.solver == "adr":
                out.append(
                    f"{self._source}: peridynamics.break_fraction: applies only to the equilibrium "
                    "solver; ADR breaks every bond past its limit at each step and ignores it"
                )
        an_raw = self._raw.get("analysis")
        if isinstance(an_raw, dict):
            level_keys = [k for k in ("levels", "level_tolerance", "record_interval") if k in an_raw]
            if self.analysis.scheme != "quasistatic":
                for k in level_keys:
                    out.append(
                        f"{self._source}: analysis.{k}: applies only to the quasi-static scheme's "
                        "levels; the explicit scheme ignores it"
                    )
            elif not self.self_sized_levels:
                for k in level_keys:
                    if k != "levels":
                        out.append(
                            f"{self._source}: analysis.{k}: applies only to self-sized levels; "
                            "these levels are fixed (record_every steps each)"
                        )
        cd_raw = self._raw.get("crack_detection")
        if isinstance(cd_raw, dict):
            other = {"max_principal_stress": "threshold", "max_principal_strain": "strength_fraction"}
            k = other[self.crack_criterion]
            if k in cd_raw:
                out.append(
                    f"{self._source}: crack_detection.{k}: applies only to the other criterion; "
                    f"this deck's is {self.crack_criterion}, which ignores it"
                )
        if self.solver == "equilibrium" and self.method != "fullpd" and isinstance(pd_raw, dict):
            for k in ("adr_iterations", "adr_tolerance", "adr_max_iterations", "adr_mass_factor"):
                if k in pd_raw:
                    out.append(
                        f"{self._source}: peridynamics.{k}: applies only to solver = \"adr\"; "
                        "the equilibrium solver ignores it"
                    )
        return out

    def output_dir(self) -> Path:
        """``output.directory`` (relative to the current directory) or ``results/<deck stem>``."""
        if self.output.directory is not None:
            return Path(self.output.directory)
        return Path("results") / self.stem

    def critical_stretch(self) -> Optional[float]:
        """s0: ``critical_stretch``, or from ``fracture_energy`` G0 = c0 s0^2 delta^4 I3 (docs/physics.md §1.4).

        c0 is the areal micromodulus (``micromodulus``, or 2E/((1-nu) pi delta^3 I2) from E). The
        core computes it (``_core.critical_stretch``, the value its bonds break at), so the kernel
        integrals I2, I3 have one owner. None when the deck has no [peridynamics] or gives neither.
        """
        pd = self.peridynamics
        if pd is None:
            return None
        if pd.bond_law in SOFTENING_LAWS:
            if pd.tensile_strength is None or pd.fracture_energy is None:
                return None
            return self.softening_stretches()[0]
        if pd.critical_stretch is None and pd.fracture_energy is None:
            return None
        return _core.critical_stretch(
            pd.kernel,
            self.material.youngs_modulus,
            self.material.poissons_ratio,
            pd.delta,
            micromodulus=pd.micromodulus,
            critical_stretch=pd.critical_stretch,
            fracture_energy=pd.fracture_energy,
        )

    def softening_stretches(self) -> tuple[float, float]:
        """(s0, s1) of a softening ``bond_law`` as the core computes them: s0 = f_t/E, or
        f_t/(kappa E) with ``tensile_strength_of = "material"`` (the elastic limit, also the stretch
        the crack-detection criterion watches), s1 from ``fracture_energy`` (docs/physics.md §1.7).
        DeckError naming the keys when s1 <= s0."""
        pd = self.peridynamics
        assert pd is not None and pd.tensile_strength is not None and pd.fracture_energy is not None
        return pd.softening_stretches(self.material)

    def master_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(nodes (M,2) float64, elements (E,4) int64) of the master mesh (copies; built once)."""
        if self._mesh_cache is None:
            m = self.mesh
            if m.file is not None:
                self._mesh_file = read_mesh((self.base_dir or Path.cwd()) / m.file)
                self._mesh_cache = (self._mesh_file.nodes, self._mesh_file.elements)
            else:
                self._mesh_cache = mesh_from(m.x, m.y, m.file, self.base_dir)
        nodes, elements = self._mesh_cache
        return nodes.copy(), elements.copy()

    @property
    def mesh_file(self) -> Optional[MeshFile]:
        """The mesh file as read (its own node/element tags and named sets); None for grid lines."""
        return self._mesh_file

    def select_nodes(self, entry: Any) -> np.ndarray:
        """Ids (int64, ascending) of the master nodes a deck entry selects by its ``box`` (inclusive,
        with the deck tolerance ``mesh.box_tolerance``) or its ``group`` (a named set of the mesh
        file): one rule for every entry that selects nodes ([[support]], [[load]], ...). ``entry``
        is a section model or a plain table. Raises MeshError for an unknown group."""
        get = entry.get if isinstance(entry, dict) else lambda k: getattr(entry, k, None)
        nodes = self.master_mesh()[0] if self._mesh_cache is None else self._mesh_cache[0]
        return select_nodes(nodes, get("box"), get("group"), self._mesh_file, box_tolerance(nodes))

    def toml_dict(self) -> dict:
        """The deck's TOML as read (a deep copy, the caller's to change): with
        :func:`build_deck`, a changed deck validated anew."""
        return _deepcopy(self._raw)

    def with_method(self, method: str) -> "Deck":
        """A re-validated copy with ``analysis.method`` replaced (the CLI's ``--method``)."""
        return build_deck(_with_method(self._raw, method), self._source, self._base_dir)

    def summary(self) -> str:
        """A one-paragraph description of the model (what ``pdnsm validate`` prints)."""
        nodes, elements = self.master_mesh()
        xmin, ymin, xmax, ymax = bounding_box(nodes)
        parts = [
            f"{self.title or self.stem}: method {self.method}",
            f"master mesh {len(nodes)} nodes / {len(elements)} Q4 elements over "
            f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}] m",
            f"E = {self.material.youngs_modulus:g} Pa, nu = {self.material.poissons_ratio:.6g}, "
            f"rho = {self.material.density:g} kg/m^3, t = {self.material.thickness:g} m, plane {self.material.plane}",
            f"{len(self.support)} support(s), {len(self.load)} load(s)",
        ]
        tol = box_tolerance(nodes)
        for ld in self.load:
            n = len(self.select_nodes(ld))
            if ld.control is not None:
                ramp = ld.displacement_increment if ld.displacement_increment is not None else ld.displacement
                unit = "m/step" if ld.displacement_increment is not None else "m"
                mag = f"the force that holds observation {ld.control!r} at {ramp:g} {unit}"
            elif ld.displacement_increment is not None:
                mag = f"prescribed displacement {ld.displacement_increment:g} m/step"
            elif ld.displacement is not None:
                mag = f"prescribed displacement {ld.displacement:g} m"
            else:
                mag = f"{ld.increment:g} N/step" if ld.increment is not None else f"{ld.value:g} N"
            parts.append(f"load {mag} along {ld.direction} on {n} node(s)")
        if self.is_pd and self.peridynamics is not None:
            pd = self.peridynamics
            if self.solver == "equilibrium":
                how = f"substructures at equilibrium every step (break fraction {pd.break_fraction:g})"
            else:
                how = f"{pd.adr_iterations} ADR iteration(s)/step" + (
                    f" (to tolerance {pd.adr_tolerance:g})" if pd.adr_tolerance else ""
                )
            parts.append(
                f"PD dx = {pd.spacing:g} m, delta = {pd.delta:g} m, kernel {pd.kernel}, "
                f"s0 = {self.critical_stretch():.4g}, surface correction {pd.surface_correction}, "
                + how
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
                trips = (
                    f"max principal stress >= {cd.strength_fraction:g} f_t = {cd.strength_fraction * self.crack_strength():.4g} Pa"
                    if self.crack_criterion == "max_principal_stress"
                    else f"max principal strain >= {cd.threshold:g} s0"
                )
                parts.append(
                    f"crack detection on ({trips}, every "
                    f"{self.crack_check_every} steps, growth {'on' if cd.growth else 'off'})"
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
        return build_deck(_with_method(raw, method), source, base)
    return build_deck(raw, source, base)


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


def build_deck(raw: dict, source: str = "<string>", base_dir: Optional[Path] = None) -> Deck:
    """Validate a deck's TOML dict (as :func:`tomllib.loads` gives it) into a :class:`Deck`:
    what :func:`parse_deck` does after reading the text, for a deck changed as a dict (a sweep's
    runs, :meth:`Deck.toml_dict`). ``source`` names it in messages, ``base_dir`` anchors relative
    paths. Every problem is one line of one :class:`DeckError`."""
    errors: list[tuple[str, str]] = []
    sec, view = views(raw, errors, Deck)
    chk = check_deck(raw, view, errors, base_dir)
    if errors:
        raise DeckError("\n".join(f"{source}: {path}: {msg}" for path, msg in errors))

    deck = Deck.model_construct(**sec)  # every section validated; defaults filled for the rest
    deck._source = source
    deck._base_dir = base_dir
    deck._raw = _deepcopy(raw)
    deck._mesh_cache = (chk.nodes, chk.elements)
    deck._mesh_file = chk.mesh_file
    return deck

