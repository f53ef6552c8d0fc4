//! The exchange of a substructure with the master (docs/physics.md §5.1, §5.4 steps 2–3): the
//! embedded particles prescribed (Eq. 11), the body relaxed or at equilibrium, and the force
//! corrector F~_s = K_s D_s − R_s (Eq. 15).

use super::{AdrMode, SubSolver, Substructure};
use crate::fe::master::Master;

/// The substructure's boundary columns D_b: the master displacements `d` on its `nodes`, 2 per
/// node in node order (the layout of its corrector contribution).
fn boundary_displacements(nodes: &[usize], d: &[f64]) -> Vec<f64> {
    nodes
        .iter()
        .flat_map(|&n| [d[2 * n], d[2 * n + 1]])
        .collect()
}

impl Substructure {
    /// docs/physics.md §5.4 step 2: this substructure's whole answer to one master step, from the
    /// master displacements `d`: its PD body brought to the state the solver defines, then its
    /// corrector contribution Σ Nᵀ f_i (Eq. 13) plus K_s D_s when `with_ks` (NSM; not in
    /// PD-FEM), Eq. 15.
    ///
    /// This is the one switch between the substructure solvers: with a region
    /// (`Substructure::make_equilibrium`, `solver = "equilibrium"`) the body is at static
    /// equilibrium with its embedded nodes, bonds broken and re-solved within the step
    /// ([`CondensedRegion::equilibrate`], docs/physics.md §5.7); without one the embedded particles
    /// are prescribed (Eq. 11) and the body relaxed by `adr` ([`AdrMode::relax`]). An error is kept
    /// for `Substructure::take_failure`.
    ///
    /// [`CondensedRegion::equilibrate`]: crate::pd::CondensedRegion::equilibrate
    pub fn exchange(
        &mut self,
        d: &[f64],
        master: &Master,
        with_ks: bool,
        adr: AdrMode,
        break_fraction: f64,
    ) {
        let db = self.columns(d);
        if let SubSolver::Equilibrium { region, lagging } = &mut self.solver {
            self.newly_broken = match region.equilibrate(&mut self.body, &db, break_fraction) {
                Ok(n) => n,
                Err(e) => {
                    self.failure.get_or_insert(e);
                    0
                }
            };
            *lagging = true;
            self.force.fill(0.0);
            region.add_boundary_forces(&db, &mut self.force);
            if with_ks {
                self.add_linear_response(d, master);
            }
            self.measure_loads(d);
            return;
        }
        self.prescribe_embedded(d);
        let stats = adr.relax(&mut self.body);
        self.newly_broken = stats.newly_broken;
        self.form_force_corrector(d, master, with_ks);
        self.measure_loads(d);
    }

    /// The region's columns at the master displacements `d`: D_b on its nodes, then the
    /// magnitudes of its particle loads (docs/physics.md §5.11).
    pub(super) fn columns(&self, d: &[f64]) -> Vec<f64> {
        let mut c = boundary_displacements(&self.nodes, d);
        c.extend_from_slice(&self.load_magnitudes);
        c
    }

    /// Paper Eq. 15 (docs/physics.md §5.1, §5.4 step 3): this substructure's force corrector on
    /// its master nodes, F~_s = K_s D_s − R_s = K_s D_s + Σ_b Σ_i N(ξ_i)ᵀ f_i, from the relaxed
    /// body's embedded-node forces f_i (Eqs. 12–13) and, when `with_ks` (NSM), the replaced
    /// elements' linear response at the same D^n; PD-FEM leaves K_s D_s out (docs/physics.md §6).
    fn form_force_corrector(&mut self, d: &[f64], master: &Master, with_ks: bool) {
        self.force.fill(0.0);
        self.embedding
            .scatter_forces(self.body.boundary_forces(), &mut self.force);
        if !self.held.is_empty() {
            // A held component's bond force goes to its node's DOF, as an embedded particle's
            // does through N (weight 1, docs/physics.md §5.11): −(its holding force).
            let r = self.body.held_reactions();
            for &(p, c, slot) in &self.held {
                self.force[2 * slot + c] -= r[p][c];
            }
        }
        if with_ks {
            self.add_linear_response(d, master);
        }
    }

    /// Paper Eq. 11 (docs/physics.md §4.4, §5.3): every embedded particle follows the master,
    /// u_i = N(ξ_i) D^b of its auxiliary element, from the master displacements `d`.
    pub(super) fn prescribe_embedded(&mut self, d: &[f64]) {
        let emb = &self.embedding;
        for r in 0..emb.rows() {
            let u = emb.interpolate(r, d);
            self.body.set_prescribed(emb.particle[r], u);
        }
        // Held components follow their node's DOF (docs/physics.md §5.11).
        for &(p, c, slot) in &self.held {
            let n = self.nodes[slot];
            let _ = self.body.set_held_component(p, c, d[2 * n + c]);
        }
    }

    /// Verification exchange (docs/physics.md §5.1): R_s is the replaced elements' own linear
    /// response, computed by the master's element routine, so F~ = K_s D_s − R_s must vanish.
    pub fn exchange_linear(&mut self, d: &[f64], master: &Master) {
        self.newly_broken = 0;
        self.force.fill(0.0);
        self.add_linear_response(d, master);
        let mut r = vec![0.0; d.len()];
        master.add_element_forces(&self.elements, d, &mut r);
        for (s, &n) in self.nodes.iter().enumerate() {
            self.force[2 * s] -= r[2 * n];
            self.force[2 * s + 1] -= r[2 * n + 1];
        }
    }

    /// The linear part of the force corrector, paper Eq. 15 (docs/physics.md §5.1):
    /// force += K_s D_s over the replaced elements, with the master's own K_e and the same D^n
    /// as the master's K D^n, so that the replaced elements' stiffness cancels exactly.
    ///
    /// Sign convention: F~_s = K_s D_s − R_s with R_s = −Σ_b F^b (Eq. 14), so the corrector is
    /// K_s D_s + Σ Nᵀ f_i: the scattered embedded forces of [`Embedding::scatter_forces`] are
    /// added, not subtracted, and this term is added on top of them.
    ///
    /// [`Embedding::scatter_forces`]: crate::coupling::Embedding::scatter_forces
    pub(crate) fn add_linear_response(&mut self, d: &[f64], master: &Master) {
        for (k, &e) in self.elements.iter().enumerate() {
            let ke = master.element_stiffness(e);
            let dofs = master.dofs_of(e);
            let mut de = [0.0; 8];
            for (a, &g) in dofs.iter().enumerate() {
                de[a] = d[g];
            }
            for a in 0..4 {
                let s = self.elem_slots[k][a];
                for c in 0..2 {
                    let row = &ke[2 * a + c];
                    let mut f = 0.0;
                    for b in 0..8 {
                        f += row[b] * de[b];
                    }
                    self.force[2 * s + c] += f;
                }
            }
        }
    }
}
