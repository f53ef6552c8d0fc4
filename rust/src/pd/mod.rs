//! Bond-based peridynamic (PD) substructure engine (PHYSICS.md §1–3, §5.3).
//!
//! - [`params`]: material, kernels (constant, conical, Huang), micromodulus in the areal
//!   convention (Option A of §1.3), volume and surface corrections, failure (§1.4).
//! - [`particles`]: cell-centred particles over master elements plus the embedded/fixed collar.
//! - [`body`]: [`PdBody`], bonds, the energy-method surface correction, damage, ADR (§3).
//! - [`bench`]: the bond-throughput benchmark of DESIGN.md §4.1.
//!
//! `pd` knows nothing about the coupling or the master state.

pub mod bench;
pub mod body;
mod geometry;
mod kernel;
pub mod params;
pub mod particles;

pub use body::{AdrStats, LinearBonds, PdBody, PdState};
pub use geometry::{Precrack, Quad};
pub use params::{
    BondFactor, Failure, Kernel, NotchMode, PdParams, Role, SurfaceCorrection, SurfaceReference,
    VolumeCorrection,
};
pub use particles::{Host, ParticleSet};
