//! The run's events (docs/design.md §4.3): first bond failure, elastic limit, through-crack and
//! collapse, detected after every master step, and the stop test of [`Model::advance`].
//!
//! The elastic limit and the through-crack are the paper's ultimate elastic and ultimate plastic
//! loads (docs/physics.md §8.4); collapse is a run-away displacement against the linear
//! compliance of the first load, measured once when the model is built.

use super::{Model, StopAt};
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
    /// First particle with run damage ≥ crack_damage (the paper's ultimate elastic load).
    pub elastic_limit: Option<Event>,
    /// First through-the-section crack (the paper's ultimate plastic load).
    pub through_crack: Option<Event>,
    /// Run-away displacement.
    pub collapse: Option<Event>,
}

/// Steps between through-crack searches while bonds keep breaking.
pub(super) const THROUGH_CRACK_EVERY: u64 = 8;

impl Events {
    /// The stop test of [`Model::advance`]: whether the event named by `stop` has happened.
    /// `ThroughCrack` also stops at collapse, when that comes first.
    pub fn reached(&self, stop: StopAt) -> bool {
        match stop {
            StopAt::ThroughCrack => self.through_crack.is_some() || self.collapse.is_some(),
            StopAt::Collapse => self.collapse.is_some(),
            StopAt::MaxSteps => false,
        }
    }
}

/// Linear compliance of the first load, for collapse detection (before any removal): the static
/// solution K d = F of the load at step 0 (or at step 1 for a ramp from zero), |u_loaded / F|
/// (m/N); 0 without a load. The master's state is reset to rest afterwards.
pub(super) fn linear_compliance(master: &mut Master) -> Result<f64> {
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

impl Model {
    /// Record the events of master step `n`, in which `newly` bonds broke (docs/design.md §4.3);
    /// while bonds keep breaking, the through-crack is searched every `check_every`-th step
    /// (explicit: [`THROUGH_CRACK_EVERY`]; a quasi-static level: every level).
    pub(super) fn detect_events(&mut self, n: u64, newly: usize, check_every: u64) {
        let load = self.master.load_magnitude(n);
        let ev = Event { step: n, load };
        if newly > 0 {
            if self.events.first_failure.is_none() {
                self.events.first_failure = Some(ev);
            }
            let cd = self.options.crack_damage;
            // The elastic limit is detected at the step (damage only grows when bonds break).
            if self.events.elastic_limit.is_none()
                && self.any_substructure(|s| s.max_run_damage() >= cd)
            {
                self.events.elastic_limit = Some(ev);
            }
            self.crack_check_pending = true;
        }
        // The through-crack search (a flood fill) runs at most every THROUGH_CRACK_EVERY steps
        // while bonds break: a load resolution of a few increments, far below a record's.
        if self.crack_check_pending
            && self.events.elastic_limit.is_some()
            && self.events.through_crack.is_none()
            && (n % check_every.max(1) == 0 || newly == 0)
        {
            self.crack_check_pending = false;
            let cd = self.options.crack_damage;
            if self.any_substructure(|s| s.has_through_crack(cd)) {
                self.events.through_crack = Some(ev);
            }
        }
        if self.events.collapse.is_none() && self.compliance > 0.0 && load != 0.0 {
            let u = self.master.loaded_displacement().abs();
            if u > self.options.collapse_factor * self.compliance * load.abs() {
                self.events.collapse = Some(ev);
            }
        }
    }
}
