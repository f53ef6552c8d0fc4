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
//!    fragment) and every [`REFACTOR_AFTER`] updates, the region is factorised afresh from the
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
//! factorisation ([`CondensedRegion::update_log`]); [`CondensedRegion::restore`] factorises the
//! body as it was then and replays them, bit for bit.

use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::Mat;

use super::body::PdBody;
use super::equilibrium::{DofClass, EquilibriumSolver, Residuals, Spring};
use super::params::Role;
use crate::{Error, Result};

/// Rank-1 updates after which the region is factorised afresh: each Woodbury term adds one pass
/// over the free DOFs to every later solve, and 256 of them cost about what one solve of the
/// case-I region does (docs/performance.md).
pub const REFACTOR_AFTER: usize = 256;

/// 1 − k c_fᵀ w below this: the broken bond held (nearly) a mechanism, and the update would
/// amplify rounding by 1/(1 − k c_fᵀ w); factorise afresh.
const DEGENERATE: f64 = 1e-6;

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
struct Watched {
    spring: Spring,
    alive: bool,
}

/// One Sherman–Morrison term of K_ff⁻¹: β w wᵀ.
#[derive(Debug, Clone)]
struct Update {
    w: Vec<f64>,
    beta: f64,
}

/// The secant changes since the last factorisation (softening bonds, docs/decisions.md
/// "Softening bonds"): the region's stiffness is K0 + C Δ Cᵀ, K0 the factor's, C the bonds'
/// elongation vectors (−n on i, +n on j), Δ their stiffness changes k_now − k_factor. With
/// W = K0_ff⁻¹ C_f, H = C_fᵀ W, L0 = C_fᵀ G0 + C_eᵀ N (the elongations per unit D at G0) and
/// X = (I + Δ H)⁻¹ Δ L0 (block Woodbury), G = G0 − W X and S = S0 + L0ᵀ X exactly.
#[derive(Debug, Clone, Default)]
struct SecantTerms {
    /// Per spring of the factor: its term, if it has one.
    col: Vec<Option<usize>>,
    /// Per term: Δ, the elongation vector's free entries, W's column, L0's row, X's row.
    delta: Vec<f64>,
    cf: Vec<Vec<(usize, f64)>>,
    w: Vec<Vec<f64>>,
    l0: Vec<Vec<f64>>,
    x: Vec<Vec<f64>>,
    /// H = C_fᵀ W, row per term.
    h: Vec<Vec<f64>>,
    /// G0 and S0 are `g` and `s` at the factorisation; S0 kept here (`s` holds S).
    s0: Vec<f64>,
}

/// A PD region at equilibrium with boundary columns D (module docs).
#[derive(Debug, Clone)]
pub struct CondensedRegion {
    solver: EquilibriumSolver,
    /// All columns: the embedding's, then the load columns.
    n_cols: usize,
    /// The embedding's columns (2 per node slot: x, y); 0 for full PD.
    n_emb: usize,
    /// The embedding: (particle, node slot, weight), the same weight for both components.
    basis: Vec<(usize, usize, f64)>,
    /// Load columns after the embedding's (module docs, "Load columns"): per column the external
    /// force (N) on every particle for a unit magnitude. Full PD's deck loads (no embedding), or
    /// a force shared by the particles of an NSM/PD-FEM region (docs/physics.md §5.11).
    loads: Vec<Vec<[f64; 2]>>,
    /// Held components moved by the columns (docs/physics.md §5.11): (particle, component,
    /// column, value per unit of the column): a master node's DOF, or full PD's
    /// displacement-controlled load.
    held_cols: Vec<(usize, usize, usize, f64)>,
    /// G, row-major: n_free_dofs × n_cols.
    g: Vec<f64>,
    /// S, row-major: n_cols × n_cols.
    s: Vec<f64>,
    /// Bonds under watch (breakable, intact at the last factorisation).
    watched: Vec<Watched>,
    /// A bound on ‖a_b‖₂ of each watched bond's stretch row (exact at the last factorisation,
    /// raised by every rank-1 update since).
    a_norm: Vec<f64>,
    /// The embedding rows of each particle: (slot, weight).
    emb_rows: Vec<Vec<(usize, f64)>>,
    /// D of the step being solved (a refactor reads it to place the particles that detach).
    d_now: Vec<f64>,
    /// Woodbury terms since the last factorisation.
    updates: Vec<Update>,
    /// The springs broken since the last factorisation, in order (the restart log).
    log: Vec<Spring>,
    /// The watch: D at the last evaluation and the radius around it in which no bond can fail
    /// (negative: evaluate at the next step).
    d_ref: Vec<f64>,
    radius: f64,
    /// Use the watch (false: evaluate every bond every step; the test reference).
    watch: bool,
    s0: f64,
    breakable_all: bool,
    stats: CondensedStats,
    /// Softening bonds: the secant changes since the last factorisation (None: G and S are the
    /// factor's).
    terms: Option<SecantTerms>,
    /// Softening bonds: update G and S by secant terms (`SecantTerms`) between factorisations (false: a fresh
    /// factorisation every round, the reference of the test).
    secant_updates: bool,
    /// Softening bonds in an embedded region: no watch, so no bounds on the stretch rows.
    soft_watchless: bool,
}

/// Secant iteration of softening bonds (docs/physics.md §1.7): converged when no bond's largest
/// stretch rises by more than this × (s1 − s0).
pub const SECANT_TOL: f64 = 1e-6;
/// Secant iteration: at most this many rounds per solve.
pub const SECANT_MAX_ROUNDS: usize = 200;
/// Secant rounds between factorisations (docs/decisions.md "Softening bonds"): the bonds whose
/// secant stiffness differs from the factor's enter G and S as one block Woodbury term of rank m
/// (one column of K_ff⁻¹ C per bond, an m × m dense solve per round); past this many bonds the
/// region is factorised afresh.
pub const SECANT_RANK_MAX: usize = 1024;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl CondensedRegion {
    /// Factorise and condense `body` on `2 · n_nodes` boundary columns: every embedded particle p
    /// follows u_p = Σ w D_slot over its `basis` entries (p, slot, w) (paper Eq. 11); fixed
    /// particles stay at rest. Refused for `bond_factor = "paper"` (no symmetric linearisation).
    ///
    /// `held` (particle, component, column, value per unit of the column) ties held components
    /// to the columns (docs/physics.md §5.11: a master node's support or prescribed displacement
    /// acting on the particles near it); held components without an entry stay at rest.
    pub fn new(
        body: &PdBody,
        n_nodes: usize,
        basis: Vec<(usize, usize, f64)>,
        held: Vec<(usize, usize, usize, f64)>,
    ) -> Result<Self> {
        Self::build(body, n_nodes, basis, held, Vec::new(), &[])
    }

    /// A region loaded by external forces instead of an embedding (full PD in the quasi-static
    /// scheme): column k is the force (N) on every particle per unit of the k-th magnitude
    /// (`forces[k]`, one per particle), so that u_f = G λ for the magnitudes λ; the fixed
    /// particles are at rest. A held component moves by `held_cols` (particle, component,
    /// column, value per unit magnitude): the column of a displacement-controlled load; held
    /// components without an entry stay at rest (supports). `log` as in
    /// [`CondensedRegion::restore`] (empty: a fresh region). Full PD reads G, never S.
    pub fn with_forces(
        body: &mut PdBody,
        forces: Vec<Vec<[f64; 2]>>,
        held_cols: Vec<(usize, usize, usize, f64)>,
        log: &[[usize; 2]],
    ) -> Result<Self> {
        Self::embedded(body, 0, Vec::new(), held_cols, forces, log)
    }

    /// An embedded region with load columns after the embedding's (module docs, "Load
    /// columns"; docs/physics.md §5.11: a force shared equally by the particles of an NSM or
    /// PD-FEM region): columns 0..2 `n_nodes` are the embedding's as in [`CondensedRegion::new`],
    /// column 2 `n_nodes` + k the force `loads[k]` (N on every particle per unit magnitude λ_k),
    /// so that u_f = G [D; λ] and the region's force on its nodes is −S_ee D − S_el λ. `log` as
    /// in [`CondensedRegion::restore`] (empty: a fresh region).
    pub fn embedded(
        body: &mut PdBody,
        n_nodes: usize,
        basis: Vec<(usize, usize, f64)>,
        held: Vec<(usize, usize, usize, f64)>,
        loads: Vec<Vec<[f64; 2]>>,
        log: &[[usize; 2]],
    ) -> Result<Self> {
        if loads.iter().any(|f| f.len() != body.n_particles()) {
            return Err(Error::InvalidInput(
                "equilibrium region: a load column does not have one force per particle".into(),
            ));
        }
        let revived = Self::revived(body, log)?;
        let mut me = Self::build(body, n_nodes, basis, held, loads, &revived)?;
        me.replay(body, &revived)?;
        Ok(me)
    }

    /// The springs of the logged bonds, recomputed by the body (they must be broken in it).
    fn revived(body: &PdBody, log: &[[usize; 2]]) -> Result<Vec<Spring>> {
        log.iter()
            .map(|&[i, j]| {
                body.intact_spring(i, j)
                    .filter(|s| (s.i, s.j) == (i, j) && !body.bond_alive(i, j))
                    .ok_or_else(|| {
                        Error::InvalidInput(format!(
                            "equilibrium restart log: ({i}, {j}) is not a broken bond of the body"
                        ))
                    })
            })
            .collect()
    }

    /// Break the `revived` bonds again by the same rank-1 updates, in order.
    fn replay(&mut self, body: &mut PdBody, revived: &[Spring]) -> Result<()> {
        for sp in revived {
            let b = self
                .watched
                .iter()
                .position(|w| w.alive && (w.spring.i, w.spring.j) == (sp.i, sp.j))
                .ok_or_else(|| {
                    Error::InvalidInput(format!(
                        "equilibrium restart log: bond ({}, {}) is not a watched bond",
                        sp.i, sp.j
                    ))
                })?;
            self.apply_break(body, b)?;
        }
        Ok(())
    }

    /// The region of a restored body: factorised as it was before the bonds of `log` broke
    /// (their springs recomputed by the body as a restart revives them), then those bonds broken again by
    /// the same rank-1 updates in the same order, so that G, S and A are bit for bit those of the
    /// run that wrote the log.
    pub fn restore(
        body: &mut PdBody,
        n_nodes: usize,
        basis: Vec<(usize, usize, f64)>,
        held: Vec<(usize, usize, usize, f64)>,
        log: &[[usize; 2]],
    ) -> Result<Self> {
        Self::embedded(body, n_nodes, basis, held, Vec::new(), log)
    }

    fn build(
        body: &PdBody,
        n_nodes: usize,
        basis: Vec<(usize, usize, f64)>,
        held_cols: Vec<(usize, usize, usize, f64)>,
        loads: Vec<Vec<[f64; 2]>>,
        revived: &[Spring],
    ) -> Result<Self> {
        let solver = EquilibriumSolver::with_revived(body, revived)?;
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
        Ok(me)
    }

    /// G, S and A from the current factor (after a fresh factorisation): the embedding's
    /// columns by [`EquilibriumSolver::condense`], the load columns after them (module docs,
    /// "Load columns").
    fn condense(&mut self, roles: &[Role]) -> Result<()> {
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
    fn condense_embedding(&mut self) -> Result<()> {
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
    fn condense_loads(&mut self) -> Result<()> {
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

    /// The watched bonds and the norms of their stretch rows, from G (after a factorisation).
    fn watch_rows(&mut self, roles: &[Role], t0: Instant) -> Result<()> {
        let nc = self.n_cols;
        self.watched = self
            .solver
            .springs()
            .iter()
            .filter(|s| {
                let fixed = |p: usize| roles[p] == Role::Fixed;
                let free = |p: usize| roles[p] == Role::Free;
                !(fixed(s.i) && fixed(s.j)) && (self.breakable_all || (free(s.i) && free(s.j)))
            })
            .map(|&spring| Watched {
                spring,
                alive: true,
            })
            .collect();
        let mut emb_rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); roles.len()];
        for &(p, slot, w) in &self.basis {
            emb_rows[p].push((slot, w));
        }
        if self.soft_watchless {
            // Softening bonds: no watch (every bond is evaluated every round), so no bounds; an
            // infinite one makes the radius 0 should anything read it.
            self.a_norm = vec![f64::INFINITY; self.watched.len()];
            self.emb_rows = emb_rows;
            self.terms = None;
            self.updates.clear();
            self.log.clear();
            self.radius = -1.0;
            self.stats.factorisations += 1;
            self.stats.factor_seconds += t0.elapsed().as_secs_f64();
            return Ok(());
        }
        // The stretch rows a_b (for their norms: the watch's bound).
        let mut a = vec![0.0; self.watched.len() * nc];
        let classes = self.solver.classes();
        for (b, wb) in self.watched.iter().enumerate() {
            let s = wb.spring;
            let row = &mut a[b * nc..(b + 1) * nc];
            for (p, sign) in [(s.i, -1.0), (s.j, 1.0)] {
                for c in 0..2 {
                    let f = sign * s.n[c] / s.len;
                    match classes[p] {
                        DofClass::Free(r) => {
                            let gr = &self.g[(2 * r + c) * nc..(2 * r + c + 1) * nc];
                            for (x, &y) in row.iter_mut().zip(gr) {
                                *x += f * y;
                            }
                        }
                        DofClass::Embedded(_) => {
                            for &(slot, w) in &emb_rows[p] {
                                row[2 * slot + c] += f * w;
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
        self.a_norm = a.chunks(nc.max(1)).map(|r| dot(r, r).sqrt()).collect();
        self.emb_rows = emb_rows;
        self.terms = None;
        self.updates.clear();
        self.log.clear();
        self.radius = -1.0;
        self.stats.factorisations += 1;
        self.stats.factor_seconds += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Factorise afresh from the body's bonds as they are now. Particles that detach here (their
    /// last path to a prescribed particle broke) leave the system with the displacement they
    /// had in the solution just before, made a rigid motion per fragment (a floating fragment
    /// carries no force; any rigid motion solves its equations), written into the body: it is
    /// theirs from now on, whatever the region solves later.
    fn refactor(&mut self, body: &mut PdBody) -> Result<()> {
        let t0 = Instant::now();
        let old_class = self.solver.classes().to_vec();
        let u_old = self.free_solution(&self.d_now.clone());
        self.solver.refactor(body)?;
        self.stats.factor_seconds += t0.elapsed().as_secs_f64();
        let newly: Vec<usize> = self
            .solver
            .classes()
            .iter()
            .enumerate()
            .filter(|&(p, c)| *c == DofClass::Detached && matches!(old_class[p], DofClass::Free(_)))
            .map(|(p, _)| p)
            .collect();
        if !newly.is_empty() {
            self.place_detached(body, &newly, &old_class, &u_old);
        }
        self.condense(body.roles())
    }

    /// Give the particles `newly` (just detached) a rigid motion per fragment (connected by
    /// intact bonds among them), fitted to their displacements `u_old` (by old free rank).
    fn place_detached(
        &self,
        body: &mut PdBody,
        newly: &[usize],
        old_class: &[DofClass],
        u_old: &[f64],
    ) {
        let x = body.positions().to_vec();
        let index: std::collections::HashMap<usize, usize> =
            newly.iter().enumerate().map(|(k, &p)| (p, k)).collect();
        let mut parent: Vec<usize> = (0..newly.len()).collect();
        fn root(parent: &mut [usize], mut a: usize) -> usize {
            while parent[a] != a {
                parent[a] = parent[parent[a]];
                a = parent[a];
            }
            a
        }
        for sp in self.solver.springs() {
            if let (Some(&a), Some(&b)) = (index.get(&sp.i), index.get(&sp.j)) {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                if ra != rb {
                    parent[ra.max(rb)] = ra.min(rb);
                }
            }
        }
        let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for k in 0..newly.len() {
            let r = root(&mut parent, k);
            groups.entry(r).or_default().push(newly[k]);
        }
        let u_of = |p: usize| match old_class[p] {
            DofClass::Free(r) => [u_old[2 * r], u_old[2 * r + 1]],
            _ => body.displacements()[p],
        };
        let mut out = Vec::new();
        for members in groups.values() {
            let m = members.len() as f64;
            let (mut xc, mut t) = ([0.0; 2], [0.0; 2]);
            for &p in members {
                let u = u_of(p);
                for c in 0..2 {
                    xc[c] += x[p][c] / m;
                    t[c] += u[c] / m;
                }
            }
            // Linearised rotation θ minimising Σ |u − t − θ ẑ × r|².
            let (mut num, mut den) = (0.0, 0.0);
            for &p in members {
                let (u, r) = (u_of(p), [x[p][0] - xc[0], x[p][1] - xc[1]]);
                num += r[0] * (u[1] - t[1]) - r[1] * (u[0] - t[0]);
                den += r[0] * r[0] + r[1] * r[1];
            }
            let th = if den > 0.0 { num / den } else { 0.0 };
            for &p in members {
                let r = [x[p][0] - xc[0], x[p][1] - xc[1]];
                out.push((p, [t[0] - th * r[1], t[1] + th * r[0]]));
            }
        }
        body.u_view.take();
        for (p, u) in out {
            let ij = body.pidx(p);
            PdBody::put(&mut body.u, ij, u);
        }
    }

    /// u_f = G d (2 per free rank); with secant terms (`SecantTerms`) G = G0 − W X.
    fn free_solution(&self, d: &[f64]) -> Vec<f64> {
        let nc = self.n_cols;
        let mut u: Vec<f64> = self.g.chunks(nc.max(1)).map(|r| dot(r, d)).collect();
        if let Some(t) = &self.terms {
            for (w, x) in t.w.iter().zip(&t.x) {
                let y = dot(x, d);
                if y != 0.0 {
                    for (v, &wr) in u.iter_mut().zip(w) {
                        *v -= wr * y;
                    }
                }
            }
        }
        u
    }

    /// The stretch of every watched bond at `d` (−∞ for the broken ones), from u_f = G d and the
    /// embedded u = N d: exact for the current G, whatever updates it had.
    fn stretches(&self, d: &[f64]) -> Vec<f64> {
        let uf = self.free_solution(d);
        let classes = self.solver.classes();
        let u = |p: usize| -> [f64; 2] {
            match classes[p] {
                DofClass::Free(r) => [uf[2 * r], uf[2 * r + 1]],
                DofClass::Embedded(_) => {
                    let mut v = [0.0; 2];
                    for &(slot, w) in &self.emb_rows[p] {
                        v[0] += w * d[2 * slot];
                        v[1] += w * d[2 * slot + 1];
                    }
                    v
                }
                _ => [0.0; 2],
            }
        };
        self.watched
            .iter()
            .map(|w| {
                if !w.alive {
                    return f64::NEG_INFINITY;
                }
                let s = w.spring;
                let (ui, uj) = (u(s.i), u(s.j));
                (s.n[0] * (uj[0] - ui[0]) + s.n[1] * (uj[1] - ui[1])) / s.len
            })
            .collect()
    }

    /// Evaluate every bond every step instead of watching (the reference of the watch's test).
    pub fn set_watch(&mut self, on: bool) {
        self.watch = on;
        self.radius = -1.0;
    }

    /// Whether no watched bond can have reached s0 at `d` (module docs, step 1).
    fn can_skip(&self, d: &[f64]) -> bool {
        if !self.watch || self.radius <= 0.0 {
            return false;
        }
        let dist: f64 = d
            .iter()
            .zip(&self.d_ref)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt();
        dist * (1.0 + 1e-12) < self.radius
    }

    /// Bring the region to equilibrium at boundary displacements `d` (2 per node slot): watch,
    /// break and re-solve until no bond exceeds s0 (module docs). Bonds are broken in `body`
    /// too (its damage follows); its displacements are not written ([`CondensedRegion::write`]).
    /// Returns the bonds broken.
    pub fn equilibrate(
        &mut self,
        body: &mut PdBody,
        d: &[f64],
        break_fraction: f64,
    ) -> Result<usize> {
        if body.params().softening() {
            return self.equilibrate_secant(body, d);
        }
        if self.can_skip(d) {
            self.stats.skipped += 1;
            return Ok(0);
        }
        self.stats.evaluations += 1;
        self.d_now.copy_from_slice(d);
        let mut broken = 0;
        loop {
            let stretch = self.stretches(d);
            let rmax = stretch.iter().fold(f64::NEG_INFINITY, |m, &s| m.max(s)) / self.s0;
            if rmax.is_nan() {
                return Err(Error::Instability {
                    step: 0,
                    message: "equilibrium region: a non-finite bond stretch".into(),
                });
            }
            if rmax < 1.0 {
                self.d_ref.copy_from_slice(d);
                let margin = 1e-10 * self.s0;
                self.radius = self
                    .watched
                    .iter()
                    .zip(&stretch)
                    .zip(&self.a_norm)
                    .filter(|((w, _), &n)| w.alive && n > 0.0)
                    .map(|((_, &s), &n)| (self.s0 - s - margin) / n)
                    .fold(f64::INFINITY, f64::min);
                return Ok(broken);
            }
            let cut = (1.0 - break_fraction) * rmax;
            self.stats.rounds += 1;
            broken += self.break_hits(body, &stretch, cut)?;
        }
    }

    /// Softening bonds (docs/physics.md §1.7, docs/decisions.md "Softening bonds at
    /// equilibrium"): the secant iteration at `d`, [`CondensedRegion::soften`] until no largest
    /// stretch rises by more than [`SECANT_TOL`] × (s1 − s0). No watch: every bond is evaluated
    /// at every solve. Returns the bonds broken (at s1).
    fn equilibrate_secant(&mut self, body: &mut PdBody, d: &[f64]) -> Result<usize> {
        self.stats.evaluations += 1;
        let mut broken = 0;
        for _ in 0..SECANT_MAX_ROUNDS {
            let (raised, b, largest) = self.soften(body, d)?;
            broken += b;
            if raised + b == 0 || largest <= SECANT_TOL {
                return Ok(broken);
            }
        }
        Err(Error::Instability {
            step: 0,
            message: format!(
                "equilibrium region: the secant iteration of softening bonds did not converge in \
                 {SECANT_MAX_ROUNDS} rounds"
            ),
        })
    }

    /// One secant round at boundary displacements `d`: the body written at the region's
    /// solution, every bond's largest stretch raised where it grew (bonds at s1 break), and
    /// when any did, G and S brought to the new secant stiffnesses by the secant terms (`SecantTerms`) on the last
    /// factor (docs/decisions.md "Softening bonds"). A fresh factorisation and condensation
    /// instead when a bond broke, past [`SECANT_RANK_MAX`] terms, and at the round that
    /// converges (no rise above [`SECANT_TOL`] × (s1 − s0)), so that the accepted state's G and S
    /// are those of the body's state: a restart refactorises the restored body to the same
    /// bits. Returns (bonds raised, bonds broken, the largest rise relative to s1 − s0).
    pub fn soften(&mut self, body: &mut PdBody, d: &[f64]) -> Result<(usize, usize, f64)> {
        self.d_now.copy_from_slice(d);
        self.write(body, d);
        if self.n_emb > 0 {
            // The embedded particles at N D too: the stretches are read from the body.
            for (p, rows) in self.emb_rows.iter().enumerate() {
                if !rows.is_empty() {
                    let mut u = [0.0; 2];
                    for &(slot, w) in rows {
                        u[0] += w * d[2 * slot];
                        u[1] += w * d[2 * slot + 1];
                    }
                    body.set_prescribed(p, u);
                }
            }
        }
        let (raised, broken, largest) = body.update_softening();
        let converged = raised + broken == 0 || largest <= SECANT_TOL;
        if raised + broken > 0 {
            self.stats.rounds += 1;
            self.stats.breaks += broken;
        }
        if converged {
            // The accepted state: G and S from a fresh factor of the body's secants (a function
            // of the body's state, as a restart rebuilds it), if they were not already.
            if raised + broken > 0 || self.terms.is_some() {
                self.refactor(body)?;
            }
        } else if broken > 0 || !self.secant_updates || !self.secant_terms(body)? {
            self.refactor(body)?;
        }
        Ok((raised, broken, largest))
    }

    /// End a softening solve that stopped before it converged (a level that ends at the
    /// through-crack): G and S from a fresh factor of the body's secants if they carry secant
    /// terms, so that the state is a function of the body's, as a restart rebuilds it (the
    /// converged rounds of [`CondensedRegion::soften`] do this already).
    pub fn settle(&mut self, body: &mut PdBody) -> Result<()> {
        if self.terms.is_some() {
            self.refactor(body)?;
        }
        Ok(())
    }

    /// Fresh factorisation every secant round (false) or the low-rank secant terms between
    /// factorisations (true, the default): the reference of the test.
    pub fn set_secant_updates(&mut self, on: bool) {
        self.secant_updates = on;
    }

    /// Bring G and S to the body's secant stiffnesses by secant terms (`SecantTerms`) instead of a fresh
    /// factorisation (no bond broke since the factorisation). False when that is not possible
    /// (the bonds differ from the factor's, or more than [`SECANT_RANK_MAX`] terms): refactor.
    fn secant_terms(&mut self, body: &PdBody) -> Result<bool> {
        let t0 = Instant::now();
        let lb = body.linear_bonds()?;
        let springs = self.solver.springs();
        let nc = self.n_cols;
        let mut t = self.terms.take().unwrap_or_else(|| SecantTerms {
            col: vec![None; springs.len()],
            s0: self.s.clone(),
            ..SecantTerms::default()
        });
        // Δ of every spring against the factor's, in the order the factor read them.
        let mut fresh: Vec<(usize, f64)> = Vec::new();
        let mut idx = 0;
        for b in 0..lb.i.len() {
            if lb.status[b] != 1 || lb.stiffness[b] == 0.0 {
                continue;
            }
            let Some(sp) = springs.get(idx) else {
                self.terms = Some(t);
                return Ok(false);
            };
            if (sp.i, sp.j) != (lb.i[b], lb.j[b]) {
                self.terms = Some(t);
                return Ok(false);
            }
            let dk = lb.stiffness[b] - sp.k;
            match t.col[idx] {
                Some(c) => t.delta[c] = dk,
                None if dk != 0.0 => fresh.push((idx, dk)),
                None => {}
            }
            idx += 1;
        }
        if idx != springs.len() || t.delta.len() + fresh.len() > SECANT_RANK_MAX {
            self.terms = Some(t);
            return Ok(false);
        }
        // The new terms: c_f, W = K0_ff⁻¹ c_f (one multi-column solve), L0, H.
        let nf = self.g.len() / nc.max(1);
        let m0 = t.delta.len();
        let mut rhs = Mat::<f64>::zeros(nf, fresh.len());
        for (k, &(idx, dk)) in fresh.iter().enumerate() {
            let (cf, ell) = self.bond_seam(&springs[idx]);
            for &(r, f) in &cf {
                rhs[(r, k)] += f;
            }
            t.col[idx] = Some(m0 + k);
            t.delta.push(dk);
            t.cf.push(cf);
            t.l0.push(ell);
        }
        if !fresh.is_empty() {
            self.solver.solve_columns(&mut rhs);
            for k in 0..fresh.len() {
                t.w.push(rhs.col_as_slice(k).to_vec());
            }
        }
        let m = t.delta.len();
        t.h.resize_with(m, Vec::new);
        for a in 0..m {
            for b in t.h[a].len()..m {
                let v: f64 = t.cf[a].iter().map(|&(r, c)| c * t.w[b][r]).sum();
                t.h[a].push(v);
            }
        }
        // X = (I + Δ H)⁻¹ Δ L0 and S = S0 + L0ᵀ X.
        let mut cap = Mat::<f64>::zeros(m, m);
        let mut dl = Mat::<f64>::zeros(m, nc);
        for a in 0..m {
            for b in 0..m {
                cap[(a, b)] = t.delta[a] * t.h[a][b];
            }
            cap[(a, a)] += 1.0;
            for c in 0..nc {
                dl[(a, c)] = t.delta[a] * t.l0[a][c];
            }
        }
        let x = cap.partial_piv_lu().solve(&dl);
        let x: Vec<Vec<f64>> = (0..m)
            .map(|a| (0..nc).map(|c| x[(a, c)]).collect())
            .collect();
        if x.iter().flatten().any(|v| !v.is_finite()) {
            // Keep the old X with the old W rows (free_solution of the refactor reads them).
            t.w.truncate(t.x.len());
            self.terms = (!t.x.is_empty()).then_some(t);
            return Ok(false);
        }
        t.x = x;
        self.s.copy_from_slice(&t.s0);
        for (l, xr) in t.l0.iter().zip(&t.x) {
            for (a, &la) in l.iter().enumerate() {
                if la != 0.0 {
                    for (sv, &xv) in self.s[a * nc..(a + 1) * nc].iter_mut().zip(xr) {
                        *sv += la * xv;
                    }
                }
            }
        }
        self.stats.updates += fresh.len();
        self.stats.update_seconds += t0.elapsed().as_secs_f64();
        self.terms = Some(t);
        Ok(true)
    }

    /// The largest s/s0 of the watched bonds at `d`, every bond evaluated (−∞ without one): the
    /// quasi-static scheme's test across substructures.
    pub fn max_ratio(&self, d: &[f64]) -> f64 {
        self.stretches(d)
            .iter()
            .fold(f64::NEG_INFINITY, |m, &s| m.max(s))
            / self.s0
    }

    /// One round of breaking at `d`: every watched bond with s/s0 ≥ max(1, `cut`) breaks (in
    /// `body` and by a rank-1 update here). Returns the bonds broken.
    pub fn break_above(&mut self, body: &mut PdBody, d: &[f64], cut: f64) -> Result<usize> {
        self.d_now.copy_from_slice(d);
        let stretch = self.stretches(d);
        self.stats.rounds += 1;
        self.break_hits(body, &stretch, cut)
    }

    /// Break the watched bonds whose `stretch` (at `d_now`) has s/s0 ≥ max(1, `cut`).
    fn break_hits(&mut self, body: &mut PdBody, stretch: &[f64], cut: f64) -> Result<usize> {
        let mut broken = 0;
        let hit: Vec<(usize, Spring)> = (0..self.watched.len())
            .filter(|&b| {
                let r = stretch[b] / self.s0;
                r >= 1.0 && r >= cut
            })
            .map(|b| (b, self.watched[b].spring))
            .collect();
        for (b, s) in hit {
            if !body.break_bond(s.i, s.j) {
                return Err(Error::InvalidInput(format!(
                    "equilibrium region: watched bond ({}, {}) is not intact in the body",
                    s.i, s.j
                )));
            }
            // A refactor inside may have rebuilt the watch list: find the bond again.
            let b = if self
                .watched
                .get(b)
                .is_some_and(|w| w.alive && w.spring == s)
            {
                b
            } else {
                match self.watched.iter().position(|w| w.alive && w.spring == s) {
                    Some(b) => b,
                    None => {
                        // Not under watch any more: factorise the body as it is.
                        self.stats.breaks += 1;
                        broken += 1;
                        self.refactor(body)?;
                        continue;
                    }
                }
            };
            self.apply_break(body, b)?;
            broken += 1;
        }
        self.radius = -1.0;
        Ok(broken)
    }

    /// The seam of a bond's change in K: c_f (−n on i, +n on j, on the unknowns; a held
    /// component is none, docs/physics.md §5.11) and ℓ = c_fᵀ G + c_eᵀ N, its elongation per
    /// unit D (held components read their rows of G: their values per column).
    fn bond_seam(&self, s: &Spring) -> (Vec<(usize, f64)>, Vec<f64>) {
        let nc = self.n_cols;
        let classes = self.solver.classes();
        let mut cf: Vec<(usize, f64)> = Vec::with_capacity(4);
        let mut ell = vec![0.0; nc];
        for (p, sign) in [(s.i, -1.0), (s.j, 1.0)] {
            for c in 0..2 {
                let f = sign * s.n[c];
                match classes[p] {
                    DofClass::Free(r) => {
                        if !self.solver.is_held(p, c) {
                            cf.push((2 * r + c, f));
                        }
                        let gr = &self.g[(2 * r + c) * nc..(2 * r + c + 1) * nc];
                        for (x, &y) in ell.iter_mut().zip(gr) {
                            *x += f * y;
                        }
                    }
                    DofClass::Embedded(_) => {
                        for &(slot, w) in &self.emb_rows[p] {
                            ell[2 * slot + c] += f * w;
                        }
                    }
                    _ => {}
                }
            }
        }
        (cf, ell)
    }

    /// The rank-1 update for watched bond `b`, already broken in `body` (module docs, step 3).
    fn apply_break(&mut self, body: &mut PdBody, b: usize) -> Result<()> {
        let t0 = Instant::now();
        let nc = self.n_cols;
        let s = self.watched[b].spring;
        self.watched[b].alive = false;
        self.stats.breaks += 1;
        let classes = self.solver.classes();
        let (cf, ell) = self.bond_seam(&s);
        if cf.is_empty() {
            // Both ends prescribed: only S changes, by the spring itself.
            for x in 0..nc {
                for y in 0..nc {
                    self.s[x * nc + y] -= s.k * ell[x] * ell[y];
                }
            }
            self.log.push(s);
            self.stats.updates += 1;
            self.stats.update_seconds += t0.elapsed().as_secs_f64();
            return Ok(());
        }
        let nf = self.g.len() / nc.max(1);
        let mut rhs = Mat::<f64>::zeros(nf, 1);
        for &(r, v) in &cf {
            rhs[(r, 0)] += v;
        }
        self.solver.solve_columns(&mut rhs);
        let mut w: Vec<f64> = rhs.col_as_slice(0).to_vec();
        for u in &self.updates {
            let f = u.beta * cf.iter().map(|&(r, v)| u.w[r] * v).sum::<f64>();
            for (x, &y) in w.iter_mut().zip(&u.w) {
                *x += f * y;
            }
        }
        let cw: f64 = cf.iter().map(|&(r, v)| w[r] * v).sum();
        let denom = 1.0 - s.k * cw;
        if denom <= DEGENERATE || self.updates.len() + 1 > REFACTOR_AFTER {
            self.stats.update_seconds += t0.elapsed().as_secs_f64();
            return self.refactor(body);
        }
        let beta = s.k / denom;
        // G ← G + β w ℓ.
        for (r, &wr) in w.iter().enumerate() {
            if wr != 0.0 {
                let f = beta * wr;
                for (x, &l) in self.g[r * nc..(r + 1) * nc].iter_mut().zip(&ell) {
                    *x += f * l;
                }
            }
        }
        // S ← S − β ℓᵀ ℓ.
        for x in 0..nc {
            for y in 0..nc {
                self.s[x * nc + y] -= beta * ell[x] * ell[y];
            }
        }
        // The watch's bounds: a_m changes by β (c_mᵀ w / |ξ_m|) ℓ.
        let ell_norm = dot(&ell, &ell).sqrt();
        for (m, wm) in self.watched.iter().enumerate() {
            if !wm.alive {
                continue;
            }
            let sp = wm.spring;
            let mut e = 0.0;
            for (p, sign) in [(sp.i, -1.0), (sp.j, 1.0)] {
                if let DofClass::Free(r) = classes[p] {
                    e += sign * (sp.n[0] * w[2 * r] + sp.n[1] * w[2 * r + 1]);
                }
            }
            self.a_norm[m] += (beta * e / sp.len).abs() * ell_norm;
        }
        self.updates.push(Update { w, beta });
        self.log.push(s);
        self.radius = -1.0;
        self.stats.updates += 1;
        self.stats.update_seconds += t0.elapsed().as_secs_f64();
        Ok(())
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

    /// The rows of G of particle `p` (its x and y), so that u_p = (row_x·D, row_y·D) as
    /// [`CondensedRegion::write`] computes them; None unless `p` is a free particle of the
    /// system (embedded, fixed, detached).
    pub fn g_rows(&self, p: usize) -> Option<(&[f64], &[f64])> {
        let nc = self.n_cols;
        match self.solver.classes().get(p) {
            Some(DofClass::Free(r)) => Some((
                &self.g[2 * r * nc..(2 * r + 1) * nc],
                &self.g[(2 * r + 1) * nc..(2 * r + 2) * nc],
            )),
            _ => None,
        }
    }

    /// Residuals of the free particles' equations at the body's displacements
    /// ([`EquilibriumSolver::residuals`]).
    pub fn residuals(&self, body: &PdBody) -> Result<Residuals> {
        self.solver.residuals(body)
    }

    /// The bonds broken since the last factorisation, in order, as particle pairs: the restart
    /// log of [`CondensedRegion::restore`].
    pub fn update_log(&self) -> Vec<[usize; 2]> {
        self.log.iter().map(|s| [s.i, s.j]).collect()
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
                    .chain(&t.x)
                    .chain(&t.h)
                    .map(Vec::len)
                    .sum::<usize>()
                    + t.s0.len()
            }))
    }

    /// The factorisation's sizes and timings.
    pub fn solver(&self) -> &EquilibriumSolver {
        &self.solver
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pd::params::{Failure, PdParams};
    use crate::pd::test_util::{collared, corner_basis, embedded_nodal_forces, prescribe_basis};

    /// A collared block with breakable bonds (s0 = 1e-4) and the bilinear basis of its bounding
    /// box's four corners (8 columns).
    fn region(nx: usize, ny: usize) -> (PdBody, Vec<(usize, usize, f64)>) {
        let params = PdParams {
            failure: Failure::CriticalStretch(1e-4),
            ..PdParams::paper()
        };
        let body = collared(nx, ny, 3, &params);
        let basis = corner_basis(&body);
        (body, basis)
    }

    /// A bending-like boundary motion growing with `t`: the right corners move apart.
    fn boundary(t: f64, h: f64) -> Vec<f64> {
        vec![
            0.0,
            0.0,
            3e-4 * t * h,
            -1e-5 * t * h,
            -2e-4 * t * h,
            -1e-5 * t * h,
            0.0,
            0.0,
        ]
    }

    /// G and S of a region updated rank by rank equal a fresh condensation's (1e-9).
    fn assert_same_condensation(reg: &CondensedRegion, fresh: &CondensedRegion) {
        let (dg, ds) = (rel_diff(&reg.g, &fresh.g), rel_diff(&reg.s, &fresh.s));
        assert!(dg < 1e-9, "G {dg}");
        assert!(ds < 1e-9, "S {ds}");
    }

    fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    /// Softening bonds: the region's secant iteration (a fresh condensation per round) reaches
    /// the state that the PD body's own secant solve reaches with the same embedded
    /// displacements (docs/physics.md §1.7): another method of the project.
    #[test]
    fn secant_equilibrium_matches_the_bodys_own_secant_solve() {
        let params = PdParams {
            failure: Failure::FractureEnergy(2.0),
            bond_law: crate::pd::params::BondLaw::Bilinear {
                tensile_strength: 2.2e6,
            },
            ..PdParams::paper()
        };
        let mk = || collared(14, 10, 3, &params);
        let (_, basis) = region(14, 10);
        let d = boundary(1.5, 0.02);
        let mut a = mk();
        let mut reg = CondensedRegion::new(&a, 4, basis.clone(), Vec::new()).unwrap();
        reg.equilibrate(&mut a, &d, 0.05).unwrap();
        reg.write(&mut a, &d);
        let mut b = mk();
        prescribe_basis(&mut b, &basis, &d);
        let mut solver = EquilibriumSolver::new(&b).unwrap();
        let st = solver.solve_secant(&mut b, SECANT_TOL, 200).unwrap();
        assert!(st.converged && st.raised > 0, "{st:?}");
        let (ua, ub): (Vec<f64>, Vec<f64>) = (0..a.n_particles())
            .filter(|&p| a.roles()[p] == Role::Free)
            .flat_map(|p| {
                let (x, y) = (a.displacements()[p], b.displacements()[p]);
                [(x[0], y[0]), (x[1], y[1])]
            })
            .unzip();
        let diff = rel_diff(&ua, &ub);
        assert!(
            diff < 1e-5,
            "free displacements differ by {diff:e} of the largest"
        );
        assert!(
            reg.stats().factorisations > 1,
            "the accepted state is refactorised"
        );
    }

    /// Softening bonds: the secant rounds by low-rank terms on the last factor (the default) reach
    /// the equilibrium of a fresh factorisation every round, level after level (the same state of
    /// every bond, displacements within the tolerance of
    /// `secant_equilibrium_matches_the_bodys_own_secant_solve`), with fewer factorisations.
    #[test]
    fn secant_terms_reach_the_equilibrium_of_fresh_factorisations() {
        let params = PdParams {
            failure: Failure::FractureEnergy(2.0),
            bond_law: crate::pd::params::BondLaw::Bilinear {
                tensile_strength: 2.2e6,
            },
            ..PdParams::paper()
        };
        let (_, basis) = region(14, 10);
        let mut runs = Vec::new();
        for updates in [true, false] {
            let mut body = collared(14, 10, 3, &params);
            let mut reg = CondensedRegion::new(&body, 4, basis.clone(), Vec::new()).unwrap();
            reg.set_secant_updates(updates);
            let mut u = Vec::new();
            for level in 1..=6 {
                let d = boundary(0.5 + 0.25 * level as f64, 0.02);
                reg.equilibrate(&mut body, &d, 0.05).unwrap();
                reg.write(&mut body, &d);
                u.push(body.displacements().to_vec());
            }
            let s: Vec<f64> = (0..64).map(|k| reg.s(k / 8, k % 8)).collect();
            runs.push((u, body.state_vectors(), s, reg.stats()));
        }
        let (a, b) = (&runs[0], &runs[1]);
        assert!(!b.1.softened.is_empty(), "the test must soften bonds");
        assert_eq!(a.1.softened, b.1.softened, "the same bonds soften");
        let sm = rel_diff(&a.1.max_stretch, &b.1.max_stretch);
        assert!(sm < 1e-5, "largest stretches differ by {sm:e}");
        for (level, (ua, ub)) in a.0.iter().zip(&b.0).enumerate() {
            let (fa, fb): (Vec<f64>, Vec<f64>) = ua
                .iter()
                .zip(ub)
                .flat_map(|(x, y)| [(x[0], y[0]), (x[1], y[1])])
                .unzip();
            let diff = rel_diff(&fa, &fb);
            assert!(
                diff < 1e-5,
                "level {level}: displacements differ by {diff:e}"
            );
        }
        assert!(rel_diff(&a.2, &b.2) < 1e-5, "S {}", rel_diff(&a.2, &b.2));
        assert!(a.3.updates > 0, "the secant terms were used: {:?}", a.3);
        assert!(
            a.3.factorisations < b.3.factorisations,
            "{} factorisations with secant terms, {} without",
            a.3.factorisations,
            b.3.factorisations
        );
    }

    /// The free particles within `r` of the block's centre, and a load column pushing them
    /// down: −1/n N each (1 N in all per unit magnitude).
    fn centre_load(body: &PdBody, r: f64) -> (Vec<usize>, Vec<[f64; 2]>) {
        let x = body.positions();
        let n = x.len() as f64;
        let c = [
            x.iter().map(|p| p[0]).sum::<f64>() / n,
            x.iter().map(|p| p[1]).sum::<f64>() / n,
        ];
        let near: Vec<usize> = (0..body.n_particles())
            .filter(|&p| body.roles()[p] == Role::Free)
            .filter(|&p| (x[p][0] - c[0]).hypot(x[p][1] - c[1]) <= r)
            .collect();
        let mut f = vec![[0.0; 2]; body.n_particles()];
        for &p in &near {
            f[p][1] = -1.0 / near.len() as f64;
        }
        (near, f)
    }

    /// Load columns (module docs, docs/physics.md §5.11): G [D; λ] written into the body is the
    /// body's direct solve with the same embedded displacements and the force λ F on its
    /// particles; −S [D; λ] on the node columns is the bond force on the embedded particles
    /// summed by Nᵀ (the region carries the load to its nodes); S is symmetric; and after a
    /// dozen breaks the rank-1 updates of the load column equal a fresh condensation.
    #[test]
    fn a_region_with_a_load_column_is_the_direct_solve_and_its_nodal_forces() {
        let (mut body, basis) = region(14, 10);
        let h = 0.02;
        let (near, f) = centre_load(&body, 3.0 * body.params().spacing);
        assert!(near.len() > 10);
        let loaded = |body: &mut PdBody| {
            CondensedRegion::embedded(body, 4, basis.clone(), Vec::new(), vec![f.clone()], &[])
                .unwrap()
        };
        let mut reg = loaded(&mut body);
        assert_eq!(reg.n_cols(), 9);
        let mut d = boundary(0.5, h);
        d.push(-2e3);
        let check = |reg: &CondensedRegion, body: &PdBody| -> (f64, f64, f64) {
            let mut a = body.clone();
            prescribe_basis(&mut a, &basis, &d[..8]);
            reg.write(&mut a, &d);
            let mut b = body.clone();
            prescribe_basis(&mut b, &basis, &d[..8]);
            let lf: Vec<[f64; 2]> = f.iter().map(|v| [v[0] * d[8], v[1] * d[8]]).collect();
            b.set_external_forces(&lf).unwrap();
            let eq = EquilibriumSolver::new(&b).unwrap();
            eq.solve(&mut b).unwrap();
            let flat = |u: &[[f64; 2]]| -> Vec<f64> { u.iter().flat_map(|v| *v).collect() };
            let du = rel_diff(&flat(a.displacements()), &flat(b.displacements()));
            let want = embedded_nodal_forces(&eq, &b, &basis, 8);
            let mut got = [0.0; 8];
            reg.add_boundary_forces(&d, &mut got);
            let df = rel_diff(&got, &want);
            let smax = (0..81)
                .map(|k| reg.s(k / 9, k % 9).abs())
                .fold(0.0, f64::max);
            let asym = (0..81)
                .map(|k| (reg.s(k / 9, k % 9) - reg.s(k % 9, k / 9)).abs())
                .fold(0.0, f64::max)
                / smax;
            (du, df, asym)
        };
        let (du, df, asym) = check(&reg, &body);
        eprintln!("load column: u {du:.2e}, −S D {df:.2e}, asym {asym:.2e}");
        assert!(du < 1e-11, "u {du}");
        assert!(df < 1e-9, "nodal forces {df}");
        assert!(asym < 1e-9, "asym {asym}");
        // A dozen breaks by rank-1 updates, then a fresh region on the same bonds.
        let n = reg.watched.len();
        for b in (0..n).step_by(n / 12) {
            let s = reg.watched[b].spring;
            assert!(body.break_bond(s.i, s.j));
            reg.apply_break(&mut body, b).unwrap();
        }
        assert_eq!(reg.stats().factorisations, 1, "no refactor expected");
        let fresh = loaded(&mut body);
        assert_same_condensation(&reg, &fresh);
        let (du, df, _) = check(&reg, &body);
        assert!(
            du < 1e-9 && df < 1e-8,
            "after the breaks: u {du}, nodal forces {df}"
        );
    }

    #[test]
    fn rank_one_updates_match_a_fresh_factorisation() {
        let (mut body, basis) = region(14, 10);
        let mut reg = CondensedRegion::new(&body, 4, basis.clone(), Vec::new()).unwrap();
        // Break a dozen watched bonds spread over the list, a free–embedded one among them.
        let n = reg.watched.len();
        let mut picked = 0;
        for b in (0..n).step_by(n / 12) {
            let s = reg.watched[b].spring;
            assert!(body.break_bond(s.i, s.j));
            reg.apply_break(&mut body, b).unwrap();
            picked += 1;
        }
        assert_eq!(reg.stats().updates, picked);
        assert_eq!(reg.stats().factorisations, 1, "no refactor expected");
        let fresh = CondensedRegion::new(&body, 4, basis, Vec::new()).unwrap();
        assert_same_condensation(&reg, &fresh);
        // The stretches of the bonds still intact, and the watch's bounds on their rows.
        let d = boundary(1.0, 0.02);
        let (got, want) = (reg.stretches(&d), fresh.stretches(&d));
        let alive: Vec<f64> = got.iter().copied().filter(|v| v.is_finite()).collect();
        assert_eq!(alive.len(), want.len());
        assert!(rel_diff(&alive, &want) < 1e-9);
        let bounds: Vec<f64> = reg
            .watched
            .iter()
            .zip(&reg.a_norm)
            .filter(|(w, _)| w.alive)
            .map(|(_, &n)| n)
            .collect();
        for (b, n) in bounds.iter().zip(&fresh.a_norm) {
            assert!(*b >= n * (1.0 - 1e-12), "bound {b} below the norm {n}");
        }
        // At the updated solution the residual of the body's actual bonds vanishes.
        for p in 0..body.n_particles() {
            if body.roles()[p] == Role::Embedded {
                let mut u = [0.0; 2];
                for &(q, slot, w) in &reg.basis {
                    if q == p {
                        u[0] += w * d[2 * slot];
                        u[1] += w * d[2 * slot + 1];
                    }
                }
                body.set_prescribed(p, u);
            }
        }
        reg.write(&mut body, &d);
        let r = reg.residuals(&body).unwrap();
        assert!(r.linear < 1e-10, "residual {}", r.linear);
    }

    #[test]
    fn watch_breaks_exactly_what_evaluating_every_bond_breaks() {
        let (body0, basis) = region(16, 12);
        let mut runs = Vec::new();
        for watch in [true, false] {
            let mut body = body0.clone();
            let mut reg = CondensedRegion::new(&body, 4, basis.clone(), Vec::new()).unwrap();
            reg.set_watch(watch);
            let mut per_step = Vec::new();
            for n in 0..600 {
                let t = n as f64 / 600.0 * (1.0 + 0.05 * (n as f64 * 0.7).sin());
                per_step.push(
                    reg.equilibrate(&mut body, &boundary(t, 0.05), 0.05)
                        .unwrap(),
                );
            }
            runs.push((
                per_step,
                body.state_vectors().broken,
                reg.g.clone(),
                reg.stats(),
            ));
        }
        let (a, b) = (&runs[0], &runs[1]);
        assert!(a.0.iter().sum::<usize>() > 10, "the test must break bonds");
        assert_eq!(a.0, b.0);
        assert_eq!(a.1, b.1);
        assert!(
            a.2 == b.2,
            "G differs between the watch and the full evaluation"
        );
        assert!(
            a.3.skipped > 100,
            "the watch skipped only {} steps",
            a.3.skipped
        );
        assert_eq!(b.3.skipped, 0);
    }

    #[test]
    fn restore_replays_the_log_bit_for_bit() {
        let (mut body, basis) = region(14, 10);
        let mut reg = CondensedRegion::new(&body, 4, basis.clone(), Vec::new()).unwrap();
        let mut t = 0.0;
        while reg.stats().breaks < 5 {
            t += 0.01;
            reg.equilibrate(&mut body, &boundary(t, 0.05), 0.05)
                .unwrap();
        }
        assert_eq!(reg.stats().factorisations, 1);
        let log = reg.update_log();
        assert!(!log.is_empty());
        // A fresh body (as a restart builds it) with the run's state put back.
        let (mut fresh, _) = region(14, 10);
        fresh.restore_state(&body.state_vectors()).unwrap();
        let back = CondensedRegion::restore(&mut fresh, 4, basis, Vec::new(), &log).unwrap();
        assert!(back.g == reg.g && back.s == reg.s && back.a_norm == reg.a_norm);
        assert_eq!(back.update_log(), log);
        // A log naming an intact bond is refused.
        let w = back.watched.iter().find(|w| w.alive).unwrap().spring;
        assert!(CondensedRegion::restore(
            &mut fresh,
            4,
            reg.basis.clone(),
            Vec::new(),
            &[[w.i, w.j]]
        )
        .is_err());
    }
}
