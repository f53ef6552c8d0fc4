//! The model's observations (docs/physics.md §5.9–5.10): a gauge or a deflection read from the
//! master field or the PD field, and the probes of the explicit feedback; the types are
//! `observe.rs`'s.

use super::observe::{observation_points, observation_value, Probe, LOCATE_TOL};
use super::{Model, Observation};
use crate::fe::q4;
use crate::{Error, Result};
impl Model {
    /// The [`Probe`] of point `x` of the undeformed structure with the current substructures.
    pub(super) fn probe_at(&self, x: [f64; 2]) -> Result<Probe> {
        let mesh = self.master.mesh();
        let holding: Vec<(usize, [f64; 2])> = (0..mesh.n_elements())
            .filter_map(|e| q4::locate(&mesh.quad(e), x, LOCATE_TOL).map(|xi| (e, xi)))
            .collect();
        let Some(&(first, xi)) = holding.first() else {
            return Err(Error::InvalidInput(format!(
                "the point {x:?} lies outside the mesh"
            )));
        };
        let mut particle = None;
        if let Some(&(e, _)) = holding.iter().find(|(e, _)| self.replaced[*e]) {
            if let Some(k) = self.subs.iter().position(|s| s.elements().contains(&e)) {
                let s = &self.subs[k];
                let pos = s.body().positions();
                let nearest = s.free.iter().copied().min_by(|&a, &b| {
                    let da = (pos[a][0] - x[0]).hypot(pos[a][1] - x[1]);
                    let db = (pos[b][0] - x[0]).hypot(pos[b][1] - x[1]);
                    da.total_cmp(&db).then(a.cmp(&b))
                });
                particle = nearest.map(|p| (k, p));
            }
        }
        Ok(Probe {
            nodes: mesh.elements()[first],
            shape: q4::shape(xi),
            particle,
        })
    }

    /// The displacement (m) at point `x` of the undeformed structure (module docs). The
    /// substructures' bodies are up to date after [`Model::advance`] and [`Model::step`].
    pub fn displacement_at(&self, x: [f64; 2]) -> Result<[f64; 2]> {
        let probe = self.probe_at(x)?;
        Ok(match probe.particle {
            Some((k, p)) => self.subs[k].body().displacements()[p],
            None => probe.master_displacement(self.master.d()),
        })
    }

    /// The value of `obs` at the current state (m): docs/physics.md §5.9.
    pub fn observe(&self, obs: &Observation) -> Result<f64> {
        if let Observation::Deflection { direction, .. } = *obs {
            let len = direction[0].hypot(direction[1]);
            if !(len > 0.0 && len.is_finite()) {
                return Err(Error::InvalidInput(format!(
                    "an observed direction must be finite and non-zero, got {direction:?}"
                )));
            }
        }
        let (a, b) = observation_points(obs);
        let ua = self.displacement_at(a)?;
        let ub = match b {
            Some(b) => self.displacement_at(b)?,
            None => [0.0; 2],
        };
        Ok(observation_value(obs, ua, ub))
    }

    /// An observation-controlled first load needs a method and scheme that can control it
    /// ([`control_refusal`](super::options::control_refusal)); its observation's points must
    /// lie in the mesh. The explicit scheme's feedback has its own conditions
    /// ([`Model::check_feedback`]).
    pub(super) fn check_observation_control(&self) -> Result<()> {
        let Some(&obs) = self.master.observation() else {
            return Ok(());
        };
        let a = self.options.analysis;
        let refusal = super::options::control_refusal(a.method(), a.scheme(), None, None);
        if let Some(why) = refusal {
            return Err(Error::Unsupported(format!("load.control: {why}")));
        }
        if !self.is_quasistatic() {
            self.check_feedback()?;
        }
        self.observe(&obs).map(|_| ())
    }
}
