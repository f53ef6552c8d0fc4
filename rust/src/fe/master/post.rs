//! Post-processing of the master model's state: Gauss-point strains (crack detection,
//! docs/physics.md §5.4) and energies.

use super::Master;
use crate::fe::q4;

impl Master {
    /// Element displacement vector d_e of element e from vector d.
    fn gather(&self, e: usize, d: &[f64]) -> [f64; 8] {
        self.dofs[e].map(|i| d[i])
    }

    /// Strains (εxx, εyy, γxy) at the 4 Gauss points of element e from the current D (§4.2).
    pub fn gauss_strains(&self, e: usize) -> [[f64; 3]; 4] {
        // The mesh is validated strictly convex, so det J > 0 and this cannot fail.
        q4::gauss_strains(&self.mesh.quad(e), &self.gather(e, &self.d))
            .unwrap_or([[f64::NAN; 3]; 4])
    }

    /// Max principal strain over the Gauss points, per element (crack detection, §5.4).
    pub fn element_max_principal_strain(&self) -> Vec<f64> {
        (0..self.mesh.n_elements())
            .map(|e| {
                self.gauss_strains(e)
                    .into_iter()
                    .map(q4::max_principal_strain)
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect()
    }

    /// ½ Σ m v² with the stored half-step velocities Ḋ^{n−1/2} (J).
    ///
    /// Prescribed DOFs are left out: the loader moves them, and their kinetic energy is not
    /// the integration's (docs/physics.md §5.9).
    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self
            .mass
            .iter()
            .zip(&self.v)
            .zip(self.fixed.iter().zip(&self.constrained))
            .filter(|(_, (f, c))| !**f && !**c)
            .map(|((m, v), _)| m * v * v)
            .sum::<f64>()
    }

    /// ½ Dᵀ K D over the active elements (J).
    pub fn strain_energy(&self) -> f64 {
        let mut w = 0.0;
        for e in 0..self.ke_of.len() {
            if !self.active[e] {
                continue;
            }
            let de = self.gather(e, &self.d);
            let ke = self.element_stiffness(e);
            for r in 0..8 {
                let s: f64 = (0..8).map(|c| ke[r][c] * de[c]).sum();
                w += 0.5 * de[r] * s;
            }
        }
        w
    }
}
