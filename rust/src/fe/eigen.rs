//! The master's eigenvalue problems (docs/physics.md §4.5, §5.2, §5.6): the largest eigenvalue of
//! M⁻¹(K + X) by Lanczos (the critical time step, alone or with the coupling stiffness), and the
//! first natural frequency by inverse iteration (the default damping α = 2ω1).

// Small dense math reads best with explicit indices; `!(x > 0.0)` is used on purpose so that
// NaN fails the check.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::master::Master;
use super::solve::{dot, Cg};

/// A linear operator `f(x, y)` that ADDS X·x into y (used by [`Master::max_eigenvalue`]).
pub type Operator<'a> = &'a dyn Fn(&[f64], &mut [f64]);

impl Master {
    /// Largest eigenvalue λ_max of M⁻¹(K + X) on the free DOFs (ω_max², docs/physics.md §4.5, §5.6).
    ///
    /// `extra(x, y)` must ADD X·x into y for a symmetric X (the coupling passes −K_s + K_add).
    /// Lanczos on the symmetric form M^{−1/2}(K + X)M^{−1/2} from a fixed pseudo-random start (the
    /// same Krylov space as power iteration, far faster for clustered top eigenvalues), stopped when
    /// the top Ritz value changes by < 1e-12 relative over two checks. Fixed and massless DOFs are
    /// excluded, so zero masses give no NaN. Returns 0 when there is no free DOF.
    pub fn max_eigenvalue(&self, extra: Option<Operator<'_>>) -> f64 {
        let n = self.n_dofs();
        let nfree = self.fixed.iter().filter(|f| !**f).count();
        if nfree == 0 {
            return 0.0;
        }
        let sq: Vec<f64> = self.inv_mass.iter().map(|m| m.sqrt()).collect();
        let mut z = vec![0.0; n];
        let apply = |x: &[f64], z: &mut [f64], y: &mut [f64]| {
            for i in 0..n {
                z[i] = x[i] * sq[i];
            }
            self.internal_force(z, y);
            if let Some(f) = extra {
                f(z, y);
            }
            for i in 0..n {
                y[i] = if self.fixed[i] { 0.0 } else { y[i] * sq[i] };
            }
        };
        let mut q = start_vector(&self.fixed);
        let mut q_prev = vec![0.0; n];
        let mut w = vec![0.0; n];
        let (mut alphas, mut betas) = (Vec::new(), Vec::new());
        let mut beta_prev = 0.0;
        let (mut theta, mut stable) = (f64::NAN, 0);
        let max_it = (nfree + 10).min(3000);
        for k in 0..max_it {
            apply(&q, &mut z, &mut w);
            let a = dot(&q, &w);
            for i in 0..n {
                w[i] -= a * q[i] + beta_prev * q_prev[i];
            }
            // one local re-orthogonalisation against q keeps the recurrence clean
            let c = dot(&q, &w);
            for i in 0..n {
                w[i] -= c * q[i];
            }
            alphas.push(a + c);
            let b = dot(&w, &w).sqrt();
            let done = k + 1 == max_it || !(b > 1e-13 * a.abs().max(f64::MIN_POSITIVE));
            if (k + 1) % 5 == 0 || done {
                let t = tridiagonal_max_eigenvalue(&alphas, &betas);
                if (t - theta).abs() <= 1e-12 * t.abs() {
                    stable += 1;
                } else {
                    stable = 0;
                }
                theta = t;
                if stable >= 2 || done {
                    break;
                }
            }
            betas.push(b);
            for i in 0..n {
                q_prev[i] = q[i];
                q[i] = w[i] / b;
            }
            beta_prev = b;
        }
        if theta.is_finite() {
            theta
        } else {
            0.0
        }
    }

    /// Critical step 2/√λ_max of the master alone (docs/physics.md §4.5); +∞ if λ_max ≤ 0.
    pub fn critical_time_step(&self) -> f64 {
        let l = self.max_eigenvalue(None);
        if l > 0.0 {
            2.0 / l.sqrt()
        } else {
            f64::INFINITY
        }
    }

    /// First natural frequency ω1 (rad/s) on the free DOFs (docs/physics.md §4.5, §5.2).
    ///
    /// Inverse iteration K y = M x with Jacobi-preconditioned CG (element-by-element K, ‖r‖ ≤
    /// 1e-8 ‖b‖, warm started from x/λ) and the exact Rayleigh quotient yᵀKy / yᵀMy (an upper
    /// bound, quadratic in the vector's error), stopped at 1e-9 relative change: ω1 agrees with a
    /// dense eigen-solve to ~1e-10. Returns 0 for an unsupported (singular) model or when there is
    /// no free DOF. Cost ~5 solves of O(√cond K) CG iterations: 1 ms for the paper's 76 elements,
    /// ~1 s for 8,000, many minutes for 1e5 (pass the damping explicitly on such meshes).
    pub fn first_frequency(&self) -> f64 {
        let n = self.n_dofs();
        if self.fixed.iter().all(|f| *f) {
            return 0.0;
        }
        let mut diag = vec![0.0; n];
        for e in 0..self.ke_of.len() {
            if self.active[e] {
                for k in 0..8 {
                    diag[self.dofs[e][k]] += self.element_stiffness(e)[k][k];
                }
            }
        }
        let mut x = start_vector(&self.fixed);
        let mut b = vec![0.0; n];
        let mut y = vec![0.0; n];
        let mut ky = vec![0.0; n];
        let mut cg = Cg::new(n);
        let mut lambda = f64::NAN;
        for _ in 0..100 {
            for i in 0..n {
                b[i] = self.mass[i] * x[i];
            }
            // warm start: K y = M x with x ≈ φ1 gives y ≈ x/λ1
            if lambda > 0.0 {
                for i in 0..n {
                    y[i] = x[i] / lambda;
                }
            } else {
                y.iter_mut().for_each(|v| *v = 0.0);
            }
            if !cg.solve(self, &diag, &b, &mut y, 1e-8) {
                return 0.0;
            }
            // exact Rayleigh quotient (an upper bound of λ1, quadratic in the vector's error)
            self.internal_force(&y, &mut ky);
            let yky: f64 = (0..n)
                .filter(|&i| !self.fixed[i])
                .map(|i| y[i] * ky[i])
                .sum();
            let ymy: f64 = (0..n).map(|i| self.mass[i] * y[i] * y[i]).sum();
            if !(ymy > 0.0) {
                return 0.0;
            }
            let l = yky / ymy;
            let s = 1.0 / ymy.sqrt();
            for i in 0..n {
                x[i] = y[i] * s;
            }
            let converged = (l - lambda).abs() <= 1e-9 * l.abs();
            lambda = l;
            if converged {
                break;
            }
        }
        if lambda > 0.0 {
            lambda.sqrt()
        } else {
            0.0
        }
    }

    /// Default mass-proportional damping α = 2ω1 (critical damping of mode 1, docs/physics.md §5.2).
    pub fn default_damping(&self) -> f64 {
        2.0 * self.first_frequency()
    }
}

/// Deterministic pseudo-random unit vector (splitmix64), zero on fixed DOFs: has a component
/// along every mode, unlike a constant vector on a symmetric mesh.
fn start_vector(fixed: &[bool]) -> Vec<f64> {
    let mut s: u64 = 0x2545_F491_4F6C_DD1D;
    let mut x: Vec<f64> = fixed
        .iter()
        .map(|&f| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            let r = (z >> 11) as f64 / (1u64 << 53) as f64;
            if f {
                0.0
            } else {
                0.5 + r
            }
        })
        .collect();
    let nrm = dot(&x, &x).sqrt();
    if nrm > 0.0 {
        x.iter_mut().for_each(|v| *v /= nrm);
    }
    x
}

/// Largest eigenvalue of the symmetric tridiagonal matrix (diag a, off-diag b) by Sturm bisection.
fn tridiagonal_max_eigenvalue(a: &[f64], b: &[f64]) -> f64 {
    let k = a.len();
    let (mut lo, mut hi) = (f64::INFINITY, -f64::INFINITY);
    for i in 0..k {
        let r = if i > 0 { b[i - 1].abs() } else { 0.0 } + if i < k - 1 { b[i].abs() } else { 0.0 };
        lo = lo.min(a[i] - r);
        hi = hi.max(a[i] + r);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return f64::NAN;
    }
    // count of eigenvalues < x (Sturm sequence via LDLᵀ pivots)
    let count_below = |x: f64| -> usize {
        let mut c = 0;
        let mut p = 1.0;
        for i in 0..k {
            let b2 = if i > 0 { b[i - 1] * b[i - 1] } else { 0.0 };
            let mut dd = a[i] - x - if i > 0 { b2 / p } else { 0.0 };
            if dd == 0.0 {
                dd = -f64::EPSILON * (x.abs() + 1e-300);
            }
            if dd < 0.0 {
                c += 1;
            }
            p = dd;
        }
        c
    };
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if count_below(mid) == k {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tridiagonal_bisection_matches_dense() {
        let a = [2.0, -1.0, 3.5, 0.25, 1.0];
        let b = [0.5, 1.5, -0.75, 2.0];
        let t = nalgebra::DMatrix::from_fn(5, 5, |r, c| {
            if r == c {
                a[r]
            } else if r + 1 == c {
                b[r]
            } else if c + 1 == r {
                b[c]
            } else {
                0.0
            }
        });
        let ev = nalgebra::SymmetricEigen::new(t).eigenvalues;
        let top = ev.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!((tridiagonal_max_eigenvalue(&a, &b) - top).abs() < 1e-13 * top.abs());
    }
}
