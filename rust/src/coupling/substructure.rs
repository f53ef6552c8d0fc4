//! One PD substructure of the coupled model (docs/physics.md §5.3–5.4, docs/design.md §2).
//!
//! It owns its replaced master elements, its PD body (free, embedded and fixed particles, bonds,
//! ADR state) and the CSR embedding of its embedded particles into the auxiliary elements. Its
//! one operation is [`Substructure::exchange`]: master displacements in, force-corrector
//! contribution out.

use std::collections::{BTreeSet, HashMap};

use crate::coupling::crack::{through_crack, BoundarySides, SurfaceLabels};
use crate::coupling::embedding::Embedding;
use crate::fe::master::Master;
use crate::fe::q4::Quad;
use crate::pd::{
    AdrStats, Columns, CondensedRegion, Host, ParticleSet, PdBody, PdParams, Precrack, Residuals,
    Role,
};
use crate::{Error, Result};

/// How many ADR iterations a substructure does per master step (docs/physics.md §5.4–5.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AdrMode {
    /// A fixed number of iterations per step (the paper: 1).
    Fixed(usize),
    /// The "iterative NSM": iterate until the free residual is below `tol` (relative), at most
    /// `max_iterations`.
    Tolerance {
        /// Relative residual tolerance.
        tol: f64,
        /// Iteration cap per step.
        max_iterations: usize,
    },
}

impl AdrMode {
    /// Relax a PD body for one master step (docs/physics.md §3, §5.4 step 2.5, §5.5): the
    /// single switch between the substructure solvers, used by every substructure's
    /// [`Substructure::exchange`] and by the full-PD step.
    pub fn relax(self, body: &mut PdBody) -> AdrStats {
        match self {
            AdrMode::Fixed(k) => body.iterate(k),
            AdrMode::Tolerance {
                tol,
                max_iterations,
            } => body.iterate_to_tolerance(tol, max_iterations),
        }
    }
}

/// The substructure's boundary columns D_b: the master displacements `d` on its `nodes`, 2 per
/// node in node order (the layout of its corrector contribution).
fn boundary_displacements(nodes: &[usize], d: &[f64]) -> Vec<f64> {
    nodes
        .iter()
        .flat_map(|&n| [d[2 * n], d[2 * n + 1]])
        .collect()
}

/// A force shared by the particles of a substructure (docs/physics.md §5.11): the share of a
/// deck load on a master node that no linear element carries, spread in equal parts over the
/// free particles within a horizon of the node.
#[derive(Debug, Clone)]
pub(crate) struct ParticleLoad {
    /// The deck load (index in deck order).
    pub(crate) load: usize,
    /// The force (N) on every particle of the body per unit of the load's magnitude.
    pub(crate) force: Vec<[f64; 2]>,
}

/// Geometry shared by every substructure of a model: grid anchor and pre-cracks.
#[derive(Debug, Clone)]
pub struct PdLayout {
    /// PD parameters.
    pub params: PdParams,
    /// Global grid anchor: particle (i, j) sits at origin + (i + ½, j + ½)·dx.
    pub origin: [f64; 2],
    /// Pre-cracks of the structure.
    pub precracks: Vec<Precrack>,
}

/// A PD substructure replacing a set of master elements.
pub struct Substructure {
    /// Replaced master elements (sorted).
    pub(crate) elements: Vec<usize>,
    /// The PD body.
    pub(crate) body: PdBody,
    /// Embedded particles -> master nodes (Eq. 11 / Eq. 13).
    pub(crate) embedding: Embedding,
    /// Host element of each embedded row.
    pub(crate) row_element: Vec<usize>,
    /// Master nodes this substructure exchanges forces with (sorted).
    pub(crate) nodes: Vec<usize>,
    /// Corrector contribution on `nodes` (2 per node) from the last exchange.
    pub(crate) force: Vec<f64>,
    /// Local slots of the 4 nodes of each replaced element (for K_s D_s).
    elem_slots: Vec<[usize; 4]>,
    /// Held components (docs/physics.md §5.11): (particle, component, slot) of the free
    /// particles within a horizon of a master node of the region that a support or a
    /// prescribed displacement holds; they follow that node's DOF.
    pub(crate) held: Vec<(usize, usize, usize)>,
    /// Forces shared by the particles (docs/physics.md §5.11), one per deck load that has a
    /// node here; the load columns of the region.
    pub(crate) loads: Vec<ParticleLoad>,
    /// The magnitudes of `loads` in the current master step (N).
    load_magnitudes: Vec<f64>,
    /// The work-conjugate displacement of each of `loads` at the last exchange, Σ_p f_p·u_p
    /// (m per unit magnitude: the displacement of the load).
    pub(crate) load_u: Vec<f64>,
    /// The work of `loads` in the last exchange, Σ λ Δ(load_u) (J; the energy guard's external
    /// work).
    pub(crate) load_work: f64,
    /// Damage at creation (pre-cuts only): damage beyond it is "run damage".
    pub(crate) initial_damage: Vec<f64>,
    /// Free-surface labels for the through-crack test.
    labels: SurfaceLabels,
    /// Bonds broken in the last exchange.
    pub(crate) newly_broken: usize,
    /// Indices of the free particles.
    pub(crate) free: Vec<usize>,
    /// PD horizon (m).
    horizon: f64,
    /// The region at equilibrium (`solver = "equilibrium"`, docs/physics.md §5.7); None under
    /// ADR.
    pub(crate) region: Option<CondensedRegion>,
    /// The body's free displacements lag the region's solution (written only when read:
    /// [`Substructure::sync`]).
    dirty: bool,
    /// An error of the last exchange (exchanges run in parallel; the model reports it).
    pub(crate) failure: Option<Error>,
}

/// Hold the components `mask` of the free particles within `horizon` of each node of
/// `held_nodes` that has a slot here (docs/physics.md §5.11): returns (particle, component,
/// slot). Two nodes on one component of one particle are refused, naming both.
fn hold_near_nodes(
    body: &mut PdBody,
    mesh: &crate::fe::Mesh,
    slot_of: &HashMap<usize, usize>,
    held_nodes: &[(usize, u8)],
    horizon: f64,
) -> Result<Vec<(usize, usize, usize)>> {
    let mut out = Vec::new();
    let mut owner: HashMap<(usize, usize), usize> = HashMap::new();
    for &(n, mask) in held_nodes {
        let Some(&slot) = slot_of.get(&n) else {
            continue;
        };
        let xn = mesh.nodes()[n];
        let near = free_near(body, xn, horizon);
        if near.is_empty() {
            return Err(Error::InvalidInput(format!(
                "node {n} at {xn:?}: no free PD particle within a horizon of it to carry its \
                 support or prescribed displacement"
            )));
        }
        for p in near {
            body.hold(p, mask, [0.0; 2])?;
            for c in (0..2).filter(|&c| mask & (1 << c) != 0) {
                if let Some(&m) = owner.get(&(p, c)) {
                    return Err(Error::InvalidInput(format!(
                        "nodes {m} and {n} both hold component {} of the PD particle at {:?} \
                         (within a horizon of both): their supports or loads overlap",
                        ["x", "y"][c],
                        body.positions()[p]
                    )));
                }
                owner.insert((p, c), n);
                out.push((p, c, slot));
            }
        }
    }
    Ok(out)
}

/// The free particles of `body` within `horizon` of `x`.
fn free_near(body: &PdBody, x: [f64; 2], horizon: f64) -> Vec<usize> {
    (0..body.n_particles())
        .filter(|&p| body.roles()[p] == Role::Free)
        .filter(|&p| {
            let y = body.positions()[p];
            (y[0] - x[0]).hypot(y[1] - x[1]) <= horizon * (1.0 + 1e-9)
        })
        .collect()
}

/// The forces of `loaded_nodes` (master node, deck load, force per unit magnitude) that have a
/// slot here, each spread in equal shares over the free particles within `horizon` of its node
/// (docs/physics.md §5.11, as full PD spreads a nodal force): one [`ParticleLoad`] per deck
/// load, in deck order. A share on a held component is refused, naming the node.
fn load_near_nodes(
    body: &PdBody,
    mesh: &crate::fe::Mesh,
    slot_of: &HashMap<usize, usize>,
    loaded_nodes: &[(usize, usize, [f64; 2])],
    horizon: f64,
) -> Result<Vec<ParticleLoad>> {
    let mut out: Vec<ParticleLoad> = Vec::new();
    for &(n, k, f) in loaded_nodes {
        if !slot_of.contains_key(&n) {
            continue;
        }
        let xn = mesh.nodes()[n];
        let near = free_near(body, xn, horizon);
        if near.is_empty() {
            return Err(Error::InvalidInput(format!(
                "load[{k}]: no free PD particle within a horizon of its node {n} at {xn:?} to \
                 share its force"
            )));
        }
        if let Some(&p) = near
            .iter()
            .find(|&&p| (0..2).any(|c| f[c] != 0.0 && body.held()[p] & (1 << c) != 0))
        {
            return Err(Error::InvalidInput(format!(
                "load[{k}]: its force on node {n} would act on the PD particle at {:?}, which a \
                 support or a prescribed displacement holds in that direction: move the load or \
                 the support",
                body.positions()[p]
            )));
        }
        let i = match out.iter().position(|l| l.load == k) {
            Some(i) => i,
            None => {
                out.push(ParticleLoad {
                    load: k,
                    force: vec![[0.0; 2]; body.n_particles()],
                });
                out.len() - 1
            }
        };
        let share = 1.0 / near.len() as f64;
        for p in near {
            out[i].force[p][0] += f[0] * share;
            out[i].force[p][1] += f[1] * share;
        }
    }
    out.sort_by_key(|l| l.load);
    Ok(out)
}

/// Fictitious clamp quad beyond a fully fixed boundary edge a→b (ccw in its element): the fixed
/// PD layer of docs/physics.md §5.3 / §8.1 ("300 fixed PD nodes").
///
/// `extend_a` / `extend_b` lengthen the quad by `width` beyond a / b along the edge: where the
/// clamp continues past the substructure (a clamped boundary edge of a linear element), the
/// particles near the end of the edge keep their fixed neighbours instead of seeing a spurious
/// free surface. At a free corner of the structure the quad is not extended.
fn clamp_quad(a: [f64; 2], b: [f64; 2], width: f64, extend_a: bool, extend_b: bool) -> Quad {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let l = (ex * ex + ey * ey).sqrt();
    let t = [ex / l * width, ey / l * width];
    let n = [ey / l * width, -ex / l * width];
    let a = if extend_a {
        [a[0] - t[0], a[1] - t[1]]
    } else {
        a
    };
    let b = if extend_b {
        [b[0] + t[0], b[1] + t[1]]
    } else {
        b
    };
    [b, a, [a[0] + n[0], a[1] + n[1]], [b[0] + n[0], b[1] + n[1]]]
}

impl Substructure {
    /// Build the substructure replacing `elements` of `master`.
    ///
    /// Auxiliary elements are the non-replaced elements sharing a node with the region; where a
    /// region edge lies on a fully clamped boundary a fictitious clamp quad holds fixed particles.
    ///
    /// `held_nodes` (master node, component mask): the region's nodes whose support or
    /// prescribed displacement acts on its particles (docs/physics.md §5.11); nodes of other
    /// regions are ignored. `loaded_nodes` (master node, deck load, its force on the node per
    /// unit magnitude): the region's nodes whose share of a force acts on its particles, spread
    /// over the free particles within a horizon of the node (§5.11).
    pub fn build(
        master: &Master,
        elements: &[usize],
        layout: &PdLayout,
        clamped_node: &[bool],
        sides: &BoundarySides,
        held_nodes: &[(usize, u8)],
        loaded_nodes: &[(usize, usize, [f64; 2])],
    ) -> Result<Substructure> {
        let mesh = master.mesh();
        let set: BTreeSet<usize> = elements.iter().copied().collect();
        if set.is_empty() {
            return Err(Error::InvalidInput(
                "a substructure needs at least one element".into(),
            ));
        }
        if let Some(&e) = set.iter().find(|&&e| e >= mesh.n_elements()) {
            return Err(Error::InvalidInput(format!(
                "substructure element {e} does not exist (the mesh has {} elements)",
                mesh.n_elements()
            )));
        }
        let elements: Vec<usize> = set.iter().copied().collect();
        let region: Vec<Quad> = elements.iter().map(|&e| mesh.quad(e)).collect();
        let mut host_elems = BTreeSet::new();
        for &e in &elements {
            for n in mesh.node_neighbours(e) {
                if !set.contains(&n) {
                    host_elems.insert(n);
                }
            }
        }
        let mut hosts: Vec<Host> = host_elems
            .iter()
            .map(|&e| Host {
                quad: mesh.quad(e),
                role: Role::Embedded,
                id: e,
            })
            .collect();
        let p = &layout.params;
        let width = p.horizon * (1.0 + 1e-6) + p.spacing;
        let nodes_xy = mesh.nodes();
        let boundary = mesh.boundary_edges();
        let clamped_edge = |a: usize, b: usize| clamped_node[a] && clamped_node[b];
        // Does the clamp continue beyond node `n` along the direction of edge (a, b), on an edge of
        // an element outside this substructure?
        let continues = |n: usize, a: usize, b: usize| {
            let (pa, pb) = (nodes_xy[a], nodes_xy[b]);
            let d = [pb[0] - pa[0], pb[1] - pa[1]];
            boundary.iter().any(|&(f, [c, g])| {
                if set.contains(&f) || !clamped_edge(c, g) || (c != n && g != n) {
                    return false;
                }
                let (pc, pg) = (nodes_xy[c], nodes_xy[g]);
                let q = [pg[0] - pc[0], pg[1] - pc[1]];
                (d[0] * q[1] - d[1] * q[0]).abs() <= 1e-9 * (d[0].hypot(d[1]) * q[0].hypot(q[1]))
            })
        };
        for &(e, [a, b]) in &boundary {
            if set.contains(&e) && clamped_edge(a, b) {
                hosts.push(Host {
                    quad: clamp_quad(
                        nodes_xy[a],
                        nodes_xy[b],
                        width,
                        continues(a, a, b),
                        continues(b, a, b),
                    ),
                    role: Role::Fixed,
                    id: usize::MAX,
                });
            }
        }
        let particles = ParticleSet::build(
            p.spacing,
            p.horizon,
            layout.origin,
            &region,
            &hosts,
            &layout.precracks,
        )?;
        let mut body = PdBody::new(particles, p, &layout.precracks)?;

        let mut embedding = Embedding::new();
        let mut row_element = Vec::new();
        let roles = body.roles();
        for i in 0..body.n_particles() {
            if roles[i] == Role::Embedded {
                let h = body.hosts()[i] as usize;
                let e = hosts[h].id;
                embedding.push(i, mesh.elements()[e], body.natural_coords()[i]);
                row_element.push(e);
            }
        }
        let mut nodes: Vec<usize> = embedding.node.clone();
        for &e in &elements {
            nodes.extend_from_slice(&mesh.elements()[e]);
        }
        nodes.sort_unstable();
        nodes.dedup();
        let slot_of: HashMap<usize, usize> =
            nodes.iter().enumerate().map(|(s, &n)| (n, s)).collect();
        embedding.slot = embedding.node.iter().map(|n| slot_of[n]).collect();
        let elem_slots = elements
            .iter()
            .map(|&e| {
                let en = mesh.elements()[e];
                [
                    slot_of[&en[0]],
                    slot_of[&en[1]],
                    slot_of[&en[2]],
                    slot_of[&en[3]],
                ]
            })
            .collect();
        let held = hold_near_nodes(&mut body, mesh, &slot_of, held_nodes, p.horizon)?;
        let loads = load_near_nodes(&body, mesh, &slot_of, loaded_nodes, p.horizon)?;
        let initial_damage = body.damage();
        let free_mask: Vec<bool> = body.roles().iter().map(|r| *r == Role::Free).collect();
        let free = (0..body.n_particles()).filter(|&i| free_mask[i]).collect();
        let (o, dx) = (layout.origin, p.spacing);
        let centre = |k: [i64; 2]| {
            [
                o[0] + (k[0] as f64 + 0.5) * dx,
                o[1] + (k[1] as f64 + 0.5) * dx,
            ]
        };
        let notches: Vec<([f64; 2], [f64; 2])> =
            layout.precracks.iter().map(|c| (c.from, c.to)).collect();
        let labels = SurfaceLabels::build(body.keys(), &free_mask, &centre, mesh, sides, &notches);
        let n_nodes = nodes.len();
        Ok(Substructure {
            elements,
            body,
            embedding,
            row_element,
            nodes,
            force: vec![0.0; 2 * n_nodes],
            elem_slots,
            held,
            load_magnitudes: vec![0.0; loads.len()],
            load_u: vec![0.0; loads.len()],
            load_work: 0.0,
            loads,
            initial_damage,
            labels,
            newly_broken: 0,
            free,
            horizon: p.horizon,
            region: None,
            dirty: false,
            failure: None,
        })
    }

    /// Replaced master elements.
    pub fn elements(&self) -> &[usize] {
        &self.elements
    }

    /// The PD body.
    pub fn body(&self) -> &PdBody {
        &self.body
    }

    /// Mutable PD body (state transfer, initialisation).
    pub fn body_mut(&mut self) -> &mut PdBody {
        &mut self.body
    }

    /// Embedding of the embedded particles.
    pub fn embedding(&self) -> &Embedding {
        &self.embedding
    }

    /// Master nodes this substructure exchanges forces with, and the last contribution on them.
    pub fn contribution(&self) -> (&[usize], &[f64]) {
        (&self.nodes, &self.force)
    }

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
    pub fn exchange(
        &mut self,
        d: &[f64],
        master: &Master,
        with_ks: bool,
        adr: AdrMode,
        break_fraction: f64,
    ) {
        let db = self.columns(d);
        if let Some(region) = self.region.as_mut() {
            self.newly_broken = match region.equilibrate(&mut self.body, &db, break_fraction) {
                Ok(n) => n,
                Err(e) => {
                    self.failure.get_or_insert(e);
                    0
                }
            };
            self.dirty = true;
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

    /// The work-conjugate displacement of particle load `k` at the master displacements `d`:
    /// Σ_p f_p·u_p over its particles ([`Substructure::particle_displacement`]).
    pub(crate) fn load_displacement(&self, k: usize, d: &[f64]) -> f64 {
        let Some(l) = self.loads.get(k) else {
            return 0.0;
        };
        let mut u = 0.0;
        for (p, f) in l.force.iter().enumerate() {
            if f[0] != 0.0 || f[1] != 0.0 {
                let up = self.particle_displacement(p, d);
                u += f[0] * up[0] + f[1] * up[1];
            }
        }
        u
    }

    /// After an exchange: `load_u` at `d` and the loads' work since the last one.
    fn measure_loads(&mut self, d: &[f64]) {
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

    /// Switch this substructure to the equilibrium solver: factorise and condense its body on
    /// its master nodes (docs/physics.md §5.7). With `log` (a restart), the factor is the one the
    /// run had before the logged bonds broke, and they are replayed ([`CondensedRegion::new`]).
    pub(crate) fn make_equilibrium(&mut self, log: Option<&[[usize; 2]]>) -> Result<()> {
        let emb = &self.embedding;
        let mut basis = Vec::with_capacity(emb.node.len());
        for r in 0..emb.rows() {
            for k in emb.offsets[r]..emb.offsets[r + 1] {
                basis.push((emb.particle[r], emb.slot[k], emb.weight[k]));
            }
        }
        let n = self.nodes.len();
        let held: Vec<(usize, usize, usize, f64)> = self
            .held
            .iter()
            .map(|&(p, c, slot)| (p, c, 2 * slot + c, 1.0))
            .collect();
        let loads = self.loads.iter().map(|l| l.force.clone()).collect();
        self.region = Some(CondensedRegion::new(
            &mut self.body,
            Columns {
                n_nodes: n,
                basis,
                held,
                loads,
            },
            log.unwrap_or(&[]),
        )?);
        // A fresh region's body holds its starting field (e.g. the master's, adaptive NSM), not
        // the equilibrium: the next sync writes it. A restored body holds the run's solution.
        self.dirty = log.is_none();
        Ok(())
    }

    /// Write the region's equilibrium solution at `d` (the master displacements of the last
    /// exchange) into the body, so that its displacements can be read (outputs, checkpoints,
    /// state transfer). A no-op under ADR and when nothing changed.
    pub(crate) fn sync(&mut self, d: &[f64]) {
        if !self.dirty {
            return;
        }
        self.prescribe_embedded(d);
        let cols = self.columns(d);
        if let Some(region) = &self.region {
            region.write(&mut self.body, &cols);
        }
        self.dirty = false;
    }

    /// The displacement of particle `p` at the master displacements `d` without writing the
    /// body (the explicit observation feedback, docs/physics.md §5.10): with a region the
    /// equilibrium solution G D_b, bit for bit what [`Substructure::sync`] writes; else (ADR, a
    /// detached particle) the body's own.
    pub(crate) fn particle_displacement(&self, p: usize, d: &[f64]) -> [f64; 2] {
        self.particle_displacement_with(p, d, &self.load_magnitudes)
    }

    /// [`Substructure::particle_displacement`] with the particle loads at the magnitudes `lam`
    /// (one per load of [`Substructure::particle_loads`]) instead of the current ones.
    pub(crate) fn particle_displacement_with(&self, p: usize, d: &[f64], lam: &[f64]) -> [f64; 2] {
        let Some((gx, gy)) = self.region.as_ref().and_then(|r| r.g_rows(p)) else {
            return self.body.displacement(p);
        };
        let nb = 2 * self.nodes.len();
        let col = |k: usize| {
            if k < nb {
                d[2 * self.nodes[k / 2] + k % 2]
            } else {
                lam[k - nb]
            }
        };
        let ux = gx.iter().enumerate().map(|(k, g)| g * col(k)).sum();
        let uy = gy.iter().enumerate().map(|(k, g)| g * col(k)).sum();
        [ux, uy]
    }

    /// The region's columns at the master displacements `d`: D_b on its nodes, then the
    /// magnitudes of its particle loads (docs/physics.md §5.11).
    fn columns(&self, d: &[f64]) -> Vec<f64> {
        let mut c = boundary_displacements(&self.nodes, d);
        c.extend_from_slice(&self.load_magnitudes);
        c
    }

    /// Set the magnitudes of the particle loads for the next exchange from every deck load's
    /// force `forces` (N, deck order, [`Master::force_magnitudes`]): the region's load columns,
    /// and the external forces on the body (what ADR relaxes against, and what the residuals
    /// of an equilibrium body are checked against). Marks the body dirty when they changed.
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
        self.dirty = true;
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

    /// The body no longer matches the master displacements (a quasi-static level moved them):
    /// the next [`Substructure::sync`] writes it.
    pub(crate) fn mark_dirty(&mut self) {
        self.dirty = true;
    }

    /// Quasi-static scheme: the largest s/s0 of this substructure's bonds at the master
    /// displacements `d` (−∞ without a region).
    pub(crate) fn level_ratio(&self, d: &[f64]) -> f64 {
        self.region
            .as_ref()
            .map_or(f64::NEG_INFINITY, |r| r.max_ratio(&self.columns(d)))
    }

    /// Quasi-static scheme: break this substructure's bonds with s/s0 ≥ max(1, `cut`) at `d`.
    pub(crate) fn level_break(&mut self, d: &[f64], cut: f64) -> Result<usize> {
        let cols = self.columns(d);
        let Some(region) = self.region.as_mut() else {
            return Ok(0);
        };
        let n = region.break_above(&mut self.body, &cols, cut)?;
        self.newly_broken = n;
        self.dirty = true;
        Ok(n)
    }

    /// Quasi-static scheme with softening bonds: one secant round of this substructure at `d`
    /// ([`CondensedRegion::soften`]): (bonds raised, bonds broken, the largest rise).
    pub(crate) fn level_soften(&mut self, d: &[f64]) -> Result<(usize, usize, f64)> {
        let cols = self.columns(d);
        let Some(region) = self.region.as_mut() else {
            return Ok((0, 0, 0.0));
        };
        let out = region.soften(&mut self.body, &cols)?;
        self.newly_broken = out.1;
        self.dirty = true;
        Ok(out)
    }

    /// Quasi-static scheme with softening bonds, a level that ends before its secant rounds
    /// converged: the region settled on a fresh factor ([`CondensedRegion::settle`]).
    pub(crate) fn level_settle(&mut self) -> Result<()> {
        match self.region.as_mut() {
            Some(region) => region.settle(&mut self.body),
            None => Ok(()),
        }
    }

    /// The body and the region, borrowed together.
    pub(crate) fn body_and_region(&mut self) -> (&mut PdBody, Option<&mut CondensedRegion>) {
        (&mut self.body, self.region.as_mut())
    }

    /// The error of the last exchange, if any (cleared).
    pub(crate) fn take_failure(&mut self) -> Option<Error> {
        self.failure.take()
    }

    /// Residuals of the free particles' equilibrium at the body's displacements (linearised and
    /// full nonlinear bond forces, relative to the body-force scale; issue 13 item 1). Call after
    /// `Substructure::sync`.
    pub fn residuals(&self) -> Result<Residuals> {
        crate::pd::equilibrium::residuals(&self.body)
    }

    /// The region of the equilibrium solver, if this substructure uses it.
    pub fn region(&self) -> Option<&CondensedRegion> {
        self.region.as_ref()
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
    fn prescribe_embedded(&mut self, d: &[f64]) {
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

    /// Damage beyond the pre-cuts, per particle (0 for all at creation).
    pub fn run_damage(&self) -> Vec<f64> {
        let d = self.body.damage();
        d.iter()
            .zip(&self.initial_damage)
            .map(|(a, b)| (a - b).max(0.0))
            .collect()
    }

    /// Largest run damage over the free particles.
    pub fn max_run_damage(&self) -> f64 {
        let d = self.run_damage();
        self.free.iter().map(|&i| d[i]).fold(0.0, f64::max)
    }

    /// Whether a zone of particles with run damage ≥ `crack_damage` joins two free surfaces.
    pub fn has_through_crack(&self, crack_damage: f64) -> bool {
        let d = self.run_damage();
        let cracked: Vec<bool> = (0..d.len())
            .map(|i| self.body.roles()[i] == Role::Free && d[i] >= crack_damage)
            .collect();
        let sep = 2.0 * self.body_horizon();
        through_crack(
            self.body.keys(),
            self.body.positions(),
            &cracked,
            &self.labels,
            sep,
        )
    }

    fn body_horizon(&self) -> f64 {
        self.horizon
    }

    /// Auxiliary elements whose embedded particles have lost bonds: the crack has reached the
    /// collar, so the substructure should grow into them (adaptive NSM).
    pub fn growth_candidates(&self) -> Vec<usize> {
        let d = self.run_damage();
        let mut out: Vec<usize> = (0..self.embedding.rows())
            .filter(|&r| d[self.embedding.particle[r]] > 0.0)
            .map(|r| self.row_element[r])
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coupling::crack::BoundarySides;
    use crate::fe::mesh::Mesh;
    use crate::fe::q4::PlaneStress;
    use crate::pd::Failure;

    /// A force shared by the particles of a region (docs/physics.md §5.11), at the same master
    /// displacements: the paper's ADR (the force on the body, relaxed to 1e-10, the corrector
    /// from the embedded particles' bond forces) and the equilibrium region (the force as a
    /// load column, −S_ee D − S_el λ) give the same corrector on the master nodes and the same
    /// displacement of the load: two independent paths of the project.
    #[test]
    fn a_shared_force_gives_the_same_corrector_under_adr_and_at_equilibrium() {
        let x = [0.0, 0.05, 0.1];
        let mesh = Mesh::grid(&x, &x).unwrap();
        let mat = PlaneStress {
            youngs_modulus: 22e9,
            poissons_ratio: 1.0 / 3.0,
            thickness: 0.2,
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
                failure: Failure::CriticalStretch(1.0),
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
