//! Construction of the master model (docs/physics.md §4.2–4.3): K_e shared by element shape,
//! the lumped mass, supports, element removal and the element data.

use std::collections::HashMap;

use super::Master;
use crate::fe::mesh::Mesh;
use crate::fe::q4::{self, Elastic2d};
use crate::{Error, Result};

impl Master {
    /// Builds K_e (§4.2) and the lumped mass (§4.3) of every element; D = Ḋ = 0, step 0.
    ///
    /// Nodes used by no element have zero mass and are treated as fixed.
    pub fn new(mesh: Mesh, material: Elastic2d, density: f64) -> Result<Master> {
        material.validate()?;
        if !(density.is_finite() && density > 0.0) {
            return Err(Error::InvalidInput(format!(
                "material.density must be finite and > 0, got {density}"
            )));
        }
        let ne = mesh.n_elements();
        let mut ke_unique: Vec<[[f64; 8]; 8]> = Vec::new();
        let mut ke_of = Vec::with_capacity(ne);
        let mut shapes: HashMap<[i64; 7], u32> = HashMap::new();
        let mut elem_mass = Vec::with_capacity(ne);
        let mut dofs = Vec::with_capacity(ne);
        for e in 0..ne {
            let q = mesh.quad(e);
            let key = shape_key(&q);
            let idx = match shapes.get(&key) {
                Some(&i) => i,
                None => {
                    let k = q4::stiffness(&q, &material)
                        .map_err(|err| Error::Mesh(format!("element {e}: {err}")))?;
                    let i = u32::try_from(ke_unique.len()).map_err(|_| {
                        Error::Unsupported("more than 2^32 distinct element shapes".into())
                    })?;
                    ke_unique.push(k);
                    shapes.insert(key, i);
                    i
                }
            };
            ke_of.push(idx);
            elem_mass.push(q4::lumped_mass(&q, density, material.thickness)?);
            let el = mesh.elements()[e];
            let mut de = [0usize; 8];
            for a in 0..4 {
                de[2 * a] = 2 * el[a];
                de[2 * a + 1] = 2 * el[a] + 1;
            }
            dofs.push(de);
        }
        let n = 2 * mesh.n_nodes();
        let mut m = Master {
            mesh,
            material,
            density,
            ke_unique,
            ke_of,
            dofs,
            elem_mass,
            active: vec![true; ne],
            mass: vec![0.0; n],
            inv_mass: vec![0.0; n],
            user_fixed: vec![false; n],
            fixed: vec![false; n],
            loads: Vec::new(),
            prescribed: Vec::new(),
            constrained: vec![false; n],
            reactions: Vec::new(),
            prescribed_power: 0.0,
            observation: None,
            controlled_force: 0.0,
            on_particles: vec![false; n / 2],
            ties: Vec::new(),
            d: vec![0.0; n],
            v: vec![0.0; n],
            step: 0,
            scratch: vec![0.0; n],
        };
        m.update_mass();
        Ok(m)
    }

    /// Re-lumps the mass over active elements; massless DOFs become fixed.
    fn update_mass(&mut self) {
        self.mass.iter_mut().for_each(|m| *m = 0.0);
        for e in 0..self.ke_of.len() {
            if !self.active[e] {
                continue;
            }
            let el = self.mesh.elements()[e];
            for a in 0..4 {
                self.mass[2 * el[a]] += self.elem_mass[e][a];
                self.mass[2 * el[a] + 1] += self.elem_mass[e][a];
            }
        }
        for i in 0..self.mass.len() {
            self.fixed[i] = self.user_fixed[i] || !(self.mass[i] > 0.0);
            if self.fixed[i] {
                self.inv_mass[i] = 0.0;
                self.d[i] = 0.0;
                self.v[i] = 0.0;
            } else {
                self.inv_mass[i] = 1.0 / self.mass[i];
            }
        }
    }

    /// The mesh.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The material.
    pub fn material(&self) -> &Elastic2d {
        &self.material
    }

    /// Mass density ρ (kg/m³).
    pub fn density(&self) -> f64 {
        self.density
    }

    /// Number of DOFs, 2 per node (u, v), DOF of node n in direction k = 2n + k.
    pub fn n_dofs(&self) -> usize {
        2 * self.mesh.n_nodes()
    }

    /// Fixes node `node` in direction `dir` (0 = x, 1 = y): D = Ḋ = 0 there from now on.
    /// Out-of-range arguments are ignored; use [`Master::try_fix`] to get an error instead.
    pub fn fix(&mut self, node: usize, dir: usize) {
        let _ = self.try_fix(node, dir);
    }

    /// As [`Master::fix`], but refuses an unknown node or direction.
    pub fn try_fix(&mut self, node: usize, dir: usize) -> Result<()> {
        if node >= self.mesh.n_nodes() || dir > 1 {
            return Err(Error::InvalidInput(format!(
                "cannot fix node {node} direction {dir}: the mesh has {} nodes, directions are 0 (x) and 1 (y)",
                self.mesh.n_nodes()
            )));
        }
        let i = 2 * node + dir;
        if self.constrained[i] {
            return Err(Error::InvalidInput(format!(
                "node {node}: its {} displacement is prescribed by a load and cannot also be fixed",
                ["x", "y"][dir]
            )));
        }
        self.user_fixed[i] = true;
        self.fixed[i] = true;
        self.inv_mass[i] = 0.0;
        self.d[i] = 0.0;
        self.v[i] = 0.0;
        Ok(())
    }

    /// Whether DOF `dof` is fixed (by a support or because it has no mass); false if out of range.
    pub fn is_fixed(&self, dof: usize) -> bool {
        self.fixed.get(dof).copied().unwrap_or(false)
    }

    /// Fixed-DOF mask (supports and massless DOFs).
    pub fn fixed(&self) -> &[bool] {
        &self.fixed
    }

    /// Removes elements from K and from the lumped mass (PD–FEM, docs/design.md §2). DOFs left without
    /// mass become fixed (inactive) with D = Ḋ = 0. Unknown element ids are ignored.
    pub fn remove_elements(&mut self, elems: &[usize]) {
        for &e in elems {
            if let Some(a) = self.active.get_mut(e) {
                *a = false;
            }
        }
        self.update_mass();
    }

    /// Whether element e still belongs to K and M (false if out of range).
    pub fn is_active(&self, e: usize) -> bool {
        self.active.get(e).copied().unwrap_or(false)
    }

    /// K_e of element e in DOF order (u1, v1, …, u4, v4).
    pub fn element_stiffness(&self, e: usize) -> &[[f64; 8]; 8] {
        &self.ke_unique[self.ke_of[e] as usize]
    }

    /// Lumped mass per node of element e (before any removal).
    pub fn element_mass(&self, e: usize) -> &[f64; 4] {
        &self.elem_mass[e]
    }

    /// Global DOFs of element e: (2n1, 2n1+1, …, 2n4, 2n4+1).
    pub fn dofs_of(&self, e: usize) -> [usize; 8] {
        self.dofs[e]
    }

    /// Free DOFs (not fixed, positive mass), increasing. Prescribed DOFs count as free here (the
    /// critical step of docs/physics.md §5.6 is then a bound for the constrained system too).
    pub fn free_dofs(&self) -> Vec<usize> {
        (0..self.n_dofs()).filter(|&i| !self.fixed[i]).collect()
    }
}

/// Translation-invariant shape key of a quad: the binary exponent of its size and the node offsets
/// from node 1 rounded to 2^-40 of that size (K_e depends only on these; sharing K_e between
/// shapes equal to ~1e-12 changes nothing measurable).
fn shape_key(q: &q4::Quad) -> [i64; 7] {
    let b = q4::bbox(q);
    let size = (b[2] - b[0]).max(b[3] - b[1]);
    let exp = size.log2().floor();
    let quantum = (exp - 40.0).exp2();
    let mut key = [exp as i64, 0, 0, 0, 0, 0, 0];
    for a in 1..4 {
        key[2 * a - 1] = ((q[a][0] - q[0][0]) / quantum).round() as i64;
        key[2 * a] = ((q[a][1] - q[0][1]) / quantum).round() as i64;
    }
    key
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat() -> Elastic2d {
        Elastic2d {
            youngs_modulus: 22e9,
            poissons_ratio: 1.0 / 3.0,
            thickness: 0.2,
            plane: crate::fe::q4::Plane::Stress,
        }
    }

    #[test]
    fn identical_shapes_share_one_stiffness() {
        let mut x = vec![0.0];
        x.extend((0..=18).map(|k| 0.1 + 0.05 * k as f64));
        let y: Vec<f64> = (0..=4).map(|j| 0.05 * j as f64).collect();
        let m = Master::new(Mesh::grid(&x, &y).unwrap(), mat(), 2400.0).unwrap();
        assert_eq!(m.ke_unique.len(), 2);
        // the shared matrix equals the element's own to round-off
        for e in 0..m.mesh().n_elements() {
            let own = q4::stiffness(&m.mesh().quad(e), &mat()).unwrap();
            let shared = m.element_stiffness(e);
            for r in 0..8 {
                for c in 0..8 {
                    assert!((own[r][c] - shared[r][c]).abs() <= 1e-9 * own[0][0].abs());
                }
            }
        }
        // a distorted element gets its own
        let nodes = vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [2.0, 0.0],
            [0.0, 1.0],
            [1.1, 1.0],
            [2.0, 1.0],
        ];
        let m = Master::new(
            Mesh::new(nodes, vec![[0, 1, 4, 3], [1, 2, 5, 4]]).unwrap(),
            mat(),
            1.0,
        )
        .unwrap();
        assert_eq!(m.ke_unique.len(), 2);
    }
}
