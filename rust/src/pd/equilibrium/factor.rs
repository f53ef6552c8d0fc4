//! K_ff assembled and factorised (faer sparse LLᵀ) with its weak springs and its definiteness
//! check (docs/physics.md §5.7): [`EquilibriumSolver`].

use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};

use super::partition::{free_pairs, hanging_directions, lower_pattern, read_partition, DofClass};
use crate::pd::body::PdBody;
use crate::pd::held::{HOLD_X, HOLD_Y};
use crate::pd::linear::Spring;
use crate::{Error, Result};

/// The weak spring to ground on the DOFs of free particles that lost a bond, relative to the
/// median diagonal of K_ff (the value of `pdnsm_rs.quasistatic`).
pub const WEAK_SPRING: f64 = 1e-10;

/// A weak spring to ground: the free rank it holds and its direction (None: both DOFs).
pub type WeakSpring = (usize, Option<[f64; 2]>);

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

/// The linearised substructure of a [`PdBody`] with K_ff factorised (module docs).
#[derive(Debug, Clone)]
pub struct EquilibriumSolver {
    /// Partition per particle.
    pub(super) class: Vec<DofClass>,
    /// Held components per particle (the body's, at the last factorisation): identity rows of
    /// K_ff (docs/physics.md §5.11).
    pub(super) held: Vec<u8>,
    /// Particle of each free rank.
    pub(super) free: Vec<usize>,
    /// Particle of each embedded rank.
    pub(super) embedded: Vec<usize>,
    /// Intact bonds.
    pub(super) springs: Vec<Spring>,
    /// Weak spring (N/m) and the free ranks that carry it, with its direction (None: both).
    pub(super) eps: f64,
    pub(super) weak: Vec<WeakSpring>,
    /// Free–free particle pairs of the sparsity pattern (the intact bonds at the last symbolic
    /// analysis).
    pub(super) pattern: Vec<(usize, usize)>,
    pub(super) symbolic: SymbolicLlt<usize>,
    /// The factor of K_ff (always present once `new` returned).
    pub(super) llt: Option<Llt<usize, f64>>,
    pub(super) stats: FactorStats,
}

pub(super) fn faer_error(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::InvalidInput(format!("equilibrium solver: {what}: {e:?}"))
}

impl EquilibriumSolver {
    /// Assemble the body's intact linearised bonds, partition the particles by role and factor
    /// K_ff. Refused for the paper-literal bond factor (no symmetric linearisation) and for a body
    /// without a free particle that has a bond; an error if K_ff is not positive definite.
    pub fn new(body: &PdBody) -> Result<EquilibriumSolver> {
        Self::with_revived(body, &[], &[])
    }

    /// [`EquilibriumSolver::new`] with the bonds `revived` (broken in the body) counted as
    /// intact with their given springs: the solver as it was before they broke, the start of a
    /// replay of rank-1 updates on restart (`rank_one`).
    ///
    /// `factor_k`: bonds whose spring takes the given stiffness instead of the body's (the
    /// secant stiffness each had in the factor of a softening region's restart log, so that the
    /// factor is the one the run's secant terms were made on).
    pub(super) fn with_revived(
        body: &PdBody,
        revived: &[Spring],
        factor_k: &[([usize; 2], f64)],
    ) -> Result<EquilibriumSolver> {
        let mut part = read_partition(body, revived)?;
        if !factor_k.is_empty() {
            let at: std::collections::HashMap<(usize, usize), usize> = part
                .springs
                .iter()
                .enumerate()
                .map(|(n, s)| ((s.i, s.j), n))
                .collect();
            for &([i, j], k) in factor_k {
                let Some(&n) = at.get(&(i, j)) else {
                    return Err(Error::InvalidInput(format!(
                        "equilibrium restart log: ({i}, {j}) is not an intact bond of the body"
                    )));
                };
                part.springs[n].k = k;
            }
        }
        let pattern = free_pairs(&part.class, &part.pairs);
        let (symbolic, symbolic_seconds) = Self::analyse(part.free.len(), &pattern)?;
        let mut me = EquilibriumSolver {
            class: part.class,
            held: body.held().to_vec(),
            free: part.free,
            embedded: part.embedded,
            springs: part.springs,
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
        me.factor(&part.lost)?;
        Ok(me)
    }

    /// Re-read the body's bonds (after bonds broke) and refactor K_ff. The symbolic analysis is
    /// kept when the unknowns are the same (broken bonds become explicit zeros of the pattern);
    /// otherwise (a particle detached) it is redone. The body must be the one the solver was
    /// built from.
    pub fn refactor(&mut self, body: &PdBody) -> Result<()> {
        self.check_body(body)?;
        let part = read_partition(body, &[])?;
        self.springs = part.springs;
        self.held = body.held().to_vec();
        if part.class != self.class {
            self.class = part.class;
            self.free = part.free;
            self.embedded = part.embedded;
            self.pattern = free_pairs(&self.class, &part.pairs);
            let (symbolic, seconds) = Self::analyse(self.free.len(), &self.pattern)?;
            self.symbolic = symbolic;
            self.stats.symbolic_seconds = seconds;
            self.stats.symbolic_analyses += 1;
        } else {
            self.stats.symbolic_seconds = 0.0;
        }
        self.factor(&part.lost)
    }

    /// The symbolic analysis of K_ff's pattern (`nfree` free particles, the free–free `pattern`
    /// pairs) and its wall time (s).
    fn analyse(nfree: usize, pattern: &[(usize, usize)]) -> Result<(SymbolicLlt<usize>, f64)> {
        let t0 = Instant::now();
        let lower = lower_pattern(nfree, pattern);
        let n = 2 * nfree;
        let sym = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &lower)
            .map_err(|e| faer_error("pattern", e))?;
        let symbolic = SymbolicLlt::try_new(sym.symbolic(), Side::Lower)
            .map_err(|e| faer_error("symbolic analysis", e))?;
        Ok((symbolic, t0.elapsed().as_secs_f64()))
    }

    /// Assemble K_ff (lower triangle, on the stored pattern) with the weak spring on the free
    /// particles of `weak_p`, and factor it.
    pub(super) fn factor(&mut self, weak_p: &[bool]) -> Result<()> {
        let nfree = self.free.len();
        let mut t = lower_pattern(nfree, &self.pattern);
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
            return Err(Error::Mechanism {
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
    pub(super) fn held_dofs(&self) -> Vec<bool> {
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
    pub(super) fn holds(llt: &Llt<usize, f64>, n: usize, eps: f64) -> bool {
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
            &lower_pattern(self.free.len(), &self.pattern),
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

    /// Solve K_ff x = rhs in place (rhs: n_free_dofs × m, column-major).
    pub(super) fn solve_in_place(&self, rhs: &mut Mat<f64>) {
        if let Some(llt) = &self.llt {
            llt.solve_in_place(rhs.as_mut());
        }
    }

    pub(super) fn check_body(&self, body: &PdBody) -> Result<()> {
        if body.n_particles() != self.class.len() {
            return Err(Error::InvalidInput(format!(
                "equilibrium solver: body has {} particles, the solver {}",
                body.n_particles(),
                self.class.len()
            )));
        }
        Ok(())
    }
}
