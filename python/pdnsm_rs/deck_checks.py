"""The rules between a deck's keys, one function per section of docs/deck.md (issue 24).

:func:`check_deck` runs them in the order of the deck reference (analysis, material, mesh, supports
and loads, observations, peridynamics, substructures and crack detection, pre-cracks) on the
sections of :func:`pdnsm_rs.deck_sections.views`, and collects every problem as a ``(key.path,
what is wrong)`` pair; :func:`pdnsm_rs.deck.build_deck` turns them into one
:class:`~pdnsm_rs.errors.DeckError`. A check that trips over a key that failed its own
validation is skipped (:meth:`Checks.run`): that key is reported already.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import numpy as np

from pdnsm_rs import _core
from pdnsm_rs.deck_schema import (
    deck_key,
    PD_METHODS,
    SOFTENING_LAWS,
    Load,
    Material,
    Mesh,
    Observe,
    Peridynamics,
    Precrack,
    Substructure,
)
from pdnsm_rs.deck_sections import failed_item_keys, failed_keys
from pdnsm_rs.errors import DeckError
from pdnsm_rs.mesh import (
    MeshFile,
    bounding_box,
    box_tolerance,
    elements_crossed,
    elements_in_box,
    grid_mesh,
    read_mesh,
    select_nodes,
)
from pdnsm_rs.output import HISTORY_COLUMNS

__all__ = ["Checks", "check_deck", "point_in_mesh"]

#: A load's magnitude keys: exactly one of them is given.
MAGNITUDES = ("increment", "value", "displacement_increment", "displacement")


class Checks:
    """One deck's cross-checks: the raw TOML dict, the validated sections (``view``), the problems
    found so far, and what the checks of one section leave for the next (the master mesh, the
    observation names, the substructure elements)."""

    def __init__(
        self, raw: dict, view: dict[str, Any], errors: list[tuple[str, str]], base_dir: Optional[Path]
    ) -> None:
        self.raw, self.view, self.errors, self.base_dir = raw, view, errors, base_dir
        self.analysis = view.get("analysis")
        method = getattr(self.analysis, "method", None) if self.analysis is not None else None
        if "method" in failed_keys(raw, "analysis"):
            method = None  # unknown: no method-specific checks
        self.method: Optional[str] = method
        self.is_pd = method in PD_METHODS
        self.quasistatic = getattr(self.analysis, "scheme", None) == "quasistatic"
        #: the master mesh (None where it failed), its box tolerance, the mesh file read
        self.nodes: Optional[np.ndarray] = None
        self.elements: Optional[np.ndarray] = None
        self.tol = 0.0
        self.mesh_files: list[MeshFile] = []
        self.mesh_file: Optional[MeshFile] = None
        self.has_file = False
        #: the [[observe]] names seen so far
        self.observed: set[str] = set()
        #: the master elements of the [[substructure]] boxes
        self.selected: set[int] = set()
        #: crack_detection.enabled
        self.detect = False

    def add(self, path: str, msg: str) -> None:
        """Note a problem of the key ``path``."""
        self.errors.append((path, msg))

    def run(self, fn: Any, *args: Any) -> Any:
        """``fn(*args)``, or None where it trips over a key that failed validation."""
        try:
            return fn(*args)
        except (AttributeError, TypeError, IndexError, KeyError, ValueError):
            return None


def check_deck(raw: dict, view: dict[str, Any], errors: list[tuple[str, str]], base_dir: Optional[Path]) -> Checks:
    """Every cross-check of a deck, in the order of docs/deck.md; the problems go to ``errors``."""
    chk = Checks(raw, view, errors, base_dir)
    check_analysis(chk)
    chk.run(check_material, chk, view.get("material"))
    check_mesh(chk)
    check_supports_and_loads(chk)
    check_stop_at(chk)
    check_observations(chk)
    check_peridynamics(chk)
    check_substructures(chk)
    check_precracks(chk)
    return chk


# --------------------------------------------------------------------------------------------------
# [analysis], [material], [mesh]


def check_analysis(chk: Checks) -> None:
    """[analysis]: the scheme runs the method (the core's rule, ``_core.scheme_refusal_of``); the
    removed keys."""
    scheme = getattr(chk.analysis, "scheme", None)
    if chk.method is not None and scheme is not None:
        why = _core.scheme_refusal_of(chk.method, scheme)
        if why is not None:
            chk.add("analysis.scheme", why)


def asked_solver(view: dict) -> str:
    """``peridynamics.solver`` as the deck gives it, or its default."""
    return getattr(view.get("peridynamics"), "solver", None) or deck_key("peridynamics.solver")["default"]


def check_material(chk: Checks, mat: Material) -> None:
    """[material]: plane stress and nu = 1/3 for the PD methods."""
    is_pd, method = chk.is_pd, chk.method
    # the bond model's lattice is plane stress (the core's rule)
    if method is not None and (why := _core.plane_refusal_of(method, mat.plane)):
        chk.add("material.plane", why)
    # nu = 1/3 for the PD methods (docs/physics.md §1.2)
    if is_pd and abs(mat.poissons_ratio - 1.0 / 3.0) > 1e-6 / 3.0:
        chk.add(
            "material.poissons_ratio",
            f"{mat.poissons_ratio} is refused for method {method}: 2-D plane-stress bond-based "
            "PD implies nu = 1/3 (docs/physics.md §1.2); use 0.3333333333, or method fe",
        )


def check_mesh(chk: Checks) -> None:
    """[mesh]: grid lines or a file, read; the master mesh for the checks that follow."""
    mesh = chk.view.get("mesh")
    m = chk.run(_build_mesh, chk, mesh) if mesh is not None else None
    chk.nodes, chk.elements = m if m is not None else (None, None)
    chk.tol = box_tolerance(chk.nodes) if chk.nodes is not None else 0.0
    chk.mesh_file = chk.mesh_files[0] if chk.mesh_files else None
    chk.has_file = isinstance(mesh, Mesh) and mesh.__dict__.get("file") is not None


def _build_mesh(chk: Checks, mesh: Mesh) -> Optional[tuple[np.ndarray, np.ndarray]]:
    raw, base_dir = chk.raw, chk.base_dir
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
            chk.mesh_files.append(read_mesh(path))
            return chk.mesh_files[-1].nodes, chk.mesh_files[-1].elements
        except DeckError as exc:
            chk.add("mesh.file", str(exc))
    elif x is None or y is None:
        if not ({"x", "y"} & set(failed_keys(raw, "mesh"))):
            chk.add(f"mesh.{'y' if x is not None else 'x'}", "required: grid lines x and y, or file")
    else:
        return grid_mesh(x, y)
    return None


# --------------------------------------------------------------------------------------------------
# [[support]], [[load]]


def check_supports_and_loads(chk: Checks) -> None:
    """[[support]] and [[load]]: what each selects; a load's magnitude and its control."""
    for name in ("support", "load"):
        for i, item in enumerate(chk.view.get(name) or []):
            if item is None:
                continue
            chk.run(_check_selection, chk, name, i, item)
            if name == "load":
                chk.run(_check_load_value, chk, i, item)


def _check_selection(chk: Checks, name: str, i: int, item: Any) -> None:
    """Exactly one of box or group, selecting at least one master node."""
    raw, has_file, nodes, mesh_file, tol = chk.raw, chk.has_file, chk.nodes, chk.mesh_file, chk.tol
    failed = set(failed_item_keys(raw, name, i))
    box, group = item.__dict__.get("box"), item.__dict__.get("group")
    has_box = box is not None or "box" in failed
    has_group = group is not None or "group" in failed
    if has_box and has_group:
        chk.add(f"{name}[{i}].group", "give exactly one of box or group, not both")
        return
    if not has_box and not has_group:
        chk.add(f"{name}[{i}].box", "required: box, or group (a named set of the mesh file)")
        return
    if group is not None and not has_file:
        chk.add(
            f"{name}[{i}].group",
            f'"{group}" needs a mesh file ([mesh] file): grid lines have no named sets; use box',
        )
        return
    if nodes is None or (box is None and group is None):
        return  # the mesh or the key itself failed: reported already
    if group is not None and mesh_file is None:
        return
    key = "group" if group is not None else "box"
    try:
        ids = select_nodes(nodes, box, group, mesh_file, tol)
    except DeckError as exc:
        chk.add(f"{name}[{i}].group", str(exc))
        return
    if ids.size == 0:
        what = f'"{group}" (of {mesh_file.path})' if group is not None and mesh_file else f"{box}"
        why = "no node of a quad" if group is not None else f"no master node (tolerance {tol:.3g} m)"
        chk.add(f"{name}[{i}].{key}", f"{what} selects {why}")


def _check_control(chk: Checks, i: int, item: Load, given: str) -> None:
    method, quasistatic, analysis, view = chk.method, chk.quasistatic, chk.analysis, chk.view
    observe_names = [getattr(o, "name", None) for o in (view.get("observe") or []) if o is not None]
    name = item.control
    if i != 0:
        # the core cannot express it (only its lead load's control can be an observation): the deck
        # names the key
        chk.add(f"load[{i}].control", "only the first [[load]] can be controlled by an observation")
    elif not given.startswith("displacement"):
        chk.add(
            f"load[{i}].control",
            f"the observation's ramp is displacement_increment (m/step) or displacement (m), not {given}",
        )
    elif name not in observe_names:
        known = ", ".join(repr(n) for n in observe_names if n) or "none"
        chk.add(f"load[{i}].control", f"{name!r} is not an [[observe]] name (the deck has {known})")
    elif method is not None and (
        why := _core.control_refusal_of(
            method, "quasistatic" if quasistatic else "explicit", getattr(analysis, "damping", None),
            asked_solver(view),
        )
    ):
        # the core's rules (docs/physics.md §5.10), their one owner
        chk.add(f"load[{i}].control", why)


def _check_load_value(chk: Checks, i: int, item: Load) -> None:
    raw, magnitudes = chk.raw, MAGNITUDES
    failed = failed_item_keys(raw, "load", i)
    given = [k for k in magnitudes if item.__dict__.get(k) is not None or k in failed]
    if len(given) > 1:
        chk.add(
            f"load[{i}].{given[1]}",
            f"give exactly one of {', '.join(magnitudes)}; {' and '.join(given)} are both given",
        )
    elif not given:
        chk.add(
            f"load[{i}].increment",
            "required: increment (N/step), value (N), displacement_increment (m/step) or "
            "displacement (m)",
        )
    elif item.__dict__.get("control") is not None:
        _check_control(chk, i, item, given[0])
    elif given[0].startswith("displacement"):
        d = item.__dict__.get("direction")
        if d is not None and d[0] != 0.0 and d[1] != 0.0:
            chk.add(
                f"load[{i}].direction",
                f"{d}: a prescribed displacement acts along x or y (e.g. [0, -1])",
            )


def check_stop_at(chk: Checks) -> None:
    """analysis.stop_at = "load_drop" needs a displacement-controlled first [[load]]."""
    loads = [ld for ld in (chk.view.get("load") or []) if ld is not None]
    first_is_displacement = bool(loads) and any(
        loads[0].__dict__.get(k) is not None for k in ("displacement_increment", "displacement", "control")
    )
    if getattr(chk.analysis, "stop_at", None) == "load_drop" and loads and not first_is_displacement:
        chk.add(
            "analysis.stop_at",
            '"load_drop" needs a displacement-controlled first [[load]] (displacement_increment '
            "or displacement): under force control the load never drops",
        )


# --------------------------------------------------------------------------------------------------
# [[observe]]


def check_observations(chk: Checks) -> None:
    """[[observe]]: names of their own, a gauge or a direction, points in the mesh."""
    for i, ob in enumerate(chk.view.get("observe") or []):
        if ob is not None:
            chk.run(_check_observe, chk, i, ob)


def _check_observe(chk: Checks, i: int, ob: Observe) -> None:
    nodes, elements, tol = chk.nodes, chk.elements, chk.tol
    d = ob.__dict__
    name = d.get("name")
    if name is not None:
        if name in chk.observed:
            chk.add(f"observe[{i}].name", f"{name!r} is used by an earlier [[observe]]")
        elif name in HISTORY_COLUMNS:
            chk.add(f"observe[{i}].name", f"{name!r} is a history.csv column of its own")
        chk.observed.add(name)
    has_to, has_dir = d.get("to") is not None, d.get("direction") is not None
    if has_to == has_dir:
        chk.add(
            f"observe[{i}].to",
            "give exactly one of to (a gauge between two points) or direction (a displacement)",
        )
    if nodes is not None and elements is not None:
        for key in ("from", "to"):
            pt = d.get("from_" if key == "from" else key)
            if pt is not None and not point_in_mesh(nodes, elements, pt, tol):
                chk.add(f"observe[{i}].{key}", f"{pt} lies outside the mesh")


# --------------------------------------------------------------------------------------------------
# [peridynamics]


def check_peridynamics(chk: Checks) -> None:
    """[peridynamics]: required by the PD methods; the bond law's keys; the solver's."""
    if chk.is_pd and "peridynamics" not in chk.raw:
        chk.add("peridynamics", f"required section for method {chk.method}")
    if chk.view.get("peridynamics") is not None:
        chk.run(_check_pd, chk, chk.view["peridynamics"])


def _check_pd(chk: Checks, pd: Peridynamics) -> None:
    raw, view, method, is_pd, quasistatic, nodes = chk.raw, chk.view, chk.method, chk.is_pd, chk.quasistatic, chk.nodes
    d = pd.__dict__
    if d.get("horizon") is not None and "spacing" in d and d["horizon"] < d["spacing"]:
        chk.add(
            "peridynamics.horizon",
            f"{d['horizon']} m is smaller than the spacing {d['spacing']} m "
            "(a particle would have no neighbours; the paper uses 3 x spacing)",
        )
    failed = set(failed_keys(raw, "peridynamics"))
    section = raw.get("peridynamics")

    def has(key: str) -> bool:
        return d.get(key) is not None or key in failed

    # which failure keys each bond law takes is the core's rule, with the words of its refusals
    # (a softening law has no critical stretch: the core's type has no place for one)
    for key, why in _core.bond_law_refusals(
        pd.bond_law,
        critical_stretch=has("critical_stretch"),
        fracture_energy=has("fracture_energy"),
        tensile_strength=has("tensile_strength"),
        tensile_strength_of=isinstance(section, dict) and "tensile_strength_of" in section,
        required_by=method if is_pd else None,
    ):
        chk.add(key, why)
    if pd.bond_law in SOFTENING_LAWS and None not in (d.get("tensile_strength"), d.get("fracture_energy")):
        mat = view.get("material")
        if mat is not None and abs(mat.poissons_ratio - 1.0 / 3.0) <= 1e-6:
            try:
                pd.softening_stretches(mat)
            except DeckError as e:
                chk.add("peridynamics.fracture_energy", str(e).removeprefix("peridynamics: "))
    scheme = "quasistatic" if quasistatic else "explicit"
    if (
        method is not None
        and pd.bond_factor is not None
        and pd.surface_correction != "none"  # the factor is the energy correction's
        and (why := _core.bond_factor_refusal_of(method, scheme, pd.solver, pd.bond_factor))
    ):
        chk.add("peridynamics.bond_factor", why)
    if d.get("adr_tolerance") is not None and pd.adr_max_iterations < pd.adr_iterations:
        chk.add(
            "peridynamics.adr_max_iterations",
            f"{pd.adr_max_iterations} is below adr_iterations = {pd.adr_iterations}",
        )
    if nodes is not None and "spacing" in d:
        xmin, ymin, xmax, ymax = bounding_box(nodes)
        if pd.spacing > max(xmax - xmin, ymax - ymin):
            chk.add("peridynamics.spacing", f"{pd.spacing} m is larger than the whole domain")


# --------------------------------------------------------------------------------------------------
# [[substructure]], [crack_detection]


def check_substructures(chk: Checks) -> None:
    """[[substructure]] and [crack_detection]: boxes that select elements, what each method needs."""
    raw, method, elements = chk.raw, chk.method, chk.elements
    subs = chk.view.get("substructure") or []
    if elements is not None:
        for i, s in enumerate(subs):
            if s is not None:
                chk.run(_check_sub, chk, i, s)
    cd = chk.view.get("crack_detection")
    detect = chk.detect = bool(getattr(cd, "enabled", False)) if cd is not None else False
    if method in ("nsm", "pdfem") and "substructure" not in raw:
        if method == "pdfem":
            chk.add("substructure", "method pdfem needs at least one [[substructure]] (its PD region)")
        elif cd is not None and "enabled" not in failed_keys(raw, "crack_detection") and not detect:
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
    if elements is not None and method == "nsm" and len(chk.selected) == len(elements):
        chk.add("substructure", "the substructures cover every element; use method fullpd instead")


def _check_sub(chk: Checks, i: int, s: Substructure) -> None:
    nodes, elements, tol = chk.nodes, chk.elements, chk.tol
    ids = elements_in_box(nodes, elements, s.box, tol)
    if ids.size == 0:
        chk.add(f"substructure[{i}].box", f"{s.box} selects no element (by centroid)")
    chk.selected.update(ids.tolist())


# --------------------------------------------------------------------------------------------------
# [[precrack]]


def check_precracks(chk: Checks) -> None:
    """[[precrack]]: inside the domain, non-zero length, through a PD region."""
    for i, c in enumerate(chk.view.get("precrack") or []):
        if c is not None:
            chk.run(_check_crack, chk, i, c)


def _check_crack(chk: Checks, i: int, c: Precrack) -> None:
    nodes, elements, tol, method = chk.nodes, chk.elements, chk.tol, chk.method
    detect, selected = chk.detect, chk.selected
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
        and not len(elements_crossed(nodes, elements[sorted(selected)], a, b, tol))
    ):
        chk.add(f"precrack[{i}]", "does not cross any substructure element: it would have no effect")


# --------------------------------------------------------------------------------------------------
# geometry


def point_in_mesh(nodes: np.ndarray, elements: np.ndarray, p: Any, tol: float) -> bool:
    """Whether point ``p`` lies in an element (convex, counter-clockwise quads), on its edges
    within ``tol`` (m) included."""
    q = nodes[elements]  # (E, 4, 2)
    a, b = q, np.roll(q, -1, axis=1)
    edge = b - a
    rel = np.asarray(p, dtype=np.float64)[None, None, :] - a
    cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]
    length = np.hypot(edge[..., 0], edge[..., 1])
    return bool(np.any(np.all(cross >= -tol * length, axis=1)))
