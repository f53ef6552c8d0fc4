//! The linear-elastic master model and its explicit integrator (docs/physics.md §4.3–4.5, §5.2).
//!
//! Topology (mesh, K_e per element, active-element mask), parameters (material, density) and state
//! (D^n, Ḋ^{n−1/2}, step) live in one struct; the hot paths ([`Master::internal_force`],
//! [`Master::step`]) are element-by-element, serial (deterministic) and allocation-free.
//!
//! Its eigenvalue problems (critical step, first frequency) are in `fe/eigen.rs`, its linear
//! solves in `fe/solve.rs` (docs/design.md §2).
//!
//! The methods are split by job over the files of this folder, one `impl Master` each:
//! `build.rs` (construction, supports, element data), `loads.rs` (loads, rigid plates,
//! prescribed DOFs, reactions), `integrator.rs` (K·D and the central-difference step) and
//! `post.rs` (strains and energies).

// Small dense element math reads best with explicit indices; `!(x > 0.0)` is used on purpose
// so that NaN fails the check.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use super::mesh::Mesh;
use super::observation::Observation;
use super::q4::Elastic2d;

mod build;
mod integrator;
mod loads;
mod post;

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

/// What a load prescribes on its nodes (docs/physics.md §5.9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Control {
    /// A total force split equally over the nodes (N).
    #[default]
    Force,
    /// The displacement of every node along the direction (m); the load reported is the
    /// reaction, the force the loader exerts (docs/physics.md §5.9).
    Displacement,
}

/// How the lead load, the first in deck order, is controlled: as any other load, or by an
/// observation (docs/physics.md §5.10). Only the lead can be controlled by an observation, and
/// the observation travels with its control: no other load's type can hold one.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum LeadControl {
    /// A total force split equally over the nodes (N), as [`Control::Force`].
    #[default]
    Force,
    /// A prescribed displacement (m), as [`Control::Displacement`].
    Displacement,
    /// A force whose total the model sets so that the observation (a gauge) follows the load's
    /// ramp (m): control by an observation, e.g. the CMOD (docs/physics.md §5.10).
    Observation(Observation),
}

impl From<Control> for LeadControl {
    fn from(c: Control) -> LeadControl {
        match c {
            Control::Force => LeadControl::Force,
            Control::Displacement => LeadControl::Displacement,
        }
    }
}

impl LeadControl {
    /// What the load prescribes on its nodes: a force under control by an observation too
    /// (its total the model's).
    pub fn acting(&self) -> Control {
        match self {
            LeadControl::Displacement => Control::Displacement,
            LeadControl::Force | LeadControl::Observation(_) => Control::Force,
        }
    }

    /// The observation that controls the load, if any.
    pub fn observation(&self) -> Option<&Observation> {
        match self {
            LeadControl::Observation(o) => Some(o),
            _ => None,
        }
    }
}

/// A total force along a direction, split equally over a set of nodes, or a displacement
/// prescribed on each of them (deck `[[load]]`). `C` is its control: [`Control`] for any load,
/// [`LeadControl`] for the first ([`LeadLoad`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NodalLoad<C = Control> {
    /// Loaded node ids (at least one).
    pub nodes: Vec<usize>,
    /// Direction; normalised to unit length by [`Master::add_load`].
    pub direction: [f64; 2],
    /// Magnitude law (N for a force, m for a displacement or the observation's ramp).
    pub kind: LoadKind,
    /// Force or displacement control (and, for the lead load, control by an observation).
    pub control: C,
    /// A rigid loading plate (docs/physics.md §5.11): where the load's nodes lie in a PD region,
    /// the particles within a horizon of each node move with the node along the load's
    /// direction, so that a force loads them as one rigid plate. A prescribed displacement in a
    /// PD region always holds its particles so (it is a plate whatever this says).
    pub plate: bool,
}

/// The lead load: the first in deck order, the one whose load and displacement the run reports
/// (docs/physics.md §5.9) and the only one that an observation can control (§5.10). Given to the
/// master by [`Master::add_lead_load`].
pub type LeadLoad = NodalLoad<LeadControl>;

impl<C> NodalLoad<C> {
    /// Total magnitude at step n: N (force control) or m (displacement control, or the
    /// observation's ramp).
    pub fn magnitude(&self, step: u64) -> f64 {
        match self.kind {
            LoadKind::Constant(v) => v,
            LoadKind::Ramp { increment } => increment * step as f64,
        }
    }
}

impl NodalLoad {
    /// Whether the load prescribes a displacement.
    pub fn is_displacement(&self) -> bool {
        self.control == Control::Displacement
    }
}

impl LeadLoad {
    /// The load as it acts on its nodes ([`LeadControl::acting`]) and the observation that
    /// controls it, if any.
    pub fn split(self) -> (NodalLoad, Option<Observation>) {
        let observation = self.control.observation().copied();
        let load = NodalLoad {
            nodes: self.nodes,
            direction: self.direction,
            kind: self.kind,
            control: self.control.acting(),
            plate: self.plate,
        };
        (load, observation)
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
    material: Elastic2d,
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
    /// The observation that controls the lead load `loads[0]` (docs/physics.md §5.10), which
    /// then acts as a force of total `controlled_force`; None without one. Only
    /// [`Master::add_lead_load`] sets it.
    observation: Option<Observation>,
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
