//! The coupled critical time step (docs/physics.md §5.6, §5.7): 2/√λ_max of M⁻¹(K + K_c − K_s),
//! recomputed whenever substructures are created or grow. K_c is what the substructures add to
//! the master: under ADR the collars' bonds, which stiffen the auxiliary nodes (K_add, so the
//! master's own Δt_cr is not enough); at equilibrium each region's superelement S, whose
//! stiffness replaces K_s and leaves the step close to the master's own.

use super::{Method, Model};
use crate::coupling::substructure::Substructure;
use crate::{Error, Result};

impl Model {
    /// Linearised stiffness the collars add to the master (docs/physics.md §5.6), minus K_s for NSM:
    /// y += (K_add − K_s)·x.
    fn add_coupling_stiffness(&self, x: &[f64], y: &mut [f64]) {
        for s in &self.subs {
            if let Some(region) = s.region() {
                // At equilibrium the region is its superelement: S on its master nodes (§5.7).
                let (nodes, _) = s.contribution();
                let xb: Vec<f64> = nodes
                    .iter()
                    .flat_map(|&n| [x[2 * n], x[2 * n + 1]])
                    .collect();
                let mut yb = vec![0.0; xb.len()];
                region.add_stiffness(&xb, &mut yb);
                for (k, &n) in nodes.iter().enumerate() {
                    y[2 * n] += yb[2 * k];
                    y[2 * n + 1] += yb[2 * k + 1];
                }
            } else {
                self.add_collar_stiffness(s, x, y);
            }
            if self.options.analysis.method() == Method::Nsm {
                for &e in s.elements() {
                    let ke = self.master.element_stiffness(e);
                    let dofs = self.master.dofs_of(e);
                    for a in 0..8 {
                        let mut v = 0.0;
                        for b in 0..8 {
                            v += ke[a][b] * x[dofs[b]];
                        }
                        y[dofs[a]] -= v;
                    }
                }
            }
        }
    }

    /// The dynamic collar's K_add (ADR substructures): the linearised bonds of the embedded
    /// particles to free ones, on the master nodes (docs/physics.md §5.6).
    fn add_collar_stiffness(&self, s: &Substructure, x: &[f64], y: &mut [f64]) {
        {
            let k = s.body().boundary_stiffness();
            let emb = s.embedding();
            for r in 0..emb.rows() {
                let u = emb.interpolate(r, x);
                let ki = k[emb.particle[r]];
                let f = [ki[0] * u[0] + ki[1] * u[1], ki[1] * u[0] + ki[2] * u[1]];
                emb.scatter_row_to_nodes(r, f, y);
            }
        }
    }

    /// Recompute the coupled critical step and the step in use (at creation and growth).
    pub(super) fn update_time_step(&mut self) -> Result<()> {
        self.balance_parallelism();
        self.dt_critical = match self.options.analysis.method() {
            Method::Fe | Method::FullPd => self.dt_critical_fe,
            Method::Nsm | Method::PdFem => {
                let extra = |x: &[f64], y: &mut [f64]| self.add_coupling_stiffness(x, y);
                let lam = self.master.max_eigenvalue(Some(&extra));
                if lam > 0.0 && lam.is_finite() {
                    2.0 / lam.sqrt()
                } else {
                    self.dt_critical_fe
                }
            }
        };
        if let Some(dt) = self.forced_dt {
            self.dt = dt;
            return Ok(());
        }
        match self.options.time_step {
            Some(dt) if !(dt > 0.0 && dt.is_finite()) => Err(Error::InvalidInput(format!(
                "time_step must be a positive number, got {dt}"
            ))),
            Some(dt) if dt > self.dt_critical && self.options.analysis.method() != Method::FullPd => {
                Err(Error::TimeStep {
                    given: dt,
                    critical: self.dt_critical,
                    what: match self.options.analysis.method() {
                        Method::Fe => "the master model".into(),
                        _ => "the coupled model: the PD collar stiffens the auxiliary nodes, docs/physics.md §5.6".into(),
                    },
                })
            }
            Some(dt) => {
                self.dt = dt;
                Ok(())
            }
            None => {
                self.dt = 0.9 * self.dt_critical;
                Ok(())
            }
        }
    }

    /// TEST-ONLY escape hatch: impose the time step `dt` without the stability check of
    /// docs/physics.md §5.6 (so that the instability guards can be tested). Never use it for results.
    pub fn force_time_step(&mut self, dt: f64) -> Result<()> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "time_step must be a positive number, got {dt}"
            )));
        }
        self.forced_dt = Some(dt);
        self.dt = dt;
        Ok(())
    }
}
