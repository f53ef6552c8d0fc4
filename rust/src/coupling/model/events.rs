//! The run's events (docs/design.md §4.3): first bond softening (softening laws), first bond
//! failure, elastic limit, through-crack and collapse, detected after every master step, and the
//! stop test of [`Model::advance`].
//!
//! The elastic limit and the through-crack are the paper's ultimate elastic and ultimate plastic
//! loads (docs/physics.md §8.4); collapse is a run-away displacement against the linear
//! compliance of the first load, measured once when the model is built.

use super::StopAt;
use crate::fe::master::Master;
use crate::fe::solve::static_solve;
use crate::Result;

/// An event of the run: master step and applied load (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// Master step at which it was detected.
    pub step: u64,
    /// Applied load at that step (N).
    pub load: f64,
}

/// The run's events (docs/design.md §4.3).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Events {
    /// First bond failure beyond the pre-cracks.
    pub first_failure: Option<Event>,
    /// Softening bond laws: the first bond past its elastic limit s0 (docs/physics.md §1.7), the
    /// onset of the process zone. None for brittle bonds.
    pub first_softening: Option<Event>,
    /// First particle with run damage ≥ crack_damage (the paper's ultimate elastic load).
    pub elastic_limit: Option<Event>,
    /// First through-the-section crack (the paper's ultimate plastic load).
    pub through_crack: Option<Event>,
    /// Run-away displacement.
    pub collapse: Option<Event>,
    /// Displacement control: the largest reaction so far (the peak load).
    pub peak: Option<Event>,
    /// The explicit scheme under displacement or observation control: how dynamic the state was
    /// at the peak's step, the master's kinetic energy over the work of the loads so far
    /// (docs/physics.md §5.12; [`Model::peak_kinetic_energy_ratio`](super::Model::peak_kinetic_energy_ratio)).
    /// None in the quasi-static scheme (a static state) and for full PD (no physical mass).
    pub peak_kinetic_energy_ratio: Option<f64>,
    /// Displacement control: the first step after the peak, once bonds broke, whose reaction is
    /// below `stop_fraction` × the peak (docs/physics.md §5.9).
    pub load_drop: Option<Event>,
    /// The quasi-static scheme: the peak and the load before the last level was solved, which
    /// [`Model::resolve_level`](super::Model::resolve_level) restores before it solves that level again (the peak must be the
    /// level's final equilibrium, not its first solve; docs/physics.md §5.8).
    pub level_start: Option<LevelStart>,
}

/// What the last quasi-static level started from (see [`Events::level_start`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelStart {
    /// The peak before the level.
    pub peak: Option<Event>,
    /// The load before the level (displacement or observation control: the reaction of the
    /// last equilibrium; the load its events carry).
    pub load: Option<f64>,
}

/// Steps between through-crack searches while bonds keep breaking.
pub(super) const THROUGH_CRACK_EVERY: u64 = 8;

impl Events {
    /// The stop test of [`Model::advance`](super::Model::advance): whether the event named by `stop` has happened.
    /// `ThroughCrack` also stops at collapse, when that comes first.
    pub fn reached(&self, stop: StopAt) -> bool {
        match stop {
            StopAt::ThroughCrack => self.through_crack.is_some() || self.collapse.is_some(),
            StopAt::Collapse => self.collapse.is_some(),
            StopAt::LoadDrop => self.load_drop.is_some(),
            StopAt::MaxSteps => false,
        }
    }
}

/// Linear compliance of the first load, for collapse detection (before any removal): the static
/// solution K d = F of the load at step 0 (or at step 1 for a ramp from zero), |u_loaded / F|
/// (m/N); 0 without a load, and 0 when the first load prescribes a displacement (no run-away
/// can happen). The master's state is reset to rest afterwards.
pub(super) fn linear_compliance(master: &mut Master) -> Result<f64> {
    if master.is_displacement_controlled() || master.is_observation_controlled() {
        return Ok(0.0);
    }
    let n = master.n_dofs();
    let mut f = vec![0.0; n];
    let (step, mag) = if master.load_magnitude(0) != 0.0 {
        (0, master.load_magnitude(0))
    } else {
        (1, master.load_magnitude(1))
    };
    Ok(if mag != 0.0 {
        master.external_force(step, &mut f);
        let d = static_solve(master, &f);
        let zero = vec![0.0; n];
        master.set_state(&d, &zero, 0)?;
        let u = master.loaded_displacement();
        master.set_state(&zero, &zero, 0)?;
        (u / mag).abs()
    } else {
        0.0
    })
}
