//! Observations (deck `[[observe]]`, docs/physics.md §5.9): the displacement of the structure at
//! a point, from which the run derives a gauge's change of length (a CMOD) or a deflection.
//!
//! Where a PD region holds the point, the displacement is the PD field's, the one that sees the
//! crack: the displacement of the free particle nearest to it (a point on a free face takes the
//! first row of particles, half a spacing inside). Elsewhere it is the master's field, interpolated
//! with the Q4 shape functions (docs/physics.md §4.1) of the element that holds it. With adaptive
//! NSM a point moves from the master's field to its particle's when its element is replaced.

use super::Model;
use crate::fe::q4;
use crate::{Error, Result};

/// An observation that can control the first load (docs/physics.md §5.10): a gauge's change of
/// length, or a point's displacement along a direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Observation {
    /// |to + u_to − from − u_from| − |to − from| (m): a CMOD, a clip gauge.
    Gauge {
        /// First point (m).
        from: [f64; 2],
        /// Second point (m).
        to: [f64; 2],
    },
    /// u(at) · direction (m), the direction normalised: a deflection.
    Deflection {
        /// The point (m).
        at: [f64; 2],
        /// The direction (non-zero).
        direction: [f64; 2],
    },
}

/// Tolerance in natural coordinates of "the element holds the point" (a point on a face or a
/// corner belongs to every element that shares it).
const LOCATE_TOL: f64 = 1e-9;

impl Model {
    /// The displacement (m) at point `x` of the undeformed structure (module docs). The
    /// substructures' bodies are up to date after [`Model::advance`] and [`Model::step`].
    pub fn displacement_at(&self, x: [f64; 2]) -> Result<[f64; 2]> {
        let mesh = self.master.mesh();
        let holding: Vec<(usize, [f64; 2])> = (0..mesh.n_elements())
            .filter_map(|e| q4::locate(&mesh.quad(e), x, LOCATE_TOL).map(|xi| (e, xi)))
            .collect();
        let Some(&(first, xi)) = holding.first() else {
            return Err(Error::InvalidInput(format!(
                "the point {x:?} lies outside the mesh"
            )));
        };
        if let Some(&(e, _)) = holding.iter().find(|(e, _)| self.replaced[*e]) {
            if let Some(s) = self.subs.iter().find(|s| s.elements().contains(&e)) {
                let body = s.body();
                let pos = body.positions();
                let nearest = s.free.iter().copied().min_by(|&a, &b| {
                    let da = (pos[a][0] - x[0]).hypot(pos[a][1] - x[1]);
                    let db = (pos[b][0] - x[0]).hypot(pos[b][1] - x[1]);
                    da.total_cmp(&db).then(a.cmp(&b))
                });
                if let Some(p) = nearest {
                    return Ok(body.displacements()[p]);
                }
            }
        }
        let n = q4::shape(xi);
        let d = self.master.d();
        let nodes = mesh.elements()[first];
        let mut u = [0.0; 2];
        for (a, &node) in nodes.iter().enumerate() {
            u[0] += n[a] * d[2 * node];
            u[1] += n[a] * d[2 * node + 1];
        }
        Ok(u)
    }

    /// The value of `obs` at the current state (m): docs/physics.md §5.9.
    pub fn observe(&self, obs: &Observation) -> Result<f64> {
        Ok(match *obs {
            Observation::Gauge { from, to } => {
                let (ua, ub) = (self.displacement_at(from)?, self.displacement_at(to)?);
                let now = [
                    to[0] + ub[0] - from[0] - ua[0],
                    to[1] + ub[1] - from[1] - ua[1],
                ];
                now[0].hypot(now[1]) - (to[0] - from[0]).hypot(to[1] - from[1])
            }
            Observation::Deflection { at, direction } => {
                let len = direction[0].hypot(direction[1]);
                if !(len > 0.0 && len.is_finite()) {
                    return Err(Error::InvalidInput(format!(
                        "an observed direction must be finite and non-zero, got {direction:?}"
                    )));
                }
                let u = self.displacement_at(at)?;
                (u[0] * direction[0] + u[1] * direction[1]) / len
            }
        })
    }

    /// An observation-controlled first load needs its observation, the quasi-static scheme
    /// (the explicit feedback is not available yet) and a master (not full PD); its points must
    /// lie in the mesh.
    pub(super) fn check_observation_control(&self) -> Result<()> {
        if !self.master.is_observation_controlled() {
            return Ok(());
        }
        let Some(obs) = self.options.observation else {
            return Err(Error::InvalidInput(
                "the first load is controlled by an observation, but none is given".into(),
            ));
        };
        if !self.is_quasistatic() {
            return Err(Error::Unsupported(
                "load.control (control by an observation) needs analysis.scheme = \"quasistatic\": \
                 the explicit feedback is not available yet"
                    .into(),
            ));
        }
        if self.options.method == super::Method::FullPd {
            return Err(Error::Unsupported(
                "load.control (control by an observation) with method fullpd: its load boxes act \
                 on PD particles, not available yet; use method nsm or pdfem"
                    .into(),
            ));
        }
        self.observe(&obs).map(|_| ())
    }
}
