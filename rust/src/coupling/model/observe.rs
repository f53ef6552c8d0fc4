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
}
