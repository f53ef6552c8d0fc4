//! Bond-based peridynamic (PD) substructure engine (docs/physics.md §1–3, §5.3).
//!
//! - [`params`]: material, kernels (constant, conical, Huang), micromodulus in the areal
//!   convention (Option A of §1.3), volume and surface corrections, the stretches of the bond law
//!   (§1.4, §1.7); [`bond_law`]: the bond law with its failure parameters and the deck keys each
//!   law takes.
//! - [`particles`]: cell-centred particles over master elements plus the embedded/fixed collar.
//! - `stencil`: the half stencil of bond offsets; `adr_state`: what the relaxation keeps of a
//!   body between steps. Both are leaves, as are `bond_law`, `params`, `geometry` and `kernel`: nothing
//!   they use uses them back (`tests/test_rust_imports.py`).
//! - [`body`]: [`PdBody`]: the struct, its lattice and construction, accessors and inputs.
//!   Its jobs, one file each (docs/physics.md numbering):
//!   - `bonds`: the half stencil, the chunk-major bond index, the bond list with its pre-crack
//!     cuts (§1.3, §5.3, §8.2), finding and breaking single bonds;
//!   - `corrections`: the energy-method surface correction and bond factors (§2.2–2.3);
//!   - `forces`: the bond pass, chunked, parallel and deterministic (§1.1), and what is read
//!     from it; `kernel`: its vectorised inner loop and the bond layout;
//!   - `damage`: the break threshold, damage index, broken/pre-cut counts (§1.4–1.5);
//!   - `adr`: adaptive dynamic relaxation, paper Eqs. 19–22 (§3): fictitious density,
//!     damping estimate, velocity update, [`PdBody::iterate`];
//!   - `held`: held DOFs of free particles (supports and load points in PD, §5.11);
//!   - `linear`: the linearised bonds ([`LinearBonds`]) and the boundary stiffness (§5.6);
//!   - [`equilibrium`]: the linearised bonds assembled and factorised, static equilibrium of the
//!     free particles, the superelement G, S of §5.7 ([`EquilibriumSolver`]), and a region kept
//!     at equilibrium while bonds break: the exact failure watch, break and re-solve, rank-1
//!     updates of G and S, softening bonds by secants ([`CondensedRegion`]), one file per job;
//!   - `state`: [`PdState`], checkpoint and restore, adaptive start, transfer on growth.
//! - [`bench`](mod@bench): the bond-throughput benchmark of docs/design.md §4.1.
//!
//! `pd` knows nothing about the coupling or the master state.

mod adr;
mod adr_state;
pub mod bench;
pub mod body;
pub mod bond_law;
mod bonds;
mod corrections;
mod damage;
pub mod equilibrium;
mod forces;
mod geometry;
mod held;
mod kernel;
mod linear;
pub mod params;
pub mod particles;
mod state;
mod stencil;
#[cfg(test)]
mod test_util;

pub use adr::AdrStats;
pub use body::PdBody;
pub use bond_law::{BondLaw, BondLawKind, Failure, FailureKeys, KeyRefusal, Softening, StrengthOf};
pub use equilibrium::{
    Columns, CondensedRegion, CondensedStats, EquilibriumSolver, RegionLog, Residuals, Superelement,
};
pub use geometry::{Precrack, Quad};
pub use held::{HOLD_X, HOLD_Y};
pub use linear::{LinearBonds, SofteningMarks};
pub use params::{
    BondFactor, Kernel, NotchMode, PdParams, Role, SurfaceCorrection, SurfaceReference,
    VolumeCorrection,
};
pub use particles::{Host, ParticleSet};
pub use state::PdState;
