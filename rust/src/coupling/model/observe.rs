//! Observations (deck `[[observe]]`, docs/physics.md §5.9): the displacement of the structure at
//! a point, from which the run derives a gauge's change of length (a CMOD) or a deflection.
//!
//! Where a PD region holds the point, the displacement is the PD field's, the one that sees the
//! crack: the displacement of the free particle nearest to it (a point on a free face takes the
//! first row of particles, half a spacing inside). Elsewhere it is the master's field, interpolated
//! with the Q4 shape functions (docs/physics.md §4.1) of the element that holds it. With adaptive
//! NSM a point moves from the master's field to its particle's when its element is replaced.
//!
//! The type [`Observation`] is the master's (`fe/observation.rs`): it can control the first load.

use crate::fe::Observation;

/// Tolerance in natural coordinates of "the element holds the point" (a point on a face or a
/// corner belongs to every element that shares it).
pub(super) const LOCATE_TOL: f64 = 1e-9;

/// Where an observed point reads its displacement (docs/physics.md §5.9), found once for a set
/// of substructures: the master's field in the element that holds the point and, where a
/// replaced element holds it, the nearest free particle of its substructure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Probe {
    /// The nodes of the element holding the point and their shape values there.
    pub nodes: [usize; 4],
    /// N_a(ξ) of the point (docs/physics.md §4.1).
    pub shape: [f64; 4],
    /// (substructure, particle): the free particle that stands for the point.
    pub particle: Option<(usize, usize)>,
}

impl Probe {
    /// The master's field at the point, Σ N_a D_a, from the master displacements `d`.
    pub fn master_displacement(&self, d: &[f64]) -> [f64; 2] {
        let mut u = [0.0; 2];
        for (a, &node) in self.nodes.iter().enumerate() {
            u[0] += self.shape[a] * d[2 * node];
            u[1] += self.shape[a] * d[2 * node + 1];
        }
        u
    }
}

/// The value of `obs` from the displacements of its points (m): `ua` at `from` (a gauge) or
/// `at` (a deflection), `ub` at a gauge's `to` (docs/physics.md §5.9).
pub(super) fn observation_value(obs: &Observation, ua: [f64; 2], ub: [f64; 2]) -> f64 {
    match *obs {
        Observation::Gauge { from, to } => {
            let now = [
                to[0] + ub[0] - from[0] - ua[0],
                to[1] + ub[1] - from[1] - ua[1],
            ];
            now[0].hypot(now[1]) - (to[0] - from[0]).hypot(to[1] - from[1])
        }
        Observation::Deflection { direction, .. } => {
            let len = direction[0].hypot(direction[1]);
            (ua[0] * direction[0] + ua[1] * direction[1]) / len
        }
    }
}

/// The points of `obs`: (the first, the second for a gauge).
pub(super) fn observation_points(obs: &Observation) -> ([f64; 2], Option<[f64; 2]>) {
    match *obs {
        Observation::Gauge { from, to } => (from, Some(to)),
        Observation::Deflection { at, .. } => (at, None),
    }
}
