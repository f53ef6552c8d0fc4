//! Damage queries of a substructure (docs/physics.md §5.4, §5.8): damage beyond the pre-cuts, a
//! crack through the region, and the auxiliary elements the crack has reached.

use super::Substructure;
use crate::coupling::crack::through_crack;
use crate::pd::Role;

impl Substructure {
    /// Damage beyond the pre-cuts, per particle (0 for all at creation).
    pub fn run_damage(&self) -> Vec<f64> {
        let d = self.body.damage();
        d.iter()
            .zip(&self.initial_damage)
            .map(|(a, b)| (a - b).max(0.0))
            .collect()
    }

    /// Largest run damage over the free particles.
    pub fn max_run_damage(&self) -> f64 {
        let d = self.run_damage();
        self.free.iter().map(|&i| d[i]).fold(0.0, f64::max)
    }

    /// Whether a zone of particles with run damage ≥ `crack_damage` joins two free surfaces.
    pub fn has_through_crack(&self, crack_damage: f64) -> bool {
        let d = self.run_damage();
        let cracked: Vec<bool> = (0..d.len())
            .map(|i| self.body.roles()[i] == Role::Free && d[i] >= crack_damage)
            .collect();
        let sep = 2.0 * self.body_horizon();
        through_crack(
            self.body.keys(),
            self.body.positions(),
            &cracked,
            &self.labels,
            sep,
        )
    }

    fn body_horizon(&self) -> f64 {
        self.horizon
    }

    /// Auxiliary elements whose embedded particles have lost bonds: the crack has reached the
    /// collar, so the substructure should grow into them (adaptive NSM).
    pub fn growth_candidates(&self) -> Vec<usize> {
        let d = self.run_damage();
        let mut out: Vec<usize> = (0..self.embedding.rows())
            .filter(|&r| d[self.embedding.particle[r]] > 0.0)
            .map(|r| self.row_element[r])
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }
}
