//! The explicit integrator of the master model (docs/physics.md §5.2, §5.9, §5.11): K·D element
//! by element, the state and the central-difference step with mass-proportional damping.

use super::Master;
use crate::{Error, Result};

impl Master {
    /// out += K_e d_e for one element (the inner kernel of the element loops). K_e is symmetric,
    /// so it is applied as Σ_c (row c)·d_c: contiguous rows into an 8-wide accumulator (SIMD).
    #[inline(always)]
    fn add_ke_de(ke: &[[f64; 8]; 8], dofs: &[usize; 8], d: &[f64], out: &mut [f64]) {
        let mut acc = [0.0; 8];
        for (row, &dof) in ke.iter().zip(dofs) {
            let dc = d[dof];
            for r in 0..8 {
                acc[r] += row[r] * dc;
            }
        }
        for (a, &dof) in acc.iter().zip(dofs) {
            out[dof] += a;
        }
    }

    /// out = K·d over the active elements, element by element (no global matrix; overwrites).
    pub fn internal_force(&self, d: &[f64], out: &mut [f64]) {
        let n = self.n_dofs();
        assert!(
            d.len() == n && out.len() == n,
            "internal_force: wrong vector length"
        );
        out.iter_mut().for_each(|f| *f = 0.0);
        for ((&k, dofs), &act) in self.ke_of.iter().zip(&self.dofs).zip(&self.active) {
            if act {
                Self::add_ke_de(&self.ke_unique[k as usize], dofs, d, out);
            }
        }
    }

    /// out += Σ_{e ∈ elems} K_e d_e, whether active or not (the K_s D_s term of the force
    /// corrector, docs/physics.md §5.1). Unknown element ids are skipped.
    pub fn add_element_forces(&self, elems: &[usize], d: &[f64], out: &mut [f64]) {
        let n = self.n_dofs();
        assert!(
            d.len() == n && out.len() == n,
            "add_element_forces: wrong vector length"
        );
        for &e in elems {
            if let (Some(&k), Some(dofs)) = (self.ke_of.get(e), self.dofs.get(e)) {
                Self::add_ke_de(&self.ke_unique[k as usize], dofs, d, out);
            }
        }
    }

    /// Lumped mass per DOF (0 on massless DOFs).
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// Displacements D^n.
    pub fn d(&self) -> &[f64] {
        &self.d
    }

    /// Half-step velocities Ḋ^{n−1/2}.
    pub fn v(&self) -> &[f64] {
        &self.v
    }

    /// Replaces the state (D^n, Ḋ^{n−1/2}, n). Fixed DOFs are set to zero.
    pub fn set_state(&mut self, d: &[f64], v: &[f64], step: u64) -> Result<()> {
        let n = self.n_dofs();
        if d.len() != n || v.len() != n {
            return Err(Error::InvalidInput(format!(
                "state vectors must have {n} entries (got d: {}, v: {})",
                d.len(),
                v.len()
            )));
        }
        if let Some(i) = d.iter().chain(v).position(|x| !x.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "state entry {} of {} is not finite",
                i % n,
                if i < n { "d" } else { "v" }
            )));
        }
        for i in 0..n {
            let free = !self.fixed[i];
            self.d[i] = if free { d[i] } else { 0.0 };
            self.v[i] = if free { v[i] } else { 0.0 };
        }
        self.step = step;
        Ok(())
    }

    /// Number of steps taken (n of D^n).
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// One central-difference step with mass-proportional damping C = αM (paper Eqs. 25–26):
    /// Ḋ^{n+1/2} = [(2 − αΔt) Ḋ^{n−1/2} + 2Δt M⁻¹(rhs − K D^n)] / (2 + αΔt),
    /// D^{n+1} = D^n + Δt Ḋ^{n+1/2}, with rhs = F^n + F̃^n. Fixed DOFs stay at 0; n += 1.
    pub fn step(&mut self, dt: f64, alpha: f64, rhs: &[f64]) {
        let n = self.n_dofs();
        assert_eq!(rhs.len(), n, "step: rhs has wrong length");
        let mut kd = std::mem::take(&mut self.scratch);
        self.internal_force(&self.d, &mut kd);
        self.central_difference_update(dt, alpha, rhs, &kd);
        if !self.prescribed.is_empty() {
            self.advance_prescribed(dt, rhs, &kd);
        }
        self.scratch = kd;
        self.step += 1;
    }

    /// The prescribed DOFs of a step n → n+1 (docs/physics.md §5.9): the reactions at D^n,
    /// R = Σ_p sign·(K D^n − F_m^n)_p (the static part: the force that holds the loaded nodes
    /// where they are, without their own inertia), then D^{n+1} = the prescribed values at
    /// n+1 and Ḋ^{n+1/2} = their change over Δt; the power R·Ḋ for the energy guard.
    fn advance_prescribed(&mut self, dt: f64, rhs: &[f64], kd: &[f64]) {
        self.reactions.iter_mut().for_each(|r| *r = 0.0);
        let mut power = 0.0;
        for p in &self.prescribed {
            let residual = kd[p.dof] - rhs[p.dof];
            self.reactions[p.load] += p.sign * residual;
            let next = p.sign * self.loads[p.load].magnitude(self.step + 1);
            let v = (next - self.d[p.dof]) / dt;
            self.v[p.dof] = v;
            self.d[p.dof] = next;
            power += residual * v;
        }
        self.prescribed_power = power;
    }

    /// The central-difference update of paper Eqs. 25–26 (docs/physics.md §5.2), with the
    /// internal force `kd` = K D^n already computed: on every free DOF,
    /// Ḋ^{n+1/2} = c1 Ḋ^{n−1/2} + c2 M⁻¹(F_m^n − K D^n) with c1 = (2 − αΔt)/(2 + αΔt) and
    /// c2 = 2Δt/(2 + αΔt), then D^{n+1} = D^n + Δt Ḋ^{n+1/2}. Fixed DOFs are left at 0
    /// (docs/physics.md §5.2–5.3: supports and the massless DOFs of removed elements).
    fn central_difference_update(&mut self, dt: f64, alpha: f64, rhs: &[f64], kd: &[f64]) {
        let n = self.n_dofs();
        let den = 2.0 + alpha * dt;
        let c1 = (2.0 - alpha * dt) / den;
        let c2 = 2.0 * dt / den;
        // A plate's DOFs share one state (they are equal): taken before the per-DOF update.
        let plates: Vec<(f64, f64)> = self
            .ties
            .iter()
            .map(|t| (self.v[t.dofs[0]], self.d[t.dofs[0]]))
            .collect();
        for i in 0..n {
            if self.fixed[i] || self.constrained[i] {
                continue;
            }
            let vi = c1 * self.v[i] + c2 * self.inv_mass[i] * (rhs[i] - kd[i]);
            self.v[i] = vi;
            self.d[i] += dt * vi;
        }
        // A rigid plate (docs/physics.md §5.11): one DOF of the summed mass under the summed
        // force.
        for (t, (v0, d0)) in self.ties.iter().zip(plates) {
            let m: f64 = t.dofs.iter().map(|&i| self.mass[i]).sum();
            if m <= 0.0 {
                continue;
            }
            let f: f64 = t.dofs.iter().map(|&i| rhs[i] - kd[i]).sum();
            let v = c1 * v0 + c2 * f / m;
            for &i in &t.dofs {
                self.v[i] = v;
                self.d[i] = d0 + dt * v;
            }
        }
    }
}
