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

    /// Max principal stress over the Gauss points, per element (crack detection of softening
    /// materials, docs/physics.md §5.4 step 5).
    pub fn element_max_principal_stress(&self) -> Vec<f64> {
        (0..self.mesh.n_elements())
            .map(|e| {
                self.gauss_strains(e)
                    .into_iter()
                    .map(|g| q4::max_principal_stress(&self.material, g))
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

#[cfg(test)]
mod tests {
    use crate::fe::master::Master;
    use crate::fe::mesh::Mesh;
    use crate::fe::q4::Elastic2d;

    /// The linear field of a uniaxial stress σ along x (u = σ x/E, v = −ν σ y/E) on an irregular
    /// grid: every element's principal stress is σ and its principal strain σ/E, exactly.
    #[test]
    fn uniaxial_stress_field_reads_sigma_in_every_element() {
        let mat = Elastic2d {
            youngs_modulus: 33.8e9,
            poissons_ratio: 0.2,
            thickness: 0.05,
            plane: crate::fe::q4::Plane::Stress,
        };
        let (x, y) = ([0.0, 0.01, 0.025, 0.03], [0.0, 0.02, 0.05]);
        let mut m = Master::new(Mesh::grid(&x, &y).unwrap(), mat, 2400.0).unwrap();
        let sig = 3.5e6;
        let (ex, ey) = (
            sig / mat.youngs_modulus,
            -mat.poissons_ratio * sig / mat.youngs_modulus,
        );
        let d: Vec<f64> = m
            .mesh()
            .nodes()
            .iter()
            .flat_map(|p| [ex * p[0], ey * p[1]])
            .collect();
        let v = vec![0.0; d.len()];
        m.set_state(&d, &v, 0).unwrap();
        for (s1, e1) in m
            .element_max_principal_stress()
            .into_iter()
            .zip(m.element_max_principal_strain())
        {
            assert!((s1 - sig).abs() <= 1e-9 * sig, "{s1}");
            assert!((e1 - ex).abs() <= 1e-9 * ex, "{e1}");
        }
    }
}
