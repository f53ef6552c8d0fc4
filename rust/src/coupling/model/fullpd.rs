//! The full-PD reference (method `fullpd`, docs/design.md §2): one PD body over the whole domain,
//! loaded through the particles around each loaded master node, with the master kept only as the
//! displayed field (the mean displacement of the particles around each node).

use std::collections::HashMap;

use super::Model;
use crate::pd::Role;
use crate::{Error, Result};

/// Full-PD loading: each loaded master node's force spread over nearby free particles.
pub(super) struct FullPdLoads {
    /// (master node, particles within a horizon of it).
    spread: Vec<(usize, Vec<usize>)>,
    /// For every master node, particles around it (for the displayed master field).
    around: Vec<Vec<usize>>,
    /// Scratch: per-particle external force.
    force: Vec<[f64; 2]>,
}

impl Model {
    /// Set up full PD: one substructure over every element, each loaded master node's force
    /// spread in equal shares over the free particles within a horizon of it, and the particles
    /// within 1.5 spacings of every node for the displayed master field.
    pub(super) fn build_fullpd(&mut self) -> Result<()> {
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
        let mut f1 = vec![0.0; self.master.n_dofs()];
        self.master.external_force(1, &mut f1);
        let mut f0 = vec![0.0; self.master.n_dofs()];
        self.master.external_force(0, &mut f0);
        let mut spread = Vec::new();
        for n in 0..mesh.n_nodes() {
            if f1[2 * n] != 0.0 || f1[2 * n + 1] != 0.0 || f0[2 * n] != 0.0 || f0[2 * n + 1] != 0.0
            {
                let list = near(mesh.nodes()[n], delta);
                if list.is_empty() {
                    return Err(Error::InvalidInput(format!(
                        "no PD particle within a horizon of loaded node {n}"
                    )));
                }
                spread.push((n, list));
            }
        }
        let around = (0..mesh.n_nodes())
            .map(|n| near(mesh.nodes()[n], 1.5 * dx))
            .collect();
        let np = body.n_particles();
        self.fullpd = Some(FullPdLoads {
            spread,
            around,
            force: vec![[0.0; 2]; np],
        });
        Ok(())
    }

    /// One full-PD step `n`: spread F^n over the loaded particles, relax the body (the ADR mode of
    /// the options), and set the displayed master field to the mean of the particles around each
    /// node. Returns the bonds broken.
    pub(super) fn step_fullpd(&mut self, n: u64) -> Result<usize> {
        let loads = self.fullpd.as_mut().expect("full PD loads");
        for f in loads.force.iter_mut() {
            *f = [0.0; 2];
        }
        for (node, list) in &loads.spread {
            let share = 1.0 / list.len() as f64;
            for &p in list {
                loads.force[p][0] += self.fext[2 * node] * share;
                loads.force[p][1] += self.fext[2 * node + 1] * share;
            }
        }
        let adr = self.options.adr;
        let sub = &mut self.subs[0];
        sub.body_mut().set_external_forces(&loads.force)?;
        let stats = self.team.install(|| adr.relax(sub.body_mut()));
        sub.newly_broken = stats.newly_broken;
        // The displayed master field: mean displacement of the particles around each node.
        let u = sub.body().displacements();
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
        self.master.set_state(&d, &v, n + 1)?;
        Ok(stats.newly_broken)
    }

    /// Full PD: each loaded master node with the particles its force is spread over (equal
    /// shares); None for the other methods.
    pub fn fullpd_load_particles(&self) -> Option<&[(usize, Vec<usize>)]> {
        self.fullpd.as_ref().map(|f| f.spread.as_slice())
    }
}
