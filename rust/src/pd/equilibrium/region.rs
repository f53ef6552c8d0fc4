//! A PD region kept at static equilibrium while its bonds break (docs/physics.md §5.7): the
//! superelement of [`EquilibriumSolver::condense`] with an exact failure watch and rank-1
//! updates.
//!
//! Between bond breaks the linearised region is linear in its boundary columns D (the master
//! DOFs it touches): u_f = G D, and the bond forces on its embedded particles, summed by Nᵀ, are
//! −S D. So are the bond stretches, s_b = a_b·D, with a_b the b-th row of the *stretch matrix* A
//! (one row per breakable intact bond). [`CondensedRegion::equilibrate`] is the whole job of
//! one master step:
//!
//! 1. **Watch** (`CondensedRegion::can_skip`). By Cauchy–Schwarz,
//!    |s_b(D) − s_b(D_ref)| ≤ ‖a_b‖ ‖D − D_ref‖, so while ‖D − D_ref‖ stays below
//!    ρ = min_b (s0 − s_b(D_ref))/‖a_b‖ (less a rounding margin) no bond can have reached s0
//!    and nothing needs evaluating. The result is the same as evaluating every bond every step
//!    (a test compares the two).
//! 2. **Break and re-solve** at the same D until no bond exceeds s0: per round only the most
//!    critical bonds break, those with s/s0 ≥ max(1, (1 − `break_fraction`) · max s/s0)
//!    (breaking all over-threshold bonds at once shatters the region, §5.7).
//! 3. **Rank-1 update per broken bond** (`CondensedRegion::apply_break`): the bond's spring
//!    k c cᵀ leaves K (c: −n on i, +n on j). With w = K_ff⁻¹ c_f (one triangular solve plus the
//!    updates since the last factorisation, Sherman–Morrison–Woodbury),
//!    β = k / (1 − k c_fᵀ w) and ℓ = the bond's elongation per unit D (= |ξ| a_b):
//!    G ← G + β w ℓ, S ← S − β ℓᵀ ℓ, A ← A + β (C w) ℓ (C w: the stretch of every bond under
//!    w). A bond whose loss makes K_ff singular (1 − k c_fᵀ w ≈ 0: it held a particle or a
//!    fragment) and every [`REFACTOR_AFTER`](super::REFACTOR_AFTER) updates, the region is factorised afresh from the
//!    body's bonds (weak springs and detached particles as in [`EquilibriumSolver`]).
//!
//! **Load columns.** External forces on particles enter as more columns after the embedding's
//! (full PD's deck loads, where there is no embedding; a force shared by the particles of an
//! NSM or PD-FEM region, docs/physics.md §5.11): column l is the force F_l on every particle at
//! unit magnitude λ_l, so that u_f = G_e D + G_l λ with G_l = K_ff⁻¹ F. S is then the Schur
//! complement of the system bordered by −F: S_ll = −Fᵀ G_l, S_el = −G_eᵀ F, and the region's
//! force on its nodes, −S_ee D − S_el λ, carries the load to the master as the nodal force
//! G_eᵀ F λ (virtual work). A bond's change touches a load column only through c_fᵀ G, so
//! every update above (rank-1, secant terms) holds for it unchanged.
//!
//! **Restart.** A fresh factor differs in its last bits from one updated rank by rank, so the
//! region's state for a checkpoint is the ordered list of the bonds broken since its last
//! factorisation ([`CondensedRegion::update_log`]); [`CondensedRegion::new`] with that log
//! factorises the body as it was then and replays them, bit for bit. A softening region logs
//! its secant terms instead ([`RegionLog`]: the bonds, their stiffness in the factor and the
//! batches of their W columns), which the restored body's fresh factor replays the same way.

use std::time::Instant;

use faer::Mat;

use super::factor::EquilibriumSolver;
use super::partition::DofClass;
use super::residuals::Residuals;
use crate::pd::body::PdBody;
use crate::pd::linear::Spring;
use crate::pd::params::Role;
use crate::{Error, Result};

/// Counters and timings of a region's equilibrium solves.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CondensedStats {
    /// Bonds broken.
    pub breaks: usize,
    /// Break-and-re-solve rounds (each breaks ≥ 1 bond).
    pub rounds: usize,
    /// Fresh factorisations (construction included).
    pub factorisations: usize,
    /// Rank-1 updates done (brittle breaks), or secant terms added (softening bonds: a bond
    /// whose secant stiffness first differs from the factor's).
    pub updates: usize,
    /// Steps at which every watched stretch was evaluated.
    pub evaluations: usize,
    /// Steps the watch let pass without evaluating.
    pub skipped: usize,
    /// Wall time of the rank-1 updates (s).
    pub update_seconds: f64,
    /// Wall time of the factorisations and condensations (s).
    pub factor_seconds: f64,
}

/// A bond under watch: its spring and whether it is still intact.
#[derive(Debug, Clone, Copy)]
pub(super) struct Watched {
    pub(super) spring: Spring,
    pub(super) alive: bool,
}

/// One Sherman–Morrison term of K_ff⁻¹: β w wᵀ.
#[derive(Debug, Clone)]
pub(super) struct Update {
    pub(super) w: Vec<f64>,
    pub(super) beta: f64,
}

/// The secant changes since the last factorisation (softening bonds, docs/decisions.md
/// "Softening bonds"): the region's stiffness is K0 + C Δ Cᵀ, K0 the factor's, C the bonds'
/// elongation vectors (−n on i, +n on j), Δ their stiffness changes k_now − k_factor. With
/// W = K0_ff⁻¹ C_f, H = C_fᵀ W, L0 = C_fᵀ G0 + C_eᵀ N (the elongations per unit D at G0) and
/// X = (I + Δ H)⁻¹ Δ L0 (block Woodbury), G = G0 − W X and S = S0 + L0ᵀ X exactly.
///
/// A secant only falls (Δ ≤ 0), so with Δ = −D² the capacitance has the symmetric form
/// M = I − D H D, positive definite while K is (docs/physics.md §1.7): M = L Lᵀ (a dense
/// Cholesky, half the work of an LU), Z = L⁻¹ D L0, so that S = S0 − Zᵀ Z and
/// X = −D L⁻ᵀ Z, which is only ever applied to a vector ([`SecantTerms::x_times`]).
#[derive(Debug, Clone)]
pub(super) struct SecantTerms {
    /// Per spring of the factor: its term, if it has one.
    pub(super) col: Vec<Option<usize>>,
    /// Per term: the spring's index in the factor, Δ, the elongation vector's free entries, W's
    /// column, L0's row.
    pub(super) idx: Vec<usize>,
    pub(super) delta: Vec<f64>,
    pub(super) cf: Vec<Vec<(usize, f64)>>,
    pub(super) w: Vec<Vec<f64>>,
    pub(super) l0: Vec<Vec<f64>>,
    /// H = C_fᵀ W, row per term.
    pub(super) h: Vec<Vec<f64>>,
    /// The terms of the current G and S (the first `scale.len()`): D = √(−Δ), L and Z.
    pub(super) scale: Vec<f64>,
    pub(super) chol: Mat<f64>,
    pub(super) z: Mat<f64>,
    /// The sizes of the batches of terms whose W columns were solved together, in order (the
    /// restart log replays them so, [`RegionLog::secant_batches`]).
    pub(super) batches: Vec<usize>,
    /// G0 and S0 are `g` and `s` at the factorisation; S0 kept here (`s` holds S).
    pub(super) s0: Vec<f64>,
}

impl SecantTerms {
    /// No terms yet on a factor whose S is `s0`, with one slot per spring of the factor.
    pub(super) fn new(n_springs: usize, s0: Vec<f64>) -> SecantTerms {
        SecantTerms {
            col: vec![None; n_springs],
            idx: Vec::new(),
            delta: Vec::new(),
            cf: Vec::new(),
            w: Vec::new(),
            l0: Vec::new(),
            h: Vec::new(),
            scale: Vec::new(),
            chol: Mat::zeros(0, 0),
            z: Mat::zeros(0, 0),
            batches: Vec::new(),
            s0,
        }
    }

    /// X d for boundary displacements `d` (one entry per term of the current G and S):
    /// −D L⁻ᵀ (Z d).
    pub(super) fn x_times(&self, d: &[f64]) -> Vec<f64> {
        let m = self.scale.len();
        if m == 0 {
            return Vec::new();
        }
        let mut y = Mat::<f64>::zeros(m, 1);
        for a in 0..m {
            y[(a, 0)] = (0..self.z.ncols()).map(|c| self.z[(a, c)] * d[c]).sum();
        }
        faer::linalg::triangular_solve::solve_upper_triangular_in_place(
            self.chol.transpose(),
            y.as_mut(),
            faer::Par::Seq,
        );
        (0..m).map(|a| -self.scale[a] * y[(a, 0)]).collect()
    }
}

/// A PD region at equilibrium with boundary columns D (module docs).
#[derive(Debug, Clone)]
pub struct CondensedRegion {
    pub(super) solver: EquilibriumSolver,
    /// All columns: the embedding's, then the load columns.
    pub(super) n_cols: usize,
    /// The embedding's columns (2 per node slot: x, y); 0 for full PD.
    pub(super) n_emb: usize,
    /// The embedding: (particle, node slot, weight), the same weight for both components.
    pub(super) basis: Vec<(usize, usize, f64)>,
    /// Load columns after the embedding's (module docs, "Load columns"): per column the external
    /// force (N) on every particle for a unit magnitude. Full PD's deck loads (no embedding), or
    /// a force shared by the particles of an NSM/PD-FEM region (docs/physics.md §5.11).
    pub(super) loads: Vec<Vec<[f64; 2]>>,
    /// Held components moved by the columns (docs/physics.md §5.11): (particle, component,
    /// column, value per unit of the column): a master node's DOF, or full PD's
    /// displacement-controlled load.
    pub(super) held_cols: Vec<(usize, usize, usize, f64)>,
    /// G, row-major: n_free_dofs × n_cols.
    pub(super) g: Vec<f64>,
    /// S, row-major: n_cols × n_cols.
    pub(super) s: Vec<f64>,
    /// Bonds under watch (breakable, intact at the last factorisation).
    pub(super) watched: Vec<Watched>,
    /// A bound on ‖a_b‖₂ of each watched bond's stretch row (exact at the last factorisation,
    /// raised by every rank-1 update since).
    pub(super) a_norm: Vec<f64>,
    /// The embedding rows of each particle: (slot, weight).
    pub(super) emb_rows: Vec<Vec<(usize, f64)>>,
    /// D of the step being solved (a refactor reads it to place the particles that detach).
    pub(super) d_now: Vec<f64>,
    /// Woodbury terms since the last factorisation.
    pub(super) updates: Vec<Update>,
    /// The springs broken since the last factorisation, in order (the restart log).
    pub(super) log: Vec<Spring>,
    /// The watch: D at the last evaluation and the radius around it in which no bond can fail
    /// (negative: evaluate at the next step).
    pub(super) d_ref: Vec<f64>,
    pub(super) radius: f64,
    /// Use the watch (false: evaluate every bond every step; the test reference).
    pub(super) watch: bool,
    pub(super) s0: f64,
    pub(super) breakable_all: bool,
    pub(super) stats: CondensedStats,
    /// Softening bonds: the secant changes since the last factorisation (None: G and S are the
    /// factor's).
    pub(super) terms: Option<SecantTerms>,
    /// Softening bonds: update G and S by secant terms (`SecantTerms`) between factorisations (false: a fresh
    /// factorisation every round, the reference of the test).
    pub(super) secant_updates: bool,
    /// Softening bonds in an embedded region: no watch, so no bounds on the stretch rows.
    pub(super) soft_watchless: bool,
}

pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The restart log of a region ([`CondensedRegion::update_log`], module docs "Restart"): what
/// a fresh factorisation of the restored body replays to reach the region's bits. At most one
/// part is non-empty: a brittle region logs its breaks, a softening one its secant terms (a break
/// of a softening bond refactorises).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RegionLog {
    /// The bonds broken since the last factorisation, in order (their rank-1 updates).
    pub broken: Vec<[usize; 2]>,
    /// Softening bonds: the bonds with a secant term since the last factorisation, in term
    /// order (docs/decisions.md "Softening bonds").
    pub secant: Vec<[usize; 2]>,
    /// The stiffness each of them had in the factor (N/m, bit for bit).
    pub secant_k: Vec<f64>,
    /// The sizes of the batches in which their W columns were solved, in order.
    pub secant_batches: Vec<usize>,
}

impl RegionLog {
    /// A log of breaks only (brittle bonds).
    pub fn of_breaks(broken: &[[usize; 2]]) -> RegionLog {
        RegionLog {
            broken: broken.to_vec(),
            ..RegionLog::default()
        }
    }

    /// Nothing to replay.
    pub fn is_empty(&self) -> bool {
        self.broken.is_empty() && self.secant.is_empty()
    }
}

/// The boundary columns of a region (module docs): the embedding's, 2 per master node (x, y),
/// then the load columns.
#[derive(Debug, Clone, Default)]
pub struct Columns {
    /// Master nodes of the embedding (columns 0..2 `n_nodes`); 0 without one (full PD).
    pub n_nodes: usize,
    /// The embedding: every embedded particle p follows u_p = Σ w D_slot over its entries
    /// (p, slot, w), the same weight for both components (paper Eq. 11).
    pub basis: Vec<(usize, usize, f64)>,
    /// Held components moved by the columns (docs/physics.md §5.11): (particle, component,
    /// column, value per unit of the column): a master node's support or prescribed
    /// displacement acting on the particles near it, or full PD's displacement-controlled load.
    /// Held components without an entry stay at rest.
    pub held: Vec<(usize, usize, usize, f64)>,
    /// Load columns after the embedding's (module docs, "Load columns"): column 2 `n_nodes` + k
    /// is the force `loads[k]` (N on every particle per unit magnitude λ_k): full PD's deck
    /// loads, or a force shared equally by the particles of an NSM or PD-FEM region.
    pub loads: Vec<Vec<[f64; 2]>>,
}

impl CondensedRegion {
    /// Factorise and condense `body` on its `columns`, so that u_f = G [D; λ] and the region's
    /// force on its nodes is −S_ee D − S_el λ; fixed particles stay at rest. Refused for
    /// `bond_factor = "paper"` (no symmetric linearisation). Full PD reads G, never S.
    ///
    /// `log` is the restart log of [`CondensedRegion::update_log`] (empty: a fresh region): the
    /// region of a restored body is factorised as it was before the bonds of `log` broke (their
    /// springs recomputed by the body as a restart revives them), then those bonds are broken
    /// again by the same rank-1 updates in the same order, so that G, S and A are bit for bit
    /// those of the run that wrote the log.
    pub fn new(body: &mut PdBody, columns: Columns, log: &RegionLog) -> Result<Self> {
        let Columns {
            n_nodes,
            basis,
            held: held_cols,
            loads,
        } = columns;
        if loads.iter().any(|f| f.len() != body.n_particles()) {
            return Err(Error::InvalidInput(
                "equilibrium region: a load column does not have one force per particle".into(),
            ));
        }
        if !log.broken.is_empty() && !log.secant.is_empty() {
            return Err(Error::InvalidInput(
                "equilibrium restart log: both breaks and secant terms since the last \
                 factorisation (a softening region refactorises at a break)"
                    .into(),
            ));
        }
        let revived = Self::revived(body, &log.broken)?;
        let factor_k = Self::factor_stiffnesses(log)?;
        let solver = EquilibriumSolver::with_revived(body, &revived, &factor_k)?;
        let p = body.params();
        let nc = 2 * n_nodes + loads.len();
        let mut me = CondensedRegion {
            solver,
            n_cols: nc,
            n_emb: 2 * n_nodes,
            basis,
            loads,
            held_cols,
            g: Vec::new(),
            s: Vec::new(),
            watched: Vec::new(),
            a_norm: Vec::new(),
            emb_rows: Vec::new(),
            d_now: vec![0.0; nc],
            updates: Vec::new(),
            log: Vec::new(),
            d_ref: vec![0.0; nc],
            radius: -1.0,
            watch: true,
            s0: body.critical_stretch(),
            breakable_all: p.boundary_bonds_breakable,
            stats: CondensedStats::default(),
            terms: None,
            secant_updates: true,
            // Full PD keeps the bounds (its level test reads every bond anyway).
            soft_watchless: p.softening() && n_nodes > 0,
        };
        me.condense(body.roles())?;
        me.replay(body, &revived)?;
        me.replay_secant(body, log)?;
        Ok(me)
    }

    /// G, S and A from the current factor (after a fresh factorisation): the embedding's
    /// columns by [`EquilibriumSolver::condense`], the load columns after them (module docs,
    /// "Load columns").
    pub(super) fn condense(&mut self, roles: &[Role]) -> Result<()> {
        let t0 = Instant::now();
        let (ne, nc) = (self.n_emb, self.n_cols);
        let nf = 2 * self.solver.free_particles().len();
        self.g = vec![0.0; nf * nc];
        self.s = vec![0.0; nc * nc];
        if ne > 0 {
            self.condense_embedding()?;
        }
        if nc > ne {
            self.condense_loads()?;
        }
        self.watch_rows(roles, t0)
    }

    /// The embedding's columns of G and S (Eq. 11 on the embedded particles, the held
    /// components of the columns < `n_emb`).
    pub(super) fn condense_embedding(&mut self) -> Result<()> {
        let (ne, nc) = (self.n_emb, self.n_cols);
        let rank: Vec<Option<usize>> = {
            let mut r = vec![None; self.solver.classes().len()];
            for (k, &p) in self.solver.embedded_particles().iter().enumerate() {
                r[p] = Some(k);
            }
            r
        };
        let mut entries = Vec::with_capacity(2 * self.basis.len());
        for &(p, slot, w) in &self.basis {
            let Some(e) = rank.get(p).copied().flatten() else {
                return Err(Error::InvalidInput(format!(
                    "equilibrium region: basis particle {p} is not embedded"
                )));
            };
            if 2 * slot + 1 >= ne {
                return Err(Error::InvalidInput(format!(
                    "equilibrium region: basis slot {slot} outside {} nodes",
                    ne / 2
                )));
            }
            entries.push((2 * e, 2 * slot, w));
            entries.push((2 * e + 1, 2 * slot + 1, w));
        }
        let held: Vec<_> = self
            .held_cols
            .iter()
            .copied()
            .filter(|h| h.2 < ne)
            .collect();
        let se = self.solver.condense(ne, &entries, &held)?;
        for c in 0..ne {
            for (r, &v) in se.g.col_as_slice(c).iter().enumerate() {
                self.g[r * nc + c] = v;
            }
        }
        for a in 0..ne {
            for b in 0..ne {
                self.s[a * nc + b] = se.s[(a, b)];
            }
        }
        Ok(())
    }

    /// The load columns of G and S (module docs, "Load columns"): G_l = K_ff⁻¹ F (a held
    /// component's row carries its value per column instead, §5.11: a force on it goes to its
    /// support), S_ll = −Fᵀ G_l and S_el = S_leᵀ = −G_eᵀ F.
    pub(super) fn condense_loads(&mut self) -> Result<()> {
        let (ne, nc) = (self.n_emb, self.n_cols);
        let m = nc - ne;
        let free = self.solver.free_particles();
        let nf = 2 * free.len();
        let held: Vec<_> = self
            .held_cols
            .iter()
            .filter(|h| h.2 >= ne)
            .map(|&(p, c, k, v)| (p, c, k - ne, v))
            .collect();
        let mut f = Mat::<f64>::zeros(nf, m);
        for (c, load) in self.loads.iter().enumerate() {
            for (r, &p) in free.iter().enumerate() {
                for k in 0..2 {
                    if !self.solver.is_held(p, k) {
                        f[(2 * r + k, c)] = load[p][k];
                    }
                }
            }
        }
        let mut g = self.solver.held_columns(m, &held)?;
        for c in 0..m {
            for r in 0..nf {
                g[(r, c)] += f[(r, c)];
            }
        }
        self.solver.solve_columns(&mut g);
        for c in 0..m {
            for r in 0..nf {
                self.g[r * nc + ne + c] = g[(r, c)];
            }
            for b in 0..m {
                self.s[(ne + b) * nc + ne + c] =
                    -(0..nf).map(|r| f[(r, b)] * g[(r, c)]).sum::<f64>();
            }
            for e in 0..ne {
                let v = -(0..nf).map(|r| self.g[r * nc + e] * f[(r, c)]).sum::<f64>();
                self.s[e * nc + ne + c] = v;
                self.s[(ne + c) * nc + e] = v;
            }
        }
        Ok(())
    }

    /// Add f × the row of component `c` of particle `p` in the response per column to `out`
    /// (one entry per column): its row of G if `p` is free, its rows of N (Eq. 11) if it is
    /// embedded, none if it is fixed or detached.
    pub(super) fn add_u_row(&self, p: usize, c: usize, f: f64, out: &mut [f64]) {
        let nc = self.n_cols;
        match self.solver.classes()[p] {
            DofClass::Free(r) => {
                let gr = &self.g[(2 * r + c) * nc..(2 * r + c + 1) * nc];
                for (x, &y) in out.iter_mut().zip(gr) {
                    *x += f * y;
                }
            }
            DofClass::Embedded(_) => {
                for &(slot, w) in &self.emb_rows[p] {
                    out[2 * slot + c] += f * w;
                }
            }
            _ => {}
        }
    }

    /// The displacement N d of particle `p` (Eq. 11; 0 unless `p` is embedded).
    pub(super) fn embedded_u(&self, p: usize, d: &[f64]) -> [f64; 2] {
        let mut v = [0.0; 2];
        for &(slot, w) in &self.emb_rows[p] {
            v[0] += w * d[2 * slot];
            v[1] += w * d[2 * slot + 1];
        }
        v
    }

    /// u_f = G d (2 per free rank); with secant terms (`SecantTerms`) G = G0 − W X.
    pub(super) fn free_solution(&self, d: &[f64]) -> Vec<f64> {
        let nc = self.n_cols;
        let mut u: Vec<f64> = self.g.chunks(nc.max(1)).map(|r| dot(r, d)).collect();
        if let Some(t) = &self.terms {
            for (w, &y) in t.w.iter().zip(&t.x_times(d)) {
                if y != 0.0 {
                    for (v, &wr) in u.iter_mut().zip(w) {
                        *v -= wr * y;
                    }
                }
            }
        }
        u
    }

    /// The region's force on its boundary columns at `d`: Σ Nᵀ f_e = −S d (the sign of the bond
    /// forces on the embedded particles, paper Eq. 13), added to `out`.
    pub fn add_boundary_forces(&self, d: &[f64], out: &mut [f64]) {
        let nc = self.n_cols;
        for (x, o) in out.iter_mut().enumerate().take(nc) {
            *o -= dot(&self.s[x * nc..(x + 1) * nc], d);
        }
    }

    /// y += S x on the boundary columns (the region's stiffness, for the coupled stable step).
    pub fn add_stiffness(&self, x: &[f64], y: &mut [f64]) {
        let nc = self.n_cols;
        for (r, o) in y.iter_mut().enumerate().take(nc) {
            *o += dot(&self.s[r * nc..(r + 1) * nc], x);
        }
    }

    /// Write the equilibrium displacements of the free particles, u_f = G d, into `body`
    /// (the embedded ones are the caller's, Eq. 11).
    pub fn write(&self, body: &mut PdBody, d: &[f64]) {
        let u = self.free_solution(d);
        self.solver.write_free(body, &u);
    }

    /// X d of the secant terms at the columns `d` (`SecantTerms`; empty without terms): what
    /// [`CondensedRegion::free_displacement`] reads, computed once for all the particles read at
    /// one `d` (an m × m triangular solve).
    pub fn secant_response(&self, d: &[f64]) -> Vec<f64> {
        self.terms.as_ref().map_or_else(Vec::new, |t| t.x_times(d))
    }

    /// The displacement of particle `p` at the columns `d` (one entry per column), bit for bit
    /// what [`CondensedRegion::write`] writes: its rows of G0 times `d`, less the secant terms'
    /// W X d with `xd` = [`CondensedRegion::secant_response`] at `d`; None unless `p` is a free
    /// particle of the system (embedded, fixed, detached).
    pub fn free_displacement(&self, p: usize, d: &[f64], xd: &[f64]) -> Option<[f64; 2]> {
        let nc = self.n_cols;
        let Some(DofClass::Free(r)) = self.solver.classes().get(p) else {
            return None;
        };
        let mut u = [
            dot(&self.g[2 * r * nc..(2 * r + 1) * nc], d),
            dot(&self.g[(2 * r + 1) * nc..(2 * r + 2) * nc], d),
        ];
        if let Some(t) = &self.terms {
            for (w, &y) in t.w.iter().zip(xd) {
                if y != 0.0 {
                    u[0] -= w[2 * r] * y;
                    u[1] -= w[2 * r + 1] * y;
                }
            }
        }
        Some(u)
    }

    /// Residuals of the free particles' equations at the body's displacements
    /// ([`EquilibriumSolver::residuals`]).
    pub fn residuals(&self, body: &PdBody) -> Result<Residuals> {
        self.solver.residuals(body)
    }

    /// The restart log that [`CondensedRegion::new`] replays: the bonds broken since the last
    /// factorisation, in order, as particle pairs, or the secant terms since then.
    pub fn update_log(&self) -> RegionLog {
        let mut log =
            RegionLog::of_breaks(&self.log.iter().map(|s| [s.i, s.j]).collect::<Vec<_>>());
        if let Some(t) = &self.terms {
            let springs = self.solver.springs();
            // Only the terms of the current G and S (a failed update leaves more, about to be
            // refactorised away).
            let m = t.scale.len();
            log.secant = t.idx[..m]
                .iter()
                .map(|&i| [springs[i].i, springs[i].j])
                .collect();
            log.secant_k = t.idx[..m].iter().map(|&i| springs[i].k).collect();
            log.secant_batches = t.batches.clone();
        }
        log
    }

    /// Counters and timings so far.
    pub fn stats(&self) -> CondensedStats {
        self.stats
    }

    /// Boundary columns.
    pub fn n_cols(&self) -> usize {
        self.n_cols
    }

    /// Entry (a, b) of S.
    pub fn s(&self, a: usize, b: usize) -> f64 {
        self.s[a * self.n_cols + b]
    }

    /// Bytes held by the factor's companions: G, S, the watch's bounds and the Woodbury terms (the sparse factor
    /// itself is in [`EquilibriumSolver::stats`]).
    pub fn dense_bytes(&self) -> usize {
        8 * (self.g.len()
            + self.s.len()
            + self.a_norm.len()
            + self.updates.iter().map(|u| u.w.len()).sum::<usize>()
            + self.terms.as_ref().map_or(0, |t| {
                t.w.iter()
                    .chain(&t.l0)
                    .chain(&t.h)
                    .map(Vec::len)
                    .sum::<usize>()
                    + t.s0.len()
                    + t.scale.len()
                    + t.chol.nrows() * t.chol.ncols()
                    + t.z.nrows() * t.z.ncols()
            }))
    }

    /// The factorisation's sizes and timings.
    pub fn solver(&self) -> &EquilibriumSolver {
        &self.solver
    }
}
