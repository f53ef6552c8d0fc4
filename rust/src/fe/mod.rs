//! The linear-elastic finite-element *master* model (docs/physics.md §4–5.2).
//!
//! - [`q4`]: stateless bilinear Q4 plane-stress element math (shape functions, K_e with 2×2 Gauss,
//!   lumped mass, strains, inverse isoparametric map).
//! - [`mesh`]: a validated counter-clockwise quad mesh with the geometric queries of the coupling.
//! - [`observation`]: an observation of the structure (a gauge, a deflection) as geometry, which
//!   can control the first load.
//! - [`master`]: the master model: element-by-element K·D, lumped M, loads, supports, and the
//!   central difference with mass-proportional damping (paper Eqs. 25–26).
//! - [`eigen`]: the largest eigenvalue of M⁻¹(K + X) by Lanczos (critical time step, alone or
//!   coupled, docs/physics.md §4.5, §5.6) and the first frequency (default damping, §5.2).
//! - [`direct`]: the master's static equilibrium by a sparse LLᵀ of assembled triplets (plates,
//!   prescribed DOFs, reactions): the quasi-static scheme's master solve (§5.8).
//! - [`solve`]: Jacobi-preconditioned CG on the free DOFs with the element-by-element K (the
//!   static solve of the collapse compliance, the inverse iteration of the first frequency).
//!
//! `fe` knows nothing of `pd` or `coupling` (docs/design.md §1).

pub mod direct;
pub mod eigen;
pub mod master;
pub mod mesh;
pub mod observation;
pub mod q4;
pub mod solve;

pub use master::{Control, LeadControl, LeadLoad, LoadKind, Master, NodalLoad};
pub use mesh::Mesh;
pub use observation::Observation;
pub use q4::{Elastic2d, Plane, Quad};
