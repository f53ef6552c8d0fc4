//! Substructure isolation (docs/physics.md §5.4 step 5, docs/design.md §2): the PD regions
//! known up front, the adaptive creation of new ones at run time ([`Model::isolate`]), and their
//! growth into the auxiliary elements reached by damage ([`Model::growth_candidates`], then
//! `isolate`), with one merge rule for all three: element sets that share a master node become
//! one substructure (two touching substructures would double-count the bonds across their
//! common boundary).

use std::collections::BTreeSet;

use super::{Method, Model, Solver};
use crate::coupling::substructure::Substructure;
use crate::fe::mesh::Mesh;
use crate::fe::q4;
use crate::pd::{PdParams, RegionLog};
use crate::pd::{HOLD_X, HOLD_Y};
use crate::{Error, Result};

/// Whether the element set `a` shares a master node with the elements `b`.
fn touches(mesh: &Mesh, a: &BTreeSet<usize>, b: &[usize]) -> bool {
    let nodes_a: BTreeSet<usize> = a.iter().flat_map(|&e| mesh.elements()[e]).collect();
    b.iter()
        .any(|&e| mesh.elements()[e].iter().any(|n| nodes_a.contains(n)))
}

/// The one merge routine of the substructures (docs/physics.md §5.4 step 5): move every item of
/// `items` whose elements (`elements_of`) share a master node with `set` into it, searching
/// again after each merge since a merged item can reach further ones. Returns the merged items
/// in the order they were taken (the order their states are transferred in); `items` keeps the
/// rest in its order.
fn merge_touching<T>(
    mesh: &Mesh,
    set: &mut BTreeSet<usize>,
    items: &mut Vec<T>,
    elements_of: impl Fn(&T) -> &[usize],
) -> Vec<T> {
    let mut merged = Vec::new();
    while let Some(k) = items
        .iter()
        .position(|h| touches(mesh, set, elements_of(h)))
    {
        let h = items.remove(k);
        set.extend(elements_of(&h).iter().copied());
        merged.push(h);
    }
    merged
}

/// A PD body without bonds (e.g. horizon = spacing with a kernel that vanishes at |ξ| = δ) has
/// nothing to integrate and cannot be advanced: refuse it with the reason.
fn check_has_bonds(sub: &Substructure, p: &PdParams) -> Result<()> {
    if sub.body().n_bonds() == 0 {
        return Err(Error::InvalidInput(format!(
            "peridynamics: the PD region of elements {:?} has no bonds (spacing {} m, horizon {} m, kernel {:?}: no neighbour within the horizon has a nonzero micromodulus); use a horizon of at least 2 x the spacing",
            sub.elements(),
            p.spacing,
            p.horizon,
            p.kernel
        )));
    }
    Ok(())
}

/// The master displacement field N·D at `x` (Eq. 11 in whatever element holds `x`; zero
/// outside the mesh): the start of a new substructure's free particles (docs/physics.md §5.4
/// step 5).
fn master_field_at(mesh: &Mesh, d: &[f64], x: [f64; 2]) -> [f64; 2] {
    match mesh.locate(x, 1e-9) {
        Some((e, xi)) => {
            let n = q4::shape(xi);
            let en = mesh.elements()[e];
            let mut u = [0.0; 2];
            for a in 0..4 {
                u[0] += n[a] * d[2 * en[a]];
                u[1] += n[a] * d[2 * en[a] + 1];
            }
            u
        }
        None => [0.0; 2],
    }
}

impl Model {
    /// Group element sets so that sets sharing a master node form one substructure (two touching
    /// substructures would double-count the bonds across their common boundary).
    pub(super) fn merge_groups(&self, sets: Vec<Vec<usize>>) -> Result<Vec<Vec<usize>>> {
        let n_el = self.master.mesh().n_elements();
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for s in sets {
            if s.is_empty() {
                continue;
            }
            if let Some(&e) = s.iter().find(|&&e| e >= n_el) {
                return Err(Error::InvalidInput(format!(
                    "element {e} does not exist (the mesh has {n_el} elements)"
                )));
            }
            let mut g: BTreeSet<usize> = s.into_iter().collect();
            merge_touching(self.master.mesh(), &mut g, &mut groups, |h| h.as_slice());
            groups.push(g.into_iter().collect());
        }
        groups.sort();
        Ok(groups)
    }

    /// Build the substructure replacing `elements` (sorted, unique), refusing it before
    /// allocating when the PD memory limit would be exceeded, and after building when its body
    /// has no bonds. The model is not changed.
    pub(super) fn build_substructure(&self, elements: &[usize]) -> Result<Substructure> {
        self.check_pd_memory(elements, &[])?;
        let layout = self.layout.as_ref().expect("PD layout");
        let held = self.held_nodes(elements);
        let loaded = self.loaded_nodes(elements);
        let sub = Substructure::build(
            &self.master,
            elements,
            layout,
            &self.clamped,
            &self.sides,
            &held,
            &loaded,
        )?;
        check_has_bonds(&sub, &layout.params)?;
        Ok(sub)
    }

    /// Give `sub` the model's substructure solver: with `solver = "equilibrium"` or the
    /// quasi-static scheme (NSM and PD-FEM) its body is factorised and condensed (docs/physics.md §5.7), from its current
    /// bonds or, on restart, replaying `log`. Under ADR and in the verification mode nothing
    /// changes.
    pub(super) fn equip(&self, sub: &mut Substructure, log: Option<&RegionLog>) -> Result<()> {
        let coupled = matches!(self.options.analysis.method(), Method::Nsm | Method::PdFem);
        if !coupled
            || self.options.analysis.solver() != Some(Solver::Equilibrium)
            || self.options.linear_substructures
        {
            return Ok(());
        }
        sub.make_equilibrium(log).map_err(|e| match e {
            Error::NoSymmetricLinearisation(_) => {
                super::options::bond_factor_error(self.options.analysis)
            }
            e => e,
        })
    }

    /// Add the substructure replacing `elements` and mark them replaced; returns its index.
    pub(super) fn add_substructure(&mut self, elements: Vec<usize>) -> Result<usize> {
        let mut sub = self.build_substructure(&elements)?;
        self.equip(&mut sub, None)?;
        for &e in sub.elements() {
            self.replaced[e] = true;
        }
        self.subs.push(sub);
        Ok(self.subs.len() - 1)
    }

    /// The nodes of `elements` whose support or prescribed displacement acts on PD particles
    /// (docs/physics.md §5.11), with the components held: a point or roller support (not a
    /// fully clamped edge: the clamp layer holds that) or a displacement-controlled load, on a
    /// node that no linear element outside `elements` carries.
    pub(super) fn held_nodes(&self, elements: &[usize]) -> Vec<(usize, u8)> {
        let mesh = self.master.mesh();
        let linear = self.linear_nodes_outside(elements);
        let supported = self.point_supported_nodes();
        // A force with `plate = true` holds its nodes' particles on the node along its
        // direction (both components for a skew one): a rigid loading plate.
        let mut plate = vec![0u8; mesh.n_nodes()];
        for l in self
            .master
            .loads()
            .iter()
            .filter(|l| l.plate && !l.is_displacement())
        {
            let mask = match (l.direction[0] != 0.0, l.direction[1] != 0.0) {
                (true, false) => HOLD_X,
                (false, true) => HOLD_Y,
                _ => HOLD_X | HOLD_Y,
            };
            for &n in &l.nodes {
                plate[n] |= mask;
            }
        }
        let mut nodes: BTreeSet<usize> = BTreeSet::new();
        for &e in elements {
            nodes.extend(mesh.elements()[e]);
        }
        nodes
            .into_iter()
            .filter(|&n| !linear[n])
            .filter_map(|n| {
                let mut mask = plate[n];
                for c in 0..2 {
                    let dof = 2 * n + c;
                    if (supported[n] && self.master.is_supported(dof))
                        || self.master.is_prescribed(dof)
                    {
                        mask |= 1 << c;
                    }
                }
                (mask != 0).then_some((n, mask))
            })
            .collect()
    }

    /// Per master node: whether a linear element other than `elements` (and the replaced
    /// ones) carries it.
    fn linear_nodes_outside(&self, elements: &[usize]) -> Vec<bool> {
        let mesh = self.master.mesh();
        let inside: BTreeSet<usize> = elements.iter().copied().collect();
        let mut linear = vec![false; mesh.n_nodes()];
        for e in (0..mesh.n_elements()).filter(|e| !self.replaced[*e] && !inside.contains(e)) {
            for &n in &mesh.elements()[e] {
                linear[n] = true;
            }
        }
        linear
    }

    /// The forces on the nodes of `elements` that act on PD particles once `elements` are
    /// replaced (docs/physics.md §5.11): every force without `plate` (force or observation
    /// control) on a node
    /// that no linear element outside `elements` carries, as (node, deck load, the load's
    /// force on the node per unit magnitude).
    pub(super) fn loaded_nodes(&self, elements: &[usize]) -> Vec<(usize, usize, [f64; 2])> {
        if !matches!(self.options.analysis.method(), Method::Nsm | Method::PdFem) {
            // Full PD spreads every load itself (`build_fullpd`).
            return Vec::new();
        }
        let mesh = self.master.mesh();
        let linear = self.linear_nodes_outside(elements);
        let mut ours = vec![false; mesh.n_nodes()];
        for &e in elements {
            for &n in &mesh.elements()[e] {
                ours[n] = true;
            }
        }
        let mut out = Vec::new();
        for (k, l) in self.master.loads().iter().enumerate() {
            if l.is_displacement() || l.plate {
                continue;
            }
            let per_node = 1.0 / l.nodes.len() as f64;
            for &n in l.nodes.iter().filter(|&&n| ours[n] && !linear[n]) {
                out.push((n, k, [per_node * l.direction[0], per_node * l.direction[1]]));
            }
        }
        out
    }

    /// Tell the master which nodes' forces act on PD particles (every force without `plate` on
    /// a node that no linear element carries, docs/physics.md §5.11): after the substructures
    /// changed.
    pub(super) fn route_forces_to_particles(&mut self) -> Result<()> {
        let linear = self.linear_nodes();
        let mut on = vec![false; linear.len()];
        // The verification mode's substructures answer with the replaced elements' own linear
        // response: the master keeps its loads there.
        if matches!(self.options.analysis.method(), Method::Nsm | Method::PdFem)
            && !self.options.linear_substructures
        {
            for l in self.master.loads().iter() {
                if l.is_displacement() || l.plate {
                    continue;
                }
                for &n in l.nodes.iter().filter(|&&n| !linear[n]) {
                    on[n] = true;
                }
            }
        }
        self.master.set_forces_on_particles(&on)
    }

    /// Per master node: whether a support fixes it other than as part of a fully clamped
    /// boundary edge (which the PD bodies' clamp layers hold): a point or roller support, held
    /// on PD particles where no linear element carries it (docs/physics.md §5.11).
    pub(super) fn point_supported_nodes(&self) -> Vec<bool> {
        let mesh = self.master.mesh();
        let mut on_clamped_edge = vec![false; mesh.n_nodes()];
        for (_, [a, b]) in mesh.boundary_edges() {
            if self.clamped[a] && self.clamped[b] {
                on_clamped_edge[a] = true;
                on_clamped_edge[b] = true;
            }
        }
        (0..mesh.n_nodes())
            .map(|n| {
                (self.master.is_supported(2 * n) || self.master.is_supported(2 * n + 1))
                    && !on_clamped_edge[n]
            })
            .collect()
    }

    /// Where a force acts on a master node that no linear element carries (docs/physics.md
    /// §5.11): shared in equal parts by the PD particles within a horizon of the node, or with
    /// `plate` through a rigid plate moving with the node (a plate over several nodes ties
    /// them, [`crate::fe::Master::check_plates`]). Refused: a plate there with `pdfem` (its
    /// master has no DOF there). With `fullpd` every load and support acts on particles
    /// (`build_fullpd`).
    pub(super) fn check_loads_outside_regions(&self) -> Result<()> {
        if matches!(self.options.analysis.method(), Method::Fe | Method::FullPd) {
            return Ok(());
        }
        let mesh = self.master.mesh();
        let has_linear = self.linear_nodes();
        for (k, l) in self.master.loads().iter().enumerate() {
            if l.is_displacement() {
                continue;
            }
            let Some(&n) = l.nodes.iter().find(|&&n| !has_linear[n]) else {
                continue;
            };
            if l.plate && self.options.analysis.method() == Method::PdFem {
                return Err(Error::Unsupported(format!(
                    "load[{k}].plate: the plate on master node {n} at {:?} lies inside a PD \
                     region of method pdfem, whose master has no DOF there to carry the \
                     force (its elements are removed); use method nsm, or prescribe the \
                     displacement",
                    mesh.nodes()[n]
                )));
            }
        }
        Ok(())
    }

    /// Per master node: whether a linear (not replaced) element carries it.
    fn linear_nodes(&self) -> Vec<bool> {
        let mesh = self.master.mesh();
        let mut has_linear = vec![false; mesh.n_nodes()];
        for e in (0..mesh.n_elements()).filter(|&e| !self.replaced[e]) {
            for &n in &mesh.elements()[e] {
                has_linear[n] = true;
            }
        }
        has_linear
    }

    /// Adaptive NSM: replace `elements` by PD at run time (docs/physics.md §5.4 step 5). Elements
    /// touching existing substructures merge with them; their particles keep their state and
    /// broken bonds, new particles start from the interpolated master field at rest. The master
    /// model itself never changes. Returns the number of newly replaced elements.
    ///
    /// A load or a support on an isolated element's node moves to the particles near the node
    /// once no linear element carries it (docs/physics.md §5.11), and never back: a force is
    /// shared by them, a support or a prescribed displacement holds them.
    pub fn isolate(&mut self, elements: &[usize]) -> Result<usize> {
        if self.options.analysis.method() != Method::Nsm {
            return Err(Error::Unsupported(format!(
                "substructures can be created at run time only with method nsm (this model is {})",
                self.options.analysis.method().name()
            )));
        }
        let n_el = self.master.mesh().n_elements();
        let mut new: BTreeSet<usize> = BTreeSet::new();
        for &e in elements {
            if e >= n_el {
                return Err(Error::InvalidInput(format!(
                    "element {e} does not exist (the mesh has {n_el} elements)"
                )));
            }
            if !self.replaced[e] {
                new.insert(e);
            }
        }
        if new.is_empty() {
            return Ok(0);
        }
        let added = new.len();
        // The merged substructures' states are read below: their bodies must be up to date.
        self.sync_substructures();
        let mut set = new;
        let olds = merge_touching(self.master.mesh(), &mut set, &mut self.subs, |s| {
            s.elements()
        });
        let elements: Vec<usize> = set.into_iter().collect();
        let mut sub = match self.build_substructure(&elements) {
            Ok(s) => s,
            Err(e) => {
                // the merged substructures go back: the model stays as it was
                self.subs.extend(olds);
                self.subs.sort_by_key(|s| s.elements()[0]);
                return Err(e);
            }
        };
        {
            let mesh = self.master.mesh();
            let d = self.master.d();
            let field = |x: [f64; 2]| -> [f64; 2] { master_field_at(mesh, d, x) };
            sub.body_mut().initialize_free(&field);
            for old in &olds {
                sub.body_mut().transfer_state_from(old.body());
            }
        }
        if let Err(e) = self.equip(&mut sub, None) {
            self.subs.extend(olds);
            self.subs.sort_by_key(|s| s.elements()[0]);
            return Err(e);
        }
        for &e in sub.elements() {
            self.replaced[e] = true;
        }
        self.subs.push(sub);
        self.subs.sort_by_key(|s| s.elements()[0]);
        // The new region's body at its equilibrium with the current master (read by records).
        self.route_forces_to_particles()?;
        let n = self.master.step_count();
        self.set_particle_loads(n.saturating_sub(1))?;
        self.sync_substructures();
        // The new substructure's loads work from here on (their work before was the master's).
        let d = self.master.d().to_vec();
        if let Some(s) = self
            .subs
            .iter_mut()
            .find(|s| s.elements().contains(&elements[0]))
        {
            s.reset_load_work(&d);
        }
        self.check_loads_outside_regions()?;
        self.update_time_step()?;
        Ok(added)
    }

    /// Elements proposed for growth: auxiliary elements reached by damage.
    pub fn growth_candidates(&self) -> Vec<usize> {
        let mut out: Vec<usize> = self
            .subs
            .iter()
            .flat_map(|s| s.growth_candidates())
            .filter(|&e| !self.replaced[e])
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }
}
