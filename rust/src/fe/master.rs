//! The linear-elastic master model and its explicit integrator (docs/physics.md §4.3–4.5, §5.2).
//!
//! Topology (mesh, K_e per element, active-element mask), parameters (material, density) and state
//! (D^n, Ḋ^{n−1/2}, step) live in one struct; the hot paths ([`Master::internal_force`],
//! [`Master::step`]) are element-by-element, serial (deterministic) and allocation-free.
//!
//! Its eigenvalue problems (critical step, first frequency) are in `fe/eigen.rs`, its linear
//! solves in `fe/solve.rs` (docs/design.md §2).

// Small dense element math reads best with explicit indices; `!(x > 0.0)` is used on purpose
// so that NaN fails the check.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use std::collections::HashMap;

use super::mesh::Mesh;
use super::q4::{self, PlaneStress};
use crate::{Error, Result};

pub use super::eigen::Operator;

/// How a load's total magnitude depends on the master step n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoadKind {
    /// A constant total force (N).
    Constant(f64),
    /// A linear ramp: total = increment · n (N); the paper's 0.03 N per step (docs/physics.md §5.2).
    Ramp {
        /// Force added per master step (N).
        increment: f64,
    },
}

/// What a load prescribes (docs/physics.md §5.9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Control {
    /// A total force split equally over the nodes (N).
    #[default]
    Force,
    /// The displacement of every node along the direction (m); the load reported is the
    /// reaction, the force the loader exerts (docs/physics.md §5.9).
    Displacement,
    /// A force whose magnitude the model sets so that an observation (a gauge) follows the
    /// load's ramp (m): control by an observation, e.g. the CMOD (docs/physics.md §5.10).
    Observation,
}

/// A total force along a direction, split equally over a set of nodes, or a displacement
/// prescribed on each of them (deck `[[load]]`).
#[derive(Debug, Clone, PartialEq)]
pub struct NodalLoad {
    /// Loaded node ids (at least one).
    pub nodes: Vec<usize>,
    /// Direction; normalised to unit length by [`Master::add_load`].
    pub direction: [f64; 2],
    /// Magnitude law (N for a force, m for a displacement).
    pub kind: LoadKind,
    /// Force or displacement control.
    pub control: Control,
    /// A rigid loading plate (docs/physics.md §5.11): where the load's nodes lie in a PD region,
    /// the particles within a horizon of each node move with the node along the load's
    /// direction, so that a force loads them as one rigid plate. A prescribed displacement in a
    /// PD region always holds its particles so (it is a plate whatever this says).
    pub plate: bool,
}

impl NodalLoad {
    /// Total magnitude at step n: N (force control) or m (displacement control).
    pub fn magnitude(&self, step: u64) -> f64 {
        match self.kind {
            LoadKind::Constant(v) => v,
            LoadKind::Ramp { increment } => increment * step as f64,
        }
    }

    /// Whether the load prescribes a displacement.
    pub fn is_displacement(&self) -> bool {
        self.control == Control::Displacement
    }

    /// Whether an observation controls the load's force.
    pub fn is_observation(&self) -> bool {
        self.control == Control::Observation
    }
}

/// The DOFs that a rigid plate under a force moves as one (docs/physics.md §5.11): one
/// component of every node of load `load`.
#[derive(Debug, Clone, PartialEq)]
struct Tie {
    load: usize,
    dofs: Vec<usize>,
}

/// One DOF whose displacement a load prescribes: D_dof = sign · magnitude(n) of load `load`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Prescribed {
    dof: usize,
    load: usize,
    sign: f64,
}

/// The master Q4 model: lumped mass, element-by-element stiffness, central-difference state.
#[derive(Debug, Clone)]
pub struct Master {
    mesh: Mesh,
    material: PlaneStress,
    density: f64,
    /// Distinct element stiffness matrices: elements of identical shape (up to translation, to
    /// ~1e-12 of their size) share one, so a regular mesh's K fits in cache.
    ke_unique: Vec<[[f64; 8]; 8]>,
    /// Index into `ke_unique` per element.
    pub(super) ke_of: Vec<u32>,
    pub(super) dofs: Vec<[usize; 8]>,
    elem_mass: Vec<[f64; 4]>,
    pub(super) active: Vec<bool>,
    /// Lumped mass per DOF over active elements.
    pub(super) mass: Vec<f64>,
    /// 1/m on free DOFs, 0 on fixed or massless ones.
    pub(super) inv_mass: Vec<f64>,
    user_fixed: Vec<bool>,
    /// user_fixed ∪ massless DOFs.
    pub(super) fixed: Vec<bool>,
    loads: Vec<NodalLoad>,
    /// DOFs prescribed by displacement-controlled loads, in load then node order.
    prescribed: Vec<Prescribed>,
    /// Per DOF: whether a load prescribes it.
    constrained: Vec<bool>,
    /// Per load: the reaction of the last step (N); 0 for force-controlled loads.
    reactions: Vec<f64>,
    /// Power of the reactions at the last step, Σ_p (K D^n − F_m^n)_p Ḋ_p^{n+1/2} (W).
    prescribed_power: f64,
    /// The force (N) of the observation-controlled load, set by the model.
    controlled_force: f64,
    /// Per node: its share of every force goes to the PD particles near it, not to the node
    /// (docs/physics.md §5.11: a node that no linear element carries), set by the model.
    on_particles: Vec<bool>,
    /// Rigid loading plates over several nodes under a force (docs/physics.md §5.11): groups of
    /// DOFs that move as one (one per tied component of each such load), in load order.
    ties: Vec<Tie>,
    d: Vec<f64>,
    v: Vec<f64>,
    step: u64,
    /// K·D^n buffer of [`Master::step`].
    scratch: Vec<f64>,
}

impl Master {
    /// Builds K_e (§4.2) and the lumped mass (§4.3) of every element; D = Ḋ = 0, step 0.
    ///
    /// Nodes used by no element have zero mass and are treated as fixed.
    pub fn new(mesh: Mesh, material: PlaneStress, density: f64) -> Result<Master> {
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
    pub fn material(&self) -> &PlaneStress {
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

    /// Adds a load. Refuses an empty or out-of-range node list, a zero or non-finite direction and
    /// a non-finite magnitude; normalises the direction.
    pub fn add_load(&mut self, mut load: NodalLoad) -> Result<()> {
        if load.nodes.is_empty() {
            return Err(Error::InvalidInput("load has no nodes".into()));
        }
        if let Some(&n) = load.nodes.iter().find(|&&n| n >= self.mesh.n_nodes()) {
            return Err(Error::InvalidInput(format!(
                "load node {n} out of range (the mesh has {} nodes)",
                self.mesh.n_nodes()
            )));
        }
        let [dx, dy] = load.direction;
        let len = dx.hypot(dy);
        if !(len.is_finite() && len > 0.0) {
            return Err(Error::InvalidInput(format!(
                "load direction must be finite and non-zero, got {:?}",
                load.direction
            )));
        }
        load.direction = [dx / len, dy / len];
        let value = match load.kind {
            LoadKind::Constant(v) => v,
            LoadKind::Ramp { increment } => increment,
        };
        if !value.is_finite() {
            return Err(Error::InvalidInput(format!(
                "load magnitude must be finite, got {value}"
            )));
        }
        if load.is_displacement() {
            self.add_prescribed(&load)?;
        }
        if load.is_observation() && !self.loads.is_empty() {
            return Err(Error::InvalidInput(
                "only the first load can be controlled by an observation".into(),
            ));
        }
        if load.plate && !load.is_displacement() && load.nodes.len() > 1 {
            // A rigid plate: the nodes move as one along the direction (both components for a
            // skew one), docs/physics.md §5.11.
            let mut nodes = load.nodes.clone();
            nodes.sort_unstable();
            nodes.dedup();
            for c in (0..2).filter(|&c| load.direction[c] != 0.0) {
                let dofs: Vec<usize> = nodes.iter().map(|&n| 2 * n + c).collect();
                if let Some(t) = self
                    .ties
                    .iter()
                    .find(|t| t.dofs.iter().any(|d| dofs.contains(d)))
                {
                    return Err(Error::InvalidInput(format!(
                        "the rigid plates of load[{}] and load[{}] share a node",
                        t.load,
                        self.loads.len()
                    )));
                }
                self.ties.push(Tie {
                    load: self.loads.len(),
                    dofs,
                });
            }
        }
        self.loads.push(load);
        self.reactions.push(0.0);
        Ok(())
    }

    /// The DOFs a displacement-controlled load prescribes (docs/physics.md §5.9): the component
    /// along its direction, which must be x or y, of every node; refuses a DOF a support fixes
    /// or another load prescribes. Sets D there to the value at step 0.
    fn add_prescribed(&mut self, load: &NodalLoad) -> Result<()> {
        let [ux, uy] = load.direction;
        let axis = if uy == 0.0 {
            0
        } else if ux == 0.0 {
            1
        } else {
            return Err(Error::InvalidInput(format!(
                "a prescribed displacement needs a direction along x or y, got {:?}",
                load.direction
            )));
        };
        let sign = load.direction[axis].signum();
        let index = self.loads.len();
        let mut added = Vec::with_capacity(load.nodes.len());
        for &n in &load.nodes {
            let dof = 2 * n + axis;
            let name = ["x", "y"][axis];
            if self.user_fixed[dof] {
                return Err(Error::InvalidInput(format!(
                    "node {n}: its {name} displacement is fixed by a support and cannot be prescribed by a load"
                )));
            }
            if self.constrained[dof] || added.iter().any(|p: &Prescribed| p.dof == dof) {
                return Err(Error::InvalidInput(format!(
                    "node {n}: its {name} displacement is prescribed twice"
                )));
            }
            if !(self.mass[dof] > 0.0) {
                return Err(Error::InvalidInput(format!(
                    "node {n} belongs to no element and cannot carry a prescribed displacement"
                )));
            }
            added.push(Prescribed {
                dof,
                load: index,
                sign,
            });
        }
        let v0 = load.magnitude(0);
        for p in &added {
            self.constrained[p.dof] = true;
            self.d[p.dof] = p.sign * v0;
            self.v[p.dof] = 0.0;
        }
        self.prescribed.extend(added);
        Ok(())
    }

    /// Whether a support fixes DOF `dof` (not counting the massless DOFs of removed elements).
    pub fn is_supported(&self, dof: usize) -> bool {
        self.user_fixed.get(dof).copied().unwrap_or(false)
    }

    /// Whether DOF `dof` is prescribed by a displacement-controlled load.
    pub fn is_prescribed(&self, dof: usize) -> bool {
        self.constrained.get(dof).copied().unwrap_or(false)
    }

    /// Whether the first load is displacement-controlled (its reported load is a reaction).
    pub fn is_displacement_controlled(&self) -> bool {
        self.loads.first().is_some_and(|l| l.is_displacement())
    }

    /// Whether an observation controls the first load (its reported load is the force the
    /// model sets, docs/physics.md §5.10).
    pub fn is_observation_controlled(&self) -> bool {
        self.loads.first().is_some_and(|l| l.is_observation())
    }

    /// The force (N) of the observation-controlled load.
    pub fn controlled_force(&self) -> f64 {
        self.controlled_force
    }

    /// Set the force (N) of the observation-controlled load (a restart, or the model's solve).
    pub fn set_controlled_force(&mut self, f: f64) -> Result<()> {
        if !f.is_finite() {
            return Err(Error::InvalidInput(format!(
                "the controlled load's force must be finite, got {f}"
            )));
        }
        self.controlled_force = f;
        Ok(())
    }

    /// Mark the nodes whose shares of the forces go to PD particles instead (one flag per node,
    /// docs/physics.md §5.11): [`Master::external_force`] and [`Master::unit_force`] leave them
    /// out; the model loads the particles.
    pub fn set_forces_on_particles(&mut self, nodes: &[bool]) -> Result<()> {
        if nodes.len() != self.mesh.n_nodes() {
            return Err(Error::InvalidInput(format!(
                "{} node flags for {} nodes",
                nodes.len(),
                self.mesh.n_nodes()
            )));
        }
        self.on_particles.copy_from_slice(nodes);
        Ok(())
    }

    /// Whether the shares of the forces on node `n` go to PD particles.
    pub fn forces_on_particles(&self, n: usize) -> bool {
        self.on_particles.get(n).copied().unwrap_or(false)
    }

    /// The total force (N) of every load at step n, in deck order: the magnitude under force
    /// control, the controlled force under observation control, 0 for a prescribed
    /// displacement.
    pub fn force_magnitudes(&self, step: u64) -> Vec<f64> {
        self.loads
            .iter()
            .map(|l| match l.control {
                Control::Displacement => 0.0,
                Control::Observation => self.controlled_force,
                Control::Force => l.magnitude(step),
            })
            .collect()
    }

    /// The force pattern (2 per master node) of load `k` at unit magnitude, split equally over
    /// its nodes (none on the nodes whose forces go to PD particles).
    pub fn unit_force(&self, k: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.n_dofs()];
        if let Some(load) = self.loads.get(k) {
            let per_node = 1.0 / load.nodes.len() as f64;
            for &n in load.nodes.iter().filter(|&&n| !self.on_particles[n]) {
                out[2 * n] += per_node * load.direction[0];
                out[2 * n + 1] += per_node * load.direction[1];
            }
        }
        out
    }

    /// [`Master::unit_force`] on all of the load's nodes, those whose forces go to PD
    /// particles included (the master's own estimate of the load's response).
    pub fn unit_force_on_nodes(&self, k: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.n_dofs()];
        if let Some(load) = self.loads.get(k) {
            let per_node = 1.0 / load.nodes.len() as f64;
            for &n in &load.nodes {
                out[2 * n] += per_node * load.direction[0];
                out[2 * n + 1] += per_node * load.direction[1];
            }
        }
        out
    }

    /// The prescribed DOFs with their values at step n: (dof, D_dof).
    pub fn prescribed_values(&self, step: u64) -> Vec<(usize, f64)> {
        self.prescribed
            .iter()
            .map(|p| (p.dof, p.sign * self.loads[p.load].magnitude(step)))
            .collect()
    }

    /// Sets D on the prescribed DOFs to their values at step n (Ḋ untouched).
    pub fn impose_prescribed(&mut self, step: u64) {
        for (dof, v) in self.prescribed_values(step) {
            self.d[dof] = v;
        }
    }

    /// The reaction of every load, in deck order, at the last step (N; 0 for force loads):
    /// the force the loader exerts along the load's direction, R = Σ_p sign·(K D − F_m)_p
    /// (docs/physics.md §5.9).
    pub fn reactions(&self) -> &[f64] {
        &self.reactions
    }

    /// Replace the reactions (a restart, or a static solve of the quasi-static scheme).
    pub fn set_reactions(&mut self, r: &[f64]) -> Result<()> {
        if r.len() != self.reactions.len() || r.iter().any(|x| !x.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "reactions: expected {} finite values, got {:?}",
                self.reactions.len(),
                r
            )));
        }
        self.reactions.copy_from_slice(r);
        Ok(())
    }

    /// The reactions of R = Σ_p sign·(K D − F_m)_p for `residual` = K D − F_m (docs/physics.md
    /// §5.9), in deck order; 0 for force loads.
    pub fn reactions_of(&self, residual: &[f64]) -> Vec<f64> {
        let mut r = vec![0.0; self.loads.len()];
        for p in &self.prescribed {
            r[p.load] += p.sign * residual[p.dof];
        }
        r
    }

    /// Power of the reactions in the last step (W): the external work rate of the loader.
    pub fn prescribed_power(&self) -> f64 {
        self.prescribed_power
    }

    /// The loads, in the order added.
    pub fn loads(&self) -> &[NodalLoad] {
        &self.loads
    }

    /// Writes F^n of all loads at step n into `out` (length n_dofs; overwrites); the shares on
    /// the nodes whose forces go to PD particles are left out ([`Master::set_forces_on_particles`]).
    pub fn external_force(&self, step: u64, out: &mut [f64]) {
        assert_eq!(
            out.len(),
            self.n_dofs(),
            "external_force: out has wrong length"
        );
        out.iter_mut().for_each(|f| *f = 0.0);
        for (load, total) in self.loads.iter().zip(self.force_magnitudes(step)) {
            if load.is_displacement() {
                continue;
            }
            let per_node = total / load.nodes.len() as f64;
            for &n in load.nodes.iter().filter(|&&n| !self.on_particles[n]) {
                out[2 * n] += per_node * load.direction[0];
                out[2 * n + 1] += per_node * load.direction[1];
            }
        }
    }

    /// Total magnitude of every load at step n, in deck order: N, or m for a displacement.
    pub fn load_magnitudes(&self, step: u64) -> Vec<f64> {
        self.loads.iter().map(|l| l.magnitude(step)).collect()
    }

    /// Number of nodal loads.
    pub fn n_loads(&self) -> usize {
        self.loads.len()
    }

    /// Total magnitude of the first load at step n (N, or m for a displacement); 0 if there is
    /// none.
    pub fn load_magnitude(&self, step: u64) -> f64 {
        self.loads.first().map_or(0.0, |l| l.magnitude(step))
    }

    /// Mean displacement of the first load's nodes along its direction (m); 0 if there is none.
    pub fn loaded_displacement(&self) -> f64 {
        let Some(l) = self.loads.first() else {
            return 0.0;
        };
        let s: f64 = l
            .nodes
            .iter()
            .map(|&n| self.d[2 * n] * l.direction[0] + self.d[2 * n + 1] * l.direction[1])
            .sum();
        s / l.nodes.len() as f64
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

    /// out += K_e d_e for one element (the inner kernel of the element loops). K_e is symmetric,
    /// so it is applied as Σ_c (row c)·d_c: contiguous rows into an 8-wide accumulator (SIMD).
    #[inline(always)]
    fn add_ke_de(ke: &[[f64; 8]; 8], dofs: &[usize; 8], d: &[f64], out: &mut [f64]) {
        let mut acc = [0.0; 8];
        for (row, &dof) in ke.iter().zip(dofs) {
            let dc = d[dof];
            for r in 0..8 {
                acc[r] += row[r] * dc;
            }
        }
        for (a, &dof) in acc.iter().zip(dofs) {
            out[dof] += a;
        }
    }

    /// out = K·d over the active elements, element by element (no global matrix; overwrites).
    pub fn internal_force(&self, d: &[f64], out: &mut [f64]) {
        let n = self.n_dofs();
        assert!(
            d.len() == n && out.len() == n,
            "internal_force: wrong vector length"
        );
        out.iter_mut().for_each(|f| *f = 0.0);
        for ((&k, dofs), &act) in self.ke_of.iter().zip(&self.dofs).zip(&self.active) {
            if act {
                Self::add_ke_de(&self.ke_unique[k as usize], dofs, d, out);
            }
        }
    }

    /// out += Σ_{e ∈ elems} K_e d_e, whether active or not (the K_s D_s term of the force
    /// corrector, docs/physics.md §5.1). Unknown element ids are skipped.
    pub fn add_element_forces(&self, elems: &[usize], d: &[f64], out: &mut [f64]) {
        let n = self.n_dofs();
        assert!(
            d.len() == n && out.len() == n,
            "add_element_forces: wrong vector length"
        );
        for &e in elems {
            if let (Some(&k), Some(dofs)) = (self.ke_of.get(e), self.dofs.get(e)) {
                Self::add_ke_de(&self.ke_unique[k as usize], dofs, d, out);
            }
        }
    }

    /// Lumped mass per DOF (0 on massless DOFs).
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// Displacements D^n.
    pub fn d(&self) -> &[f64] {
        &self.d
    }

    /// Half-step velocities Ḋ^{n−1/2}.
    pub fn v(&self) -> &[f64] {
        &self.v
    }

    /// Replaces the state (D^n, Ḋ^{n−1/2}, n). Fixed DOFs are set to zero.
    pub fn set_state(&mut self, d: &[f64], v: &[f64], step: u64) -> Result<()> {
        let n = self.n_dofs();
        if d.len() != n || v.len() != n {
            return Err(Error::InvalidInput(format!(
                "state vectors must have {n} entries (got d: {}, v: {})",
                d.len(),
                v.len()
            )));
        }
        if let Some(i) = d.iter().chain(v).position(|x| !x.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "state entry {} of {} is not finite",
                i % n,
                if i < n { "d" } else { "v" }
            )));
        }
        for i in 0..n {
            let free = !self.fixed[i];
            self.d[i] = if free { d[i] } else { 0.0 };
            self.v[i] = if free { v[i] } else { 0.0 };
        }
        self.step = step;
        Ok(())
    }

    /// Number of steps taken (n of D^n).
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// One central-difference step with mass-proportional damping C = αM (paper Eqs. 25–26):
    /// Ḋ^{n+1/2} = [(2 − αΔt) Ḋ^{n−1/2} + 2Δt M⁻¹(rhs − K D^n)] / (2 + αΔt),
    /// D^{n+1} = D^n + Δt Ḋ^{n+1/2}, with rhs = F^n + F̃^n. Fixed DOFs stay at 0; n += 1.
    pub fn step(&mut self, dt: f64, alpha: f64, rhs: &[f64]) {
        let n = self.n_dofs();
        assert_eq!(rhs.len(), n, "step: rhs has wrong length");
        let mut kd = std::mem::take(&mut self.scratch);
        self.internal_force(&self.d, &mut kd);
        self.central_difference_update(dt, alpha, rhs, &kd);
        if !self.prescribed.is_empty() {
            self.advance_prescribed(dt, rhs, &kd);
        }
        self.scratch = kd;
        self.step += 1;
    }

    /// The prescribed DOFs of a step n → n+1 (docs/physics.md §5.9): the reactions at D^n,
    /// R = Σ_p sign·(K D^n − F_m^n)_p (the static part: the force that holds the loaded nodes
    /// where they are, without their own inertia), then D^{n+1} = the prescribed values at
    /// n+1 and Ḋ^{n+1/2} = their change over Δt; the power R·Ḋ for the energy guard.
    fn advance_prescribed(&mut self, dt: f64, rhs: &[f64], kd: &[f64]) {
        self.reactions.iter_mut().for_each(|r| *r = 0.0);
        let mut power = 0.0;
        for p in &self.prescribed {
            let residual = kd[p.dof] - rhs[p.dof];
            self.reactions[p.load] += p.sign * residual;
            let next = p.sign * self.loads[p.load].magnitude(self.step + 1);
            let v = (next - self.d[p.dof]) / dt;
            self.v[p.dof] = v;
            self.d[p.dof] = next;
            power += residual * v;
        }
        self.prescribed_power = power;
    }

    /// The central-difference update of paper Eqs. 25–26 (docs/physics.md §5.2), with the
    /// internal force `kd` = K D^n already computed: on every free DOF,
    /// Ḋ^{n+1/2} = c1 Ḋ^{n−1/2} + c2 M⁻¹(F_m^n − K D^n) with c1 = (2 − αΔt)/(2 + αΔt) and
    /// c2 = 2Δt/(2 + αΔt), then D^{n+1} = D^n + Δt Ḋ^{n+1/2}. Fixed DOFs are left at 0
    /// (docs/physics.md §5.2–5.3: supports and the massless DOFs of removed elements).
    fn central_difference_update(&mut self, dt: f64, alpha: f64, rhs: &[f64], kd: &[f64]) {
        let n = self.n_dofs();
        let den = 2.0 + alpha * dt;
        let c1 = (2.0 - alpha * dt) / den;
        let c2 = 2.0 * dt / den;
        // A plate's DOFs share one state (they are equal): taken before the per-DOF update.
        let plates: Vec<(f64, f64)> = self
            .ties
            .iter()
            .map(|t| (self.v[t.dofs[0]], self.d[t.dofs[0]]))
            .collect();
        for i in 0..n {
            if self.fixed[i] || self.constrained[i] {
                continue;
            }
            let vi = c1 * self.v[i] + c2 * self.inv_mass[i] * (rhs[i] - kd[i]);
            self.v[i] = vi;
            self.d[i] += dt * vi;
        }
        // A rigid plate (docs/physics.md §5.11): one DOF of the summed mass under the summed
        // force.
        for (t, (v0, d0)) in self.ties.iter().zip(plates) {
            let m: f64 = t.dofs.iter().map(|&i| self.mass[i]).sum();
            if m <= 0.0 {
                continue;
            }
            let f: f64 = t.dofs.iter().map(|&i| rhs[i] - kd[i]).sum();
            let v = c1 * v0 + c2 * f / m;
            for &i in &t.dofs {
                self.v[i] = v;
                self.d[i] = d0 + dt * v;
            }
        }
    }

    /// Whether a rigid plate ties any DOFs (docs/physics.md §5.11).
    pub fn has_plates(&self) -> bool {
        !self.ties.is_empty()
    }

    /// Per DOF, the DOF that stands for it in a static solve: the first of its plate's DOFs,
    /// else itself (docs/physics.md §5.11: a plate's DOFs are one unknown, P the expansion,
    /// Pᵀ K P the reduced matrix).
    pub fn plate_representatives(&self) -> Vec<usize> {
        let mut r: Vec<usize> = (0..self.n_dofs()).collect();
        for t in &self.ties {
            for &i in &t.dofs {
                r[i] = t.dofs[0];
            }
        }
        r
    }

    /// The plates that cannot move as one: a DOF of a plate that a support fixes, a load
    /// prescribes, or no element carries. Called once the model is complete.
    pub fn check_plates(&self) -> Result<()> {
        for t in &self.ties {
            if let Some(&i) = t
                .dofs
                .iter()
                .find(|&&i| self.fixed[i] || self.constrained[i])
            {
                return Err(Error::InvalidInput(format!(
                    "load[{}].plate: node {} ({}) is also held by a support, a prescribed \
                     displacement or no element; a rigid plate moves all of its nodes",
                    t.load,
                    i / 2,
                    ["x", "y"][i % 2]
                )));
            }
        }
        Ok(())
    }

    /// Free DOFs (not fixed, positive mass), increasing. Prescribed DOFs count as free here (the
    /// critical step of docs/physics.md §5.6 is then a bound for the constrained system too).
    pub fn free_dofs(&self) -> Vec<usize> {
        (0..self.n_dofs()).filter(|&i| !self.fixed[i]).collect()
    }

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

    fn mat() -> PlaneStress {
        PlaneStress {
            youngs_modulus: 22e9,
            poissons_ratio: 1.0 / 3.0,
            thickness: 0.2,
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
