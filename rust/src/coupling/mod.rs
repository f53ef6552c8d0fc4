//! The coupling of the master and the PD substructures: embedded-node weights (Eqs. 11–13),
//! the force corrector (Eq. 15), and the coupled model for the methods `nsm`, `pdfem`, `fullpd`
//! and `fe` (docs/physics.md §5–6).

pub mod crack;
pub mod embedding;
pub mod model;
pub mod substructure;

pub use embedding::Embedding;
pub use model::{
    assign_owners, control_refusal, plane_refusal, scheme_refusal, Analysis, Collective, Event,
    Events, ExchangeStats, LevelStart, Method, Model, ModelOptions, Observation, Scheme, Solver,
    Stepping, StopAt,
};
pub use substructure::{AdrMode, PdLayout, Substructure};
