//! The master's equilibrium of a level (docs/physics.md §5.7–5.10): the superelements assembled
//! with the linear elements, the direct solve, control by an observation.

use crate::coupling::model::{Model, Observation};
use crate::{Error, Result};

impl Model {
    /// D of (K − K_s + Σ S) D = F^n on the free DOFs (module docs), F^n in `fext`, with the
    /// prescribed DOFs at their values of step `n` moved to the right-hand side
    /// (docs/physics.md §5.9), and the loads' reactions R = Σ_p sign·(K D − F^n)_p; None if the
    /// system is not positive definite (a mechanism: the structure came apart). DOFs without
    /// stiffness (nodes of replaced elements only, which no embedded particle follows) stay at 0.
    pub(super) fn master_equilibrium(&self, n: u64) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        self.master_solve(n, true, None)
    }

    /// The equilibrium of a level at the load of step `n`: [`Model::master_equilibrium`], or
    /// under observation control [`Model::controlled_equilibrium`].
    pub(super) fn level_equilibrium(&mut self, n: u64) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        if let Some(&obs) = self.master.observation() {
            self.controlled_equilibrium(n, &obs)
        } else {
            self.master_equilibrium(n)
        }
    }

    /// Control by an observation (docs/physics.md §5.10), an arc-length-type solve: the force λ
    /// of the first load is the unknown, and the constraint is that the observation equals the
    /// load's ramp at step `n`. With one factor, D0 solves every other load (and the prescribed
    /// displacements) with λ = 0 and D1 the first load at unit force; the observation of
    /// D0 + λ D1 is affine in λ to second order in the displacements, so λ follows from the
    /// slope, corrected until the constraint holds to 1e-12. Returns D = D0 + λ D1 and the
    /// reactions, with the master's controlled force set to λ; None for a mechanism. `obs` is
    /// the master's observation ([`Master::observation`](crate::fe::Master::observation)).
    pub(super) fn controlled_equilibrium(
        &mut self,
        n: u64,
        obs: &Observation,
    ) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        let target = self.master.load_magnitude(n);
        self.master.set_controlled_force(0.0)?;
        self.master.external_force(n, &mut self.fext);
        self.set_particle_loads(n)?;
        let Some((d0, r0)) = self.master_solve(n, true, None)? else {
            return Ok(None);
        };
        // The controlled load at unit force: its share on master nodes, and the share that PD
        // particles carry (docs/physics.md §5.11).
        let unit = self.master.unit_force(0);
        let others = std::mem::replace(&mut self.fext, unit);
        let one = self.master_solve(n, false, Some(0));
        self.fext = others;
        let Some((d1, r1)) = one? else {
            return Ok(None);
        };
        let combine =
            |lam: f64| -> Vec<f64> { d0.iter().zip(&d1).map(|(a, b)| a + lam * b).collect() };
        let o0 = self.observe_state(&d0, obs)?;
        self.set_controlled_particle_loads(n, 1.0)?;
        let slope = self.observe_state(&combine(1.0), obs)? - o0;
        if !(slope.is_finite() && slope != 0.0) {
            return Err(Error::Instability {
                step: n,
                message: format!(
                    "observation control: the observation does not respond to the controlled \
                     load (slope {slope:e} m/N)"
                ),
            });
        }
        let (mut lam, mut o) = (0.0, o0);
        for _ in 0..4 {
            lam += (target - o) / slope;
            self.set_controlled_particle_loads(n, lam)?;
            o = self.observe_state(&combine(lam), obs)?;
            if (o - target).abs() <= 1e-12 * target.abs().max(f64::MIN_POSITIVE) {
                break;
            }
        }
        self.set_controlled_particle_loads(n, lam)?;
        self.master.external_force(n, &mut self.fext);
        let r: Vec<f64> = r0.iter().zip(&r1).map(|(a, b)| a + lam * b).collect();
        Ok(Some((combine(lam), r)))
    }

    /// The controlled force at `lam` (N), also on the PD particles that share it.
    pub(super) fn set_controlled_particle_loads(&mut self, n: u64, lam: f64) -> Result<()> {
        self.master.set_controlled_force(lam)?;
        self.set_particle_loads(n)
    }

    /// The observation `obs` with the master at `d` and the bodies written at it.
    pub(super) fn observe_state(&mut self, d: &[f64], obs: &Observation) -> Result<f64> {
        let zero = vec![0.0; d.len()];
        let step = self.master.step_count();
        self.master.set_state(d, &zero, step)?;
        for s in &mut self.subs {
            s.mark_dirty();
        }
        self.sync_substructures();
        self.observe(obs)
    }

    /// [`Model::master_equilibrium`] with the prescribed displacements of step `n` and the
    /// forces shared by PD particles at their magnitudes or, if not `prescribed`, with both at
    /// zero (the response to the loads in `fext` alone) but for load `unit`'s shares on PD
    /// particles at unit magnitude (the unit response of a controlled load).
    pub(in crate::coupling::model) fn master_solve(
        &self,
        n: u64,
        prescribed: bool,
        unit: Option<usize>,
    ) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        let mut entries = crate::fe::direct::element_triplets(&self.master, &self.replaced);
        // The loads in fext and, if `prescribed`, the forces shared by PD particles, carried to
        // the nodes by their regions (−S_el λ, docs/physics.md §5.11).
        let mut f = self.fext.clone();
        for s in &self.subs {
            let Some(region) = s.region() else { continue };
            let (nodes, _) = s.contribution();
            let dof = |k: usize| 2 * nodes[k / 2] + k % 2;
            let nc = 2 * nodes.len();
            let lam: Vec<f64> = match (prescribed, unit) {
                (true, _) => s.particle_loads().1.to_vec(),
                (false, Some(k)) => s.unit_magnitudes(k),
                (false, None) => Vec::new(),
            };
            if lam.iter().any(|&v| v != 0.0) {
                let mut cols = vec![0.0; nc];
                cols.extend_from_slice(&lam);
                let mut fl = vec![0.0; nc];
                region.add_boundary_forces(&cols, &mut fl);
                for (k, v) in fl.into_iter().enumerate() {
                    f[dof(k)] += v;
                }
            }
            for a in 0..nc {
                for b in 0..nc {
                    // S is symmetric to rounding: its symmetric part.
                    let v = 0.5 * (region.s(a, b) + region.s(b, a));
                    entries.push((dof(a), dof(b), v));
                }
            }
        }
        crate::fe::direct::direct_solve(&self.master, &entries, &f, prescribed.then_some(n))
    }
}
