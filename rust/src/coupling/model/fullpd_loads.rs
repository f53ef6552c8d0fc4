//! Full PD's loads on particles (docs/physics.md §5.11): the deck loads spread over the particles
//! within a horizon of their nodes and the held ones; what the model holds of full PD.

/// The particles a displacement-controlled load holds: the load (deck order), the held
/// component (0: x, 1: y), its sign (the load's direction along that axis) and the particles.
pub(super) struct HeldLoad {
    pub(super) load: usize,
    pub(super) comp: usize,
    pub(super) sign: f64,
    pub(super) particles: Vec<usize>,
}

/// Full-PD loading: each loaded master node's force spread over nearby free particles.
pub(super) struct FullPdLoads {
    /// (master node, particles within a horizon of it).
    pub(super) spread: Vec<(usize, Vec<usize>)>,
    /// The displacement-controlled loads' held particles.
    pub(super) held_loads: Vec<HeldLoad>,
    /// For every master node, particles around it (for the displayed master field).
    pub(super) around: Vec<Vec<usize>>,
    /// Particles of the body.
    pub(super) n_particles: usize,
}
