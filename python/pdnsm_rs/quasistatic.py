"""Quasi-static reference solutions: equilibrium at every load level (issue 6, "Against full PD").

The explicit runs take one ADR iteration per master step, as the paper does. Whether their loads are
converged is a question only an equilibrium solution can answer. This module gives it with sparse
direct solves of the linearised bond-based PD (docs/physics.md §1.1). The pair force on i is
k (n·(u_j − u_i)) n, exact to O(strain) ≈ 1e-4, using the core's own bond coefficients
(`Model.pd_bonds`, which a Rust test checks against the bond pass).

- **Load stepping.** At each load level the system is solved, every intact bond with stretch ≥ s0
  is broken, and the system is solved again at the same load, until no bond exceeds s0. Then the
  load goes up by one increment.
- **Full PD** (`method = "fullpd"`): the unknowns are the free particles; the clamp layer is fixed,
  and the nodal loads are spread as the core spreads them (`Model.fullpd_load_particles`).
- **NSM and PD-FEM at equilibrium** (`nsm`, `pdfem`): both solve the same static problem (their
  difference is only where the replaced elements' mass sits, docs/physics.md §5.4). The unknowns are
  the free particles and the master DOFs. Embedded particles follow u = N D (Eq. 11); the master
  keeps the stiffness of its non-replaced elements, since the corrector cancels K_s of the replaced
  ones (Eq. 15).
- **Condensation** (`linear_beyond_x`). The particles beyond x = X are assumed to stay intact and
  are condensed out once (a Schur complement). Each re-solve then factors only the region that can
  crack. Whether they really stay intact is checked at every recorded load (`far_max_stretch`).

Needs scipy (an optional dependency: ``pip install scipy``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

__all__ = ["QuasiStatic", "StaticResult"]


def _scipy():
    try:
        import scipy.sparse as sp
        import scipy.sparse.linalg as sla
    except ImportError as e:  # pragma: no cover - exercised only without scipy
        raise ImportError("pdnsm_rs.quasistatic needs scipy: pip install scipy") from e
    return sp, sla


def _factor(K):
    """Sparse LU of a symmetric matrix (minimum degree on A + Aᵀ: ~3x faster than COLAMD here)."""
    _, sla = _scipy()
    return sla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})


@dataclass
class StaticResult:
    """Loads (N) of the events and the damage snapshots of a quasi-static run."""

    method: str
    first_failure_load: Optional[float] = None
    elastic_limit_load: Optional[float] = None
    ultimate_load: Optional[float] = None
    collapse_load: Optional[float] = None
    loads: list[float] = field(default_factory=list)
    displacement: list[float] = field(default_factory=list)
    broken_bonds: list[int] = field(default_factory=list)
    solves: int = 0
    snapshots: dict[float, np.ndarray] = field(default_factory=dict)  # load -> run damage (N,)
    x: Optional[np.ndarray] = None
    free: Optional[np.ndarray] = None
    far_max_stretch: float = 0.0
    unconverged_levels: list[float] = field(default_factory=list)  # levels that hit max_breaks_per_level

    def summary(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "first_failure_load": self.first_failure_load,
            "elastic_limit_load": self.elastic_limit_load,
            "ultimate_load": self.ultimate_load,
            "collapse_load": self.collapse_load,
            "final_load": self.loads[-1] if self.loads else None,
            "final_displacement": self.displacement[-1] if self.displacement else None,
            "broken_bonds": self.broken_bonds[-1] if self.broken_bonds else 0,
            "solves": self.solves,
            "far_max_stretch": self.far_max_stretch,
            "unconverged_levels": self.unconverged_levels,
        }


class QuasiStatic:
    """The static system of a built model (`pdnsm_rs.build_model`) with one PD body.

    ``s0`` is the critical stretch, ``crack_damage`` the damage that counts as cracked.
    ``breakable_boundary`` says whether bonds to fixed or embedded particles may break (the deck's
    ``boundary_bonds_breakable``).
    """

    def __init__(self, model, *, s0: float, crack_damage: float = 0.35, breakable_boundary: bool = True,
                 linear_beyond_x: Optional[float] = None) -> None:
        sp, _ = _scipy()
        self.method = model.method
        if self.method not in ("fullpd", "nsm", "pdfem"):
            raise ValueError(f"quasi-static reference: method {self.method!r} has no PD body")
        if model.n_substructures != 1:
            raise ValueError(f"quasi-static reference: needs exactly one PD body, the model has {model.n_substructures}")
        self.s0, self.crack_damage = float(s0), float(crack_damage)
        b = model.pd_bonds(0)
        self.x, self.role = b["x"], b["role"]
        self.bi, self.bj = b["i"], b["j"]
        self.k, self.length, self.n = b["stiffness"], b["length"], b["direction"]
        self.weight = b["weight"]
        status = b["status"]
        self.alive = status == 1
        self.precut = status == 2
        free = self.role == 0
        self.free = free
        self.breakable = np.ones(len(self.bi), dtype=bool) if breakable_boundary else (free[self.bi] & free[self.bj])
        # Damage bookkeeping (run damage: bonds broken here over the family incl. pre-cuts).
        self.total_w = np.bincount(self.bi, self.weight, len(self.x)) + np.bincount(self.bj, self.weight, len(self.x))
        # The external force per newton of applied load (the load is linear in the step).
        ext = model.external_force(1000) / model.load_at(1000)
        # Unknowns: the free particles' DOFs first (then, for NSM, the master's), and the map T
        # from them to every particle DOF (2N).
        n_p = len(self.x)
        fidx = np.flatnonzero(free)
        n_f = 2 * len(fidx)
        rows = [2 * fidx, 2 * fidx + 1]
        cols = [2 * np.arange(len(fidx)), 2 * np.arange(len(fidx)) + 1]
        vals = [np.ones(len(fidx)), np.ones(len(fidx))]
        if self.method == "fullpd":
            n_u = n_f
            T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(2 * n_p, n_u))
            f_pd = np.zeros(2 * n_p)
            for node, parts in model.fullpd_load_particles():
                for p in parts:
                    f_pd[2 * p:2 * p + 2] += ext[2 * node:2 * node + 2] / len(parts)
            self.F = T.T @ f_pd
            # The reported displacement, as the core reports it for full PD: the mean over the
            # loaded nodes of the mean displacement of the free particles within 1.5 dx of each,
            # along the load direction (decisions.md).
            nodes = np.asarray(model.fe_nodes())
            h = float(np.min(self.length))
            meas = np.zeros(2 * n_p)
            loaded = [nd for nd, _ in model.fullpd_load_particles()]
            for nd in loaded:
                e = ext[2 * nd:2 * nd + 2]
                near = np.flatnonzero(free & (np.linalg.norm(self.x - nodes[nd], axis=1) <= 1.5 * h * (1 + 1e-9)))
                for p in near:
                    meas[2 * p:2 * p + 2] += e / max(np.linalg.norm(e), 1e-300) / len(near) / len(loaded)
            self._measure = meas
            self.K_fe = sp.csr_matrix((n_u, n_u))
            self.master_cols = None
        else:
            fixed = np.asarray(model.fixed_dofs(), dtype=bool)
            ke, edofs = model.element_stiffness()
            keep = ~np.asarray(model.replaced(), dtype=bool)
            # Master DOFs that carry stiffness or host an embedded particle, minus the supports.
            emb = model.embedding(0)
            used = np.zeros(len(fixed), dtype=bool)
            used[edofs[keep].ravel()] = True
            used[2 * emb["node"]] = True
            used[2 * emb["node"] + 1] = True
            mdofs = np.flatnonzero(used & ~fixed)
            mcol = -np.ones(len(fixed), dtype=np.int64)
            mcol[mdofs] = n_f + np.arange(len(mdofs))
            n_u = n_f + len(mdofs)
            # Embedded particles follow u = N D (Eq. 11): the CSR weights as rows of T.
            part, off, node, w = emb["particle"], emb["offsets"], emb["node"], emb["weight"]
            owner = np.repeat(part, np.diff(off))
            for c in range(2):
                g = mcol[2 * node + c]
                ok = g >= 0
                rows.append(2 * owner[ok] + c)
                cols.append(g[ok])
                vals.append(w[ok])
            T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(2 * n_p, n_u))
            # K of the non-replaced elements on the master unknowns.
            r_, c_, v_ = [], [], []
            for e in np.flatnonzero(keep):
                g = mcol[edofs[e]]
                m = g >= 0
                gi, gj = np.meshgrid(g[m], g[m], indexing="ij")
                r_.append(gi.ravel())
                c_.append(gj.ravel())
                v_.append(ke[e][np.ix_(m, m)].ravel())
            self.K_fe = sp.csr_matrix((np.concatenate(v_), (np.concatenate(r_), np.concatenate(c_))), shape=(n_u, n_u))
            self.F = np.zeros(n_u)
            ok = mcol >= 0
            self.F[mcol[ok]] = ext[ok]
            self.master_cols = mcol
            # The mean over the loaded nodes of the displacement along the load direction.
            e2 = ext.reshape(-1, 2)
            norms = np.linalg.norm(e2, axis=1)
            on = norms > 0
            meas = np.zeros_like(e2)
            meas[on] = e2[on] / norms[on, None] / max(int(on.sum()), 1)
            self._measure = meas.ravel()
        self.T = T
        self.n_u = n_u
        # Condensation of a region assumed to stay linear.
        self.far = None
        if linear_beyond_x is not None:
            far_p = self.x[:, 0] > linear_beyond_x
            far_dof = np.zeros(2 * n_p, dtype=bool)
            far_dof[2 * np.flatnonzero(far_p)] = True
            far_dof[2 * np.flatnonzero(far_p) + 1] = True
            # An unknown is far if every particle DOF it moves is far (master DOFs stay near).
            Tc = T.tocsc()
            touches_near = np.asarray(abs(Tc).T @ (~far_dof).astype(float)).ravel() > 0
            touches_far = np.asarray(abs(Tc).T @ far_dof.astype(float)).ravel() > 0
            is_far = touches_far & ~touches_near
            if self.master_cols is not None:
                is_far[self.master_cols[self.master_cols >= 0]] = False
            self.far = is_far
            self.far_bonds = far_p[self.bi] | far_p[self.bj]  # bonds with an end in the linear region
            self.breakable = self.breakable & ~self.far_bonds
        self._far_factor = None
        self._K0 = None
        self.solves = 0

    # ------------------------------------------------------------------ assembly and solves

    def _k_bonds(self, sel: np.ndarray):
        """Tᵀ K T of the bonds `sel` (boolean mask) on the unknowns."""
        sp, _ = _scipy()
        i, j, k, n = self.bi[sel], self.bj[sel], self.k[sel], self.n[sel]
        rows, cols, vals = [], [], []
        for a in range(2):
            for c in range(2):
                kv = k * n[:, a] * n[:, c]
                for p, q, sg in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
                    rows.append(2 * p + a)
                    cols.append(2 * q + c)
                    vals.append(sg * kv)
        n2 = 2 * len(self.x)
        K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n2, n2))
        return (self.T.T @ K @ self.T).tocsr()

    def _prepare(self) -> None:
        """K of the intact model, and with `linear_beyond_x` the condensed far block."""
        sp, _ = _scipy()
        K0 = self._k_bonds(self.alive) + self.K_fe
        self._eps = 1e-10 * float(np.median(np.abs(K0.diagonal())))
        if self.far is None:
            self._K0 = K0
            return
        a, f = ~self.far, self.far
        Kff = K0[f][:, f].tocsc()
        lu = _factor(Kff)
        Kfa = K0[f][:, a].tocsc()
        cols = np.flatnonzero(np.diff(Kfa.indptr))  # near unknowns coupled to the far block
        Kfc = Kfa[:, cols].toarray()
        X = lu.solve(Kfc)
        S = -(Kfc.T @ X)  # − K_af K_ff⁻¹ K_fa on those unknowns (dense, symmetric)
        ci, cj = np.meshgrid(cols, cols, indexing="ij")
        n_a = int(np.sum(a))
        self._K0 = (K0[a][:, a] + sp.csr_matrix((S.ravel(), (ci.ravel(), cj.ravel())), shape=(n_a, n_a))).tocsr()
        g = lu.solve(self.F[f])  # K_ff⁻¹ F_f per unit load
        self._Fa = self.F[a] - Kfa.T @ g
        self._far_factor = (lu, Kfa, g)

    def _solve(self, alive: np.ndarray, load: float) -> np.ndarray:
        if self._K0 is None:
            self._prepare()
        broken = self.alive & ~alive
        self.solves += 1
        K = self._K0
        if broken.any():
            dK = self._k_bonds(broken)
            if self.far is not None:
                a = ~self.far
                dK = dK[a][:, a]
            K = K - dK
        # A weak spring to ground (1e-10 of the median stiffness) on the unknowns of particles that
        # lost bonds (in the run or to a pre-crack): one that lost them all, or hangs on collinear
        # ones, is a mechanism.
        weak = broken | self.precut
        if weak.any():
            sp, _ = _scipy()
            touched = np.zeros(2 * len(self.x))
            ends = np.concatenate([self.bi[weak], self.bj[weak]])
            touched[2 * ends] = 1.0
            touched[2 * ends + 1] = 1.0
            on = np.asarray(abs(self.T).T @ touched).ravel() > 0
            if self.far is not None:
                on = on[~self.far]
            K = K + sp.diags(np.where(on, self._eps, 0.0))
        if self.far is None:
            return _factor(K).solve(load * self.F)
        ua = _factor(K).solve(load * self._Fa)
        u = np.zeros(self.n_u)
        u[~self.far] = ua
        return u

    def _far_displacements(self, u: np.ndarray, load: float) -> np.ndarray:
        lu, Kfa, g = self._far_factor
        full = u.copy()
        full[self.far] = load * g - lu.solve(Kfa @ u[~self.far])
        return full

    def _stretch(self, up: np.ndarray) -> np.ndarray:
        u = up.reshape(-1, 2)
        e = np.einsum("ij,ij->i", self.n, u[self.bj] - u[self.bi])
        return e / self.length

    def _run_damage(self, alive0: np.ndarray, alive: np.ndarray) -> np.ndarray:
        newly = alive0 & ~alive
        w = np.bincount(self.bi[newly], self.weight[newly], len(self.x)) + np.bincount(
            self.bj[newly], self.weight[newly], len(self.x))
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.where(self.total_w > 0, w / self.total_w, 0.0)
        return d

    def _through(self, cracked: np.ndarray) -> bool:
        """A connected zone of cracked free particles (8-neighbours on the lattice) that touches
        both the top and the bottom free face of the body (case I's section)."""
        xs = self.x[cracked]
        if len(xs) == 0:
            return False
        h = float(np.min(self.length))
        keys = np.rint((xs - self.x.min(axis=0)) / h).astype(np.int64)
        index = {(int(a), int(b)): m for m, (a, b) in enumerate(keys)}
        ytop = np.rint((self.x[self.free][:, 1].max() - self.x.min(axis=0)[1]) / h)
        ybot = np.rint((self.x[self.free][:, 1].min() - self.x.min(axis=0)[1]) / h)
        seen = np.zeros(len(keys), dtype=bool)
        for s in np.flatnonzero(keys[:, 1] == ytop):
            if seen[s]:
                continue
            stack, seen[s] = [s], True
            while stack:
                m = stack.pop()
                if keys[m, 1] == ybot:
                    return True
                a, b = keys[m]
                for da in (-1, 0, 1):
                    for db in (-1, 0, 1):
                        q = index.get((int(a + da), int(b + db)))
                        if q is not None and not seen[q]:
                            seen[q] = True
                            stack.append(q)
        return False

    # ------------------------------------------------------------------ the run

    def run(self, increment: float, max_load: float, snapshot_loads: Sequence[float] = (),
            max_breaks_per_level: int = 10_000, band: float = 0.05, log=None) -> StaticResult:
        """Quasi-static loading from the first bond failure (found exactly, the response being
        linear until then) in steps of ``increment`` N up to ``max_load``, or to the through-crack.

        Per re-solve only the most critical bonds break: those with s/s0 ≥ max(1, (1 − ``band``)
        × the largest s/s0), so that the stress redistribution of each break is seen before the
        next (``band = inf`` breaks every bond above s0 at once).
        A level that breaks more than a quarter of all bonds is a collapse: the run stops there."""
        res = StaticResult(method=self.method, x=self.x, free=self.free)
        self.solves = 0
        alive0 = self.alive.copy()
        alive = self.alive.copy()
        u1 = self._solve(alive, 1.0)
        if self.far is not None:
            u1 = self._far_displacements(u1, 1.0)
        up1 = self.T @ u1
        s1 = self._stretch(up1)
        cand = alive & self.breakable
        smax = float(np.max(s1[cand])) if cand.any() else 0.0
        if smax <= 0:
            raise ValueError("quasi-static reference: no bond is stretched by the load")
        first = self.s0 / smax
        res.first_failure_load = first
        # Levels: the first failure, then multiples of `increment` above it.
        levels = [first] + [increment * m for m in range(int(np.floor(first / increment)) + 1,
                                                         int(np.floor(max_load / increment)) + 1)]
        snaps = sorted(float(v) for v in snapshot_loads)
        collapsed = False
        through = False
        for load in levels:
            for it in range(max_breaks_per_level):
                u = self._solve(alive, load)
                up = self.T @ u
                s = self._stretch(up)
                # Tie-break at the first level: the most stretched bond is at s0 exactly.
                cand = alive & self.breakable
                r = np.where(cand, s / self.s0, 0.0)
                rmax = float(r.max(initial=0.0))
                if rmax < 1.0 - 1e-9:
                    break
                hit = cand & (r >= max(1.0 - 1e-9, (1.0 - band) * rmax))
                alive &= ~hit
                if np.sum(alive0 & ~alive) > 0.25 * len(alive):
                    collapsed = True
                # A crack that runs on at a fixed load: stop once it is through the section.
                elif it % 5 == 4 and self._through(self.free & (self._run_damage(alive0, alive) >= self.crack_damage)):
                    through = True
                if collapsed or through:
                    u = self._solve(alive, load)  # the state that goes with the damage recorded
                    up = self.T @ u
                    break
            else:
                res.unconverged_levels.append(float(load))
            d = self._run_damage(alive0, alive)
            if self.far is not None:  # the far part of the solution, and its check
                u = self._far_displacements(u, load)
                up = self.T @ u
                sf = self._stretch(up)
                res.far_max_stretch = max(res.far_max_stretch, float(np.max(sf[self.far_bonds & alive], initial=0.0)))
            res.loads.append(float(load))
            res.broken_bonds.append(int(np.sum(alive0 & ~alive)))
            if log is not None:
                log(f"{self.method}: {load:.1f} N, {res.broken_bonds[-1]} broken, {self.solves} solves")
            v = up if self.method == "fullpd" else self._master_u(u)
            res.displacement.append(float(self._measure @ v))
            cracked = self.free & (d >= self.crack_damage)
            if res.elastic_limit_load is None and cracked.any():
                res.elastic_limit_load = float(load)
            while snaps and load >= snaps[0] - 1e-9:
                res.snapshots[snaps.pop(0)] = d.copy()
            if collapsed:
                res.collapse_load = float(load)
                res.snapshots[float(load)] = d.copy()
                break
            if res.elastic_limit_load is not None and (through or self._through(cracked)):
                res.ultimate_load = float(load)
                res.snapshots[float(load)] = d.copy()
                break
        res.solves = self.solves
        return res

    def elastic_displacement(self, load: float) -> float:
        """Displacement (m) along the load of the loaded point(s) at ``load`` with every bond intact."""
        u = self._solve(self.alive.copy(), load)
        if self.far is not None:
            u = self._far_displacements(u, load)
        v = (self.T @ u) if self.method == "fullpd" else self._master_u(u)
        return float(self._measure @ v)

    def _master_u(self, u: np.ndarray) -> np.ndarray:
        full = np.zeros(len(self.master_cols))
        ok = self.master_cols >= 0
        full[ok] = u[self.master_cols[ok]]
        return full
