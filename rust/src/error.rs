//! The one error type of the core. Every variant maps to one Python exception
//! (`rust/src/python/`): user input never panics, it returns one of these.

/// Errors of the pdnsm core.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Invalid input (sizes, parameters, indices); the message names what is wrong.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A bad master mesh (degenerate or inverted element, bad connectivity).
    #[error("mesh error: {0}")]
    Mesh(String),
    /// A requested time step above the critical one.
    #[error("time step {given:.4e} s exceeds the critical step {critical:.4e} s ({what})")]
    TimeStep {
        /// The requested step (s).
        given: f64,
        /// The critical step (s).
        critical: f64,
        /// Which model the critical step belongs to.
        what: String,
    },
    /// A combination of options that is not supported, with the reason.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// The run became unstable (NaN/inf or unbounded growth).
    #[error("instability at step {step}: {message}")]
    Instability {
        /// Master step at which it was detected.
        step: u64,
        /// What blew up, where, and the likely cause.
        message: String,
    },
    /// A PD region that came apart (docs/physics.md §5.7): no free particle tied to a prescribed
    /// one, or a stiffness that no weak spring keeps positive definite. The quasi-static scheme
    /// ends its level there (a through-crack or a collapse); elsewhere it reaches the user as an
    /// instability.
    #[error("mechanism at step {step}: {message}")]
    Mechanism {
        /// Master step at which it was found (0 outside a run).
        step: u64,
        /// What came apart.
        message: String,
    },
    /// The paper-literal bond factor (`bond_factor = "paper"`) has no symmetric linearisation, so
    /// no equilibrium solve can use it; the message names the caller's way out.
    #[error("unsupported: {0}")]
    NoSymmetricLinearisation(String),
    /// Interrupted by a signal between chunks.
    #[error("interrupted")]
    Interrupted,
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, Error>;
