//! The model's events as they happen (docs/design.md §4.3): first failure, elastic limit,
//! through-crack, collapse, peak and load drop, found after every step or level; the types are
//! `events.rs`'s.

use super::{Event, Model};
impl Model {
    /// The load of step `n` as the run reports it (docs/physics.md §5.9): the first load's
    /// magnitude under force control, its reaction under displacement control (the reaction
    /// of the last step, or of the last quasi-static level).
    pub(super) fn load_of_step(&self, n: u64) -> f64 {
        if self.master.is_displacement_controlled() {
            self.master.reactions()[0]
        } else if self.master.is_observation_controlled() {
            self.master.controlled_force()
        } else {
            self.master.load_magnitude(n)
        }
    }

    /// Whether the run follows a path past its peak (displacement or observation control):
    /// it has a peak and a load drop.
    pub(super) fn has_peak(&self) -> bool {
        self.master.is_displacement_controlled() || self.master.is_observation_controlled()
    }

    /// The peak of a displacement-controlled run: the largest reaction in magnitude so far.
    fn detect_peak(&mut self, ev: Event) {
        if self
            .events
            .peak
            .is_none_or(|p| ev.load.abs() > p.load.abs())
        {
            self.events.peak = Some(ev);
            self.events.peak_kinetic_energy_ratio = self.kinetic_energy_ratio();
        }
    }

    /// How dynamic the present state is (docs/physics.md §5.12): the master's kinetic energy
    /// (its physical masses; the loader's prescribed DOFs left out) over the work of the loads
    /// so far. PD at equilibrium has no mass and ADR's masses are fictitious, so neither counts;
    /// None in the quasi-static scheme (a static state), for full PD (whose only masses are
    /// ADR's) and before the loads have done work.
    fn kinetic_energy_ratio(&self) -> Option<f64> {
        if self.is_quasistatic() || self.options.analysis.method() == super::Method::FullPd {
            return None;
        }
        let w = self.external_work;
        (w > 0.0).then(|| self.master.kinetic_energy() / w)
    }

    /// Record the events of master step `n`, in which `newly` bonds broke (docs/design.md §4.3);
    /// while bonds keep breaking, the through-crack is searched every `check_every`-th step
    /// (explicit: [`THROUGH_CRACK_EVERY`]; a quasi-static level: every level).
    ///
    /// `event_load`, when given, is the load the events of this step carry instead of the
    /// step's own (a quasi-static level under displacement control: the reaction of the last
    /// equilibrium before the level, docs/physics.md §5.9); the peak and the load drop always
    /// use the step's own load.
    pub(super) fn detect_events(
        &mut self,
        n: u64,
        newly: usize,
        check_every: u64,
        event_load: Option<f64>,
    ) {
        let load = self.load_of_step(n);
        if self.has_peak() {
            self.detect_peak(Event { step: n, load });
        }
        let ev = Event {
            step: n,
            load: event_load.unwrap_or(load),
        };
        if self.events.first_softening.is_none()
            && self.subs.iter().any(|s| s.body().params().softening())
            && (newly > 0 || self.any_substructure(|s| s.body().any_bond_softened()))
        {
            self.events.first_softening = Some(ev);
        }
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
        if self.events.load_drop.is_none()
            && self.events.first_failure.is_some()
            && self.events.peak.is_some_and(|p| {
                p.step < n && load.abs() < self.options.stop_fraction * p.load.abs()
            })
        {
            self.events.load_drop = Some(Event { step: n, load });
        }
        if self.events.collapse.is_none() && self.compliance > 0.0 && load != 0.0 {
            let u = self.loaded_displacement().abs();
            if u > self.options.collapse_factor * self.compliance * load.abs() {
                self.events.collapse = Some(ev);
            }
        }
    }
}
