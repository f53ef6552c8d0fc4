//! One PD substructure of the coupled model (docs/physics.md §5.3–5.4, docs/design.md §2).
//!
//! It owns its replaced master elements, its PD body (free, embedded and fixed particles, bonds,
//! ADR state) and the CSR embedding of its embedded particles into the auxiliary elements. Its
//! one operation is [`Substructure::exchange`]: master displacements in, force-corrector
//! contribution out.
//!
//! The methods are split by job over the files of this folder, one `impl Substructure` each:
//! `build.rs` (the PD body, its embedding, held components and shared forces), `corrector.rs`
//! (the exchange and the force corrector, Eqs. 11–15), `loads.rs` (the forces its particles
//! share, §5.11), `lifecycle.rs` (the switch to the equilibrium solver, the lagging body, the
//! quasi-static levels) and `damage.rs` (run damage, through cracks, growth).

use crate::coupling::crack::SurfaceLabels;
use crate::coupling::embedding::Embedding;
use crate::pd::{AdrStats, PdBody, PdParams, Precrack, Residuals};
use crate::{Error, Result};

mod build;
mod corrector;
mod damage;
mod lifecycle;
mod loads;
mod solver;

use solver::SubSolver;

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
    /// The sub-solver, ADR or the region at equilibrium (`solver = "equilibrium"`,
    /// docs/physics.md §5.7), and whether the body lags it (written only when read:
    /// [`Substructure::sync`]).
    solver: SubSolver,
    /// An error of the last exchange (exchanges run in parallel; the model reports it).
    pub(crate) failure: Option<Error>,
}

impl Substructure {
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
}
