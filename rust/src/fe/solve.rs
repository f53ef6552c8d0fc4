//! Linear solves with the master's element-by-element K on its free DOFs (docs/physics.md §4.2):
//! Jacobi-preconditioned conjugate gradients, never a global matrix.
//!
//! Two CG loops remain on purpose: [`static_solve`] (a static solution from zero, to 1e-13, for
//! the collapse compliance of the coupled model) and `Cg` (reusable buffers, a warm start and
//! a caller's tolerance, for the inverse iteration of [`Master::first_frequency`]). They differ
//! in their masks (a DOF with no stiffness on its diagonal), their stopping tests and the
//! summation of the residual norm, so merging them would change results in the last bits.

// `!(x > 0.0)` is used on purpose so that NaN fails the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::master::Master;

/// Σ a_i b_i in index order.
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solve K d = f on the free DOFs by Jacobi-preconditioned CG with the element-by-element K.
///
/// A rigid plate's DOFs (docs/physics.md §5.11) are one unknown, held by the first of them: CG
/// runs on Pᵀ K P with Pᵀ f (P spreads a plate's value over its DOFs), the Jacobi diagonal the
/// plate's summed diagonal; without plates P is the identity and nothing changes.
pub fn static_solve(master: &Master, f: &[f64]) -> Vec<f64> {
    let n = master.n_dofs();
    let rep = master.plate_representatives();
    let plates = master.has_plates();
    let mut diag = vec![0.0; n];
    for e in 0..master.mesh().n_elements() {
        if !master.is_active(e) {
            continue;
        }
        let ke = master.element_stiffness(e);
        for (a, &g) in master.dofs_of(e).iter().enumerate() {
            diag[rep[g]] += ke[a][a];
        }
    }
    let free = |i: usize| rep[i] == i && !master.is_fixed(i) && diag[i] > 0.0;
    let spread = |x: &mut [f64]| {
        for i in 0..n {
            x[i] = x[rep[i]];
        }
    };
    let reduce = |y: &mut [f64]| {
        for i in (0..n).filter(|&i| rep[i] != i) {
            y[rep[i]] += y[i];
            y[i] = 0.0;
        }
    };
    let mut full = vec![0.0; if plates { n } else { 0 }];
    let mut apply = |x: &[f64], y: &mut [f64]| {
        if plates {
            full.copy_from_slice(x);
            spread(&mut full);
            master.internal_force(&full, y);
            reduce(y);
        } else {
            master.internal_force(x, y);
        }
        for i in 0..n {
            if !free(i) {
                y[i] = 0.0;
            }
        }
    };
    let mut x = vec![0.0; n];
    let mut fr = f.to_vec();
    if plates {
        reduce(&mut fr);
    }
    let f = &fr;
    let mut r: Vec<f64> = (0..n).map(|i| if free(i) { f[i] } else { 0.0 }).collect();
    let mut z: Vec<f64> = (0..n)
        .map(|i| if free(i) { r[i] / diag[i] } else { 0.0 })
        .collect();
    let mut p = z.clone();
    let mut q = vec![0.0; n];
    let mut rz = dot(&r, &z);
    let r0 = dot(&r, &r).sqrt();
    if r0 == 0.0 {
        return x;
    }
    for _ in 0..(20 * n + 100) {
        apply(&p, &mut q);
        let pq = dot(&p, &q);
        if pq <= 0.0 {
            break;
        }
        let a = rz / pq;
        for i in 0..n {
            x[i] += a * p[i];
            r[i] -= a * q[i];
        }
        if dot(&r, &r).sqrt() <= 1e-13 * r0 {
            break;
        }
        for i in 0..n {
            z[i] = if free(i) { r[i] / diag[i] } else { 0.0 };
        }
        let rz1 = dot(&r, &z);
        let b = rz1 / rz;
        rz = rz1;
        for i in 0..n {
            p[i] = z[i] + b * p[i];
        }
    }
    if plates {
        spread(&mut x);
    }
    x
}

/// Jacobi-preconditioned conjugate gradients on the free DOFs with the element-by-element K.
pub(super) struct Cg {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    kp: Vec<f64>,
}

impl Cg {
    pub(super) fn new(n: usize) -> Cg {
        Cg {
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            kp: vec![0.0; n],
        }
    }

    /// Solves K y = b on the free DOFs (y = 0 on fixed ones) from the initial guess in y, to
    /// ‖r‖ ≤ tol ‖b‖; false if CG fails (singular K) within 20·n iterations.
    pub(super) fn solve(
        &mut self,
        m: &Master,
        diag: &[f64],
        b: &[f64],
        y: &mut [f64],
        tol: f64,
    ) -> bool {
        let n = b.len();
        let fixed = &m.fixed;
        for i in 0..n {
            if fixed[i] || !y[i].is_finite() {
                y[i] = 0.0;
            }
        }
        m.internal_force(y, &mut self.kp);
        let mut bn = 0.0;
        for i in 0..n {
            self.r[i] = if fixed[i] { 0.0 } else { b[i] - self.kp[i] };
            bn += if fixed[i] { 0.0 } else { b[i] * b[i] };
            self.z[i] = if fixed[i] || !(diag[i] > 0.0) {
                0.0
            } else {
                self.r[i] / diag[i]
            };
            self.p[i] = self.z[i];
        }
        let bn = bn.sqrt();
        if bn == 0.0 {
            y.iter_mut().for_each(|v| *v = 0.0);
            return true;
        }
        if dot(&self.r, &self.r).sqrt() <= tol * bn {
            return true;
        }
        let mut rz = dot(&self.r, &self.z);
        for _ in 0..(20 * n + 100) {
            m.internal_force(&self.p, &mut self.kp);
            for i in 0..n {
                if fixed[i] {
                    self.kp[i] = 0.0;
                }
            }
            let pkp = dot(&self.p, &self.kp);
            if !(pkp > 0.0) {
                return false;
            }
            let a = rz / pkp;
            let mut rn = 0.0;
            for i in 0..n {
                y[i] += a * self.p[i];
                self.r[i] -= a * self.kp[i];
                rn += self.r[i] * self.r[i];
            }
            if rn.sqrt() <= tol * bn {
                return true;
            }
            for i in 0..n {
                self.z[i] = if fixed[i] || !(diag[i] > 0.0) {
                    0.0
                } else {
                    self.r[i] / diag[i]
                };
            }
            let rz_new = dot(&self.r, &self.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                self.p[i] = self.z[i] + beta * self.p[i];
            }
        }
        false
    }
}
