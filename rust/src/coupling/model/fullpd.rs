//! The full-PD reference (method `fullpd`, docs/design.md §2): one PD body over the whole domain,
//! loaded through the particles around each loaded master node, with the master kept only as the
//! displayed field (the mean displacement of the particles around each node).
//!
//! Supports and prescribed displacements act on the same particles (docs/physics.md §5.11):
//! the free particles within a horizon of each node of a support (other than a fully clamped
//! edge, which the fictitious clamp layer holds) have the support's fixed components held at
//! 0; those of a displacement-controlled load's nodes have the load's component held at its
//! displacement (they move together, a rigid punch of the horizon's size), and the load's
//! reaction is the sum of the forces that hold them.

use std::collections::HashMap;

use super::Model;
use crate::pd::{Role, HOLD_X, HOLD_Y};
use crate::{Error, Result};

use super::fullpd_loads::{FullPdLoads, HeldLoad};
impl Model {
    /// Set up full PD: one substructure over every element, each loaded master node's force
    /// spread in equal shares over the free particles within a horizon of it, and the particles
    /// within 1.5 spacings of every node for the displayed master field.
    pub(super) fn build_fullpd(&mut self) -> Result<()> {
        for (k, l) in self.master.loads().iter().enumerate() {
            if !l.plate || l.is_displacement() {
                continue;
            }
            if !self.is_quasistatic() {
                return Err(Error::Unsupported(format!(
                    "load[{k}].plate with method fullpd: a rigid plate under a force needs the \
                     quasi-static scheme (analysis.scheme = \"quasistatic\"), where its \
                     displacement is solved with the equilibrium; or prescribe the displacement"
                )));
            }
            if l.direction[0] != 0.0 && l.direction[1] != 0.0 {
                return Err(Error::Unsupported(format!(
                    "load[{k}].plate with method fullpd: the plate's direction must be x or y"
                )));
            }
        }
        let n_el = self.master.mesh().n_elements();
        let all: Vec<usize> = (0..n_el).collect();
        self.add_substructure(all)?;
        let sub = &self.subs[0];
        let body = sub.body();
        let p = &self.layout.as_ref().expect("layout").params;
        let (dx, delta) = (p.spacing, p.horizon);
        let mesh = self.master.mesh();
        let index: HashMap<[i64; 2], usize> = body
            .keys()
            .iter()
            .enumerate()
            .filter(|(i, _)| body.roles()[*i] == Role::Free)
            .map(|(i, k)| (*k, i))
            .collect();
        let origin = self.layout.as_ref().expect("layout").origin;
        let near = |x: [f64; 2], radius: f64| -> Vec<usize> {
            let r = (radius / dx).ceil() as i64 + 1;
            let ci = ((x[0] - origin[0]) / dx - 0.5).round() as i64;
            let cj = ((x[1] - origin[1]) / dx - 0.5).round() as i64;
            let mut out = Vec::new();
            for j in cj - r..=cj + r {
                for i in ci - r..=ci + r {
                    if let Some(&k) = index.get(&[i, j]) {
                        let y = body.positions()[k];
                        if (y[0] - x[0]).hypot(y[1] - x[1]) <= radius * (1.0 + 1e-9) {
                            out.push(k);
                        }
                    }
                }
            }
            out.sort_unstable();
            out
        };
        // Supports (docs/physics.md §5.11): the particles near a supported node, its fixed
        // components held at 0; a fully clamped edge is the clamp layer's.
        let supported = self.point_supported_nodes();
        let mut holds: Vec<(usize, u8)> = Vec::new();
        let mut owner: HashMap<(usize, usize), String> = HashMap::new();
        let mut claim = |p: usize, c: usize, who: String| -> Result<()> {
            if let Some(first) = owner.get(&(p, c)) {
                return Err(Error::InvalidInput(format!(
                    "{who} and {first} both act on component {} of the PD particle at {:?} \
                     (within a horizon of both): move one of them",
                    ["x", "y"][c],
                    body.positions()[p]
                )));
            }
            owner.insert((p, c), who);
            Ok(())
        };
        for n in (0..mesh.n_nodes()).filter(|&n| supported[n]) {
            let hold = |dof: usize, bit: u8| {
                if self.master.is_supported(dof) {
                    bit
                } else {
                    0
                }
            };
            let mask = hold(2 * n, HOLD_X) | hold(2 * n + 1, HOLD_Y);
            let list = near(mesh.nodes()[n], delta);
            if list.is_empty() {
                return Err(Error::InvalidInput(format!(
                    "no PD particle within a horizon of supported node {n}"
                )));
            }
            for p in list {
                for c in 0..2 {
                    if mask & (1 << c) != 0 {
                        claim(p, c, format!("the support on node {n}"))?;
                    }
                }
                holds.push((p, mask));
            }
        }
        let mut held_loads = Vec::new();
        for (k, l) in self.master.loads().iter().enumerate() {
            if !l.is_displacement() && !l.plate {
                continue;
            }
            // The master refuses a skew prescribed direction, and a plate's is checked above:
            // it is ±x or ±y. A plate under a force holds its particles at a displacement that
            // the quasi-static level solves for (`Model::fullpd_unknowns`).
            let comp = if l.direction[0] != 0.0 { 0 } else { 1 };
            let mut particles: Vec<usize> = Vec::new();
            for &n in &l.nodes {
                let list = near(mesh.nodes()[n], delta);
                if list.is_empty() {
                    return Err(Error::InvalidInput(format!(
                        "no PD particle within a horizon of node {n} of load[{k}]"
                    )));
                }
                particles.extend(list);
            }
            particles.sort_unstable();
            particles.dedup();
            for &p in &particles {
                claim(p, comp, format!("load[{k}]"))?;
                holds.push((p, 1 << comp));
            }
            held_loads.push(HeldLoad {
                load: k,
                comp,
                sign: l.direction[comp].signum(),
                particles,
            });
        }
        // The nodes of the forces (an observation-controlled one too, whose force is 0 until
        // a level solves it); a plate's nodes hold their particles instead.
        let mut forced = vec![[false; 2]; mesh.n_nodes()];
        for l in self.master.loads().iter() {
            if !l.is_displacement() && !l.plate {
                for &n in &l.nodes {
                    for c in 0..2 {
                        forced[n][c] |= l.direction[c] != 0.0;
                    }
                }
            }
        }
        let mut spread = Vec::new();
        for n in (0..mesh.n_nodes()).filter(|&n| forced[n] != [false; 2]) {
            {
                let list = near(mesh.nodes()[n], delta);
                if list.is_empty() {
                    return Err(Error::InvalidInput(format!(
                        "no PD particle within a horizon of loaded node {n}"
                    )));
                }
                for &p in &list {
                    for c in 0..2 {
                        if forced[n][c] && owner.contains_key(&(p, c)) {
                            return Err(Error::InvalidInput(format!(
                                "the force on node {n} would act on the PD particle at {:?}, \
                                 whose {} component {} holds: move the load or the support",
                                body.positions()[p],
                                ["x", "y"][c],
                                owner[&(p, c)]
                            )));
                        }
                    }
                }
                spread.push((n, list));
            }
        }
        let around = (0..mesh.n_nodes())
            .map(|n| near(mesh.nodes()[n], 1.5 * dx))
            .collect();
        let np = body.n_particles();
        let body = self.subs[0].body_mut();
        for (p, mask) in holds {
            body.hold(p, mask, [0.0; 2])?;
        }
        self.fullpd = Some(FullPdLoads {
            spread,
            held_loads,
            around,
            n_particles: np,
        });
        self.impose_fullpd_displacements(0)?;
        self.equip_fullpd(None)
    }

    /// Set the held particles of the displacement-controlled loads to their values at step
    /// `n` (docs/physics.md §5.11).
    pub(super) fn impose_fullpd_displacements(&mut self, n: u64) -> Result<()> {
        let lam = self.master.load_magnitudes(n);
        let loads = self.fullpd.as_ref().expect("full PD loads");
        let plates: Vec<bool> = self
            .master
            .loads()
            .iter()
            .map(|l| l.plate && !l.is_displacement())
            .collect();
        let body = self.subs[0].body_mut();
        for h in loads.held_loads.iter().filter(|h| !plates[h.load]) {
            for &p in &h.particles {
                body.set_held_component(p, h.comp, h.sign * lam[h.load])?;
            }
        }
        Ok(())
    }

    /// The reactions of the deck's loads from the forces that hold the particles (`held`: per
    /// particle, [`crate::pd::PdBody::held_reactions`]): R = Σ sign · holding force along the
    /// load's axis (docs/physics.md §5.9, §5.11), 0 for force loads; set as the master's.
    pub(super) fn set_fullpd_reactions(&mut self, held: &[[f64; 2]]) -> Result<()> {
        let loads = self.fullpd.as_ref().expect("full PD loads");
        let mut r = vec![0.0; self.master.n_loads()];
        for h in &loads.held_loads {
            r[h.load] = h.sign * h.particles.iter().map(|&p| held[p][h.comp]).sum::<f64>();
        }
        self.master.set_reactions(&r)
    }

    /// One full-PD step `n`: spread F^n over the loaded particles, relax the body (the ADR mode of
    /// the options), and set the displayed master field to the mean of the particles around each
    /// node. Returns the bonds broken.
    pub(super) fn step_fullpd(&mut self, n: u64) -> Result<usize> {
        let force = self.spread_nodal_forces(&self.fext.clone());
        let adr = self.options.adr;
        self.impose_fullpd_displacements(n)?;
        let sub = &mut self.subs[0];
        sub.body_mut().set_external_forces(&force)?;
        let stats = self.team.install(|| adr.relax(sub.body_mut()));
        sub.newly_broken = stats.newly_broken;
        if self.master.is_displacement_controlled() {
            let held = self.subs[0].body().held_reactions();
            self.set_fullpd_reactions(&held)?;
        }
        self.display_fullpd_field(n + 1)?;
        Ok(stats.newly_broken)
    }

    /// The nodal forces `f` (2 per master node) spread over the loaded particles, in equal
    /// shares per node.
    fn spread_nodal_forces(&self, f: &[f64]) -> Vec<[f64; 2]> {
        let loads = self.fullpd.as_ref().expect("full PD loads");
        let mut force = vec![[0.0; 2]; loads.n_particles];
        for (node, list) in &loads.spread {
            let share = 1.0 / list.len() as f64;
            for &p in list {
                force[p][0] += f[2 * node] * share;
                force[p][1] += f[2 * node + 1] * share;
            }
        }
        force
    }

    /// The particle forces of the deck's loads at magnitudes `lam` (one per load, deck order);
    /// a displacement-controlled load and a plate exert none (they hold their particles).
    pub(super) fn fullpd_force_of(&self, lam: &[f64]) -> Vec<[f64; 2]> {
        let mut f = vec![0.0; self.master.n_dofs()];
        for (l, &m) in self.master.loads().iter().zip(lam) {
            if l.is_displacement() || l.plate {
                continue;
            }
            let per_node = m / l.nodes.len() as f64;
            for &n in &l.nodes {
                f[2 * n] += per_node * l.direction[0];
                f[2 * n + 1] += per_node * l.direction[1];
            }
        }
        self.spread_nodal_forces(&f)
    }

    /// The displayed master field of full PD at step `step`: the mean displacement of the
    /// particles around each node.
    pub(super) fn display_fullpd_field(&mut self, step: u64) -> Result<()> {
        let loads = self.fullpd.as_ref().expect("full PD loads");
        let u = self.subs[0].body().displacements();
        let nd = self.master.n_dofs();
        let mut d = vec![0.0; nd];
        for (node, list) in loads.around.iter().enumerate() {
            if list.is_empty() {
                continue;
            }
            let inv = 1.0 / list.len() as f64;
            for &p in list {
                d[2 * node] += u[p][0] * inv;
                d[2 * node + 1] += u[p][1] * inv;
            }
        }
        let v = vec![0.0; nd];
        self.master.set_state(&d, &v, step)
    }

    /// Full PD: each loaded master node with the particles its force is spread over (equal
    /// shares); None for the other methods.
    pub fn fullpd_load_particles(&self) -> Option<&[(usize, Vec<usize>)]> {
        self.fullpd.as_ref().map(|f| f.spread.as_slice())
    }
}
