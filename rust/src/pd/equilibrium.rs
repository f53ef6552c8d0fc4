//! The linearised PD substructure at static equilibrium, and its condensation to a superelement
//! (docs/physics.md §5.7).
//!
//! Between bond breaks a body's linearised bonds ([`LinearBonds`](super::LinearBonds): the pair force on `i` is
//! k (n·(u_j − u_i)) n) are a linear spring network. Its particle DOFs split by role (§5.3) into
//! free (f, the unknowns), embedded (e, prescribed by the master, u_e = N D_b) and fixed (u = 0 in
//! the coupled model; any prescribed value here). Static equilibrium of the free particles is
//!
//! ```text
//! K_ff u_f = f_ext − K_fe u_e − K_fx u_x,
//! ```
//!
//! solved here with a sparse LLᵀ factorisation of K_ff (faer). With the embedding N of the
//! embedded DOFs on a set of boundary columns D_b, the substructure condenses to
//! G = −K_ff⁻¹ K_fe N (u_f = G D_b) and S = Nᵀ (K_ee + K_ef G) N (the stiffness the region adds to
//! the master: the bond forces on the embedded particles sum to −S D_b), [`Superelement`].
//!
//! **Singular particles** (docs/physics.md §5.7, "A particle that loses its last bond"): a free
//! particle that no path of intact bonds ties to a prescribed particle (no bond left, or a
//! fragment cut loose) is *detached*: its DOFs leave the system and its displacement is left as
//! it is (it carries no force). A particle whose own bonds leave a direction without stiffness
//! (one bond, or collinear ones) gets a weak spring of [`WEAK_SPRING`] × the median diagonal of
//! K_ff in that direction only; if K_ff is still not positive definite, every free particle that
//! lost a bond gets it on both DOFs, the rule of the independent reference
//! `pdnsm_rs.quasistatic`. [`EquilibriumSolver::residuals`] measures the residual of the
//! equations *without* that spring, so its effect is visible, never hidden.
//!
//! **Broken bonds.** The solver is built from the body's intact bonds. After bonds break,
//! [`EquilibriumSolver::refactor`] re-reads them and refactors; it keeps the symbolic analysis
//! when the set of unknowns has not changed (the pattern holds every bond, intact or not). The
//! rank-1 updates of G and S between factorisations are [`condensed`](super::condensed)'s.
//!
//! `pd` knows nothing of the coupling: the embedding enters as a generic column basis
//! ([`EquilibriumSolver::condense`]).

use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};

use super::body::PdBody;
use super::held::{HOLD_X, HOLD_Y};
use super::params::Role;
use crate::{Error, Result};

/// The weak spring to ground on the DOFs of free particles that lost a bond, relative to the
/// median diagonal of K_ff (the value of `pdnsm_rs.quasistatic`).
pub const WEAK_SPRING: f64 = 1e-10;

/// Where a particle's two DOFs sit in the partition (docs/physics.md §5.3, §5.7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DofClass {
    /// A free particle with at least one intact bond: unknowns 2r, 2r + 1 of K_ff.
    Free(usize),
    /// An embedded particle: rows 2r, 2r + 1 of the embedding basis.
    Embedded(usize),
    /// A fixed particle (its prescribed displacement enters the right-hand side of `solve`).
    Fixed,
    /// A free particle without an intact bond: not in the system.
    Detached,
}

/// One intact bond, linearised: force on `i` is k (n·(u_j − u_i)) n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Spring {
    pub(super) i: usize,
    pub(super) j: usize,
    pub(super) k: f64,
    pub(super) n: [f64; 2],
    pub(super) len: f64,
}

impl Spring {
    /// The 2×2 block k n nᵀ.
    #[inline]
    pub(super) fn block(&self) -> [[f64; 2]; 2] {
        let (k, n) = (self.k, self.n);
        [
            [k * n[0] * n[0], k * n[0] * n[1]],
            [k * n[1] * n[0], k * n[1] * n[1]],
        ]
    }
}

/// A weak spring to ground: the free rank it holds and its direction (None: both DOFs).
pub type WeakSpring = (usize, Option<[f64; 2]>);

/// [`EquilibriumSolver::read_bonds`]: the intact springs, whether each particle lost a bond, and
/// the particle pairs of every bond.
pub(super) type BondRead = (Vec<Spring>, Vec<bool>, Vec<(usize, usize)>);

/// Sizes and cost of the latest factorisation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FactorStats {
    /// Unknowns (free DOFs).
    pub n_free_dofs: usize,
    /// Stored non-zeros of K_ff (lower triangle, explicit zeros of broken bonds included).
    pub nnz_lower: usize,
    /// DOFs with the weak spring.
    pub n_weak_dofs: usize,
    /// Detached free particles.
    pub n_detached: usize,
    /// Wall time of the symbolic analysis (s; 0 when it was reused).
    pub symbolic_seconds: f64,
    /// Wall time of the numeric factorisation (s).
    pub numeric_seconds: f64,
    /// Numeric factorisations so far (construction included).
    pub factorisations: usize,
    /// Symbolic analyses so far.
    pub symbolic_analyses: usize,
}

/// What one secant solve of a softening body did ([`EquilibriumSolver::solve_secant`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SecantStats {
    /// Linear solves (one per iteration).
    pub iterations: usize,
    /// Refactorisations (one per iteration that changed a bond).
    pub refactorisations: usize,
    /// Bond raises of the largest stretch, summed over the iterations.
    pub raised: usize,
    /// Bonds broken (s ≥ s1).
    pub broken: usize,
    /// Whether the last iteration's largest raise was within the tolerance.
    pub converged: bool,
}

/// Residuals of the free particles' equations at a displacement field (relative to the PD
/// body-force scale, issue 13 item 1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Residuals {
    /// max over free DOFs of |b| of the linearised bonds (+ external force), divided by `scale`.
    pub linear: f64,
    /// The same with the full nonlinear pair force k (1 − |ξ|/|ξ + η|)(ξ + η), bonds as they
    /// are (none is broken by the evaluation).
    pub nonlinear: f64,
    /// max over all DOFs of all particles of |b| of the linearised bonds (+ external), N/m³.
    pub scale: f64,
}

/// A PD substructure condensed on a set of boundary columns (docs/physics.md §5.7):
/// u_f = G D_b, and the bond forces f_e on the embedded particles, summed on the columns, are
/// Nᵀ f_e = −S D_b.
#[derive(Debug, Clone)]
pub struct Superelement {
    /// G = −K_ff⁻¹ K_fe N, n_free_dofs × n_cols.
    pub(super) g: Mat<f64>,
    /// S = Nᵀ (K_ee + K_ef G) N, n_cols × n_cols (not symmetrised).
    pub(super) s: Mat<f64>,
}

impl Superelement {
    /// Number of boundary columns.
    pub fn n_cols(&self) -> usize {
        self.s.ncols()
    }

    /// Entry (r, c) of G (r a free DOF 2·rank + component).
    pub fn g(&self, r: usize, c: usize) -> f64 {
        self.g[(r, c)]
    }

    /// Entry (a, b) of S.
    pub fn s(&self, a: usize, b: usize) -> f64 {
        self.s[(a, b)]
    }

    /// u_f = G d, per free rank.
    pub fn free_displacements(&self, d: &[f64]) -> Vec<[f64; 2]> {
        let nf = self.g.nrows();
        let mut u = vec![0.0; nf];
        for (c, &dc) in d.iter().enumerate().take(self.g.ncols()) {
            for (r, v) in u.iter_mut().enumerate() {
                *v += self.g[(r, c)] * dc;
            }
        }
        u.chunks(2).map(|p| [p[0], p[1]]).collect()
    }

    /// S d: the stiffness force of the region on the columns (the bond forces on the embedded
    /// particles, summed by Nᵀ, are −S d).
    pub fn stiffness_force(&self, d: &[f64]) -> Vec<f64> {
        let m = self.s.nrows();
        (0..m)
            .map(|a| (0..m).map(|b| self.s[(a, b)] * d[b]).sum())
            .collect()
    }
}

/// The linearised substructure of a [`PdBody`] with K_ff factorised (module docs).
#[derive(Debug, Clone)]
pub struct EquilibriumSolver {
    /// Partition per particle.
    class: Vec<DofClass>,
    /// Held components per particle (the body's, at the last factorisation): identity rows of
    /// K_ff (docs/physics.md §5.11).
    held: Vec<u8>,
    /// Particle of each free rank.
    free: Vec<usize>,
    /// Particle of each embedded rank.
    embedded: Vec<usize>,
    /// Intact bonds.
    springs: Vec<Spring>,
    /// Weak spring (N/m) and the free ranks that carry it, with its direction (None: both).
    eps: f64,
    weak: Vec<WeakSpring>,
    /// Free–free particle pairs of the sparsity pattern (the intact bonds at the last symbolic
    /// analysis).
    pattern: Vec<(usize, usize)>,
    symbolic: SymbolicLlt<usize>,
    /// The factor of K_ff (always present once `new` returned).
    llt: Option<Llt<usize, f64>>,
    stats: FactorStats,
}

/// The partition (docs/physics.md §5.7): free ranks for the free particles that an intact path
/// of bonds ties to a prescribed (embedded or fixed) particle; embedded ranks; the rest. A free
/// particle without such a path (no bond left, or a fragment cut loose from every prescribed
/// particle) is *detached*: its equations are singular (any rigid motion solves them) and it
/// carries no force, so it leaves the system.
fn partition(
    roles: &[Role],
    held: &[u8],
    springs: &[Spring],
) -> (Vec<DofClass>, Vec<usize>, Vec<usize>) {
    let np = roles.len();
    // Union–find over free particles joined by intact free–free bonds.
    let mut parent: Vec<usize> = (0..np).collect();
    fn root(parent: &mut [usize], mut a: usize) -> usize {
        while parent[a] != a {
            parent[a] = parent[parent[a]];
            a = parent[a];
        }
        a
    }
    for s in springs {
        if roles[s.i] == Role::Free && roles[s.j] == Role::Free {
            let (a, b) = (root(&mut parent, s.i), root(&mut parent, s.j));
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut anchored = vec![false; np];
    // A particle with a held DOF is prescribed in that DOF: it anchors its fragment (§5.11).
    for p in 0..np {
        if roles[p] == Role::Free && held[p] != 0 {
            let r = root(&mut parent, p);
            anchored[r] = true;
        }
    }
    for s in springs {
        for (p, q) in [(s.i, s.j), (s.j, s.i)] {
            if roles[p] == Role::Free && roles[q] != Role::Free {
                let r = root(&mut parent, p);
                anchored[r] = true;
            }
        }
    }
    let (mut free, mut embedded) = (Vec::new(), Vec::new());
    let class = (0..np)
        .map(|p| match roles[p] {
            Role::Free if anchored[root(&mut parent, p)] => {
                free.push(p);
                DofClass::Free(free.len() - 1)
            }
            Role::Free => DofClass::Detached,
            Role::Embedded => {
                embedded.push(p);
                DofClass::Embedded(embedded.len() - 1)
            }
            Role::Fixed => DofClass::Fixed,
        })
        .collect();
    (class, free, embedded)
}

/// Particles `p` whose own bonds leave a direction without stiffness (one bond, or collinear
/// ones: the 2×2 sum B = Σ k n nᵀ has λ_min ≤ 1e-8 λ_max): the unit null direction of each.
///
/// A particle with one held component hangs in the other if its bonds give that one no
/// stiffness; one with both held never hangs (docs/physics.md §5.11).
fn hanging_directions(
    class: &[DofClass],
    held: &[u8],
    springs: &[Spring],
) -> Vec<(usize, [f64; 2])> {
    let mut b = vec![[0.0f64; 3]; class.len()];
    for s in springs {
        let bl = s.block();
        for p in [s.i, s.j] {
            b[p][0] += bl[0][0];
            b[p][1] += bl[0][1];
            b[p][2] += bl[1][1];
        }
    }
    let mut out = Vec::new();
    for (p, c) in class.iter().enumerate() {
        let DofClass::Free(r) = *c else { continue };
        let [a, o, d] = b[p];
        match held[p] {
            0 => {}
            HOLD_X | HOLD_Y => {
                // The unheld component's own stiffness.
                let (kf, dir) = if held[p] == HOLD_X {
                    (d, [0.0, 1.0])
                } else {
                    (a, [1.0, 0.0])
                };
                if kf <= 1e-8 * (a + d) {
                    out.push((r, dir));
                }
                continue;
            }
            _ => continue,
        }
        let (m, h) = (0.5 * (a + d), (0.25 * (a - d) * (a - d) + o * o).sqrt());
        let (lmax, lmin) = (m + h, m - h);
        if lmin <= 1e-8 * lmax {
            // Eigenvector of λ_min.
            let v = if o.abs() > 1e-300 {
                [lmin - d, o]
            } else if a <= d {
                [1.0, 0.0]
            } else {
                [0.0, 1.0]
            };
            let n = v[0].hypot(v[1]);
            out.push((r, [v[0] / n, v[1] / n]));
        }
    }
    out
}

/// Forces (N) of the linearised bonds on every particle at displacements `u`.
fn linear_forces(springs: &[Spring], u: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut f = vec![[0.0; 2]; u.len()];
    for s in springs {
        let e = s.n[0] * (u[s.j][0] - u[s.i][0]) + s.n[1] * (u[s.j][1] - u[s.i][1]);
        for c in 0..2 {
            f[s.i][c] += s.k * e * s.n[c];
            f[s.j][c] -= s.k * e * s.n[c];
        }
    }
    f
}

/// Forces (N) of the full nonlinear pair force of the same bonds at displacements `u`:
/// k (1 − |ξ|/|ξ + η|)(ξ + η) on `i`, the kernel's c (1/|ξ| − 1/|ξ + η|)(ξ + η) times V
/// with k = V c/|ξ| (docs/physics.md §1.1). No bond breaks.
fn nonlinear_forces(springs: &[Spring], u: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut f = vec![[0.0; 2]; u.len()];
    for s in springs {
        let d = [
            s.n[0] * s.len + u[s.j][0] - u[s.i][0],
            s.n[1] * s.len + u[s.j][1] - u[s.i][1],
        ];
        let t = s.k * (1.0 - s.len / d[0].hypot(d[1]));
        for c in 0..2 {
            f[s.i][c] += t * d[c];
            f[s.j][c] -= t * d[c];
        }
    }
    f
}

/// Residuals of the free particles' equilibrium at the body's displacements (issue 13 item 1,
/// docs/physics.md §5.7): the largest |b| (N/m³) of a free DOF, of the linearised bonds and of the
/// full nonlinear pair force, relative to the largest |b| of the linearised bonds over every DOF
/// of the body (the PD body-force scale of `iterate_to_tolerance`). External forces count; the
/// bonds are the body's as they are now. The weak spring is not part of these equations. Any
/// body, whatever its solver: under ADR it measures how far the body is from equilibrium.
pub fn residuals(body: &PdBody) -> Result<Residuals> {
    let u = body.displacements();
    let (springs, ..) = EquilibriumSolver::read_bonds(body, &[])?;
    let mut lin = linear_forces(&springs, u);
    let mut nl = nonlinear_forces(&springs, u);
    if let Some(ext) = EquilibriumSolver::external_forces(body) {
        for p in 0..u.len() {
            for c in 0..2 {
                lin[p][c] += ext[p][c];
                nl[p][c] += ext[p][c];
            }
        }
    }
    let amax = |v: &[f64; 2]| v[0].abs().max(v[1].abs());
    let scale = lin.iter().map(amax).fold(0.0, f64::max);
    let (mut rl, mut rn) = (0.0f64, 0.0f64);
    // A held component's force is its reaction, not a residual (docs/physics.md §5.11).
    let unheld = |v: &[f64; 2], m: u8| -> f64 {
        let x = if m & HOLD_X == 0 { v[0].abs() } else { 0.0 };
        let y = if m & HOLD_Y == 0 { v[1].abs() } else { 0.0 };
        x.max(y)
    };
    let held = body.held();
    for (p, role) in body.roles().iter().enumerate() {
        if *role == Role::Free {
            rl = rl.max(unheld(&lin[p], held[p]));
            rn = rn.max(unheld(&nl[p], held[p]));
        }
    }
    let rel = |r: f64| {
        if scale > 0.0 {
            r / scale
        } else if r == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    };
    Ok(Residuals {
        linear: rel(rl),
        nonlinear: rel(rn),
        scale: scale / body.vol,
    })
}

/// The force (N) that holds each particle's held components at the body's displacements, of
/// its linearised intact bonds: −(bond force + external force) on a held component, 0
/// elsewhere (docs/physics.md §5.11). At the solution of the equilibrium solver these are the
/// supports' and load points' reactions (the relaxation's own are
/// [`PdBody::held_reactions`], from its latest force pass).
pub fn held_reactions(body: &PdBody) -> Result<Vec<[f64; 2]>> {
    let (springs, ..) = EquilibriumSolver::read_bonds(body, &[])?;
    let mut f = linear_forces(&springs, body.displacements());
    if let Some(ext) = EquilibriumSolver::external_forces(body) {
        for (fp, e) in f.iter_mut().zip(&ext) {
            fp[0] += e[0];
            fp[1] += e[1];
        }
    }
    let held = body.held();
    Ok(f.iter()
        .zip(held)
        .map(|(fp, &m)| {
            let r = |c: usize| if m & (1 << c) != 0 { -fp[c] } else { 0.0 };
            [r(0), r(1)]
        })
        .collect())
}

fn faer_error(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::InvalidInput(format!("equilibrium solver: {what}: {e:?}"))
}

impl EquilibriumSolver {
    /// Assemble the body's intact linearised bonds, partition the particles by role and factor
    /// K_ff. Refused for the paper-literal bond factor (no symmetric linearisation) and for a body
    /// without a free particle that has a bond; an error if K_ff is not positive definite.
    pub fn new(body: &PdBody) -> Result<EquilibriumSolver> {
        Self::with_revived(body, &[])
    }

    /// [`EquilibriumSolver::new`] with the bonds `revived` (broken in the body) counted as
    /// intact with their given springs: the solver as it was before they broke, the start of a
    /// replay of rank-1 updates on restart (`condensed`).
    pub(super) fn with_revived(body: &PdBody, revived: &[Spring]) -> Result<EquilibriumSolver> {
        let (springs, weak_p, all_pairs) = Self::read_bonds(body, revived)?;
        let (class, free, embedded) = partition(body.roles(), body.held(), &springs);
        if free.is_empty() {
            return Err(Error::InvalidInput(
                "equilibrium solver: the body has no free particle with an intact bond".into(),
            ));
        }
        let pattern = Self::free_pairs(&class, &all_pairs);
        let t0 = Instant::now();
        let lower = Self::lower_pattern(free.len(), &pattern);
        let n = 2 * free.len();
        let sym = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &lower)
            .map_err(|e| faer_error("pattern", e))?;
        let symbolic = SymbolicLlt::try_new(sym.symbolic(), Side::Lower)
            .map_err(|e| faer_error("symbolic analysis", e))?;
        let symbolic_seconds = t0.elapsed().as_secs_f64();
        let mut me = EquilibriumSolver {
            class,
            held: body.held().to_vec(),
            free,
            embedded,
            springs,
            eps: 0.0,
            weak: Vec::new(),
            pattern,
            llt: None,
            symbolic,
            stats: FactorStats {
                symbolic_seconds,
                symbolic_analyses: 1,
                ..FactorStats::default()
            },
        };
        me.factor(&weak_p)?;
        Ok(me)
    }

    /// Re-read the body's bonds (after bonds broke) and refactor K_ff. The symbolic analysis is
    /// kept when the unknowns are the same (broken bonds become explicit zeros of the pattern);
    /// otherwise (a particle detached) it is redone. The body must be the one the solver was
    /// built from.
    pub fn refactor(&mut self, body: &PdBody) -> Result<()> {
        if body.n_particles() != self.class.len() {
            return Err(Error::InvalidInput(format!(
                "equilibrium solver: body has {} particles, the solver {}",
                body.n_particles(),
                self.class.len()
            )));
        }
        let (springs, weak_p, all_pairs) = Self::read_bonds(body, &[])?;
        let (class, free, embedded) = partition(body.roles(), body.held(), &springs);
        if free.is_empty() {
            return Err(Error::InvalidInput(
                "equilibrium solver: the body has no free particle with an intact bond".into(),
            ));
        }
        self.springs = springs;
        self.held = body.held().to_vec();
        if class != self.class {
            self.class = class;
            self.free = free;
            self.embedded = embedded;
            self.pattern = Self::free_pairs(&self.class, &all_pairs);
            let t0 = Instant::now();
            let lower = Self::lower_pattern(self.free.len(), &self.pattern);
            let n = 2 * self.free.len();
            let sym = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &lower)
                .map_err(|e| faer_error("pattern", e))?;
            self.symbolic = SymbolicLlt::try_new(sym.symbolic(), Side::Lower)
                .map_err(|e| faer_error("symbolic analysis", e))?;
            self.stats.symbolic_seconds = t0.elapsed().as_secs_f64();
            self.stats.symbolic_analyses += 1;
        } else {
            self.stats.symbolic_seconds = 0.0;
        }
        self.factor(&weak_p)
    }

    /// The intact bonds of the body as springs (with `revived` ones counted as intact), per
    /// particle whether it lost a bond (broken or pre-cut), and the particle pairs of every
    /// bond whatever its status.
    pub(super) fn read_bonds(body: &PdBody, revived: &[Spring]) -> Result<BondRead> {
        let lb = body.linear_bonds().map_err(|_| {
            Error::Unsupported(
                "equilibrium solver: bond_factor = \"paper\" has no symmetric linearisation".into(),
            )
        })?;
        let key = |i: usize, j: usize| (i.min(j), i.max(j));
        let revived: std::collections::HashMap<(usize, usize), Spring> =
            revived.iter().map(|s| (key(s.i, s.j), *s)).collect();
        let mut weak = vec![false; body.n_particles()];
        let mut springs = Vec::with_capacity(lb.i.len());
        let mut all = Vec::with_capacity(lb.i.len());
        for b in 0..lb.i.len() {
            let (i, j) = (lb.i[b], lb.j[b]);
            all.push((i, j));
            if lb.status[b] == 1 && lb.stiffness[b] != 0.0 {
                springs.push(Spring {
                    i,
                    j,
                    k: lb.stiffness[b],
                    n: lb.direction[b],
                    len: lb.length[b],
                });
            } else if let (3, Some(s)) = (lb.status[b], revived.get(&key(i, j))) {
                springs.push(*s);
            } else {
                weak[i] = true;
                weak[j] = true;
            }
        }
        Ok((springs, weak, all))
    }

    /// Free–free particle pairs (both free ranks) of the bonds `pairs`, sorted: the sparsity
    /// pattern, a function of the partition alone (every bond, intact or not, is in it), so that
    /// a solver rebuilt on restart from the same partition orders the factor the same way.
    fn free_pairs(class: &[DofClass], pairs: &[(usize, usize)]) -> Vec<(usize, usize)> {
        let mut p: Vec<(usize, usize)> = pairs
            .iter()
            .filter_map(|&(i, j)| match (class[i], class[j]) {
                (DofClass::Free(a), DofClass::Free(b)) => Some((a.min(b), a.max(b))),
                _ => None,
            })
            .collect();
        p.sort_unstable();
        p.dedup();
        p
    }

    /// Zero-valued lower-triangle entries of K_ff: every free particle's diagonal block and the
    /// blocks of the pattern pairs.
    fn lower_pattern(nfree: usize, pattern: &[(usize, usize)]) -> Vec<Triplet<usize, usize, f64>> {
        let mut t = Vec::with_capacity(3 * nfree + 4 * pattern.len());
        for r in 0..nfree {
            t.push(Triplet::new(2 * r, 2 * r, 0.0));
            t.push(Triplet::new(2 * r + 1, 2 * r, 0.0));
            t.push(Triplet::new(2 * r + 1, 2 * r + 1, 0.0));
        }
        for &(a, b) in pattern {
            // a < b: the block (b, a) is below the diagonal.
            for ra in 0..2 {
                for cb in 0..2 {
                    t.push(Triplet::new(2 * b + ra, 2 * a + cb, 0.0));
                }
            }
        }
        t
    }

    /// Assemble K_ff (lower triangle, on the stored pattern) with the weak spring on the free
    /// particles of `weak_p`, and factor it.
    fn factor(&mut self, weak_p: &[bool]) -> Result<()> {
        let nfree = self.free.len();
        let mut t = Self::lower_pattern(nfree, &self.pattern);
        let mut diag = vec![0.0; 2 * nfree];
        // A held DOF's row and column are the identity (docs/physics.md §5.11): its coupling
        // moves to the right-hand side, and its solution is its value to the bit.
        let held = self.held_dofs();
        for s in &self.springs {
            let bl = s.block();
            let (ci, cj) = (self.class[s.i], self.class[s.j]);
            for (p, q) in [(ci, cj), (cj, ci)] {
                let DofClass::Free(a) = p else { continue };
                for r in 0..2 {
                    for c in 0..=r {
                        if !held[2 * a + r] && !held[2 * a + c] {
                            t.push(Triplet::new(2 * a + r, 2 * a + c, bl[r][c]));
                        }
                    }
                    diag[2 * a + r] += bl[r][r];
                }
                if let DofClass::Free(b) = q {
                    if b < a {
                        for r in 0..2 {
                            for c in 0..2 {
                                if !held[2 * a + r] && !held[2 * b + c] {
                                    t.push(Triplet::new(2 * a + r, 2 * b + c, -bl[r][c]));
                                }
                            }
                        }
                    }
                }
            }
        }
        for (i, _) in held.iter().enumerate().filter(|(_, h)| **h) {
            t.push(Triplet::new(i, i, 1.0));
        }
        let mut sorted: Vec<f64> = diag
            .iter()
            .zip(&held)
            .filter(|(_, h)| !**h)
            .map(|(d, _)| *d)
            .collect();
        if sorted.is_empty() {
            sorted.push(0.0);
        }
        sorted.sort_by(f64::total_cmp);
        let med = sorted[sorted.len() / 2];
        self.eps = WEAK_SPRING * med;
        // First only the directions in which a particle hangs on collinear bonds; if K_ff is still
        // not positive definite (a mechanism spread over several particles), the rule of the
        // quasi-static reference: both DOFs of every free particle that lost a bond.
        let hanging: Vec<WeakSpring> = hanging_directions(&self.class, &self.held, &self.springs)
            .into_iter()
            .map(|(r, v)| (r, Some(v)))
            .collect();
        let lost: Vec<WeakSpring> = self
            .free
            .iter()
            .enumerate()
            .filter(|&(_, &p)| weak_p[p])
            .map(|(r, _)| (r, None))
            .collect();
        let n = 2 * nfree;
        let t0 = Instant::now();
        let mut last_err = None;
        for (attempt, weak) in [hanging, lost].into_iter().enumerate() {
            let mut tw = t.clone();
            for &(r, dir) in &weak {
                let e = self.eps;
                match dir {
                    Some(v) => {
                        tw.push(Triplet::new(2 * r, 2 * r, e * v[0] * v[0]));
                        tw.push(Triplet::new(2 * r + 1, 2 * r, e * v[1] * v[0]));
                        tw.push(Triplet::new(2 * r + 1, 2 * r + 1, e * v[1] * v[1]));
                    }
                    None => {
                        for i in [2 * r, 2 * r + 1] {
                            if !held[i] {
                                tw.push(Triplet::new(i, i, e));
                            }
                        }
                    }
                }
            }
            let kff = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &tw)
                .map_err(|e| faer_error("assembly", e))?;
            match Llt::try_new_with_symbolic(self.symbolic.clone(), kff.as_ref(), Side::Lower) {
                // The reference's rule is taken as it factorises (it holds every particle that
                // lost a bond; a fragment hinged on such particles is held by their springs).
                Ok(llt) if attempt == 1 || Self::holds(&llt, n, self.eps) => {
                    self.llt = Some(llt);
                    self.weak = weak;
                    self.stats.nnz_lower = kff.compute_nnz();
                    last_err = None;
                    break;
                }
                Ok(_) => {
                    last_err = Some(faer::sparse::linalg::LltError::Numeric(
                        faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot {
                            index: 0,
                        },
                    ))
                }
                Err(e) => last_err = Some(e),
            }
        }
        if let Some(e) = last_err {
            // Outside a run: step 0 (the caller knows its master step).
            return Err(Error::Instability {
                step: 0,
                message: format!(
                    "equilibrium solver: K_ff is not positive definite ({e:?}): a mechanism \
                     the weak spring does not hold"
                ),
            });
        }
        self.stats.numeric_seconds = t0.elapsed().as_secs_f64();
        self.stats.factorisations += 1;
        self.stats.n_free_dofs = n;
        self.stats.n_weak_dofs = self
            .weak
            .iter()
            .map(|w| if w.1.is_some() { 1 } else { 2 })
            .sum();
        self.stats.n_detached = self
            .class
            .iter()
            .filter(|c| **c == DofClass::Detached)
            .count();
        Ok(())
    }

    /// Per unknown (2·free rank + component): whether it is a held DOF (an identity row).
    fn held_dofs(&self) -> Vec<bool> {
        let mut h = vec![false; 2 * self.free.len()];
        for (r, &p) in self.free.iter().enumerate() {
            h[2 * r] = self.held[p] & HOLD_X != 0;
            h[2 * r + 1] = self.held[p] & HOLD_Y != 0;
        }
        h
    }

    /// Whether component `c` of particle `p` is held.
    #[inline]
    pub(super) fn is_held(&self, p: usize, c: usize) -> bool {
        self.held[p] & (1 << c) != 0
    }

    /// Whether a factor of K_ff holds every mode: a mechanism that rounding left with a tiny
    /// positive pivot (a fragment hinged on one particle, say) passes the factorisation but not
    /// this test. One step of inverse iteration from a fixed, generic vector b: x = K⁻¹ b is then
    /// dominated by the softest mode, and its Rayleigh quotient xᵀb / xᵀx bounds λ_min from
    /// above. Below a tenth of the weak spring, some mode is held by rounding alone.
    fn holds(llt: &Llt<usize, f64>, n: usize, eps: f64) -> bool {
        let mut x = Mat::<f64>::zeros(n, 1);
        for i in 0..n {
            x[(i, 0)] = 1.0 + 0.5 * (1.7 * i as f64).sin();
        }
        let b: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
        llt.solve_in_place(x.as_mut());
        let (mut xb, mut xx) = (0.0, 0.0);
        for (i, bi) in b.iter().enumerate() {
            let v = x[(i, 0)];
            if !v.is_finite() {
                return false;
            }
            xb += v * bi;
            xx += v * v;
        }
        xx > 0.0 && xb / xx > 0.1 * eps
    }

    /// The springs of the latest factorisation (the body's intact bonds then).
    pub(super) fn springs(&self) -> &[Spring] {
        &self.springs
    }

    /// Solve K_ff x = rhs in place with the latest factor (rhs: n_free_dofs × m).
    pub(super) fn solve_columns(&self, rhs: &mut Mat<f64>) {
        self.solve_in_place(rhs);
    }

    /// Write displacements `u` (2 per free rank) into the body's free particles.
    pub(super) fn write_free(&self, body: &mut PdBody, u: &[f64]) {
        body.u_view.take();
        for (r, &p) in self.free.iter().enumerate() {
            let ij = body.pidx(p);
            PdBody::put(&mut body.u, ij, [u[2 * r], u[2 * r + 1]]);
        }
    }

    /// Sizes and timings of the latest factorisation.
    pub fn stats(&self) -> FactorStats {
        self.stats
    }

    /// Non-zeros of the Cholesky factor L (its values: 8 bytes each, plus 4–8 bytes of row
    /// index), from a symbolic analysis of the current pattern: for memory reports, not cheap.
    pub fn factor_nnz(&self) -> usize {
        let n = 2 * self.free.len();
        let Ok(pattern) = SparseColMat::<usize, f64>::try_new_from_triplets(
            n,
            n,
            &Self::lower_pattern(self.free.len(), &self.pattern),
        ) else {
            return 0;
        };
        faer::sparse::linalg::cholesky::factorize_symbolic_cholesky(
            pattern.symbolic(),
            Side::Lower,
            Default::default(),
            Default::default(),
        )
        .map_or(0, |l| l.len_val())
    }

    /// The partition of every particle.
    pub fn classes(&self) -> &[DofClass] {
        &self.class
    }

    /// The particle of each free rank (the unknowns 2r, 2r + 1).
    pub fn free_particles(&self) -> &[usize] {
        &self.free
    }

    /// The particle of each embedded rank (the rows 2r, 2r + 1 of an embedding basis).
    pub fn embedded_particles(&self) -> &[usize] {
        &self.embedded
    }

    /// The weak spring in use (N/m) and the free ranks that carry it, each with its direction
    /// (None: on both DOFs).
    pub fn weak_spring(&self) -> (f64, &[WeakSpring]) {
        (self.eps, &self.weak)
    }

    /// The vector a_b of intact bond `(p, q)` on the free DOFs (n on p, −n on q, 0 on a
    /// prescribed end), so that breaking it changes K_ff by −k_b a_b a_bᵀ: the seam of a
    /// Sherman–Morrison update. Returns (k_b, the nonzero entries (DOF, value)); None if the two
    /// particles share no intact bond.
    pub fn bond_vector(&self, p: usize, q: usize) -> Option<(f64, Vec<(usize, f64)>)> {
        let s = self
            .springs
            .iter()
            .find(|s| (s.i, s.j) == (p, q) || (s.i, s.j) == (q, p))?;
        let mut a = Vec::new();
        for (end, sign) in [(s.i, 1.0), (s.j, -1.0)] {
            if let DofClass::Free(r) = self.class[end] {
                // A held component is not an unknown (its row of K_ff is the identity).
                for c in 0..2 {
                    if !self.is_held(end, c) {
                        a.push((2 * r + c, sign * s.n[c]));
                    }
                }
            }
        }
        Some((s.k, a))
    }

    /// Solve K_ff x = rhs in place (rhs: n_free_dofs × m, column-major).
    fn solve_in_place(&self, rhs: &mut Mat<f64>) {
        if let Some(llt) = &self.llt {
            llt.solve_in_place(rhs.as_mut());
        }
    }

    /// Right-hand side f_ext − K_fp u_p (one column) for prescribed displacements per particle
    /// (only non-free entries are read) and external forces per particle (N).
    ///
    /// A held component's row is the identity: its entry is its value u; the other rows move
    /// the held components' coupling to the right (docs/physics.md §5.11).
    fn rhs(&self, u: &[[f64; 2]], ext: Option<&[[f64; 2]]>) -> Mat<f64> {
        let mut b = Mat::<f64>::zeros(2 * self.free.len(), 1);
        if let Some(f) = ext {
            for (r, &p) in self.free.iter().enumerate() {
                b[(2 * r, 0)] += f[p][0];
                b[(2 * r + 1, 0)] += f[p][1];
            }
        }
        for s in &self.springs {
            let bl = s.block();
            for (a, q) in [(s.i, s.j), (s.j, s.i)] {
                let DofClass::Free(r) = self.class[a] else {
                    continue;
                };
                if matches!(self.class[q], DofClass::Embedded(_) | DofClass::Fixed) {
                    // −K_aq u_q = +k n nᵀ u_q.
                    for c in 0..2 {
                        b[(2 * r + c, 0)] += bl[c][0] * u[q][0] + bl[c][1] * u[q][1];
                    }
                } else if self.held[q] != 0 || self.held[a] != 0 {
                    // −K_aq u_q on q's held components (q free), −K_aa u_a on a's own.
                    for c in 0..2 {
                        for k in 0..2 {
                            if self.is_held(q, k) {
                                b[(2 * r + c, 0)] += bl[c][k] * u[q][k];
                            }
                            if self.is_held(a, k) {
                                b[(2 * r + c, 0)] -= bl[c][k] * u[a][k];
                            }
                        }
                    }
                }
                if matches!(self.class[q], DofClass::Embedded(_) | DofClass::Fixed)
                    && self.held[a] != 0
                {
                    for c in 0..2 {
                        for k in 0..2 {
                            if self.is_held(a, k) {
                                b[(2 * r + c, 0)] -= bl[c][k] * u[a][k];
                            }
                        }
                    }
                }
            }
        }
        for (r, &p) in self.free.iter().enumerate() {
            for c in 0..2 {
                if self.is_held(p, c) {
                    b[(2 * r + c, 0)] = u[p][c];
                }
            }
        }
        b
    }

    /// Equilibrium displacements of the free ranks for prescribed displacements of the non-free
    /// particles (`prescribed`, one per particle; free entries are ignored) and no external force.
    pub fn free_displacements(&self, prescribed: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        if prescribed.len() != self.class.len() {
            return Err(Error::InvalidInput(format!(
                "equilibrium solver: {} displacements for {} particles",
                prescribed.len(),
                self.class.len()
            )));
        }
        let mut b = self.rhs(prescribed, None);
        self.solve_in_place(&mut b);
        Ok((0..self.free.len())
            .map(|r| [b[(2 * r, 0)], b[(2 * r + 1, 0)]])
            .collect())
    }

    /// u_f = −K_ff⁻¹ K_fe u_e for the embedded displacements `u_e` (one per embedded rank), the
    /// fixed particles at rest: per free rank.
    pub fn solve_embedded(&self, u_e: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        if u_e.len() != self.embedded.len() {
            return Err(Error::InvalidInput(format!(
                "equilibrium solver: {} embedded displacements for {} embedded particles",
                u_e.len(),
                self.embedded.len()
            )));
        }
        let mut u = vec![[0.0; 2]; self.class.len()];
        for (r, &p) in self.embedded.iter().enumerate() {
            u[p] = u_e[r];
        }
        self.free_displacements(&u)
    }

    /// Solve for the body's free particles with its current prescribed displacements (embedded
    /// and fixed) and external forces, and write the result into the body. Detached particles
    /// keep their displacement; the ADR state (velocities, force history) and the force
    /// densities of the latest bond pass are left as they are.
    pub fn solve(&self, body: &mut PdBody) -> Result<()> {
        self.check_body(body)?;
        let u = body.displacements().to_vec();
        let ext = Self::external_forces(body);
        let mut b = self.rhs(&u, ext.as_deref());
        self.solve_in_place(&mut b);
        body.u_view.take();
        for (r, &p) in self.free.iter().enumerate() {
            let ij = body.pidx(p);
            PdBody::put(&mut body.u, ij, [b[(2 * r, 0)], b[(2 * r + 1, 0)]]);
        }
        Ok(())
    }

    /// Static equilibrium of a softening body by secant iteration (docs/physics.md §1.7,
    /// decisions.md "Softening bonds at equilibrium"): solve with every bond's secant stiffness
    /// c (1 − d), raise the largest stretch of the bonds past it (irreversible; break at s1),
    /// refactor, and again, until no bond's largest stretch rises by more than `tol` (s1 − s0)
    /// or `max_iter` solves. A brittle body is one plain [`EquilibriumSolver::solve`].
    pub fn solve_secant(
        &mut self,
        body: &mut PdBody,
        tol: f64,
        max_iter: usize,
    ) -> Result<SecantStats> {
        let mut st = SecantStats::default();
        loop {
            self.solve(body)?;
            st.iterations += 1;
            let (raised, broken, largest) = body.update_softening();
            st.raised += raised;
            st.broken += broken;
            if raised + broken == 0 || largest <= tol {
                st.converged = true;
                // The accepted state's secants (and compression) in the factor.
                if raised + broken > 0 {
                    self.refactor(body)?;
                    st.refactorisations += 1;
                }
                return Ok(st);
            }
            if st.iterations >= max_iter {
                return Ok(st);
            }
            self.refactor(body)?;
            st.refactorisations += 1;
        }
    }

    fn check_body(&self, body: &PdBody) -> Result<()> {
        if body.n_particles() != self.class.len() {
            return Err(Error::InvalidInput(format!(
                "equilibrium solver: body has {} particles, the solver {}",
                body.n_particles(),
                self.class.len()
            )));
        }
        Ok(())
    }

    /// External forces (N) per particle, if the body has any.
    fn external_forces(body: &PdBody) -> Option<Vec<[f64; 2]>> {
        body.ext.as_ref().map(|e| {
            body.gather(e)
                .into_iter()
                .map(|v| [v[0] * body.vol, v[1] * body.vol])
                .collect()
        })
    }

    /// The bond forces (N) on each embedded particle (embedded order) of the linearised bonds at
    /// the body's displacements: the sign of [`PdBody::boundary_forces`], so that at the solution
    /// Σ Nᵀ f_e = −S D_b.
    pub fn reaction(&self, body: &PdBody) -> Result<Vec<[f64; 2]>> {
        self.check_body(body)?;
        let f = linear_forces(&self.springs, body.displacements());
        Ok(self.embedded.iter().map(|&p| f[p]).collect())
    }

    /// The right-hand sides of held values given per column (docs/physics.md §5.11): `entries`
    /// (particle, component, column, weight) say that held component (p, c) moves by w per unit
    /// of the column. Rows of unknowns: −K_fh P_h; rows of held DOFs: P_h (their identity rows),
    /// so that K_ff⁻¹ of it is the response to the columns (n_free_dofs × n_cols).
    pub(super) fn held_columns(
        &self,
        n_cols: usize,
        entries: &[(usize, usize, usize, f64)],
    ) -> Result<Mat<f64>> {
        let np = self.class.len();
        let mut v = vec![Vec::<(usize, usize, f64)>::new(); np];
        for &(p, c, col, w) in entries {
            if p >= np || c > 1 || col >= n_cols || !w.is_finite() {
                return Err(Error::InvalidInput(format!(
                    "equilibrium solver: held entry ({p}, {c}, {col}, {w}) outside {np} particles x {n_cols} columns or not finite"
                )));
            }
            if !self.is_held(p, c) || !matches!(self.class[p], DofClass::Free(_)) {
                return Err(Error::InvalidInput(format!(
                    "equilibrium solver: component {c} of particle {p} is not held"
                )));
            }
            v[p].push((c, col, w));
        }
        let mut b = Mat::<f64>::zeros(2 * self.free.len(), n_cols);
        for s in &self.springs {
            let bl = s.block();
            for (a, q) in [(s.i, s.j), (s.j, s.i)] {
                let DofClass::Free(r) = self.class[a] else {
                    continue;
                };
                for c in (0..2).filter(|&c| !self.is_held(a, c)) {
                    // −K_aq v_q (K_aq = −B) and −K_aa v_a (K_aa ∋ +B).
                    for &(k, col, w) in &v[q] {
                        b[(2 * r + c, col)] += bl[c][k] * w;
                    }
                    for &(k, col, w) in &v[a] {
                        b[(2 * r + c, col)] -= bl[c][k] * w;
                    }
                }
            }
        }
        for (p, list) in v.iter().enumerate() {
            if let DofClass::Free(r) = self.class[p] {
                for &(c, col, w) in list {
                    b[(2 * r + c, col)] += w;
                }
            }
        }
        Ok(b)
    }

    /// Residuals of the free particles' equilibrium at the body's displacements ([`residuals`]).
    pub fn residuals(&self, body: &PdBody) -> Result<Residuals> {
        self.check_body(body)?;
        residuals(body)
    }

    /// Condense on `n_cols` boundary columns: the embedding N as entries (row, column, value)
    /// with row = 2·(embedded rank) + component (duplicates add), the fixed particles at rest.
    /// Returns G = −K_ff⁻¹ K_fe N and S = Nᵀ (K_ee + K_ef G) N (docs/physics.md §5.7).
    ///
    /// `held` (particle, component, column, value per unit of the column) ties held components
    /// to the columns too (docs/physics.md §5.11: a support or a load point of the master on PD
    /// particles); held components without an entry stay at rest. Then, with P the basis of
    /// every prescribed DOF (embedded and held) and U = [G; P] the response per column,
    /// S = Pᵀ K U: the embedded rows as above plus their coupling to the held components, and
    /// the held rows Σ w (K U)_h.
    pub fn condense(
        &self,
        n_cols: usize,
        basis: &[(usize, usize, f64)],
        held: &[(usize, usize, usize, f64)],
    ) -> Result<Superelement> {
        let ne = 2 * self.embedded.len();
        let mut rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); ne];
        for &(r, c, v) in basis {
            if r >= ne || c >= n_cols || !v.is_finite() {
                return Err(Error::InvalidInput(format!(
                    "equilibrium solver: basis entry ({r}, {c}, {v}) outside {ne} x {n_cols} or not finite"
                )));
            }
            rows[r].push((c, v));
        }
        let nf = 2 * self.free.len();
        // K_fe N (n_f × m) and K_ee N (n_e × m), bond by bond.
        let mut kfen = Mat::<f64>::zeros(nf, n_cols);
        let mut keen = Mat::<f64>::zeros(ne, n_cols);
        for s in &self.springs {
            let bl = s.block();
            for (a, q) in [(s.i, s.j), (s.j, s.i)] {
                let DofClass::Embedded(eq) = self.class[q] else {
                    continue;
                };
                // Row block of a: K_aq = −B on the embedded end q; K_qq += B (once, from q's side).
                match self.class[a] {
                    DofClass::Free(r) => {
                        // A held component (at rest here) keeps its identity row.
                        for rc in (0..2).filter(|&rc| !self.is_held(a, rc)) {
                            for cc in 0..2 {
                                for &(col, w) in &rows[2 * eq + cc] {
                                    kfen[(2 * r + rc, col)] -= bl[rc][cc] * w;
                                }
                            }
                        }
                    }
                    DofClass::Embedded(ea) => {
                        for rc in 0..2 {
                            for cc in 0..2 {
                                for &(col, w) in &rows[2 * eq + cc] {
                                    keen[(2 * ea + rc, col)] -= bl[rc][cc] * w;
                                }
                            }
                        }
                    }
                    _ => {}
                }
                for rc in 0..2 {
                    for cc in 0..2 {
                        for &(col, w) in &rows[2 * eq + cc] {
                            keen[(2 * eq + rc, col)] += bl[rc][cc] * w;
                        }
                    }
                }
            }
        }
        let mut g = kfen.clone();
        if !held.is_empty() {
            // Rows of unknowns: K_fh P_h more; held rows: −P_h (so that G_h = P_h).
            let hb = self.held_columns(n_cols, held)?;
            for c in 0..n_cols {
                for (x, &y) in g.col_as_slice_mut(c).iter_mut().zip(hb.col_as_slice(c)) {
                    *x -= y;
                }
            }
        }
        self.solve_in_place(&mut g);
        for c in 0..n_cols {
            for v in g.col_as_slice_mut(c) {
                *v = -*v;
            }
        }
        // S = Nᵀ K_ee N + (K_fe N)ᵀ G.
        let mut s = kfen.as_ref().transpose() * g.as_ref();
        for (r, row) in rows.iter().enumerate() {
            for &(a, w) in row {
                for b in 0..n_cols {
                    s[(a, b)] += w * keen[(r, b)];
                }
            }
        }
        if !held.is_empty() {
            self.add_held_stiffness(&mut s, &rows, &g, held);
        }
        Ok(Superelement { g, s })
    }

    /// The held components' part of S = Pᵀ K U (`condense`): the embedded rows' coupling to the
    /// held components, Nᵀ K_eh P_h, and the held rows, P_hᵀ (K U)_h, bond by bond, with U the
    /// response per column (G on free particles, held rows included; N on embedded ones).
    fn add_held_stiffness(
        &self,
        s: &mut Mat<f64>,
        emb_rows: &[Vec<(usize, f64)>],
        g: &Mat<f64>,
        held: &[(usize, usize, usize, f64)],
    ) {
        let n_cols = s.ncols();
        let np = self.class.len();
        let mut hrow = vec![Vec::<(usize, usize, f64)>::new(); np];
        for &(p, c, col, w) in held {
            hrow[p].push((c, col, w));
        }
        // U row of component c of particle p.
        let u_row = |p: usize, c: usize, out: &mut [f64]| {
            out.iter_mut().for_each(|x| *x = 0.0);
            match self.class[p] {
                DofClass::Free(r) => {
                    for (b, x) in out.iter_mut().enumerate() {
                        *x = g[(2 * r + c, b)];
                    }
                }
                DofClass::Embedded(e) => {
                    for &(col, w) in &emb_rows[2 * e + c] {
                        out[col] += w;
                    }
                }
                _ => {}
            }
        };
        let (mut ua, mut uq) = (vec![0.0; n_cols], vec![0.0; n_cols]);
        for sp in &self.springs {
            let bl = sp.block();
            for (a, q) in [(sp.i, sp.j), (sp.j, sp.i)] {
                // Held rows of a: w · Σ_k B[c][k] (U_a,k − U_q,k).
                for &(c, col, w) in &hrow[a] {
                    for k in 0..2 {
                        u_row(a, k, &mut ua);
                        u_row(q, k, &mut uq);
                        for b in 0..n_cols {
                            s[(col, b)] += w * bl[c][k] * (ua[b] - uq[b]);
                        }
                    }
                }
                // Embedded rows of a coupled to q's held components: K_(a,c),(q,k) = −B[c][k].
                if let DofClass::Embedded(e) = self.class[a] {
                    for &(k, hcol, hw) in &hrow[q] {
                        for c in 0..2 {
                            for &(col, w) in &emb_rows[2 * e + c] {
                                s[(col, hcol)] -= w * bl[c][k] * hw;
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pd::params::{Failure, PdParams, SurfaceCorrection};
    use crate::pd::particles::ParticleSet;
    use crate::pd::test_util::collared;

    /// Unbreakable bonds (the tests impose fields far above the paper's s0).
    fn unbreakable() -> PdParams {
        PdParams {
            failure: Failure::CriticalStretch(1.0),
            ..PdParams::paper()
        }
    }

    /// Prescribe `field` on every non-free particle.
    fn prescribe(b: &mut PdBody, field: &dyn Fn([f64; 2]) -> [f64; 2]) {
        for p in 0..b.n_particles() {
            if b.roles()[p] != Role::Free {
                let x = b.positions()[p];
                b.set_prescribed(p, field(x));
            }
        }
    }

    fn amax(u: &[[f64; 2]]) -> f64 {
        u.iter()
            .map(|v| v[0].abs().max(v[1].abs()))
            .fold(0.0, f64::max)
    }

    #[test]
    fn uniform_strain_on_the_collar_gives_the_uniform_field() {
        // Every free particle has a complete family (collar of δ/dx = 3 layers), so the uniform
        // field is the exact discrete solution of the linearised equations, with the energy
        // surface correction on (complete families get the bulk factor 1) and without.
        let (exx, eyy, gxy) = (2e-5, -1e-5, 8e-6);
        let exact = |x: [f64; 2]| [exx * x[0] + 0.5 * gxy * x[1], 0.5 * gxy * x[0] + eyy * x[1]];
        for params in [
            unbreakable(),
            PdParams {
                surface_correction: SurfaceCorrection::None,
                ..unbreakable()
            },
        ] {
            let mut b = collared(20, 20, 3, &params);
            prescribe(&mut b, &exact);
            let eq = EquilibriumSolver::new(&b).unwrap();
            assert_eq!(eq.free_particles().len(), 400);
            assert_eq!(eq.stats().n_weak_dofs, 0);
            eq.solve(&mut b).unwrap();
            let u = b.displacements();
            let scale = amax(u);
            let worst = eq
                .free_particles()
                .iter()
                .map(|&p| {
                    let w = exact(b.positions()[p]);
                    (u[p][0] - w[0]).abs().max((u[p][1] - w[1]).abs())
                })
                .fold(0.0, f64::max)
                / scale;
            eprintln!("uniform strain: max |u − u_exact| / max |u| = {worst:.2e}");
            assert!(worst < 1e-10, "{worst}");
        }
    }

    #[test]
    fn solve_agrees_with_adr_iterated_to_tolerance() {
        // A smooth non-uniform field on a collar with free top and bottom surfaces (surface
        // correction active there). ADR solves the nonlinear equations, this solver the
        // linearised ones: u_ADR(a) − u_eq(a) = a² w + (ADR's error) for a field of amplitude a,
        // since u_eq is linear in a. The relative difference is O(strain); the combination
        // d(a1) − (a1/a2) d(a2) of two amplitudes removes that term and leaves ADR's own error.
        let params = unbreakable();
        let field = |a: f64| {
            move |x: [f64; 2]| {
                [
                    a * (1.0 * x[0] + 0.3 * (x[1] * 91.0).sin()),
                    a * (-0.4 * x[1] + 0.2 * (x[0] * 57.0).cos()),
                ]
            }
        };
        let build = |a: f64| {
            let mut set = ParticleSet::grid_block(26, 20, params.spacing, [0.0; 2]);
            for p in 0..set.x.len() {
                if set.key[p][0] < 3 || set.key[p][0] >= 23 {
                    set.role[p] = Role::Embedded;
                }
            }
            let mut b = PdBody::new(set, &params, &[]).unwrap();
            prescribe(&mut b, &field(a));
            b
        };
        let tol = 1e-10;
        let mut rel_diff = Vec::new();
        for a in [1e-7, 1e-5] {
            let mut adr = build(a);
            let stats = adr.iterate_to_tolerance(tol, 400_000);
            assert!(stats.iterations < 400_000, "ADR did not converge");
            let mut lin = build(a);
            let eq = EquilibriumSolver::new(&lin).unwrap();
            eq.solve(&mut lin).unwrap();
            let (ua, ul) = (adr.displacements(), lin.displacements());
            let scale = amax(ul);
            let d: Vec<f64> = eq
                .free_particles()
                .iter()
                .flat_map(|&p| (0..2).map(move |c| (ua[p][c] - ul[p][c]) / scale))
                .collect();
            let diff = d.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let r_adr = eq.residuals(&adr).unwrap();
            let r_lin = eq.residuals(&lin).unwrap();
            eprintln!(
                "amplitude {a:.0e}: ADR {} iterations to {tol:.0e}; max |u_ADR − u_eq| / max |u| = \
                 {diff:.2e}; residuals at u_eq: linear {:.2e}, nonlinear {:.2e}; at u_ADR: \
                 linear {:.2e}, nonlinear {:.2e}",
                stats.iterations, r_lin.linear, r_lin.nonlinear, r_adr.linear, r_adr.nonlinear
            );
            assert!(r_lin.linear <= 1e-8);
            // The difference is the linearisation's: the nonlinear residual at u_eq is of its size.
            assert!(r_lin.nonlinear > 10.0 * r_lin.linear);
            assert!(diff < 100.0 * a, "{diff}");
            rel_diff.push((a, d));
        }
        let ((a1, d1), (a2, d2)) = (&rel_diff[0], &rel_diff[1]);
        let rest = d1
            .iter()
            .zip(d2)
            .map(|(x, y)| (x - a1 / a2 * y).abs())
            .fold(0.0, f64::max);
        eprintln!("ADR − equilibrium without the linearisation term: {rest:.2e} (of max |u|)");
        assert!(rest < 1e-8, "{rest}");
    }

    #[test]
    fn secant_equilibrium_agrees_with_adr_on_a_softening_notched_strip() {
        // A strip with a notch from the bottom to mid-height, the left collar fixed and the right
        // one pulled in x in four increments, bilinear bonds: the bonds ahead of the notch tip
        // soften. ADR relaxes the nonlinear bond pass at each increment, the secant iteration the
        // linearised one: displacements and largest stretches agree to the linearisation's size.
        use crate::pd::params::{BondLaw, Failure};
        use crate::pd::Precrack;
        let params = PdParams {
            youngs_modulus: 30e9,
            failure: Failure::FractureEnergy(100.0),
            bond_law: BondLaw::Bilinear {
                tensile_strength: 3e6,
            },
            ..PdParams::paper()
        };
        let (nx, ny) = (30, 16);
        let dx = params.spacing;
        let notch = Precrack {
            from: [15.0 * dx, 0.0],
            to: [15.0 * dx, 8.0 * dx],
            width: 0.0,
        };
        let build = || {
            let mut set = ParticleSet::grid_block(nx, ny, dx, [0.0; 2]);
            for p in 0..set.x.len() {
                if set.key[p][0] < 3 {
                    set.role[p] = Role::Fixed;
                } else if set.key[p][0] >= nx as i64 - 3 {
                    set.role[p] = Role::Embedded;
                }
            }
            PdBody::new(set, &params, &[notch]).unwrap()
        };
        const NINC: usize = 10;
        let (mut adr, mut lin) = (build(), build());
        let mut eq = EquilibriumSolver::new(&lin).unwrap();
        let u_end = 0.5 * params.critical_stretch() * (nx as f64 * dx);
        let pull = |b: &mut PdBody, u: f64| {
            for p in 0..b.n_particles() {
                if b.roles()[p] == Role::Embedded {
                    b.set_prescribed(p, [u, 0.0]);
                }
            }
        };
        for inc in 1..=NINC {
            let u = u_end * inc as f64 / NINC as f64;
            pull(&mut adr, u);
            // The free particles start from the previous state plus the increment's uniform
            // strain (a jump of the collar alone would overstretch, and so soften, its bonds).
            let (prev, pos) = (adr.displacements().to_vec(), adr.positions().to_vec());
            let (x0, x1) = (2.5 * dx, (nx as f64 - 3.5) * dx);
            adr.initialize_free(&|x| {
                let p = pos.iter().position(|q| *q == x).unwrap();
                [
                    prev[p][0] + u_end / NINC as f64 * (x[0] - x0) / (x1 - x0),
                    prev[p][1],
                ]
            });
            let st = adr.iterate_to_tolerance(1e-11, 200_000);
            assert!(st.iterations < 200_000, "ADR did not converge");
            pull(&mut lin, u);
            let sec = eq.solve_secant(&mut lin, 1e-6, 100).unwrap();
            assert!(sec.converged);
            let d = adr
                .displacements()
                .iter()
                .zip(lin.displacements())
                .map(|(a, l)| (a[0] - l[0]).abs().max((a[1] - l[1]).abs()))
                .fold(0.0, f64::max)
                / amax(lin.displacements());
            eprintln!(
                "increment {inc}: ADR {} iterations, {} softened; secant {} solves, {} raises, {} \
                 softened; diff {d:.2e}",
                st.iterations,
                adr.softened_bonds().len(),
                sec.iterations,
                sec.raised,
                lin.softened_bonds().len()
            );
        }
        let (sa, sl) = (adr.softened_bonds(), lin.softened_bonds());
        assert!(sl.len() > 10, "the test must soften bonds: {}", sl.len());
        assert_eq!(adr.broken_bonds() + lin.broken_bonds(), 0);
        let (ua, ul) = (adr.displacements(), lin.displacements());
        let diff = ua
            .iter()
            .zip(ul)
            .map(|(a, l)| (a[0] - l[0]).abs().max((a[1] - l[1]).abs()))
            .fold(0.0, f64::max)
            / amax(ul);
        let sm_l: std::collections::HashMap<[usize; 2], f64> = sl.iter().copied().collect();
        let s0 = params.critical_stretch();
        // Bonds just past s0 in one solution may be just below it in the other.
        let mut worst: f64 = 0.0;
        for (pq, sm) in &sa {
            let other = sm_l.get(pq).copied().unwrap_or(s0);
            worst = worst.max((sm - other).abs() / s0);
        }
        eprintln!(
            "softened bonds: ADR {}, secant {}; max |u_ADR − u_eq| / max |u| = {diff:.2e}; \
             max |Δ s_max| / s0 = {worst:.2e}",
            sa.len(),
            sl.len()
        );
        assert!(diff < 5e-4, "{diff}");
        assert!(worst < 5e-4, "{worst}");
    }

    #[test]
    fn residual_is_tiny_at_the_solution_and_large_off_it() {
        let params = unbreakable();
        let mut b = collared(20, 20, 3, &params);
        prescribe(&mut b, &|x| {
            [1e-5 * (x[0] * 40.0).sin(), 2e-5 * x[0] * x[1] * 30.0]
        });
        let eq = EquilibriumSolver::new(&b).unwrap();
        eq.solve(&mut b).unwrap();
        let r = eq.residuals(&b).unwrap();
        eprintln!(
            "residual at the solution: linear {:.2e}, nonlinear {:.2e}, scale {:.3e} N/m³",
            r.linear, r.nonlinear, r.scale
        );
        assert!(r.linear <= 1e-8, "{r:?}");
        assert!(r.scale > 0.0);
        // Perturb one free particle by 1 % of the largest displacement.
        let p = eq.free_particles()[210];
        let mut u = b.displacements()[p];
        u[0] += 0.01 * amax(b.displacements());
        let ij = b.pidx(p);
        b.u_view.take();
        PdBody::put(&mut b.u, ij, u);
        let r2 = eq.residuals(&b).unwrap();
        eprintln!("perturbed: linear {:.2e}", r2.linear);
        assert!(r2.linear > 1e-3, "{r2:?}");
    }

    #[test]
    fn superelement_is_symmetric_and_reproduces_the_direct_solve() {
        // Embedding: the bilinear shape functions of one quad around the whole body (4 nodes,
        // 8 columns), as coupling/embedding.rs would give for one host element.
        let params = unbreakable();
        let mut b = collared(20, 20, 3, &params);
        for p in 0..b.n_particles() {
            if b.roles()[p] == Role::Fixed {
                // Fixed at rest (the superelement's assumption).
                b.set_prescribed(p, [0.0; 2]);
            }
        }
        let eq = EquilibriumSolver::new(&b).unwrap();
        let side = 26.0 * params.spacing;
        let mut basis = Vec::new();
        for (r, &p) in eq.embedded_particles().iter().enumerate() {
            let x = b.positions()[p];
            let (s, t) = (x[0] / side, x[1] / side);
            let w = [(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t];
            for (node, wn) in w.iter().enumerate() {
                for c in 0..2 {
                    basis.push((2 * r + c, 2 * node + c, *wn));
                }
            }
        }
        let se = eq.condense(8, &basis, &[]).unwrap();
        let smax = (0..8)
            .flat_map(|a| (0..8).map(move |c| (a, c)))
            .map(|(a, c)| se.s(a, c).abs())
            .fold(0.0, f64::max);
        let asym = (0..8)
            .flat_map(|a| (0..8).map(move |c| (a, c)))
            .map(|(a, c)| (se.s(a, c) - se.s(c, a)).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "S: max |S| {smax:.3e} N/m, max |S − Sᵀ| / max |S| = {:.2e}",
            asym / smax
        );
        assert!(asym <= 1e-10 * smax);
        for a in 0..8 {
            assert!(se.s(a, a) > 0.0);
        }
        // A master displacement d: G d against the direct solve with u_e = N d.
        let d = [1e-5, -2e-5, 3e-5, 0.5e-5, -1e-5, 2e-5, 0.7e-5, -0.3e-5];
        let mut ue = vec![[0.0; 2]; eq.embedded_particles().len()];
        for &(r, c, w) in &basis {
            ue[r / 2][r % 2] += w * d[c];
        }
        let direct = eq.solve_embedded(&ue).unwrap();
        let via_g = se.free_displacements(&d);
        let err = direct
            .iter()
            .zip(&via_g)
            .map(|(a, g)| (a[0] - g[0]).abs().max((a[1] - g[1]).abs()))
            .fold(0.0, f64::max)
            / amax(&direct);
        eprintln!("G d vs direct solve: {err:.2e}");
        assert!(err < 1e-12, "{err}");
        // S d against the bond forces on the embedded particles of that solution: Nᵀ f_e = −S d.
        for (r, &p) in eq.embedded_particles().iter().enumerate() {
            b.set_prescribed(p, ue[r]);
        }
        eq.solve(&mut b).unwrap();
        let fe = eq.reaction(&b).unwrap();
        let mut ntf = [0.0; 8];
        for &(r, c, w) in &basis {
            ntf[c] += w * fe[r / 2][r % 2];
        }
        let sd = se.stiffness_force(&d);
        let fmax = sd.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for c in 0..8 {
            assert!(
                (ntf[c] + sd[c]).abs() <= 1e-9 * fmax,
                "{c}: {} vs {}",
                ntf[c],
                -sd[c]
            );
        }
    }

    #[test]
    fn detached_particle_and_broken_bonds_keep_the_factor_regular() {
        let params = unbreakable();
        let mut b = collared(12, 12, 3, &params);
        prescribe(&mut b, &|x| [1e-5 * x[0], -0.5e-5 * x[1]]);
        let eq0 = EquilibriumSolver::new(&b).unwrap();
        let p = eq0.free_particles()[60];
        // Cut every bond of particle p, and one bond of a neighbour.
        let pairs: Vec<[usize; 2]> = b
            .bond_pairs()
            .into_iter()
            .filter(|&[i, j]| i == p || j == p)
            .collect();
        assert!(pairs.len() > 20);
        for [i, j] in &pairs {
            assert!(b.break_bond(*i, *j));
        }
        let mut eq = eq0.clone();
        eq.refactor(&b).unwrap();
        assert_eq!(eq.classes()[p], DofClass::Detached);
        assert_eq!(eq.stats().symbolic_analyses, 2);
        // The neighbours keep enough bonds: no weak spring anywhere.
        assert_eq!(eq.stats().n_weak_dofs, 0);
        let before = b.displacements()[p];
        eq.solve(&mut b).unwrap();
        assert_eq!(b.displacements()[p], before);
        let r = eq.residuals(&b).unwrap();
        assert!(r.linear <= 1e-12, "{r:?}");
        // A further break with the same unknowns reuses the symbolic analysis.
        let q = eq.free_particles()[10];
        let [i, j] = b
            .bond_pairs()
            .into_iter()
            .find(|&[i, j]| (i == q || j == q) && b.bond_alive(i, j))
            .unwrap();
        let (k, a) = eq.bond_vector(i, j).unwrap();
        assert!(k > 0.0 && !a.is_empty());
        b.break_bond(i, j);
        eq.refactor(&b).unwrap();
        assert_eq!(eq.stats().symbolic_analyses, 2);
        assert_eq!(eq.stats().factorisations, 3);
        assert!(eq.bond_vector(i, j).is_none());
    }

    #[test]
    fn hanging_particle_gets_a_directional_spring_and_a_fragment_detaches() {
        let params = unbreakable();
        let mut b = collared(12, 12, 3, &params);
        prescribe(&mut b, &|x| [1e-5 * x[0], -0.5e-5 * x[1]]);
        let eq0 = EquilibriumSolver::new(&b).unwrap();
        let keys = b.keys().to_vec();
        let at = |i: i64, j: i64| (0..keys.len()).find(|&p| keys[p] == [i, j]).unwrap();
        // Particle (8, 8) keeps only its bond to (9, 8): it hangs along x.
        let p = at(8, 8);
        let q = at(9, 8);
        for [i, j] in b.bond_pairs() {
            if (i == p || j == p) && i != q && j != q {
                b.break_bond(i, j);
            }
        }
        let mut eq = eq0.clone();
        eq.refactor(&b).unwrap();
        assert!(matches!(eq.classes()[p], DofClass::Free(_)));
        let (_, weak) = eq.weak_spring();
        assert_eq!(weak.len(), 1, "{weak:?}");
        let v = weak[0].1.expect("a directional spring");
        assert!(
            v[0].abs() < 1e-9 && (v[1].abs() - 1.0).abs() < 1e-9,
            "{v:?}"
        );
        eq.solve(&mut b).unwrap();
        assert!(eq.residuals(&b).unwrap().linear <= 1e-12);
        // Cut the 2 × 2 block at (4..6, 4..6) loose: it detaches as a whole.
        let block: Vec<usize> = (4..6)
            .flat_map(|i| (4..6).map(move |j| (i, j)))
            .map(|(i, j)| at(i, j))
            .collect();
        for [i, j] in b.bond_pairs() {
            if block.contains(&i) != block.contains(&j) {
                b.break_bond(i, j);
            }
        }
        eq.refactor(&b).unwrap();
        for &m in &block {
            assert_eq!(eq.classes()[m], DofClass::Detached);
        }
    }

    #[test]
    #[ignore = "measurement: cargo test --release -p pdnsm case1_sized -- --ignored --nocapture"]
    fn case1_sized_factor_cost() {
        let params = PdParams::paper();
        let mut b = collared(50, 100, 3, &params);
        prescribe(&mut b, &|x| [1e-5 * x[1], -2e-5 * x[0]]);
        let t = Instant::now();
        let eq = EquilibriumSolver::new(&b).unwrap();
        let build = t.elapsed().as_secs_f64();
        let t = Instant::now();
        eq.solve(&mut b).unwrap();
        let solve = t.elapsed().as_secs_f64();
        let st = eq.stats();
        let pattern = SparseColMat::<usize, f64>::try_new_from_triplets(
            st.n_free_dofs,
            st.n_free_dofs,
            &EquilibriumSolver::lower_pattern(eq.free.len(), &eq.pattern),
        )
        .unwrap();
        let l = faer::sparse::linalg::cholesky::factorize_symbolic_cholesky(
            pattern.symbolic(),
            Side::Lower,
            Default::default(),
            Default::default(),
        )
        .unwrap();
        let r = eq.residuals(&b).unwrap();
        eprintln!(
            "50 x 100: {} DOFs, nnz(K_ff lower) {}, nnz(L) {}, symbolic {:.3} s, numeric {:.3} s, \
             new {build:.3} s, solve {solve:.4} s, residual {:.2e}, nonlinear {:.2e}",
            st.n_free_dofs,
            st.nnz_lower,
            l.len_val(),
            st.symbolic_seconds,
            st.numeric_seconds,
            r.linear,
            r.nonlinear
        );
    }
}
