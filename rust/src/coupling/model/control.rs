//! Control by an observation in the explicit scheme (docs/physics.md §5.10): a feedback on the
//! force λ of the first load, updated every master step so that the observation (a CMOD, a
//! deflection) follows its ramp.
//!
//! The law is an integral one on the error e = ō(n) − o(D^n), in velocity form,
//! λ^n = λ^{n−1} + (k_i Δt / c) e^n, with the gains taken from the structure itself:
//!
//! - c = ∂o/∂λ, the observation's static compliance: one static solve with the load at unit
//!   force, on the master (`fe`, NSM with ADR: the replaced elements stand for their PD), or on
//!   the quasi-static system K − K_s + Σ S of the equilibrium solver (docs/physics.md §5.8),
//!   whose particles give the observation by G. It is solved again when the substructures change
//!   and, with equilibrium regions, every [`COMPLIANCE_EVERY`] steps (breaks and softening raise
//!   it, and with it the loop gain).
//! - k_i = min(α, ω1²/α) / 4 (1/s), α the master's mass-proportional damping and ω1 its first
//!   frequency: a quarter of the Routh–Hurwitz bound k_i < α of one mode (docs/physics.md §5.10).
//!
//! The observation is read every step through [`Probe`]s found once per set of substructures:
//! the master's field, or the nearest free particle (from G D_b with its secant terms under the
//! equilibrium solver, `CondensedRegion::free_displacement`, from the body under ADR): one vector
//! of the region's columns per particle probe in the step, nothing else allocated.

// `!(x > 0.0)` is used on purpose so that NaN fails the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::observe::{observation_points, observation_value, Probe};
use super::{Method, Model, Observation, Solver};
use crate::fe::solve::static_solve;
use crate::{Error, Result};

/// With equilibrium regions, the compliance c is solved again every this many master steps (a
/// static solve of the master's size; bonds broken or softened since then changed it).
pub const COMPLIANCE_EVERY: u64 = 64;

/// The factor between the gain k_i and its bound (docs/physics.md §5.10).
pub const GAIN_MARGIN: f64 = 4.0;

/// The state of the explicit observation feedback (module docs).
#[derive(Debug, Clone)]
pub(super) struct Feedback {
    obs: Observation,
    /// The probes of the observation's points (the second only for a gauge).
    probes: [Option<Probe>; 2],
    /// The substructures the probes were found for: (count, replaced elements).
    key: (usize, usize),
    /// c = ∂o/∂λ (m/N).
    compliance: f64,
    /// k_i (1/s).
    rate: f64,
}

/// The integral gain k_i (1/s) of the feedback for damping `alpha` and first frequency `omega1`
/// (docs/physics.md §5.10): min(α, ω1²/α) / [`GAIN_MARGIN`].
pub fn feedback_rate(alpha: f64, omega1: f64) -> f64 {
    alpha.min(omega1 * omega1 / alpha) / GAIN_MARGIN
}

/// One step of the integral law (docs/physics.md §5.10): λ^n = λ^{n−1} + k_i Δt (ō − o) / c.
pub fn feedback_update(lambda: f64, rate: f64, dt: f64, compliance: f64, error: f64) -> f64 {
    lambda + rate * dt * error / compliance
}

impl Model {
    /// The explicit feedback's conditions (docs/physics.md §5.10): damping (an integral law on
    /// an undamped structure has no stable gain), a static compliance of the PD regions
    /// (PD-FEM's removed elements need the equilibrium solver) and one process.
    pub(super) fn check_feedback(&self) -> Result<()> {
        // PD-FEM's removed elements without an equilibrium region (ADR) have no static compliance.
        let solver = if self.options.analysis.method() == Method::PdFem
            && self.subs.iter().any(|s| s.region().is_none())
        {
            Solver::Adr
        } else {
            Solver::Equilibrium
        };
        let a = self.options.analysis;
        let refusal =
            super::options::control_refusal(a.method(), a.scheme(), Some(self.alpha), Some(solver));
        if let Some(why) = refusal {
            return Err(Error::Unsupported(format!("load.control: {why}")));
        }
        Ok(())
    }

    /// Set up the explicit feedback of an observation-controlled first load (none otherwise):
    /// its gain k_i from α and the master's first frequency `omega1` (of all its elements), its
    /// probes and its compliance.
    pub(super) fn init_feedback(&mut self, omega1: f64) -> Result<()> {
        let Some(&obs) = self.master.observation() else {
            return Ok(());
        };
        if self.is_quasistatic() {
            return Ok(());
        }
        if !(omega1 > 0.0) {
            return Err(Error::InvalidInput(
                "load.control: the master has no first frequency (is it supported?), so the \
                 observation feedback has no gain"
                    .into(),
            ));
        }
        self.feedback = Some(Feedback {
            obs,
            probes: [None, None],
            key: (usize::MAX, 0),
            compliance: 0.0,
            rate: feedback_rate(self.alpha, omega1),
        });
        self.refresh_feedback(true)
    }

    /// The substructures' signature: (count, replaced elements). Elements are only ever added
    /// to substructures, so every change changes it.
    fn feedback_key(&self) -> (usize, usize) {
        (
            self.subs.len(),
            self.subs.iter().map(|s| s.elements().len()).sum(),
        )
    }

    /// Find the probes for the current substructures and, with `solve`, the compliance.
    fn refresh_feedback(&mut self, solve: bool) -> Result<()> {
        let Some(fb) = self.feedback.as_ref() else {
            return Ok(());
        };
        let (a, b) = observation_points(&fb.obs);
        let probes = [
            Some(self.probe_at(a)?),
            b.map(|b| self.probe_at(b)).transpose()?,
        ];
        let key = self.feedback_key();
        if let Some(fb) = self.feedback.as_mut() {
            fb.probes = probes;
            fb.key = key;
        }
        if solve {
            self.solve_compliance()?;
        }
        Ok(())
    }

    /// After a restore: the probes of the restored substructures and the checkpoint's
    /// compliance (solved afresh if the checkpoint has none, an older one).
    pub(super) fn restore_feedback(&mut self, compliance: f64) -> Result<()> {
        if self.feedback.is_none() {
            return Ok(());
        }
        let keep = compliance.is_finite() && compliance != 0.0;
        self.refresh_feedback(!keep)?;
        if let (true, Some(fb)) = (keep, self.feedback.as_mut()) {
            fb.compliance = compliance;
        }
        Ok(())
    }

    /// The feedback's compliance c (m/N), 0 without a feedback (the checkpoint's value).
    pub fn feedback_compliance(&self) -> f64 {
        self.feedback.as_ref().map_or(0.0, |f| f.compliance)
    }

    /// The feedback's integral gain k_i (1/s), 0 without a feedback.
    pub fn feedback_rate(&self) -> f64 {
        self.feedback.as_ref().map_or(0.0, |f| f.rate)
    }

    /// c = ∂o/∂λ from one static solve with the first load at unit force (module docs); the
    /// observation linearised at the reference configuration (a gauge: the change of length
    /// along from → to).
    fn solve_compliance(&mut self) -> Result<()> {
        let Some(fb) = self.feedback.as_ref() else {
            return Ok(());
        };
        let (obs, probes) = (fb.obs, fb.probes);
        let regions = self.subs.iter().any(|s| s.region().is_some());
        // The controlled load at unit force: with regions its shares on PD particles are their
        // load columns (docs/physics.md §5.11); under ADR the master's K carries it all.
        let unit = if regions {
            self.master.unit_force(0)
        } else {
            self.master.unit_force_on_nodes(0)
        };
        let d1 =
            if regions {
                let n = self.master.step_count();
                let others = std::mem::replace(&mut self.fext, unit);
                let one = self.master_solve(n, false, Some(0));
                self.fext = others;
                match one? {
                    Some((d, _)) => d,
                    // The structure came apart (a mechanism): keep the last compliance; the load
                    // drop (or the energy guard) ends the run.
                    None if fb.compliance != 0.0 => return Ok(()),
                    None => return Err(Error::InvalidInput(
                        "load.control: the static system of the observation's compliance is not \
                         positive definite (is the structure supported?)"
                            .into(),
                    )),
                }
            } else {
                static_solve(&self.master, &unit)
            };
        let read = |p: &Option<Probe>| -> [f64; 2] {
            match p {
                Some(Probe {
                    particle: Some((k, q)),
                    ..
                }) if regions => {
                    let s = &self.subs[*k];
                    s.particle_displacement_with(*q, &d1, &s.unit_magnitudes(0))
                }
                Some(p) => p.master_displacement(&d1),
                None => [0.0; 2],
            }
        };
        let (ua, ub) = (read(&probes[0]), read(&probes[1]));
        let c = match obs {
            Observation::Gauge { from, to } => {
                let l = (to[0] - from[0]).hypot(to[1] - from[1]);
                ((to[0] - from[0]) * (ub[0] - ua[0]) + (to[1] - from[1]) * (ub[1] - ua[1])) / l
            }
            Observation::Deflection { .. } => observation_value(&obs, ua, [0.0; 2]),
        };
        let scale = ua[0].hypot(ua[1]).max(ub[0].hypot(ub[1]));
        if !(c.is_finite() && c.abs() > 1e-9 * scale) {
            return Err(Error::InvalidInput(format!(
                "load.control: the observation does not respond to the controlled load (static \
                 compliance {c:e} m/N), so no feedback can hold it"
            )));
        }
        if let Some(fb) = self.feedback.as_mut() {
            fb.compliance = c;
        }
        Ok(())
    }

    /// The feedback's observation at the current master displacements (module docs).
    fn feedback_observation(&self, fb: &Feedback) -> f64 {
        let d = self.master.d();
        let read = |p: &Option<Probe>| -> [f64; 2] {
            match p {
                Some(Probe {
                    particle: Some((k, q)),
                    ..
                }) => self.subs[*k].particle_displacement(*q, d),
                Some(p) => p.master_displacement(d),
                None => [0.0; 2],
            }
        };
        observation_value(&fb.obs, read(&fb.probes[0]), read(&fb.probes[1]))
    }

    /// Step n of the feedback, before F^n is formed (docs/physics.md §5.10): the probes and c
    /// after a change of the substructures, c every [`COMPLIANCE_EVERY`] steps with equilibrium
    /// regions, then λ^n = λ^{n−1} + k_i Δt (ō(n) − o(D^n)) / c.
    pub(super) fn feedback_step(&mut self, n: u64) -> Result<()> {
        let Some(fb) = self.feedback.as_ref() else {
            return Ok(());
        };
        if self.dist.active() && !self.subs.is_empty() {
            return Err(Error::Unsupported(
                "load.control (control by an observation) over MPI ranks with PD substructures: \
                 the feedback reads the regions every step, not available yet; run in one process"
                    .into(),
            ));
        }
        if fb.key != self.feedback_key() {
            self.refresh_feedback(true)?;
        } else if n > 0
            && n % COMPLIANCE_EVERY == 0
            && self.subs.iter().any(|s| s.region().is_some())
        {
            self.solve_compliance()?;
        }
        let Some(fb) = self.feedback.as_ref() else {
            return Ok(());
        };
        let error = self.master.load_magnitude(n) - self.feedback_observation(fb);
        let lambda = feedback_update(
            self.master.controlled_force(),
            fb.rate,
            self.dt,
            fb.compliance,
            error,
        );
        self.master
            .set_controlled_force(lambda)
            .map_err(|_| Error::Instability {
                step: n,
                message: format!(
                "observation control: the controlled force is no longer finite (error {error:e} m)"
            ),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// s³ + α s² + ω² s + k ω² at real s (one mode under the integral law, ω = 1).
    fn loop_polynomial(alpha: f64, k: f64, s: f64) -> f64 {
        s * s * s + alpha * s * s + s + k
    }

    #[test]
    fn the_gain_is_a_quarter_of_the_routh_hurwitz_bound() {
        for alpha in [0.05, 0.5, 1.0, 2.0, 8.0, 50.0] {
            let k = feedback_rate(alpha, 1.0);
            // Routh–Hurwitz of s³ + α s² + s + k: stable iff α·1 > k
            assert!(
                k > 0.0 && k <= alpha / GAIN_MARGIN + 1e-15,
                "α {alpha}: k {k}"
            );
            // overdamped: the reduced loop s² + s/α + k/α is critically damped
            if alpha > 1.0 {
                assert!((1.0 / alpha).powi(2) - 4.0 * k / alpha <= 1e-15);
            }
        }
    }

    #[test]
    fn at_the_default_damping_the_loop_has_three_real_poles_the_slowest_at_0_191() {
        // α = 2ω1: k = 1/8; the polynomial changes sign three times on the negative axis
        let (alpha, k) = (2.0, feedback_rate(2.0, 1.0));
        assert_eq!(k, 0.125);
        let mut roots = Vec::new();
        let mut s = 0.0;
        let ds = 1e-4;
        while s > -3.0 {
            if loop_polynomial(alpha, k, s) * loop_polynomial(alpha, k, s - ds) <= 0.0 {
                roots.push(s - ds / 2.0);
            }
            s -= ds;
        }
        assert_eq!(roots.len(), 3, "{roots:?}");
        assert!((roots[0] + 0.191).abs() < 1e-3, "slowest pole {}", roots[0]);
    }

    #[test]
    fn the_update_integrates_the_error_over_the_compliance() {
        // k_i Δt e / c = 100 · 1e-3 · 2e-6 / 1e-6 = 0.2 N
        let lambda = feedback_update(10.0, 100.0, 1e-3, 1e-6, 2e-6);
        assert!((lambda - 10.2).abs() < 1e-12, "{lambda}");
    }
}
