"""Crack-detection policies for the adaptive NSM ([P] Step 4; docs/physics.md §5.4 step 5).

Between chunks of master steps the run loop hands a :class:`MasterState` to the policy, which returns
the master elements to isolate into new PD substructures (or to absorb into existing ones when their
crack approaches the substructure's FE boundary). Any object with a matching ``select`` method is a
policy (:class:`CrackPolicy` is a structural protocol). Pure numpy: no Rust core here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Optional, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from pdnsm_rs.deck import Deck

__all__ = ["MasterState", "CrackPolicy", "MaxPrincipalStrain", "MaxPrincipalStress", "policy_from_deck"]


@dataclass
class MasterState:
    """What a policy sees of the master model after a chunk of steps.

    - ``step``: the master step just completed; ``load``: the applied load (N) at that step.
    - ``element_strain``: (E,) max principal strain per element, the max over its 4 Gauss points
      (docs/physics.md §4.2).
    - ``replaced``: (E,) bool, True for elements already inside a PD substructure.
    - ``growth_candidates``: element ids the core proposes because damage reached a substructure's
      collar (growth, docs/design.md §2).
    - ``critical_stretch``: s0 of the PD material.
    - ``element_stress``: (E,) max principal stress per element (Pa), the max over its 4 Gauss
      points (the stress criterion; None when the policy does not need it).
    """

    step: int
    load: float
    element_strain: np.ndarray
    replaced: np.ndarray
    growth_candidates: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    critical_stretch: float = 0.0
    element_nodes: Optional[np.ndarray] = None  # (E, 4) connectivity, for the buffer rings
    supported_nodes: Optional[np.ndarray] = None  # (N,) bool: nodes with a fixed DOF (along_support)
    element_stress: Optional[np.ndarray] = None

    @classmethod
    def of(
        cls, model: Any, critical_stretch: float, element_nodes: Any, supported_nodes: Any, stress: bool = False
    ) -> MasterState:
        """The state of a core ``Model`` now (its strains, replaced elements, growth proposals;
        with ``stress``, its principal stresses too)."""
        return cls(
            step=model.step,
            load=model.load,
            element_strain=model.element_strain(),
            replaced=np.asarray(model.replaced(), dtype=bool),
            growth_candidates=np.asarray(model.growth_candidates(), dtype=np.int64),
            critical_stretch=critical_stretch,
            element_nodes=element_nodes,
            supported_nodes=supported_nodes,
            element_stress=model.element_stress() if stress else None,
        )


@runtime_checkable
class CrackPolicy(Protocol):
    """A crack-detection policy: the elements to isolate or grow into (ascending, never replaced).

    A policy may set ``needs_stress = True`` to receive the master's principal stresses in
    :attr:`MasterState.element_stress` (the run loop reads them only then; absent: False)."""

    def select(self, state: MasterState) -> list[int]:
        """Return the element ids to turn into PD now (empty list: nothing to do)."""
        ...


class _ElementCriterion:
    """What the two criteria share: when a check is due (``every``), the growth candidates, the
    buffer rings and the elements along a support. A subclass says which elements trip
    (:meth:`_tripped`) and what its policy needs of the master (:attr:`needs_stress`)."""

    #: whether :meth:`MasterState.of` must read the master's principal stresses
    needs_stress = False

    def __init__(self, every: Optional[int], growth: Optional[bool], buffer: Optional[int],
                 along_support: Optional[bool]) -> None:
        # An argument left out takes the deck's default ([crack_detection] in the core's key table).
        d = _defaults()
        every = d["every"] if every is None else every
        growth = d["growth"] if growth is None else growth
        buffer = d["buffer"] if buffer is None else buffer
        along_support = d["along_support"] if along_support is None else along_support
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        self.every = int(every)
        self.growth = bool(growth)
        if isinstance(buffer, bool) or not isinstance(buffer, (int, np.integer)) or buffer < 0:
            raise ValueError(f"buffer must be an integer >= 0, got {buffer!r}")
        self.buffer = int(buffer)
        self.along_support = bool(along_support)
        self._last_check: Optional[int] = None

    def _common_repr(self) -> str:
        return f"every={self.every}, growth={self.growth}, buffer={self.buffer}, along_support={self.along_support}"

    def due(self, step: int) -> bool:
        """True if the criterion is to be checked at ``step``."""
        if self._last_check is None:
            return step >= self.every
        return step - self._last_check >= self.every

    def _tripped(self, state: MasterState, n_elements: int) -> np.ndarray:
        """(E,) bool: the elements whose measure reaches the criterion's limit."""
        raise NotImplementedError

    def select(self, state: MasterState) -> list[int]:
        """Elements not yet replaced that trip the criterion, plus growth candidates."""
        replaced = np.asarray(state.replaced, dtype=bool).reshape(-1)
        chosen: set[int] = set()
        if self.due(state.step):
            self._last_check = int(state.step)
            hit = self._tripped(state, replaced.size) & ~replaced
            tripped = np.flatnonzero(hit)
            chosen.update(tripped.tolist())
            if self.buffer and tripped.size and state.element_nodes is not None:
                chosen.update(_rings(np.asarray(state.element_nodes), tripped, self.buffer).tolist())
            chosen.difference_update(np.flatnonzero(replaced).tolist())
        if self.growth:
            cand = np.asarray(state.growth_candidates, dtype=np.int64).reshape(-1)
            if cand.size and (cand.min() < 0 or cand.max() >= replaced.size):
                raise ValueError("growth candidate out of range of the element ids")
            chosen.update(int(e) for e in cand if not replaced[e])
        if self.along_support and chosen and state.element_nodes is not None and state.supported_nodes is not None:
            seeds = np.asarray(sorted(chosen), dtype=np.int64)
            extra = _along_support(
                np.asarray(state.element_nodes), np.asarray(state.supported_nodes, dtype=bool), seeds
            )
            chosen.update(int(e) for e in extra if not replaced[e])
        return sorted(chosen)


def _measure(values: Optional[np.ndarray], name: str, n_elements: int) -> np.ndarray:
    """A per-element measure of the master state as a float array of ``n_elements``."""
    if values is None:
        raise ValueError(f"the master state carries no {name}")
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size != n_elements:
        raise ValueError(f"{name} has {v.size} entries but replaced has {n_elements}")
    return v


class MaxPrincipalStrain(_ElementCriterion):
    """Isolate unreplaced elements with max principal strain >= ``threshold`` x s0.

    docs/physics.md §5.4 step 5: on the paper's coarse mesh the FE strain at the root reaches s0 only at
    3.13 kN, far above the PD elastic limit (1.545 kN), so ``threshold`` must be well below 1 (< 0.49;
    default 0.4). The strain check runs when at least ``every`` steps have passed since the last one
    (the run loop calls the policy between chunks, which need not be multiples of ``every``). With
    ``growth`` on, the core's growth candidates are returned at every call, checked or not, because a
    crack that reaches a collar must not wait.

    With ``along_support`` on, a tripped element that has an edge on a support brings along every
    element connected to it through supported edges (the whole supported face of case I's root
    column): a PD region that ends part-way along a support puts a PD/FE boundary on the clamp,
    where the particles' fixed layer meets the coarse element's nodal clamp, and that corner cracks
    first (case I: the elastic limit fell 3.8 % below the run with the region given up front;
    docs/validation.md §5).
    """

    def __init__(
        self,
        threshold: Optional[float] = None,
        every: Optional[int] = None,
        growth: Optional[bool] = None,
        buffer: Optional[int] = None,
        along_support: Optional[bool] = None,
    ) -> None:
        threshold = _defaults()["threshold"] if threshold is None else threshold
        if not (isinstance(threshold, (int, float)) and np.isfinite(threshold) and threshold > 0):
            raise ValueError(f"threshold must be a positive number, got {threshold!r}")
        super().__init__(every, growth, buffer, along_support)
        self.threshold = float(threshold)

    def __repr__(self) -> str:
        return f"MaxPrincipalStrain(threshold={self.threshold}, {self._common_repr()})"

    def _tripped(self, state: MasterState, n_elements: int) -> np.ndarray:
        strain = _measure(state.element_strain, "element_strain", n_elements)
        s0 = float(state.critical_stretch)
        if not (np.isfinite(s0) and s0 > 0):
            raise ValueError(f"critical_stretch must be positive, got {s0!r}")
        with np.errstate(invalid="ignore"):
            return strain >= self.threshold * s0  # NaN never trips


class MaxPrincipalStress(_ElementCriterion):
    """Isolate unreplaced elements with max principal stress >= ``fraction`` x f_t (Rankine's
    criterion: the crack-detection criterion of softening materials, docs/physics.md §5.4 step 5).

    ``strength`` is f_t (Pa): ``peridynamics.tensile_strength`` for softening bonds. A softening
    bond starts to soften where the material reaches f_t, so an element must be PD before its
    stress gets there: the master is linear and would carry the process zone elastically past
    f_t. ``fraction`` < 1 is the margin for the coarse element's stress, an average over a field
    that the PD region's crack tip raises locally (docs/validation.md §9.2 measures it).
    """

    needs_stress = True

    def __init__(
        self,
        strength: float,
        fraction: Optional[float] = None,
        every: Optional[int] = None,
        growth: Optional[bool] = None,
        buffer: Optional[int] = None,
        along_support: Optional[bool] = None,
    ) -> None:
        fraction = _defaults()["strength_fraction"] if fraction is None else fraction
        for name, v in (("strength", strength), ("fraction", fraction)):
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        super().__init__(every, growth, buffer, along_support)
        self.strength = float(strength)
        self.fraction = float(fraction)

    def __repr__(self) -> str:
        return f"MaxPrincipalStress(strength={self.strength:g}, fraction={self.fraction}, {self._common_repr()})"

    def _tripped(self, state: MasterState, n_elements: int) -> np.ndarray:
        stress = _measure(state.element_stress, "element_stress", n_elements)
        with np.errstate(invalid="ignore"):
            return stress >= self.fraction * self.strength  # NaN never trips


def _rings(elements: np.ndarray, seeds: np.ndarray, rings: int) -> np.ndarray:
    """Elements within `rings` node-sharing steps of `seeds` (the seeds included)."""
    n_nodes = int(elements.max()) + 1 if elements.size else 0
    sel = np.zeros(len(elements), dtype=bool)
    sel[seeds] = True
    for _ in range(rings):
        nodes = np.zeros(n_nodes, dtype=bool)
        nodes[elements[sel].ravel()] = True
        sel |= nodes[elements].any(axis=1)
    return np.flatnonzero(sel)


def _along_support(elements: np.ndarray, supported: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Elements reachable from the supported-edge elements among `seeds` through supported edges.

    An element is on the support when one of its edges has both nodes supported; two such elements
    are connected when they share a supported node."""
    if elements.size == 0 or supported.size == 0:
        return np.zeros(0, dtype=np.int64)
    nxt = np.roll(elements, -1, axis=1)
    on_edge = supported[elements] & supported[nxt]  # (E, 4): edge k = (node k, node k+1)
    edge_el = on_edge.any(axis=1)
    sel = np.zeros(len(elements), dtype=bool)
    sel[seeds[edge_el[seeds]]] = True
    if not sel.any():
        return np.zeros(0, dtype=np.int64)
    node_sup = supported[elements]  # (E, 4)
    while True:
        reach = np.zeros(supported.size, dtype=bool)
        reach[elements[sel][node_sup[sel]]] = True
        grown = sel | (edge_el & (reach[elements] & node_sup).any(axis=1))
        if grown.sum() == sel.sum():
            return np.flatnonzero(sel)
        sel = grown


def _defaults() -> dict[str, Any]:
    """The defaults of ``[crack_detection]``: those of the deck's section, i.e. of the core's key table."""
    from pdnsm_rs.deck_schema import CrackDetection

    c = CrackDetection()
    return {k: getattr(c, k) for k in ("threshold", "strength_fraction", "every", "growth", "buffer", "along_support")}


def policy_from_deck(deck: "Deck") -> Optional[CrackPolicy]:
    """The deck's policy ([crack_detection]); None when detection is off or the method is not nsm."""
    cd = deck.crack_detection
    if not cd.enabled or deck.analysis.method != "nsm":
        return None
    common = {"every": deck.crack_check_every, "growth": cd.growth, "buffer": cd.buffer, "along_support": cd.along_support}
    if deck.crack_criterion == "max_principal_stress":
        return MaxPrincipalStress(deck.crack_strength(), cd.strength_fraction, **common)
    return MaxPrincipalStrain(cd.threshold, **common)
