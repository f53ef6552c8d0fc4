//! The sub-solver of a substructure (docs/physics.md §5.4–5.7): ADR, or an equilibrium region,
//! and whether the body lags the master's D. A leaf of `substructure/`: its struct holds one.

use crate::pd::CondensedRegion;

/// How a substructure's body is brought to the state of a master step (docs/physics.md
/// §5.4–5.7), and whether the body lags it: `lagging` means the body's displacements are not yet
/// those of the master's D, and the next [`Substructure::sync`] writes them.
pub(super) enum SubSolver {
    /// Dynamic relaxation, [`AdrMode::relax`](super::AdrMode::relax) (docs/physics.md §5.4–5.5):
    /// the body is the solver's state. While `lagging` (the particle loads changed, or a
    /// quasi-static level moved D), the next sync prescribes the embedded particles and held
    /// components at the master's D.
    Adr {
        /// The embedded particles lag the master's D.
        lagging: bool,
    },
    /// Static equilibrium with the embedded nodes (`solver = "equilibrium"`, docs/physics.md
    /// §5.7): the region's condensed factor. While `lagging`, the body's free displacements
    /// lag the region's solution, written by the next sync.
    Equilibrium {
        /// The condensed region (boxed: it is large beside the ADR variant).
        region: Box<CondensedRegion>,
        /// The body lags the region's solution.
        lagging: bool,
    },
}

impl SubSolver {
    /// The region at equilibrium; None under ADR.
    pub(super) fn region(&self) -> Option<&CondensedRegion> {
        match self {
            SubSolver::Adr { .. } => None,
            SubSolver::Equilibrium { region, .. } => Some(region),
        }
    }

    /// The region at equilibrium, mutable; None under ADR.
    pub(super) fn region_mut(&mut self) -> Option<&mut CondensedRegion> {
        match self {
            SubSolver::Adr { .. } => None,
            SubSolver::Equilibrium { region, .. } => Some(region),
        }
    }

    /// Whether the body lags the solver (the next sync writes it).
    pub(super) fn is_lagging(&self) -> bool {
        match self {
            SubSolver::Adr { lagging } | SubSolver::Equilibrium { lagging, .. } => *lagging,
        }
    }

    /// Mark the body as lagging the solver.
    pub(super) fn lag(&mut self) {
        self.set_lagging(true);
    }

    /// Set whether the body lags the solver.
    pub(super) fn set_lagging(&mut self, value: bool) {
        match self {
            SubSolver::Adr { lagging } | SubSolver::Equilibrium { lagging, .. } => *lagging = value,
        }
    }
}
