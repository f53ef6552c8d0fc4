//! The coupled model: the master plus its PD substructures (DESIGN.md §2, PHYSICS.md §5.4).
//!
//! One master step n → n+1: (1) every substructure, in parallel, receives D^n (no delay,
//! PHYSICS.md §5.6) and returns Σ Nᵀ f (+ K_s D_s for NSM); (2) the contributions are summed in
//! substructure order (fixed order: results do not depend on the thread count); (3) the master's
//! central-difference update with F + F~ (Eqs. 25–26).

use std::collections::{BTreeSet, HashMap};

use rayon::prelude::*;

use crate::coupling::crack::BoundarySides;
use crate::coupling::substructure::{AdrMode, PdLayout, Substructure};
use crate::fe::master::Master;
use crate::fe::q4;
use crate::pd::{PdParams, Precrack, Role};
use crate::{Error, Result};

/// The analysis method (deck `analysis.method`, DESIGN.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// PD-NSM: elastic master + force corrector F~ = K_s D_s − R_s.
    Nsm,
    /// Conventional PD-FE coupling: PD region removed from the FE model, no K_s term (§6).
    PdFem,
    /// One PD body over the whole domain (reference).
    FullPd,
    /// The linear master alone.
    Fe,
}

impl Method {
    /// Parse a deck name.
    pub fn parse(s: &str) -> Result<Method> {
        match s {
            "nsm" => Ok(Method::Nsm),
            "pdfem" => Ok(Method::PdFem),
            "fullpd" => Ok(Method::FullPd),
            "fe" => Ok(Method::Fe),
            _ => Err(Error::InvalidInput(format!(
                "unknown method {s:?} (expected nsm, pdfem, fullpd or fe)"
            ))),
        }
    }

    /// The deck name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Nsm => "nsm",
            Method::PdFem => "pdfem",
            Method::FullPd => "fullpd",
            Method::Fe => "fe",
        }
    }
}

/// When [`Model::advance`] stops early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopAt {
    /// At the through-crack (the paper's ultimate load), or at collapse if that comes first.
    ThroughCrack,
    /// At collapse (run-away displacement).
    Collapse,
    /// Never early.
    MaxSteps,
}

/// Options of a coupled model.
#[derive(Debug, Clone)]
pub struct ModelOptions {
    /// Method.
    pub method: Method,
    /// PD parameters (required unless `Fe`).
    pub pd: Option<PdParams>,
    /// ADR iterations per master step.
    pub adr: AdrMode,
    /// Pre-cracks.
    pub precracks: Vec<Precrack>,
    /// Requested time step (s); default 0.9 × the coupled critical step.
    pub time_step: Option<f64>,
    /// Mass-proportional damping α (1/s); default 2·ω1.
    pub damping: Option<f64>,
    /// Damage at which a particle counts as cracked (DESIGN.md §4.2).
    pub crack_damage: f64,
    /// Collapse when the loaded displacement exceeds this × its linear-elastic value.
    pub collapse_factor: f64,
    /// Worker threads (0: rayon's default).
    pub threads: usize,
    /// Verification mode (PHYSICS.md §5.1): every substructure answers with its own elements'
    /// linear response R_s = K_s D_s instead of PD, so the corrector must cancel exactly and the
    /// run must reproduce the `fe` one.
    pub linear_substructures: bool,
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions {
            method: Method::Fe,
            pd: None,
            adr: AdrMode::Fixed(1),
            precracks: Vec::new(),
            time_step: None,
            damping: None,
            crack_damage: 0.35,
            collapse_factor: 10.0,
            threads: 0,
            linear_substructures: false,
        }
    }
}

/// An event of the run: master step and applied load (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// Master step at which it was detected.
    pub step: u64,
    /// Applied load at that step (N).
    pub load: f64,
}

/// The run's events (DESIGN.md §4.3).
#[derive(Debug, Clone, Default)]
pub struct Events {
    /// First bond failure beyond the pre-cracks.
    pub first_failure: Option<Event>,
    /// First particle with run damage ≥ crack_damage (the paper's ultimate elastic load).
    pub elastic_limit: Option<Event>,
    /// First through-the-section crack (the paper's ultimate plastic load).
    pub through_crack: Option<Event>,
    /// Run-away displacement.
    pub collapse: Option<Event>,
}

/// Steps between through-crack searches while bonds keep breaking.
const THROUGH_CRACK_EVERY: u64 = 8;

/// Full-PD loading: each loaded master node's force spread over nearby free particles.
struct FullPdLoads {
    /// (master node, particles within a horizon of it).
    spread: Vec<(usize, Vec<usize>)>,
    /// For every master node, particles around it (for the displayed master field).
    around: Vec<Vec<usize>>,
    /// Scratch: per-particle external force.
    force: Vec<[f64; 2]>,
}

/// The coupled model.
pub struct Model {
    master: Master,
    options: ModelOptions,
    layout: Option<PdLayout>,
    subs: Vec<Substructure>,
    sides: BoundarySides,
    clamped: Vec<bool>,
    replaced: Vec<bool>,
    fullpd: Option<FullPdLoads>,
    dt: f64,
    dt_critical: f64,
    dt_critical_fe: f64,
    alpha: f64,
    compliance: f64,
    pool: std::sync::Arc<rayon::ThreadPool>,
    /// Bonds broke since the last through-crack check.
    crack_check_pending: bool,
    fext: Vec<f64>,
    rhs: Vec<f64>,
    events: Events,
    broken_total: usize,
}

/// Solve K d = f on the free DOFs by Jacobi-preconditioned CG with the element-by-element K.
fn static_solve(master: &Master, f: &[f64]) -> Vec<f64> {
    let n = master.n_dofs();
    let mut diag = vec![0.0; n];
    for e in 0..master.mesh().n_elements() {
        if !master.is_active(e) {
            continue;
        }
        let ke = master.element_stiffness(e);
        for (a, &g) in master.dofs_of(e).iter().enumerate() {
            diag[g] += ke[a][a];
        }
    }
    let free = |i: usize| !master.is_fixed(i) && diag[i] > 0.0;
    let apply = |x: &[f64], y: &mut [f64]| {
        master.internal_force(x, y);
        for i in 0..n {
            if !free(i) {
                y[i] = 0.0;
            }
        }
    };
    let mut x = vec![0.0; n];
    let mut r: Vec<f64> = (0..n).map(|i| if free(i) { f[i] } else { 0.0 }).collect();
    let mut z: Vec<f64> = (0..n)
        .map(|i| if free(i) { r[i] / diag[i] } else { 0.0 })
        .collect();
    let mut p = z.clone();
    let mut q = vec![0.0; n];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut rz = dot(&r, &z);
    let r0 = dot(&r, &r).sqrt();
    if r0 == 0.0 {
        return x;
    }
    for _ in 0..(20 * n + 100) {
        apply(&p, &mut q);
        let pq = dot(&p, &q);
        if pq <= 0.0 {
            break;
        }
        let a = rz / pq;
        for i in 0..n {
            x[i] += a * p[i];
            r[i] -= a * q[i];
        }
        if dot(&r, &r).sqrt() <= 1e-13 * r0 {
            break;
        }
        for i in 0..n {
            z[i] = if free(i) { r[i] / diag[i] } else { 0.0 };
        }
        let rz1 = dot(&r, &z);
        let b = rz1 / rz;
        rz = rz1;
        for i in 0..n {
            p[i] = z[i] + b * p[i];
        }
    }
    x
}

impl Model {
    /// Build the model. `substructures` lists the element sets known up front (NSM, PD-FEM);
    /// touching sets are merged. Supports and loads are already on `master`.
    pub fn new(
        mut master: Master,
        options: ModelOptions,
        substructures: Vec<Vec<usize>>,
    ) -> Result<Model> {
        let pool = std::sync::Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(options.threads)
                .build()
                .map_err(|e| Error::InvalidInput(format!("thread pool: {e}")))?,
        );
        if !(options.crack_damage > 0.0 && options.crack_damage <= 1.0) {
            return Err(Error::InvalidInput(format!(
                "crack_damage must be in (0, 1], got {}",
                options.crack_damage
            )));
        }
        if options.collapse_factor.is_nan() || options.collapse_factor <= 1.0 {
            return Err(Error::InvalidInput(format!(
                "collapse_factor must be > 1, got {}",
                options.collapse_factor
            )));
        }
        match options.adr {
            AdrMode::Fixed(0) => {
                return Err(Error::InvalidInput("adr_iterations must be >= 1".into()))
            }
            AdrMode::Tolerance {
                tol,
                max_iterations,
            } if !(tol > 0.0 && tol.is_finite()) || max_iterations == 0 => {
                return Err(Error::InvalidInput(
                    "adr_tolerance must be > 0 and adr_max_iterations >= 1".into(),
                ))
            }
            _ => {}
        }
        let mesh = master.mesh();
        let n_nodes = mesh.n_nodes();
        let clamped: Vec<bool> = (0..n_nodes)
            .map(|a| master.is_fixed(2 * a) && master.is_fixed(2 * a + 1))
            .collect();
        let sides = BoundarySides::of(mesh);
        let bb = mesh.bounding_box();
        let layout = match (options.method, &options.pd) {
            (Method::Fe, _) => None,
            (_, None) => {
                return Err(Error::InvalidInput(format!(
                    "method {} needs [peridynamics] parameters",
                    options.method.name()
                )))
            }
            (_, Some(p)) => {
                p.validate()?;
                Some(PdLayout {
                    params: p.clone(),
                    origin: [bb[0], bb[1]],
                    precracks: options.precracks.clone(),
                })
            }
        };
        // Linear compliance of the first load, for collapse detection (before any removal).
        let compliance = {
            let n = master.n_dofs();
            let mut f = vec![0.0; n];
            let (step, mag) = if master.load_magnitude(0) != 0.0 {
                (0, master.load_magnitude(0))
            } else {
                (1, master.load_magnitude(1))
            };
            if mag != 0.0 {
                master.external_force(step, &mut f);
                let d = static_solve(&master, &f);
                let zero = vec![0.0; n];
                master.set_state(&d, &zero, 0)?;
                let u = master.loaded_displacement();
                master.set_state(&zero, &zero, 0)?;
                (u / mag).abs()
            } else {
                0.0
            }
        };
        let dt_critical_fe = master.critical_time_step();
        let alpha = match options.damping {
            Some(a) if a >= 0.0 && a.is_finite() => a,
            Some(a) => {
                return Err(Error::InvalidInput(format!(
                    "damping must be finite and >= 0, got {a}"
                )))
            }
            None => master.default_damping(),
        };
        let n_dofs = master.n_dofs();
        let n_el = master.mesh().n_elements();
        let mut model = Model {
            master,
            options,
            layout,
            subs: Vec::new(),
            sides,
            clamped,
            replaced: vec![false; n_el],
            fullpd: None,
            dt: 0.0,
            dt_critical: dt_critical_fe,
            dt_critical_fe,
            alpha,
            compliance,
            pool,
            crack_check_pending: false,
            fext: vec![0.0; n_dofs],
            rhs: vec![0.0; n_dofs],
            events: Events::default(),
            broken_total: 0,
        };
        match model.options.method {
            Method::Fe => {
                if substructures.iter().any(|s| !s.is_empty()) {
                    // The fe method ignores PD regions: it is the linear reference.
                }
            }
            Method::Nsm | Method::PdFem => {
                let groups = model.merge_groups(substructures)?;
                for g in groups {
                    model.add_substructure(g)?;
                }
                if model.options.method == Method::PdFem {
                    let removed: Vec<usize> = (0..n_el).filter(|&e| model.replaced[e]).collect();
                    model.master.remove_elements(&removed);
                }
            }
            Method::FullPd => model.build_fullpd()?,
        }
        model.check_loads_outside_regions()?;
        model.update_time_step()?;
        Ok(model)
    }

    /// Group element sets so that sets sharing a master node form one substructure (two touching
    /// substructures would double-count the bonds across their common boundary).
    fn merge_groups(&self, sets: Vec<Vec<usize>>) -> Result<Vec<Vec<usize>>> {
        let n_el = self.master.mesh().n_elements();
        let mut groups: Vec<BTreeSet<usize>> = Vec::new();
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
            loop {
                let touching = groups.iter().position(|h| self.touches(&g, h));
                match touching {
                    Some(k) => {
                        let h = groups.remove(k);
                        g.extend(h);
                    }
                    None => break,
                }
            }
            groups.push(g);
        }
        let mut out: Vec<Vec<usize>> = groups
            .into_iter()
            .map(|g| g.into_iter().collect())
            .collect();
        out.sort();
        Ok(out)
    }

    fn touches(&self, a: &BTreeSet<usize>, b: &BTreeSet<usize>) -> bool {
        let mesh = self.master.mesh();
        let nodes_a: BTreeSet<usize> = a.iter().flat_map(|&e| mesh.elements()[e]).collect();
        b.iter()
            .any(|&e| mesh.elements()[e].iter().any(|n| nodes_a.contains(n)))
    }

    fn add_substructure(&mut self, elements: Vec<usize>) -> Result<usize> {
        let layout = self.layout.as_ref().expect("PD layout");
        let sub = Substructure::build(&self.master, &elements, layout, &self.clamped, &self.sides)?;
        for &e in sub.elements() {
            self.replaced[e] = true;
        }
        self.subs.push(sub);
        Ok(self.subs.len() - 1)
    }

    /// A load on a master node that no longer has a linear element would push an unsupported
    /// node: refuse it (PHYSICS.md §5.1).
    fn check_loads_outside_regions(&self) -> Result<()> {
        if matches!(self.options.method, Method::Fe | Method::FullPd) {
            return Ok(());
        }
        let mesh = self.master.mesh();
        let mut f = vec![0.0; self.master.n_dofs()];
        self.master.external_force(1, &mut f);
        let mut g = vec![0.0; self.master.n_dofs()];
        self.master.external_force(0, &mut g);
        let mut has_linear = vec![false; mesh.n_nodes()];
        for e in 0..mesh.n_elements() {
            if !self.replaced[e] {
                for &n in &mesh.elements()[e] {
                    has_linear[n] = true;
                }
            }
        }
        for n in 0..mesh.n_nodes() {
            let loaded =
                f[2 * n] != 0.0 || f[2 * n + 1] != 0.0 || g[2 * n] != 0.0 || g[2 * n + 1] != 0.0;
            if loaded && !has_linear[n] {
                return Err(Error::Unsupported(format!(
                    "the load on master node {n} at {:?} lies inside a PD substructure; load a node of a linear element",
                    mesh.nodes()[n]
                )));
            }
        }
        Ok(())
    }

    fn build_fullpd(&mut self) -> Result<()> {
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

    /// Linearised stiffness the collars add to the master (PHYSICS.md §5.6), minus K_s for NSM:
    /// y += (K_add − K_s)·x.
    fn add_coupling_stiffness(&self, x: &[f64], y: &mut [f64]) {
        for s in &self.subs {
            let k = s.body().boundary_stiffness();
            let emb = s.embedding();
            for r in 0..emb.rows() {
                let u = emb.interpolate(r, x);
                let ki = k[emb.particle[r]];
                let f = [ki[0] * u[0] + ki[1] * u[1], ki[1] * u[0] + ki[2] * u[1]];
                for j in emb.offsets[r]..emb.offsets[r + 1] {
                    let (n, w) = (emb.node[j], emb.weight[j]);
                    y[2 * n] += w * f[0];
                    y[2 * n + 1] += w * f[1];
                }
            }
            if self.options.method == Method::Nsm {
                for &e in s.elements() {
                    let ke = self.master.element_stiffness(e);
                    let dofs = self.master.dofs_of(e);
                    for a in 0..8 {
                        let mut v = 0.0;
                        for b in 0..8 {
                            v += ke[a][b] * x[dofs[b]];
                        }
                        y[dofs[a]] -= v;
                    }
                }
            }
        }
    }

    /// Recompute the coupled critical step and the step in use (at creation and growth).
    fn update_time_step(&mut self) -> Result<()> {
        self.dt_critical = match self.options.method {
            Method::Fe | Method::FullPd => self.dt_critical_fe,
            Method::Nsm | Method::PdFem => {
                let extra = |x: &[f64], y: &mut [f64]| self.add_coupling_stiffness(x, y);
                let lam = self.master.max_eigenvalue(Some(&extra));
                if lam > 0.0 && lam.is_finite() {
                    2.0 / lam.sqrt()
                } else {
                    self.dt_critical_fe
                }
            }
        };
        match self.options.time_step {
            Some(dt) if !(dt > 0.0 && dt.is_finite()) => Err(Error::InvalidInput(format!(
                "time_step must be a positive number, got {dt}"
            ))),
            Some(dt) if dt > self.dt_critical && self.options.method != Method::FullPd => {
                Err(Error::TimeStep {
                    given: dt,
                    critical: self.dt_critical,
                    what: match self.options.method {
                        Method::Fe => "the master model".into(),
                        _ => "the coupled model: the PD collar stiffens the auxiliary nodes, PHYSICS.md §5.6".into(),
                    },
                })
            }
            Some(dt) => {
                self.dt = dt;
                Ok(())
            }
            None => {
                self.dt = 0.9 * self.dt_critical;
                Ok(())
            }
        }
    }

    /// Advance one master step (PHYSICS.md §5.4).
    pub fn step(&mut self) -> Result<()> {
        let n = self.master.step_count();
        self.master.external_force(n, &mut self.fext);
        let mut newly = 0;
        if self.options.method == Method::FullPd {
            newly = self.step_fullpd(n)?;
        } else {
            self.rhs.copy_from_slice(&self.fext);
            if !self.subs.is_empty() {
                let with_ks = self.options.method == Method::Nsm;
                let adr = self.options.adr;
                let linear = self.options.linear_substructures;
                let master = &self.master;
                let d = master.d();
                let subs = &mut self.subs;
                self.pool.install(|| {
                    subs.par_iter_mut().for_each(|s| {
                        if linear {
                            s.exchange_linear(d, master)
                        } else {
                            s.exchange(d, master, with_ks, adr)
                        }
                    });
                });
                for s in &self.subs {
                    let (nodes, f) = s.contribution();
                    for (k, &node) in nodes.iter().enumerate() {
                        self.rhs[2 * node] += f[2 * k];
                        self.rhs[2 * node + 1] += f[2 * k + 1];
                    }
                    newly += s.newly_broken;
                }
                if let Some(i) = self.rhs.iter().position(|v| !v.is_finite()) {
                    return Err(Error::Instability {
                        step: n,
                        message: format!(
                            "non-finite force corrector at master DOF {i} (node {}): the PD substructure diverged; check the time step, ADR mass factor and loads",
                            i / 2
                        ),
                    });
                }
            }
            self.master.step(self.dt, self.alpha, &self.rhs);
        }
        self.broken_total += newly;
        self.detect_events(n, newly);
        if n % 64 == 0 {
            self.check_finite(n)?;
        }
        Ok(())
    }

    fn step_fullpd(&mut self, n: u64) -> Result<usize> {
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
        let stats = self.pool.install(|| match adr {
            AdrMode::Fixed(k) => sub.body_mut().iterate(k),
            AdrMode::Tolerance {
                tol,
                max_iterations,
            } => sub.body_mut().iterate_to_tolerance(tol, max_iterations),
        });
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

    fn check_finite(&self, n: u64) -> Result<()> {
        if let Some(i) = self.master.d().iter().position(|v| !v.is_finite()) {
            return Err(Error::Instability {
                step: n,
                message: format!(
                    "non-finite displacement at master DOF {i} (node {}); likely cause: time step {:.3e} s against a critical {:.3e} s, or damping",
                    i / 2,
                    self.dt,
                    self.dt_critical
                ),
            });
        }
        for (k, s) in self.subs.iter().enumerate() {
            if let Some(p) = s
                .body()
                .displacements()
                .iter()
                .position(|u| !(u[0].is_finite() && u[1].is_finite()))
            {
                return Err(Error::Instability {
                    step: n,
                    message: format!(
                        "non-finite displacement of PD particle {p} at {:?} in substructure {k}; likely cause: ADR mass factor too small or loads too large",
                        s.body().positions()[p]
                    ),
                });
            }
        }
        Ok(())
    }

    fn detect_events(&mut self, n: u64, newly: usize) {
        let load = self.master.load_magnitude(n);
        let ev = Event { step: n, load };
        if newly > 0 {
            if self.events.first_failure.is_none() {
                self.events.first_failure = Some(ev);
            }
            let cd = self.options.crack_damage;
            // The elastic limit is detected at the step (damage only grows when bonds break).
            if self.events.elastic_limit.is_none()
                && self.subs.iter().any(|s| s.max_run_damage() >= cd)
            {
                self.events.elastic_limit = Some(ev);
            }
            self.crack_check_pending = true;
        }
        // The through-crack search (a flood fill) runs at most every THROUGH_CRACK_EVERY steps
        // while bonds break: a load resolution of a few increments, far below a record's.
        if self.crack_check_pending
            && self.events.elastic_limit.is_some()
            && self.events.through_crack.is_none()
            && (n % THROUGH_CRACK_EVERY == 0 || newly == 0)
        {
            self.crack_check_pending = false;
            let cd = self.options.crack_damage;
            if self.subs.iter().any(|s| s.has_through_crack(cd)) {
                self.events.through_crack = Some(ev);
            }
        }
        if self.events.collapse.is_none() && self.compliance > 0.0 && load != 0.0 {
            let u = self.master.loaded_displacement().abs();
            if u > self.options.collapse_factor * self.compliance * load.abs() {
                self.events.collapse = Some(ev);
            }
        }
    }

    /// Advance up to `n` steps; stop early at the event named by `stop`. Returns the steps done.
    ///
    /// The whole chunk runs inside the model's thread pool, so that the per-step parallel phase
    /// does not pay a cross-thread hand-off.
    pub fn advance(&mut self, n: u64, stop: StopAt) -> Result<u64> {
        let pool = std::sync::Arc::clone(&self.pool);
        pool.install(|| self.advance_in_pool(n, stop))
    }

    fn advance_in_pool(&mut self, n: u64, stop: StopAt) -> Result<u64> {
        for k in 0..n {
            self.step()?;
            let done = match stop {
                StopAt::ThroughCrack => {
                    self.events.through_crack.is_some() || self.events.collapse.is_some()
                }
                StopAt::Collapse => self.events.collapse.is_some(),
                StopAt::MaxSteps => false,
            };
            if done {
                return Ok(k + 1);
            }
        }
        Ok(n)
    }

    /// Adaptive NSM: replace `elements` by PD at run time (PHYSICS.md §5.4 step 5). Elements
    /// touching existing substructures merge with them; their particles keep their state and
    /// broken bonds, new particles start from the interpolated master field at rest. The master
    /// model itself never changes. Returns the number of newly replaced elements.
    pub fn isolate(&mut self, elements: &[usize]) -> Result<usize> {
        if self.options.method != Method::Nsm {
            return Err(Error::Unsupported(format!(
                "substructures can be created at run time only with method nsm (this model is {})",
                self.options.method.name()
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
        let mut set = new;
        let mut olds = Vec::new();
        loop {
            let k = self.subs.iter().position(|s| {
                let h: BTreeSet<usize> = s.elements().iter().copied().collect();
                self.touches(&set, &h)
            });
            match k {
                Some(k) => {
                    let s = self.subs.remove(k);
                    set.extend(s.elements().iter().copied());
                    olds.push(s);
                }
                None => break,
            }
        }
        let elements: Vec<usize> = set.into_iter().collect();
        let layout = self.layout.as_ref().expect("PD layout");
        let mut sub =
            Substructure::build(&self.master, &elements, layout, &self.clamped, &self.sides)?;
        {
            let mesh = self.master.mesh();
            let d = self.master.d();
            let field = |x: [f64; 2]| -> [f64; 2] {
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
            };
            sub.body_mut().initialize_free(&field);
            for old in &olds {
                sub.body_mut().transfer_state_from(old.body());
            }
        }
        for &e in sub.elements() {
            self.replaced[e] = true;
        }
        self.subs.push(sub);
        self.subs.sort_by_key(|s| s.elements()[0]);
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

    /// The master model.
    pub fn master(&self) -> &Master {
        &self.master
    }
    /// The substructures.
    pub fn substructures(&self) -> &[Substructure] {
        &self.subs
    }
    /// The method.
    pub fn method(&self) -> Method {
        self.options.method
    }
    /// Time step in use (s).
    pub fn time_step(&self) -> f64 {
        self.dt
    }
    /// Critical step of the coupled model (s).
    pub fn critical_time_step(&self) -> f64 {
        self.dt_critical
    }
    /// Critical step of the master alone (s).
    pub fn critical_time_step_fe(&self) -> f64 {
        self.dt_critical_fe
    }
    /// Mass-proportional damping α (1/s).
    pub fn damping(&self) -> f64 {
        self.alpha
    }
    /// Linear-elastic compliance of the first load (m/N).
    pub fn compliance(&self) -> f64 {
        self.compliance
    }
    /// Master steps done.
    pub fn step_count(&self) -> u64 {
        self.master.step_count()
    }
    /// Load applied in the last step (N).
    pub fn load(&self) -> f64 {
        let n = self.master.step_count();
        if n == 0 {
            self.master.load_magnitude(0)
        } else {
            self.master.load_magnitude(n - 1)
        }
    }
    /// Mean displacement of the loaded nodes along the load (m).
    pub fn loaded_displacement(&self) -> f64 {
        self.master.loaded_displacement()
    }
    /// Events so far.
    pub fn events(&self) -> &Events {
        &self.events
    }
    /// Replaced-element flags.
    pub fn replaced(&self) -> &[bool] {
        &self.replaced
    }
    /// Total PD particles (all roles).
    pub fn pd_nodes(&self) -> usize {
        self.subs.iter().map(|s| s.body().n_particles()).sum()
    }
    /// Total bonds.
    pub fn bonds(&self) -> usize {
        self.subs.iter().map(|s| s.body().n_bonds()).sum()
    }
    /// Bonds broken in the run (not counting pre-cuts).
    pub fn broken_bonds(&self) -> usize {
        self.subs.iter().map(|s| s.body().broken_bonds()).sum()
    }
    /// Free particles of all substructures: positions, displacements, damage (Eq. 4).
    pub fn pd_fields(&self) -> (Vec<[f64; 2]>, Vec<[f64; 2]>, Vec<f64>) {
        let (mut x, mut u, mut dmg) = (Vec::new(), Vec::new(), Vec::new());
        for s in &self.subs {
            let b = s.body();
            let d = b.damage();
            for &i in &s.free {
                x.push(b.positions()[i]);
                u.push(b.displacements()[i]);
                dmg.push(d[i]);
            }
        }
        (x, u, dmg)
    }
    /// Largest damage (Eq. 4) over free particles.
    pub fn max_damage(&self) -> f64 {
        let mut m: f64 = 0.0;
        for s in &self.subs {
            let d = s.body().damage();
            for &i in &s.free {
                m = m.max(d[i]);
            }
        }
        m
    }
    /// Max principal strain per master element (crack detection, PHYSICS.md §5.4 step 5).
    pub fn element_strain(&self) -> Vec<f64> {
        self.master.element_max_principal_strain()
    }
}
