//! The coupled model: the master plus its PD substructures (DESIGN.md §2, PHYSICS.md §5.4).
//!
//! One master step n → n+1: (1) every substructure, in parallel, receives D^n (no delay,
//! PHYSICS.md §5.6) and returns Σ Nᵀ f (+ K_s D_s for NSM); (2) the contributions are summed in
//! substructure order (fixed order: results do not depend on the thread count); (3) the master's
//! central-difference update with F + F~ (Eqs. 25–26).

use std::collections::{BTreeSet, HashMap};

use crate::coupling::crack::BoundarySides;
use crate::coupling::substructure::{AdrMode, PdLayout, Substructure};
use crate::fe::master::Master;
use crate::fe::q4;
use crate::pd::{PdParams, PdState, Precrack, Role};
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
    /// Worker threads (0: one per available core).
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
#[derive(Debug, Clone, Default, PartialEq)]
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
    team: std::sync::Arc<crate::par::Team>,
    /// Bonds broke since the last through-crack check.
    crack_check_pending: bool,
    fext: Vec<f64>,
    rhs: Vec<f64>,
    events: Events,
    broken_total: usize,
    /// Work of the external loads on the master so far, Σ Δt F^n·Ḋ^{n+1/2} (J): the energy guard.
    external_work: f64,
    /// Simulated time so far, Σ Δt over the steps taken (s). Not step × Δt: the step changes
    /// when substructures are created or grow (PHYSICS.md §5.6).
    time: f64,
    /// Test-only escape hatch: a time step imposed without the stability check.
    forced_dt: Option<f64>,
    /// Refuse PD bodies whose memory estimate exceeds this (bytes).
    memory_limit: u64,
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
        let team = std::sync::Arc::new(crate::par::Team::new(options.threads)?);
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
            team,
            crack_check_pending: false,
            fext: vec![0.0; n_dofs],
            rhs: vec![0.0; n_dofs],
            events: Events::default(),
            broken_total: 0,
            external_work: 0.0,
            time: 0.0,
            forced_dt: None,
            memory_limit: memory_limit_from_env()?,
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
        self.check_pd_memory(&elements, &[])?;
        let layout = self.layout.as_ref().expect("PD layout");
        let sub = Substructure::build(&self.master, &elements, layout, &self.clamped, &self.sides)?;
        check_has_bonds(&sub, &layout.params)?;
        for &e in sub.elements() {
            self.replaced[e] = true;
        }
        self.subs.push(sub);
        Ok(self.subs.len() - 1)
    }

    /// Master nodes with a nodal load (at step 0 or 1: constant or ramped loads).
    fn loaded_nodes(&self) -> Vec<bool> {
        let nd = self.master.n_dofs();
        let (mut f0, mut f1) = (vec![0.0; nd], vec![0.0; nd]);
        self.master.external_force(0, &mut f0);
        self.master.external_force(1, &mut f1);
        (0..nd / 2)
            .map(|n| {
                f0[2 * n] != 0.0 || f0[2 * n + 1] != 0.0 || f1[2 * n] != 0.0 || f1[2 * n + 1] != 0.0
            })
            .collect()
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
        self.balance_parallelism();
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
        if let Some(dt) = self.forced_dt {
            self.dt = dt;
            return Ok(());
        }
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

    /// With at least as many substructures as threads, the parallel phase already keeps every
    /// thread busy: nested parallelism inside the bodies would only add hand-offs.
    fn balance_parallelism(&mut self) {
        let serial = self.subs.len() >= self.team.threads().max(1) && self.subs.len() > 1;
        for s in &mut self.subs {
            s.body_mut().set_serial(serial);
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
                self.team.install(|| {
                    crate::par::for_each_mut(subs, |s| {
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
            self.accumulate_external_work();
        }
        self.time += self.dt;
        self.broken_total += newly;
        self.detect_events(n, newly);
        if n % 64 == 0 {
            self.check_finite(n)?;
        }
        if n % ENERGY_CHECK_EVERY == 0 {
            self.check_energy(n)?;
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
        let stats = self.team.install(|| match adr {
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
    /// The whole chunk runs with the model's team current, so that the per-step parallel phase
    /// does not pay a cross-thread hand-off.
    pub fn advance(&mut self, n: u64, stop: StopAt) -> Result<u64> {
        let team = std::sync::Arc::clone(&self.team);
        team.install(|| self.advance_on_team(n, stop))
    }

    fn advance_on_team(&mut self, n: u64, stop: StopAt) -> Result<u64> {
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
    ///
    /// Elements with a loaded node stay linear (they are skipped): a nodal load needs a linear
    /// element under it (see `check_loads_outside_regions`), and the load point is not where a
    /// crack is resolved.
    pub fn isolate(&mut self, elements: &[usize]) -> Result<usize> {
        if self.options.method != Method::Nsm {
            return Err(Error::Unsupported(format!(
                "substructures can be created at run time only with method nsm (this model is {})",
                self.options.method.name()
            )));
        }
        let n_el = self.master.mesh().n_elements();
        let loaded = self.loaded_nodes();
        let mut new: BTreeSet<usize> = BTreeSet::new();
        for &e in elements {
            if e >= n_el {
                return Err(Error::InvalidInput(format!(
                    "element {e} does not exist (the mesh has {n_el} elements)"
                )));
            }
            let carries_load = self.master.mesh().elements()[e].iter().any(|&n| loaded[n]);
            if !self.replaced[e] && !carries_load {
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
        if let Err(e) = self.check_pd_memory(&elements, &[]) {
            // put the merged substructures back: the model stays as it was
            self.subs.extend(olds);
            self.subs.sort_by_key(|s| s.elements()[0]);
            return Err(e);
        }
        let layout = self.layout.as_ref().expect("PD layout");
        let built =
            Substructure::build(&self.master, &elements, layout, &self.clamped, &self.sides)
                .and_then(|s| check_has_bonds(&s, &layout.params).map(|_| s));
        let mut sub = match built {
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

    /// Full PD: each loaded master node with the particles its force is spread over (equal
    /// shares); None for the other methods.
    pub fn fullpd_load_particles(&self) -> Option<&[(usize, Vec<usize>)]> {
        self.fullpd.as_ref().map(|f| f.spread.as_slice())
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

// ---------------------------------------------------------------------------------------------
// Reliability: checkpoint state, instability guards, memory estimate (issue 7)
// ---------------------------------------------------------------------------------------------

/// Steps between energy-guard checks (each is O(master DOFs)).
pub const ENERGY_CHECK_EVERY: u64 = 16;

/// The energy guard trips when the master's kinetic energy exceeds this multiple of the work
/// done by the external loads so far. Energy balance of a passive, damped system
/// (PHYSICS.md §5.2, Eqs. 25–26): T + U + dissipated = W_ext, so T ≤ W_ext whatever the
/// cracking; a stable run stays below 1. An integration above the critical step creates energy
/// and grows geometrically (|λ| ≈ 7 per step at 1.5 × Δt_cr), so the factor only sets how many
/// steps of growth are allowed, not whether it is caught.
pub const ENERGY_GUARD_FACTOR: f64 = 10.0;

/// Default cap on the estimated memory of the PD bodies of one model (bytes, 4 GiB); override
/// with the environment variable `PDNSM_MEMORY_LIMIT` (bytes, e.g. `16e9`).
pub const DEFAULT_MEMORY_LIMIT: u64 = 4 << 30;

/// Estimated bytes per lattice slot of a PD body, besides its bonds: positions, keys, views,
/// the four state vector fields (u, v, F, F_prev: 2 × 8 B each), masks and indices.
const BYTES_PER_SLOT: u64 = 200;
/// Estimated bytes per bond slot: coefficient (8 B), status (1 B), y-coefficient (8 B).
const BYTES_PER_BOND_SLOT: u64 = 17;

fn memory_limit_from_env() -> Result<u64> {
    match std::env::var("PDNSM_MEMORY_LIMIT") {
        Err(_) => Ok(DEFAULT_MEMORY_LIMIT),
        Ok(s) => match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 1.0 => Ok(v.min(u64::MAX as f64) as u64),
            _ => Err(Error::InvalidInput(format!(
                "PDNSM_MEMORY_LIMIT must be a number of bytes >= 1 (e.g. 16e9), got {s:?}"
            ))),
        },
    }
}

/// Memory estimate of one PD body over a set of master quads (bytes), before anything is
/// allocated: the body's lattice is the bounding box of the region grown by a horizon plus a
/// spacing (collar and clamp layers, PHYSICS.md §5.3), padded by a horizon, in slots of
/// `spacing`; each slot costs [`BYTES_PER_SLOT`] plus one bond slot per half-stencil offset
/// (≈ π (δ/Δx)² / 2 of them) at [`BYTES_PER_BOND_SLOT`]. Saturates instead of overflowing.
pub fn pd_memory_estimate(quads: &[[[f64; 2]; 4]], spacing: f64, horizon: f64) -> u64 {
    if quads.is_empty() || !(spacing > 0.0 && horizon > 0.0) {
        return 0;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for q in quads {
        for p in q {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
    }
    let grow = horizon + spacing;
    let r = (horizon / spacing).ceil();
    let w = ((x1 - x0 + 2.0 * grow) / spacing).ceil() + 2.0 * r;
    let h = ((y1 - y0 + 2.0 * grow) / spacing).ceil() + r;
    let slots = w * h;
    let offsets = (std::f64::consts::PI * r * r / 2.0).ceil() + r;
    let bytes = slots * (BYTES_PER_SLOT as f64 + offsets * BYTES_PER_BOND_SLOT as f64);
    if bytes.is_finite() && bytes < u64::MAX as f64 {
        bytes as u64
    } else {
        u64::MAX
    }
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

fn fmt_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else {
        format!("{:.1} MB", b / 1e6)
    }
}

/// State of one substructure in a [`ModelState`].
#[derive(Debug, Clone, PartialEq)]
pub struct SubstructureState {
    /// Replaced master elements (sorted): the substructure is rebuilt from them.
    pub elements: Vec<usize>,
    /// The PD body's mutable state (displacements, ADR velocities and forces, broken bonds).
    pub body: PdState,
    /// Pre-cut bond pairs (a consistency check: a rebuilt body must have the same ones).
    pub precut: Vec<[usize; 2]>,
}

/// The complete mutable state of a coupled model: with the deck that built the model, enough to
/// continue a run bit for bit (checkpoint/restart, issue 7).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelState {
    /// Master step n of D^n.
    pub step: u64,
    /// Master displacements D^n (2 per node).
    pub displacements: Vec<f64>,
    /// Master velocities Ḋ^{n−1/2}.
    pub velocities: Vec<f64>,
    /// Time step in use (s).
    pub time_step: f64,
    /// Critical step of the coupled model at the last change of the substructures (s).
    pub critical_time_step: f64,
    /// Work of the external loads so far (J).
    pub external_work: f64,
    /// Simulated time so far (s).
    pub time: f64,
    /// Events so far.
    pub events: Events,
    /// Bonds broken so far (sum of per-step counts).
    pub broken_total: usize,
    /// A through-crack search is pending.
    pub crack_check_pending: bool,
    /// The substructures, in model order.
    pub substructures: Vec<SubstructureState>,
}

impl Model {
    /// The complete mutable state, for a checkpoint (see [`ModelState`]).
    pub fn state(&self) -> ModelState {
        ModelState {
            step: self.master.step_count(),
            displacements: self.master.d().to_vec(),
            velocities: self.master.v().to_vec(),
            time_step: self.dt,
            critical_time_step: self.dt_critical,
            external_work: self.external_work,
            time: self.time,
            events: self.events.clone(),
            broken_total: self.broken_total,
            crack_check_pending: self.crack_check_pending,
            substructures: self
                .subs
                .iter()
                .map(|s| SubstructureState {
                    elements: s.elements().to_vec(),
                    body: s.body().state_vectors(),
                    precut: s.body().precut_pairs(),
                })
                .collect(),
        }
    }

    /// Restore a state taken by [`Model::state`] from a model built from the same input: the
    /// substructures are rebuilt from their element lists (in the same order) and their PD
    /// states restored; the time step in use is the checkpoint's (not recomputed, since the
    /// coupled critical step depends on the bonds alive when it was computed). Errors found
    /// before any substructure is touched (sizes, non-finite values, element ids) leave the
    /// model unchanged; a later one (a mismatching rebuilt body) may leave it half-restored:
    /// rebuild the model then.
    pub fn restore(&mut self, s: &ModelState) -> Result<()> {
        let n_dofs = self.master.n_dofs();
        let n_el = self.master.mesh().n_elements();
        if s.displacements.len() != n_dofs || s.velocities.len() != n_dofs {
            return Err(Error::InvalidInput(format!(
                "checkpoint: the master has {n_dofs} DOFs, the state has {} displacements and {} velocities",
                s.displacements.len(),
                s.velocities.len()
            )));
        }
        if let Some(i) = s
            .displacements
            .iter()
            .chain(&s.velocities)
            .position(|v| !v.is_finite())
        {
            return Err(Error::InvalidInput(format!(
                "checkpoint: master state entry {i} is not finite"
            )));
        }
        for (what, v) in [
            ("time_step", s.time_step),
            ("critical_time_step", s.critical_time_step),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::InvalidInput(format!(
                    "checkpoint: {what} must be a positive number, got {v}"
                )));
            }
        }
        if !(s.external_work.is_finite()) {
            return Err(Error::InvalidInput(
                "checkpoint: external_work is not finite".into(),
            ));
        }
        // Σ Δt over `step` steps: zero exactly when no step was taken, positive otherwise.
        if !(s.time.is_finite() && s.time >= 0.0 && (s.time > 0.0) == (s.step > 0)) {
            return Err(Error::InvalidInput(format!(
                "checkpoint: time {} s does not fit step {} (it must be 0 at step 0 and positive after)",
                s.time, s.step
            )));
        }
        // Rebuild (or reuse) the substructures.
        let mut subs: Vec<Substructure> = Vec::with_capacity(s.substructures.len());
        let mut replaced = vec![false; n_el];
        let current: Vec<Vec<usize>> = self.subs.iter().map(|x| x.elements().to_vec()).collect();
        match self.options.method {
            Method::Fe if !s.substructures.is_empty() => {
                return Err(Error::InvalidInput(
                    "checkpoint: the state has PD substructures but the method is fe".into(),
                ))
            }
            Method::PdFem | Method::FullPd => {
                let given: Vec<&Vec<usize>> = s.substructures.iter().map(|x| &x.elements).collect();
                if given.len() != current.len() || given.iter().zip(&current).any(|(a, b)| *a != b)
                {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: method {} has fixed PD regions, and the state's differ",
                        self.options.method.name()
                    )));
                }
            }
            _ => {}
        }
        let mut seen = vec![false; n_el];
        for (k, st) in s.substructures.iter().enumerate() {
            if st.elements.is_empty() {
                return Err(Error::InvalidInput(format!(
                    "checkpoint: substructure {k} has no elements"
                )));
            }
            for &e in &st.elements {
                if e >= n_el {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: substructure {k} names element {e} (the mesh has {n_el})"
                    )));
                }
                if seen[e] {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: element {e} is in two substructures"
                    )));
                }
                seen[e] = true;
            }
        }
        let mut reuse: Vec<Option<Substructure>> = std::mem::take(&mut self.subs)
            .into_iter()
            .map(Some)
            .collect();
        let result = (|| -> Result<()> {
            for (k, st) in s.substructures.iter().enumerate() {
                let mut sub = match current.iter().position(|c| *c == st.elements) {
                    Some(i) if reuse[i].is_some() => reuse[i].take().expect("checked"),
                    _ => {
                        if self.options.method != Method::Nsm {
                            return Err(Error::InvalidInput(format!(
                                "checkpoint: substructure {k} does not match the model"
                            )));
                        }
                        self.check_pd_memory(&st.elements, &[])?;
                        let layout = self.layout.as_ref().ok_or_else(|| {
                            Error::InvalidInput("checkpoint: the model has no PD layout".into())
                        })?;
                        {
                            let sub = Substructure::build(
                                &self.master,
                                &st.elements,
                                layout,
                                &self.clamped,
                                &self.sides,
                            )?;
                            check_has_bonds(&sub, &layout.params)?;
                            sub
                        }
                    }
                };
                if sub.elements() != st.elements.as_slice() {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: substructure {k}'s elements are not sorted and unique"
                    )));
                }
                let mut precut = sub.body().precut_pairs();
                let mut want = st.precut.clone();
                precut.sort_unstable();
                want.sort_unstable();
                if precut != want {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: substructure {k} has {} pre-cut bonds, the state {}: the pre-cracks changed",
                        precut.len(),
                        want.len()
                    )));
                }
                sub.body_mut().restore_state(&st.body)?;
                for &e in sub.elements() {
                    replaced[e] = true;
                }
                subs.push(sub);
            }
            Ok(())
        })();
        if let Err(e) = result {
            // Keep every substructure we still have (the model stays usable but may mix old
            // and restored states): the caller should rebuild it from the deck.
            self.subs = subs;
            self.subs.extend(reuse.into_iter().flatten());
            self.subs.sort_by_key(|s| s.elements()[0]);
            return Err(e);
        }
        self.subs = subs;
        if self.options.method == Method::Nsm {
            self.replaced = replaced;
        }
        self.master
            .set_state(&s.displacements, &s.velocities, s.step)?;
        self.dt = s.time_step;
        self.dt_critical = s.critical_time_step;
        self.external_work = s.external_work;
        self.time = s.time;
        self.events = s.events.clone();
        self.broken_total = s.broken_total;
        self.crack_check_pending = s.crack_check_pending;
        Ok(())
    }

    /// TEST-ONLY escape hatch: impose the time step `dt` without the stability check of
    /// PHYSICS.md §5.6 (so that the instability guards can be tested). Never use it for results.
    pub fn force_time_step(&mut self, dt: f64) -> Result<()> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "time_step must be a positive number, got {dt}"
            )));
        }
        self.forced_dt = Some(dt);
        self.dt = dt;
        Ok(())
    }

    /// Work of the external loads on the master so far (J).
    pub fn external_work(&self) -> f64 {
        self.external_work
    }

    /// Simulated time so far, Σ Δt (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Kinetic energy of the master (J).
    pub fn kinetic_energy(&self) -> f64 {
        self.master.kinetic_energy()
    }

    /// Memory cap of the PD bodies (bytes): [`DEFAULT_MEMORY_LIMIT`] or `PDNSM_MEMORY_LIMIT`.
    pub fn memory_limit(&self) -> u64 {
        self.memory_limit
    }

    /// Change the memory cap of the PD bodies (bytes, ≥ 1).
    pub fn set_memory_limit(&mut self, bytes: u64) {
        self.memory_limit = bytes.max(1);
    }

    /// [`pd_memory_estimate`] of a PD body over `elements` of the master (bytes).
    pub fn pd_memory_estimate(&self, elements: &[usize]) -> u64 {
        let Some(layout) = self.layout.as_ref() else {
            return 0;
        };
        let mesh = self.master.mesh();
        let quads: Vec<[[f64; 2]; 4]> = elements
            .iter()
            .filter(|&&e| e < mesh.n_elements())
            .map(|&e| mesh.quad(e))
            .collect();
        pd_memory_estimate(&quads, layout.params.spacing, layout.params.horizon)
    }

    /// Refuse a new PD body over `elements` whose estimate, with the other substructures
    /// (all but those listed in `replacing`), exceeds the memory cap: before allocating.
    fn check_pd_memory(&self, elements: &[usize], replacing: &[usize]) -> Result<()> {
        let new = self.pd_memory_estimate(elements);
        let others: u64 = self
            .subs
            .iter()
            .enumerate()
            .filter(|(k, _)| !replacing.contains(k))
            .map(|(_, s)| self.pd_memory_estimate(s.elements()))
            .fold(0u64, |a, b| a.saturating_add(b));
        let total = new.saturating_add(others);
        if total > self.memory_limit {
            let p = &self
                .layout
                .as_ref()
                .expect("estimate > 0 needs a layout")
                .params;
            return Err(Error::InvalidInput(format!(
                "the PD region of {} element(s) needs about {} (memory estimate: lattice slots of the region's bounding box plus a collar, spacing {} m, horizon {} m, ~{} B/slot + {} B per bond slot; other substructures {}), above the limit of {}: use a coarser spacing, a smaller region, or raise PDNSM_MEMORY_LIMIT (bytes)",
                elements.len(),
                fmt_bytes(new),
                p.spacing,
                p.horizon,
                BYTES_PER_SLOT,
                BYTES_PER_BOND_SLOT,
                fmt_bytes(others),
                fmt_bytes(self.memory_limit)
            )));
        }
        Ok(())
    }

    /// Σ Δt F^n·Ḋ^{n+1/2} over the loaded DOFs, after a master step.
    fn accumulate_external_work(&mut self) {
        let v = self.master.v();
        let mut w = 0.0;
        for (f, vi) in self.fext.iter().zip(v) {
            if *f != 0.0 {
                w += f * vi;
            }
        }
        self.external_work += self.dt * w;
    }

    /// Energy guard: kinetic energy above [`ENERGY_GUARD_FACTOR`] × the external work means the
    /// integration creates energy (time step, ADR mass, loads); also catches non-finite values.
    fn check_energy(&self, n: u64) -> Result<()> {
        if self.options.method == Method::FullPd {
            return Ok(());
        }
        let t = self.master.kinetic_energy();
        let w = self.external_work.max(0.0);
        if t.is_finite() && t <= ENERGY_GUARD_FACTOR * w || t == 0.0 {
            return Ok(());
        }
        // The worst node: largest speed.
        let v = self.master.v();
        let mut worst = (0usize, 0.0f64);
        for a in 0..v.len() / 2 {
            let s = v[2 * a].hypot(v[2 * a + 1]);
            if !s.is_finite() || s > worst.1 {
                worst = (a, s);
                if !s.is_finite() {
                    break;
                }
            }
        }
        let x = self.master.mesh().nodes()[worst.0];
        let cause = if self.dt > self.dt_critical {
            format!(
                "the time step {:.4e} s is {:.2} x the critical step {:.4e} s (PHYSICS.md §5.6)",
                self.dt,
                self.dt / self.dt_critical,
                self.dt_critical
            )
        } else if self.subs.is_empty() {
            format!(
                "the loads or the damping (time step {:.4e} s, critical {:.4e} s)",
                self.dt, self.dt_critical
            )
        } else {
            format!(
                "the PD substructure (ADR mass factor too small, or loads too large) or the time step {:.4e} s against the critical {:.4e} s",
                self.dt, self.dt_critical
            )
        };
        Err(Error::Instability {
            step: n,
            message: format!(
                "kinetic energy {t:.4e} J exceeds {ENERGY_GUARD_FACTOR} x the external work {w:.4e} J (energy is being created); worst master node {} at ({:.4}, {:.4}) m, speed {:.4e} m/s; likely cause: {cause}",
                worst.0, x[0], x[1], worst.1
            ),
        })
    }
}
