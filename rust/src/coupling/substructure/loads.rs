//! The forces a substructure's particles share (docs/physics.md §5.11): their magnitudes per
//! master step, the work-conjugate displacement of each and its work.

use super::{ParticleLoad, Substructure};
use crate::pd::CondensedRegion;
use crate::Result;

impl Substructure {
    /// The work-conjugate displacement of particle load `k` at the master displacements `d`:
    /// Σ_p f_p·u_p over its particles ([`Substructure::particle_displacement`]).
    pub(crate) fn load_displacement(&self, k: usize, d: &[f64]) -> f64 {
        let Some(l) = self.loads.get(k) else {
            return 0.0;
        };
        // The region's columns and its secant response once for all the load's particles.
        let at = self.solver.region().map(|r| {
            let cols = self.region_columns(r, d, &self.load_magnitudes);
            let xd = r.secant_response(&cols);
            (r, cols, xd)
        });
        let mut u = 0.0;
        for (p, f) in l.force.iter().enumerate() {
            if f[0] != 0.0 || f[1] != 0.0 {
                let up = at
                    .as_ref()
                    .and_then(|(r, cols, xd)| r.free_displacement(p, cols, xd))
                    .unwrap_or_else(|| self.body.displacement(p));
                u += f[0] * up[0] + f[1] * up[1];
            }
        }
        u
    }

    /// After an exchange: `load_u` at `d` and the loads' work since the last one.
    pub(super) fn measure_loads(&mut self, d: &[f64]) {
        if self.loads.is_empty() {
            return;
        }
        let u: Vec<f64> = (0..self.loads.len())
            .map(|k| self.load_displacement(k, d))
            .collect();
        self.load_work = u
            .iter()
            .zip(&self.load_u)
            .zip(&self.load_magnitudes)
            .map(|((a, b), m)| m * (a - b))
            .sum();
        self.load_u = u;
    }

    /// Start the loads' work from the state at `d` (a restored or newly isolated substructure:
    /// the work before it is the run's).
    pub(crate) fn reset_load_work(&mut self, d: &[f64]) {
        self.load_u = (0..self.loads.len())
            .map(|k| self.load_displacement(k, d))
            .collect();
        self.load_work = 0.0;
    }

    /// The displacement of particle `p` at the master displacements `d` without writing the
    /// body (the explicit observation feedback, docs/physics.md §5.10): with a region the
    /// equilibrium solution G D_b with its secant terms, bit for bit what [`Substructure::sync`]
    /// writes; else (ADR, a detached particle) the body's own.
    pub(crate) fn particle_displacement(&self, p: usize, d: &[f64]) -> [f64; 2] {
        self.particle_displacement_with(p, d, &self.load_magnitudes)
    }

    /// [`Substructure::particle_displacement`] with the particle loads at the magnitudes `lam`
    /// (one per load of [`Substructure::particle_loads`]) instead of the current ones.
    pub(crate) fn particle_displacement_with(&self, p: usize, d: &[f64], lam: &[f64]) -> [f64; 2] {
        let Some(region) = self.solver.region() else {
            return self.body.displacement(p);
        };
        let cols = self.region_columns(region, d, lam);
        region
            .free_displacement(p, &cols, &region.secant_response(&cols))
            .unwrap_or_else(|| self.body.displacement(p))
    }

    /// The region's column values at the master displacements `d` and the particle loads'
    /// magnitudes `lam`: its nodes' DOFs, then the load columns.
    fn region_columns(&self, region: &CondensedRegion, d: &[f64], lam: &[f64]) -> Vec<f64> {
        let nb = 2 * self.nodes.len();
        (0..region.n_cols())
            .map(|k| {
                if k < nb {
                    d[2 * self.nodes[k / 2] + k % 2]
                } else {
                    lam[k - nb]
                }
            })
            .collect()
    }

    /// Set the magnitudes of the particle loads for the next exchange from every deck load's
    /// force `forces` (N, deck order, [`Master::force_magnitudes`]): the region's load columns,
    /// and the external forces on the body (what ADR relaxes against, and what the residuals
    /// of an equilibrium body are checked against). Marks the body dirty when they changed.
    ///
    /// [`Master::force_magnitudes`]: crate::fe::Master::force_magnitudes
    pub(crate) fn set_load_magnitudes(&mut self, forces: &[f64]) -> Result<()> {
        if self.loads.is_empty() {
            return Ok(());
        }
        let lam: Vec<f64> = self
            .loads
            .iter()
            .map(|l| forces.get(l.load).copied().unwrap_or(0.0))
            .collect();
        if lam == self.load_magnitudes {
            return Ok(());
        }
        self.load_magnitudes = lam;
        self.solver.lag();
        let mut f = vec![[0.0; 2]; self.body.n_particles()];
        for (l, &m) in self.loads.iter().zip(&self.load_magnitudes) {
            for (fp, lp) in f.iter_mut().zip(&l.force) {
                fp[0] += m * lp[0];
                fp[1] += m * lp[1];
            }
        }
        self.body.set_external_forces(&f)
    }

    /// The magnitudes of the particle loads with deck load `k` at 1 and the others at 0 (a
    /// unit response).
    pub(crate) fn unit_magnitudes(&self, k: usize) -> Vec<f64> {
        self.loads
            .iter()
            .map(|l| if l.load == k { 1.0 } else { 0.0 })
            .collect()
    }

    /// The particle loads and their current magnitudes (N).
    pub(crate) fn particle_loads(&self) -> (&[ParticleLoad], &[f64]) {
        (&self.loads, &self.load_magnitudes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coupling::crack::BoundarySides;
    use crate::coupling::substructure::{AdrMode, PdLayout};
    use crate::fe::master::Master;
    use crate::fe::mesh::Mesh;
    use crate::fe::q4::Elastic2d;
    use crate::pd::{BondLaw, Failure, PdParams};

    /// A force shared by the particles of a region (docs/physics.md §5.11), at the same master
    /// displacements: the paper's ADR (the force on the body, relaxed to 1e-10, the corrector
    /// from the embedded particles' bond forces) and the equilibrium region (the force as a
    /// load column, −S_ee D − S_el λ) give the same corrector on the master nodes and the same
    /// displacement of the load: two independent paths of the project.
    #[test]
    fn a_shared_force_gives_the_same_corrector_under_adr_and_at_equilibrium() {
        let x = [0.0, 0.05, 0.1];
        let mesh = Mesh::grid(&x, &x).unwrap();
        let mat = Elastic2d {
            youngs_modulus: 22e9,
            poissons_ratio: 1.0 / 3.0,
            thickness: 0.2,
            plane: crate::fe::q4::Plane::Stress,
        };
        let master = Master::new(mesh, mat, 2400.0).unwrap();
        let mesh = master.mesh();
        let corner = (0..mesh.n_nodes())
            .find(|&n| mesh.nodes()[n] == [0.1, 0.1])
            .unwrap();
        let elements = mesh.elements_in_box([0.05, 0.05, 0.1, 0.1], 1e-9);
        assert_eq!(elements.len(), 1);
        let layout = PdLayout {
            params: PdParams {
                spacing: 0.005,
                horizon: 0.015,
                bond_law: BondLaw::Brittle(Failure::CriticalStretch(1.0)),
                ..PdParams::paper()
            },
            origin: [0.0; 2],
            precracks: Vec::new(),
        };
        let sides = BoundarySides::of(mesh);
        let clamped = vec![false; mesh.n_nodes()];
        let build = || {
            Substructure::build(
                &master,
                &elements,
                &layout,
                &clamped,
                &sides,
                &[],
                &[(corner, 0, [0.0, -1.0])],
            )
            .unwrap()
        };
        // A bending-like field of the master, small enough (strains ~1e-6) that the
        // linearisation of the equilibrium solver is below the comparison's tolerance.
        let d: Vec<f64> = mesh
            .nodes()
            .iter()
            .flat_map(|p| [2e-7 * p[0] * (p[1] - 0.05), -1e-7 * p[0] * p[0]])
            .collect();
        let mut eq = build();
        assert_eq!(eq.loads.len(), 1);
        eq.make_equilibrium(None).unwrap();
        eq.set_load_magnitudes(&[20.0]).unwrap();
        eq.exchange(&d, &master, true, AdrMode::Fixed(1), 0.05);
        let mut adr = build();
        adr.set_load_magnitudes(&[20.0]).unwrap();
        let relax = AdrMode::Tolerance {
            tol: 1e-10,
            max_iterations: 200_000,
        };
        adr.exchange(&d, &master, true, relax, 0.05);
        let scale = eq.force.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = eq
            .force
            .iter()
            .zip(&adr.force)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
            / scale;
        let (ue, ua) = (eq.load_u[0], adr.load_u[0]);
        eprintln!("shared force: corrector {diff:.2e}, load displacement {ue:e} vs {ua:e}");
        assert!(diff < 1e-6, "correctors differ by {diff:e} of the largest");
        // Positive: the corner moves along the load (down).
        assert!(
            ue > 0.0 && ((ue - ua) / ue).abs() < 1e-6,
            "{ue:e} vs {ua:e}"
        );
        // The region carries the whole load to its nodes: without it Σ_y of the corrector
        // differs by the load.
        let mut unloaded = build();
        unloaded.make_equilibrium(None).unwrap();
        unloaded.exchange(&d, &master, true, AdrMode::Fixed(1), 0.05);
        let sum_y = |f: &[f64]| -> f64 { f.iter().skip(1).step_by(2).sum() };
        let carried = sum_y(&unloaded.force) - sum_y(&eq.force);
        assert!(
            (carried - 20.0).abs() < 1e-9 * 20.0,
            "the region carries {carried} N of the 20 N to its nodes"
        );
    }
}
