//! The guards of a run: non-finite values, the energy guard, and the memory estimate and
//! limit of the PD bodies (issue 7). Each turns a failure that would otherwise show as garbage
//! results (or an out-of-memory kill) into an error with its likely cause.

use super::limits::{
    fmt_bytes, pd_memory_estimate, BYTES_PER_BOND_SLOT, BYTES_PER_SLOT, ENERGY_GUARD_FACTOR,
};
use super::{Method, Model};
use crate::{Error, Result};
impl Model {
    /// Memory cap of the PD bodies (bytes): [`DEFAULT_MEMORY_LIMIT`](super::DEFAULT_MEMORY_LIMIT) or `PDNSM_MEMORY_LIMIT`.
    pub fn memory_limit(&self) -> u64 {
        self.memory_limit
    }

    /// Change the memory cap of the PD bodies (bytes, ≥ 1).
    pub fn set_memory_limit(&mut self, bytes: u64) {
        self.memory_limit = bytes.max(1);
    }

    /// [`pd_memory_estimate`] of a PD body over `elements` of the master (bytes).
    pub fn pd_memory_estimate(&self, elements: &[usize]) -> u64 {
        let Some(layout) = self.layout.as_ref() else {
            return 0;
        };
        let mesh = self.master.mesh();
        let quads: Vec<[[f64; 2]; 4]> = elements
            .iter()
            .filter(|&&e| e < mesh.n_elements())
            .map(|&e| mesh.quad(e))
            .collect();
        pd_memory_estimate(&quads, layout.params.spacing, layout.params.horizon)
    }

    /// Refuse a new PD body over `elements` whose estimate, with the other substructures
    /// (all but those listed in `replacing`), exceeds the memory cap: before allocating.
    pub(super) fn check_pd_memory(&self, elements: &[usize], replacing: &[usize]) -> Result<()> {
        let new = self.pd_memory_estimate(elements);
        let others: u64 = self
            .subs
            .iter()
            .enumerate()
            .filter(|(k, _)| !replacing.contains(k))
            .map(|(_, s)| self.pd_memory_estimate(s.elements()))
            .fold(0u64, |a, b| a.saturating_add(b));
        let total = new.saturating_add(others);
        if total > self.memory_limit {
            let p = &self
                .layout
                .as_ref()
                .expect("estimate > 0 needs a layout")
                .params;
            return Err(Error::InvalidInput(format!(
                "the PD region of {} element(s) needs about {} (memory estimate: lattice slots of the region's bounding box plus a collar, spacing {} m, horizon {} m, ~{} B/slot + {} B per bond slot; other substructures {}), above the limit of {}: use a coarser spacing, a smaller region, or raise PDNSM_MEMORY_LIMIT (bytes)",
                elements.len(),
                fmt_bytes(new),
                p.spacing,
                p.horizon,
                BYTES_PER_SLOT,
                BYTES_PER_BOND_SLOT,
                fmt_bytes(others),
                fmt_bytes(self.memory_limit)
            )));
        }
        Ok(())
    }

    /// A non-finite force corrector after the substructure phase of step `n` (the PD diverged):
    /// stop before the master integrates it.
    pub(super) fn check_corrector_finite(&self, n: u64) -> Result<()> {
        if let Some(i) = self.rhs.iter().position(|v| !v.is_finite()) {
            return Err(Error::Instability {
                step: n,
                message: format!(
                    "non-finite force corrector at master DOF {i} (node {}): the PD substructure diverged; check the time step, ADR mass factor and loads",
                    i / 2
                ),
            });
        }
        Ok(())
    }

    /// Non-finite master displacements or PD particle displacements (checked every 64 steps).
    pub(super) fn check_finite(&self, n: u64) -> Result<()> {
        if let Some(i) = self.master.d().iter().position(|v| !v.is_finite()) {
            return Err(Error::Instability {
                step: n,
                message: format!(
                    "non-finite displacement at master DOF {i} (node {}); likely cause: time step {:.3e} s against a critical {:.3e} s, or damping",
                    i / 2,
                    self.dt,
                    self.dt_critical
                ),
            });
        }
        for (k, s) in self.subs.iter().enumerate() {
            if let Some(p) = self.substructure_nonfinite(k) {
                return Err(Error::Instability {
                    step: n,
                    message: format!(
                        "non-finite displacement of PD particle {p} at {:?} in substructure {k}; likely cause: ADR mass factor too small or loads too large",
                        s.body().positions()[p]
                    ),
                });
            }
        }
        Ok(())
    }

    /// Σ Δt F^n·Ḋ^{n+1/2} over the loaded DOFs, after a master step.
    pub(super) fn accumulate_external_work(&mut self) {
        let v = self.master.v();
        let mut w = 0.0;
        for (f, vi) in self.fext.iter().zip(v) {
            if *f != 0.0 {
                w += f * vi;
            }
        }
        self.external_work += self.dt * (w + self.master.prescribed_power());
        // The forces shared by PD particles (docs/physics.md §5.11): their work in the step.
        self.external_work += self.subs.iter().map(|s| s.load_work).sum::<f64>();
    }

    /// Energy guard: kinetic energy above [`ENERGY_GUARD_FACTOR`] × the external work means the
    /// integration creates energy (time step, ADR mass, loads); also catches non-finite values.
    pub(super) fn check_energy(&self, n: u64) -> Result<()> {
        if self.options.analysis.method() == Method::FullPd {
            return Ok(());
        }
        let t = self.master.kinetic_energy();
        let w = self.external_work.max(0.0);
        if t.is_finite() && t <= ENERGY_GUARD_FACTOR * w || t == 0.0 {
            return Ok(());
        }
        // The worst node: largest speed.
        let v = self.master.v();
        let mut worst = (0usize, 0.0f64);
        for a in 0..v.len() / 2 {
            let s = v[2 * a].hypot(v[2 * a + 1]);
            if !s.is_finite() || s > worst.1 {
                worst = (a, s);
                if !s.is_finite() {
                    break;
                }
            }
        }
        let x = self.master.mesh().nodes()[worst.0];
        let cause = if self.dt > self.dt_critical {
            format!(
                "the time step {:.4e} s is {:.2} x the critical step {:.4e} s (docs/physics.md §5.6)",
                self.dt,
                self.dt / self.dt_critical,
                self.dt_critical
            )
        } else if self.subs.is_empty() {
            format!(
                "the loads or the damping (time step {:.4e} s, critical {:.4e} s)",
                self.dt, self.dt_critical
            )
        } else {
            format!(
                "the PD substructure (ADR mass factor too small, or loads too large) or the time step {:.4e} s against the critical {:.4e} s",
                self.dt, self.dt_critical
            )
        };
        Err(Error::Instability {
            step: n,
            message: format!(
                "kinetic energy {t:.4e} J exceeds {ENERGY_GUARD_FACTOR} x the external work {w:.4e} J (energy is being created); worst master node {} at ({:.4}, {:.4}) m, speed {:.4e} m/s; likely cause: {cause}",
                worst.0, x[0], x[1], worst.1
            ),
        })
    }
}
