//! The loads of the master model (docs/physics.md §5.9–5.11): forces, prescribed displacements
//! and their reactions, the observation-controlled force, the forces that go to PD particles and
//! the rigid loading plates.

use super::{Control, LeadLoad, LoadKind, Master, NodalLoad, Prescribed, Tie};
use crate::fe::Observation;
use crate::{Error, Result};

impl Master {
    /// Adds the lead load, the first (docs/physics.md §5.9–5.10): under force or displacement
    /// control as [`Master::add_load`] adds it; under control by an observation as a force whose
    /// total the model sets ([`Master::set_controlled_force`]), the observation kept with it
    /// ([`Master::observation`]). Refuses a master that has a load already (the lead comes
    /// first), and what [`Master::add_load`] refuses.
    pub fn add_lead_load(&mut self, load: LeadLoad) -> Result<()> {
        if !self.loads.is_empty() {
            return Err(Error::InvalidInput(format!(
                "the lead load is the first: add it before the others (the master has {} \
                 load(s) already)",
                self.loads.len()
            )));
        }
        let (load, observation) = load.split();
        self.add_load(load)?;
        self.observation = observation;
        Ok(())
    }

    /// Adds a load after the others (the first one added is the lead, under its force or
    /// displacement control; [`Master::add_lead_load`] gives it control by an observation).
    /// Refuses an empty or out-of-range node list, a zero or non-finite direction and a
    /// non-finite magnitude; normalises the direction.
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
        self.observation.is_some()
    }

    /// The observation that controls the first load, if any (docs/physics.md §5.10).
    pub fn observation(&self) -> Option<&Observation> {
        self.observation.as_ref()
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
            .enumerate()
            .map(|(k, l)| match l.control {
                Control::Displacement => 0.0,
                Control::Force if k == 0 && self.observation.is_some() => self.controlled_force,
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

    /// The loads as they act on the master nodes, in the order added: a force or a prescribed
    /// displacement. Under control by an observation ([`Master::observation`]) the first is a
    /// force whose total is [`Master::controlled_force`], its `kind` the observation's ramp (m).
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

    /// Total magnitude of every load at step n, in deck order: N, or m for a displacement (and
    /// for the ramp of the observation that controls the first load).
    pub fn load_magnitudes(&self, step: u64) -> Vec<f64> {
        self.loads.iter().map(|l| l.magnitude(step)).collect()
    }

    /// Number of nodal loads.
    pub fn n_loads(&self) -> usize {
        self.loads.len()
    }

    /// Total magnitude of the first load at step n (N, or m for a displacement or the ramp of
    /// its observation); 0 if there is none.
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
}
