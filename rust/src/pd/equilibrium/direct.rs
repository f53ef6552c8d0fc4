//! Direct solves of the factorised body, the superelement's accessors and the region's switches
//! to its references: the references of the tests (compiled for tests only).

use faer::Mat;

use super::factor::{EquilibriumSolver, WeakSpring};
use super::partition::DofClass;
use super::region::CondensedRegion;
use super::residuals::external_forces;
use super::residuals::linear_forces;
use super::superelement::Superelement;
use crate::pd::body::PdBody;
use crate::{Error, Result};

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

impl EquilibriumSolver {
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

    /// Right-hand side f_ext − K_fp u_p (one column) for prescribed displacements per particle
    /// (only non-free entries are read) and external forces per particle (N).
    ///
    /// A held component's row is the identity: its entry is its value u; the other rows move
    /// the held components' coupling to the right (docs/physics.md §5.11).
    pub(super) fn rhs(&self, u: &[[f64; 2]], ext: Option<&[[f64; 2]]>) -> Mat<f64> {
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
        let ext = external_forces(body);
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

    /// The bond forces (N) on each embedded particle (embedded order) of the linearised bonds at
    /// the body's displacements: the sign of [`PdBody::boundary_forces`], so that at the solution
    /// Σ Nᵀ f_e = −S D_b.
    pub fn reaction(&self, body: &PdBody) -> Result<Vec<[f64; 2]>> {
        self.check_body(body)?;
        let f = linear_forces(&self.springs, body.displacements());
        Ok(self.embedded.iter().map(|&p| f[p]).collect())
    }
}

impl CondensedRegion {
    /// Evaluate every bond every step instead of watching (the reference of the watch's test).
    pub fn set_watch(&mut self, on: bool) {
        self.watch = on;
        self.radius = -1.0;
    }

    /// Fresh factorisation every secant round (false) or the low-rank secant terms between
    /// factorisations (true, the default): the reference of the test.
    pub fn set_secant_updates(&mut self, on: bool) {
        self.secant_updates = on;
    }
}
