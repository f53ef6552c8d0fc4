//! Embedded-node interpolation (paper Eqs. 11–13, docs/physics.md §4.4), stored as CSR.
//!
//! Row r belongs to one embedded PD particle; its entries are the master nodes of the host
//! (auxiliary) element with the shape-function values N_a(ξ_r). The same weights give the
//! displacement u_r = Σ_a N_a D_a (Eq. 11) and, transposed, the consistent nodal force
//! F_a = Σ_r N_a f_r (Eq. 13, by virtual work).

use crate::fe::q4;

/// CSR interpolation weights from master nodes to embedded PD particles.
#[derive(Debug, Clone, Default)]
pub struct Embedding {
    /// PD particle index (in its body) of each row.
    pub particle: Vec<usize>,
    /// Row offsets into `node` / `weight` (length rows + 1).
    pub offsets: Vec<usize>,
    /// Master node of each entry.
    pub node: Vec<usize>,
    /// Local slot of each entry in the substructure's node list (for scatter without search).
    pub slot: Vec<usize>,
    /// Shape-function value of each entry.
    pub weight: Vec<f64>,
}

impl Embedding {
    /// An empty embedding.
    pub fn new() -> Self {
        Embedding {
            offsets: vec![0],
            ..Default::default()
        }
    }

    /// Append one row: particle `p` in the element with nodes `nodes` at natural coords `xi`.
    /// Entries with a zero weight (a particle on an element edge) are kept: the pattern stays fixed.
    pub fn push(&mut self, p: usize, nodes: [usize; 4], xi: [f64; 2]) {
        let n = q4::shape(xi);
        self.particle.push(p);
        for a in 0..4 {
            self.node.push(nodes[a]);
            self.weight.push(n[a]);
        }
        self.offsets.push(self.node.len());
    }

    /// Number of rows (embedded particles).
    pub fn rows(&self) -> usize {
        self.particle.len()
    }

    /// Eq. 11: displacement of row r from the master displacement vector `d` (2 DOFs per node).
    #[inline]
    pub fn interpolate(&self, r: usize, d: &[f64]) -> [f64; 2] {
        let mut u = [0.0; 2];
        for k in self.offsets[r]..self.offsets[r + 1] {
            let n = self.node[k];
            let w = self.weight[k];
            u[0] += w * d[2 * n];
            u[1] += w * d[2 * n + 1];
        }
        u
    }

    /// Eqs. 12–13 (docs/physics.md §4.4): the consistent nodal forces of the embedded particles'
    /// forces `f` (indexed by particle), F^b = Σ_i N(ξ_i)ᵀ f_i, added into `out` on the
    /// substructure's local node slots (2 per slot), row by row in embedding order.
    pub fn scatter_forces(&self, f: &[[f64; 2]], out: &mut [f64]) {
        for r in 0..self.rows() {
            let f = f[self.particle[r]];
            for k in self.offsets[r]..self.offsets[r + 1] {
                let (s, w) = (self.slot[k], self.weight[k]);
                out[2 * s] += w * f[0];
                out[2 * s + 1] += w * f[1];
            }
        }
    }

    /// Eq. 13 for one row on global master DOFs: out[2n..2n+2] += N_a(ξ_r) f for the nodes n of
    /// row r (the transpose of [`Embedding::interpolate`]; used for the coupling stiffness of
    /// docs/physics.md §5.6).
    #[inline]
    pub fn scatter_row_to_nodes(&self, r: usize, f: [f64; 2], out: &mut [f64]) {
        for j in self.offsets[r]..self.offsets[r + 1] {
            let (n, w) = (self.node[j], self.weight[j]);
            out[2 * n] += w * f[0];
            out[2 * n + 1] += w * f[1];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_reproduces_linear_field_and_force_map_conserves_total() {
        // Element with nodes 0..3 of a distorted quad; a linear master field is reproduced exactly.
        let quad: q4::Quad = [[0.0, 0.0], [1.2, 0.1], [1.0, 0.9], [-0.1, 1.1]];
        let field = |x: [f64; 2]| [1e-3 * x[0] + 2e-4 * x[1] + 1e-5, -3e-4 * x[0] + 5e-4 * x[1]];
        let mut d = vec![0.0; 8];
        for a in 0..4 {
            let u = field(quad[a]);
            d[2 * a] = u[0];
            d[2 * a + 1] = u[1];
        }
        let mut emb = Embedding::new();
        let pts = [[0.3, 0.2], [0.9, 0.7], [0.1, 0.95]];
        for (k, p) in pts.iter().enumerate() {
            let xi = q4::inverse_map(&quad, *p).expect("inside");
            emb.push(k, [0, 1, 2, 3], xi);
        }
        for (r, p) in pts.iter().enumerate() {
            let u = emb.interpolate(r, &d);
            let e = field(*p);
            assert!((u[0] - e[0]).abs() < 1e-15 && (u[1] - e[1]).abs() < 1e-15);
            // Partition of unity: the mapped force N^T f sums to f.
            let s: f64 = emb.weight[emb.offsets[r]..emb.offsets[r + 1]].iter().sum();
            assert!((s - 1.0).abs() < 1e-14);
        }
    }
}
