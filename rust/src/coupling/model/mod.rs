//! The coupled model: the master plus its PD substructures (docs/design.md §2, docs/physics.md §5.4).
//!
//! [`Model`] holds the master, the substructures and the run's bookkeeping; its jobs live in one
//! file each (docs/design.md §2):
//!
//! - `options.rs`: the method, the early stop and [`ModelOptions`] with its defaults;
//! - `step.rs`: the master step of NSM and PD-FEM (the substructure phase, the fixed-order
//!   assembly of the force correctors, the master update) and [`Model::advance`];
//! - `stable_step.rs`: the coupled critical time step and the coupling stiffness K_add;
//! - `isolation.rs`: substructures known up front, created at run time ([`Model::isolate`]) and
//!   grown, with one merge routine;
//! - `fullpd.rs`: the full-PD reference set-up and step; `fullpd_loads.rs` its loads' types;
//! - `events.rs`: first failure, elastic limit, through-crack and collapse ([`Events`], types);
//!   `detect.rs`: finding them;
//! - `guards.rs`: non-finite values, the energy guard, the PD memory check; `limits.rs` the
//!   constants and the estimate;
//! - `observe.rs`: observations' geometry and probes (the type [`Observation`] is `fe`'s, since it
//!   can control the master's first load); `observing.rs`: reading them from the model;
//!
//! The type files are leaves: the job files import them and hold `impl Model` blocks, and this
//! file imports only the leaves, so that no file imports one that imports it back
//! (tests/test_rust_imports.py).
//! - `checkpoint.rs`: [`ModelState`], [`Model::state`] and [`Model::restore`];
//! - `control.rs`: control by an observation in the explicit scheme, the feedback on the first
//!   load's force (docs/physics.md §5.10);
//! - `distributed.rs`: the substructures spread over MPI ranks ([`Model::distribute`], issue 15).

use crate::coupling::crack::BoundarySides;
use crate::coupling::substructure::{PdLayout, Substructure};
use crate::fe::master::Master;
use crate::{Error, Result};

mod checkpoint;
mod control;
mod detect;
mod distributed;
mod events;
mod fullpd;
mod fullpd_loads;
mod guards;
mod isolation;
mod limits;
mod observe;
mod observing;
mod options;
mod quasistatic;
mod stable_step;
mod step;

pub use crate::fe::Observation;
pub use checkpoint::{ModelState, SubstructureState};
pub use control::{feedback_rate, feedback_update, COMPLIANCE_EVERY, GAIN_MARGIN};
pub use distributed::{assign_owners, Collective, ExchangeStats};
pub use events::{Event, Events, LevelStart};
pub use limits::{
    pd_memory_estimate, DEFAULT_MEMORY_LIMIT, DYNAMIC_PEAK_RATIO, ENERGY_CHECK_EVERY,
    ENERGY_GUARD_FACTOR,
};
pub use options::{
    bond_factor_error, bond_factor_refusal, control_refusal, plane_refusal, scheme_refusal,
    Analysis, Method, ModelOptions, Scheme, Solver, Stepping, StopAt,
};

use events::linear_compliance;
pub use quasistatic::{LevelController, LevelReport, Verdict};

/// Whether `options` ask for the quasi-static scheme's self-sized levels.
fn options_quasistatic_self_sized(options: &ModelOptions) -> bool {
    options.analysis.is_quasistatic() && options.level_tolerance.is_some()
}
use fullpd_loads::FullPdLoads;
use limits::memory_limit_from_env;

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
    /// when substructures are created or grow (docs/physics.md §5.6).
    time: f64,
    /// Test-only escape hatch: a time step imposed without the stability check.
    forced_dt: Option<f64>,
    /// Refuse PD bodies whose memory estimate exceeds this (bytes).
    memory_limit: u64,
    /// Which substructures this process steps (all of them unless [`Model::distribute`]d).
    dist: distributed::Distribution,
    /// The explicit scheme's feedback of an observation-controlled load (docs/physics.md §5.10).
    feedback: Option<control::Feedback>,
    /// The quasi-static scheme's self-sized levels (docs/physics.md §5.8): their controller.
    levels: Option<quasistatic::LevelController>,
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
        options.validate()?;
        let mesh = master.mesh();
        let n_nodes = mesh.n_nodes();
        let clamped: Vec<bool> = (0..n_nodes)
            .map(|a| master.is_fixed(2 * a) && master.is_fixed(2 * a + 1))
            .collect();
        let sides = BoundarySides::of(mesh);
        let bb = mesh.bounding_box();
        let layout = match (options.analysis.method(), &options.pd) {
            (Method::Fe, _) => None,
            (_, None) => {
                return Err(Error::InvalidInput(format!(
                    "method {} needs [peridynamics] parameters",
                    options.analysis.method().name()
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
        let compliance = linear_compliance(&mut master)?;
        master.impose_prescribed(0);
        let dt_critical_fe = master.critical_time_step();
        // The first frequency of the whole master, before PD-FEM removes its PD elements: the
        // explicit observation feedback's gain (docs/physics.md §5.10).
        let omega1 = if master.is_observation_controlled()
            && options.analysis.scheme() == Scheme::Explicit
        {
            master.first_frequency()
        } else {
            0.0
        };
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
            dist: distributed::Distribution::single(),
            feedback: None,
            levels: None,
        };
        if options_quasistatic_self_sized(&model.options) {
            model.levels = model
                .options
                .level_tolerance
                .map(quasistatic::LevelController::new);
        }
        match model.options.analysis.method() {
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
                if model.options.analysis.method() == Method::PdFem {
                    let removed: Vec<usize> = (0..n_el).filter(|&e| model.replaced[e]).collect();
                    model.master.remove_elements(&removed);
                }
            }
            Method::FullPd => model.build_fullpd()?,
        }
        model.route_forces_to_particles()?;
        model.master.check_plates()?;
        model.check_loads_outside_regions()?;
        model.check_observation_control()?;
        model.update_time_step()?;
        model.init_feedback(omega1)?;
        // A displacement prescribed from step 0 puts the strain energy of D^0 in at once: the
        // loader's work so far (docs/physics.md §5.9), for the energy guard.
        model.external_work = model.master.strain_energy();
        Ok(model)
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
        self.options.analysis.method()
    }
    /// The substructure solver in use: equilibrium regions for NSM and PD-FEM with
    /// `solver = "equilibrium"`; ADR otherwise (full PD's explicit scheme is ADR whatever the
    /// option says, docs/physics.md §5.7); None for the fe method.
    pub fn solver(&self) -> Option<Solver> {
        if self.subs.iter().any(|s| s.region().is_some()) {
            return Some(Solver::Equilibrium);
        }
        if !self.subs.is_empty() && !self.is_quasistatic() {
            // substructures without an equilibrium region (ADR, or the verification mode)
            return Some(Solver::Adr);
        }
        self.options.analysis.solver()
    }
    /// The scheme in use.
    pub fn scheme(&self) -> super::Scheme {
        self.options.analysis.scheme()
    }
    /// Residuals of every substructure's free-particle equations at its current displacements,
    /// the largest over the substructures: (linearised, full nonlinear), each relative to its
    /// body-force scale (issue 13 item 1, docs/physics.md §5.7); None without substructures.
    /// The bodies are up to date after [`Model::advance`] and [`Model::step`].
    pub fn substructure_residuals(&self) -> Result<Option<(f64, f64)>> {
        let mut out: Option<(f64, f64)> = None;
        for s in &self.subs {
            let r = s.residuals()?;
            let (a, b) = out.unwrap_or((0.0, 0.0));
            out = Some((a.max(r.linear), b.max(r.nonlinear)));
        }
        Ok(out)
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
    /// Load applied in the last step (N): under displacement control, the reaction of the last
    /// step (docs/physics.md §5.9).
    pub fn load(&self) -> f64 {
        let n = self.master.step_count();
        self.load_of_step(n.saturating_sub(1))
    }
    /// Under displacement control, the first load's prescribed displacement at step `n` (m);
    /// None under force control.
    pub fn prescribed_displacement(&self, n: u64) -> Option<f64> {
        self.master
            .is_displacement_controlled()
            .then(|| self.master.load_magnitude(n))
    }
    /// Mean displacement of the first load's nodes along the load (m). Where the force is
    /// shared by PD particles (docs/physics.md §5.11), their displacement weighted by their
    /// shares stands for the node's: the load's work-conjugate displacement, u = Σ f_i·u_i / |F|
    /// (in the explicit scheme that of the last exchange, the same on every rank).
    pub fn loaded_displacement(&self) -> f64 {
        let Some(l) = self.master.loads().first() else {
            return 0.0;
        };
        if !l.nodes.iter().any(|&n| self.master.forces_on_particles(n)) {
            return self.master.loaded_displacement();
        }
        let d = self.master.d();
        let share = 1.0 / l.nodes.len() as f64;
        let mut u = 0.0;
        for &n in l
            .nodes
            .iter()
            .filter(|&&n| !self.master.forces_on_particles(n))
        {
            u += share * (d[2 * n] * l.direction[0] + d[2 * n + 1] * l.direction[1]);
        }
        for s in &self.subs {
            let (loads, _) = s.particle_loads();
            if let Some(k) = loads.iter().position(|pl| pl.load == 0) {
                u += if self.is_quasistatic() {
                    s.load_displacement(k, d)
                } else {
                    s.load_u[k]
                };
            }
        }
        u
    }

    /// Set every substructure's particle loads (docs/physics.md §5.11) to the forces of step
    /// `n` ([`Master::force_magnitudes`]).
    pub(super) fn set_particle_loads(&mut self, n: u64) -> Result<()> {
        let f = self.master.force_magnitudes(n);
        for s in &mut self.subs {
            s.set_load_magnitudes(&f)?;
        }
        Ok(())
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
    /// Max principal strain per master element (crack detection, docs/physics.md §5.4 step 5).
    pub fn element_strain(&self) -> Vec<f64> {
        self.master.element_max_principal_strain()
    }

    /// Max principal stress per master element (Pa; the stress criterion of crack detection,
    /// docs/physics.md §5.4 step 5).
    pub fn element_stress(&self) -> Vec<f64> {
        self.master.element_max_principal_stress()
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
    /// The master's kinetic energy over the work of the loads at the peak's step, in the
    /// explicit scheme under displacement or observation control (docs/physics.md §5.12): above
    /// [`DYNAMIC_PEAK_RATIO`] the peak is a dynamic one, not the structure's. None in the
    /// quasi-static scheme, for full PD and without a peak.
    pub fn peak_kinetic_energy_ratio(&self) -> Option<f64> {
        self.events.peak_kinetic_energy_ratio
    }
}
