//! pdnsm: bond-based peridynamics (PD) coupled with the numerical substructure method (NSM).
//!
//! A coarse linear-elastic Q4 *master* model ([`fe`]) carries the whole structure; cracking regions
//! are replaced by PD *substructures* ([`pd`]) joined to the master through embedded PD nodes in
//! auxiliary elements ([`coupling`]). Equations follow `docs/physics.md` and Sun, Li, Gu & Ou (CMES).
#![warn(missing_docs)]
// Index loops over several parallel arrays are the clearest form of the numerical kernels here.
#![allow(clippy::needless_range_loop)]

pub mod coupling;
pub mod deck_keys;
pub mod error;
pub mod fe;
#[cfg(feature = "mpi")]
pub mod mpi;
pub mod par;
pub mod pd;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
