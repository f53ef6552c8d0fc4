"""Deck -> core model: turns a validated :class:`~pdnsm_rs.deck.Deck` into ``_core.Model``.

Boxes and named sets of a mesh file are resolved to node and element ids here (boxes inclusive,
with the deck tolerance of ``mesh.box_tolerance``; nodes through :meth:`Deck.select_nodes`);
everything else is passed through unchanged. Errors raised by the core while building (a time step
above the critical one, a bad mesh) are re-raised as :class:`DeckError` naming the deck file and
the key, with master node and element ids rewritten as the mesh file's own tags
(:meth:`MeshFile.translate`).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from pdnsm_rs import _core
from pdnsm_rs.errors import DeckError, InstabilityError, MeshError, PdnsmError, TimeStepError, UnsupportedError
from pdnsm_rs.mesh import box_tolerance, elements_crossed, elements_in_box


def model_config(deck, threads: Optional[int] = None) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(nodes, elements, config) for ``_core.Model`` from a deck."""
    nodes, elements = deck.master_mesh()
    tol = box_tolerance(nodes)
    m = deck.material
    supports: list[tuple[int, int]] = []
    for s in deck.support:
        for n in deck.select_nodes(s).tolist():
            for d in s.fix:
                supports.append((int(n), 0 if d == "x" else 1))
    loads = []
    for ld in deck.load:
        loads.append(
            {
                "nodes": [int(n) for n in deck.select_nodes(ld)],
                "direction": tuple(float(c) for c in ld.unit_direction),
                "increment": ld.increment,
                "value": ld.value,
                "displacement_increment": ld.displacement_increment,
                "displacement": ld.displacement,
                "plate": ld.plate,
            }
        )
    if deck.load and deck.load[0].control is not None:
        # the first load's control carries its observation (only the first can have one)
        ob = next(o for o in deck.observe if o.name == deck.load[0].control)
        loads[0]["control"] = {
            "from": tuple(float(c) for c in ob.from_),
            "to": None if ob.to is None else tuple(float(c) for c in ob.to),
            "direction": None if ob.direction is None else tuple(float(c) for c in ob.direction),
        }
    a = deck.analysis
    cfg: dict[str, Any] = {
        "material": {
            "youngs_modulus": m.youngs_modulus,
            "poissons_ratio": m.poissons_ratio,
            "thickness": m.thickness,
            "plane": m.plane,
            "density": m.density,
        },
        "method": a.method,
        "scheme": a.scheme,
        "record_every": int(a.record_every),
        "level_tolerance": float(a.level_tolerance) if deck.self_sized_levels else None,
        "supports": supports,
        "loads": loads,
        "time_step": a.time_step,
        "damping": a.damping,
        "crack_damage": a.crack_damage,
        "collapse_factor": a.collapse_factor,
        "stop_fraction": a.stop_fraction,
        "threads": int(threads if threads is not None else (a.threads or 0)),
        "substructures": [],
        "precracks": [],
    }
    pd = deck.peridynamics
    if pd is not None and a.method != "fe":
        cfg["pd"] = {
            "spacing": pd.spacing,
            "horizon": pd.delta,
            "kernel": pd.kernel,
            "micromodulus": pd.micromodulus,
            "critical_stretch": pd.critical_stretch,
            "fracture_energy": pd.fracture_energy,
            "bond_law": pd.bond_law,
            "tensile_strength": pd.tensile_strength,
            "tensile_strength_of": pd.tensile_strength_of,
            "surface_correction": pd.surface_correction,
            "volume_correction": pd.volume_correction,
            "surface_reference": pd.surface_reference,
            "bond_factor": pd.bond_factor,
            "notch": pd.notch,
            "boundary_bonds_breakable": pd.boundary_bonds_breakable,
            "adr_mass_factor": pd.adr_mass_factor,
        }
        cfg["solver"] = pd.solver
        cfg["break_fraction"] = pd.break_fraction
        # adaptive growth in the quasi-static scheme: a level pauses when damage reaches a new
        # collar, the run loop grows the region and solves it again (docs/physics.md §5.8)
        cd = deck.crack_detection
        cfg["pause_at_collar"] = bool(cd.enabled and cd.growth)
        cfg["adr_iterations"] = pd.adr_iterations
        cfg["adr_tolerance"] = pd.adr_tolerance
        cfg["adr_max_iterations"] = pd.adr_max_iterations
        cfg["substructures"] = [
            [int(e) for e in elements_in_box(nodes, elements, s.box, tol)] for s in deck.substructure
        ]
        if cd.enabled and a.method == "nsm":
            # only PD can hold a notch: with crack detection on, the elements a pre-crack crosses,
            # and those within two horizons of it, are PD from the start (docs/physics.md §4.2):
            # the master would never see the notch, and a tip's bonds (δ) and the embedded collar
            # beyond them (δ more) must lie in PD for the tip to crack as it does in a region
            # given up front
            reach = 2.0 * pd.horizon + tol
            cfg["substructures"] += [
                [int(e) for e in elements_crossed(nodes, elements, c.from_, c.to, 0.5 * c.width + reach)]
                for c in deck.precrack
            ]
        cfg["precracks"] = [
            (float(c.from_[0]), float(c.from_[1]), float(c.to[0]), float(c.to[1]), float(c.width))
            for c in deck.precrack
        ]
    return nodes, elements, cfg


def build_model(deck, threads: Optional[int] = None, overrides: Optional[dict[str, Any]] = None) -> "_core.Model":
    """Build the core model of a deck; core input errors become DeckErrors naming the key.

    ``overrides`` (test hooks such as ``{"time_step": ..., "unsafe_time_step": True}``: see
    ``_core.Model``) is merged into the core configuration; its errors name only the deck."""
    nodes, elements, cfg = model_config(deck, threads)
    if overrides:
        cfg.update(overrides)
        try:
            return _model(nodes, elements, cfg)
        except (TimeStepError, MeshError, UnsupportedError, DeckError) as e:
            raise type(e)(f"{deck.source}: {e}") from None
    mf = deck.mesh_file
    tr = mf.translate if mf is not None else (lambda m: m)
    try:
        return _model(nodes, elements, cfg)
    except TimeStepError as e:
        raise TimeStepError(f"{deck.source}: analysis.time_step: {e}") from None
    except MeshError as e:
        raise MeshError(f"{deck.source}: mesh: {tr(str(e))}") from None
    except UnsupportedError as e:
        raise UnsupportedError(f"{deck.source}: {tr(str(e))}") from None
    except DeckError as e:
        raise DeckError(f"{deck.source}: {tr(str(e))}") from None


def _model(nodes: np.ndarray, elements: np.ndarray, cfg: dict[str, Any]) -> "_core.Model":
    return _core.Model(
        np.ascontiguousarray(nodes, dtype=np.float64), np.ascontiguousarray(elements, dtype=np.int64), cfg
    )


def in_file_tags(e: PdnsmError, deck: Any) -> PdnsmError:
    """A core error of a run with master node/element ids rewritten as the mesh file's own tags
    (:meth:`MeshFile.translate`); the error itself without a mesh file or for the Python layer's own."""
    mf = deck.mesh_file
    if mf is None or type(e) not in (DeckError, MeshError, UnsupportedError, InstabilityError):
        return e
    text = mf.translate(str(e))
    return e if text == str(e) else type(e)(text)
