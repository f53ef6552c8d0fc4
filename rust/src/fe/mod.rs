//! The linear-elastic finite-element *master* model (PHYSICS.md §4–5.2).
//!
//! - [`q4`]: stateless bilinear Q4 plane-stress element math (shape functions, K_e with 2×2 Gauss,
//!   lumped mass, strains, inverse isoparametric map).
//! - [`mesh`]: a validated counter-clockwise quad mesh with the geometric queries of the coupling.
//! - [`master`]: the master model: element-by-element K·D, lumped M, central difference with
//!   mass-proportional damping (paper Eqs. 25–26), critical step and first frequency.
//!
//! `fe` knows nothing of `pd` or `coupling` (DESIGN.md §1).

pub mod master;
pub mod mesh;
pub mod q4;

pub use master::{LoadKind, Master, NodalLoad};
pub use mesh::Mesh;
pub use q4::{PlaneStress, Quad};
