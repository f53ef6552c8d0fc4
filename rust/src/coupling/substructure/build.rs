//! Building a substructure (docs/physics.md §5.3, §5.11): its PD body over the replaced
//! elements, the auxiliary elements and clamp layers, the embedding of the embedded particles,
//! the held components and the forces its particles share.

use std::collections::{BTreeSet, HashMap};

use super::{ParticleLoad, PdLayout, SubSolver, Substructure};
use crate::coupling::crack::{BoundarySides, SurfaceLabels};
use crate::coupling::embedding::Embedding;
use crate::fe::master::Master;
use crate::fe::q4::Quad;
use crate::pd::{Host, ParticleSet, PdBody, Role};
use crate::{Error, Result};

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
            solver: SubSolver::Adr { lagging: false },
            failure: None,
        })
    }
}
