//! An observation of the structure (deck `[[observe]]`, docs/physics.md §5.9–5.10): a gauge's
//! change of length or a point's displacement along a direction, as geometry. It is a type of
//! the master's because it can control the master's first load ([`LeadControl`]); the coupled
//! model reads its value from whichever field holds its points (`coupling/model/observe.rs`).
//!
//! [`LeadControl`]: super::master::LeadControl

/// An observation that can control the first load (docs/physics.md §5.10): a gauge's change of
/// length, or a point's displacement along a direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Observation {
    /// |to + u_to − from − u_from| − |to − from| (m): a CMOD, a clip gauge.
    Gauge {
        /// First point (m).
        from: [f64; 2],
        /// Second point (m).
        to: [f64; 2],
    },
    /// u(at) · direction (m), the direction normalised: a deflection.
    Deflection {
        /// The point (m).
        at: [f64; 2],
        /// The direction (non-zero).
        direction: [f64; 2],
    },
}
