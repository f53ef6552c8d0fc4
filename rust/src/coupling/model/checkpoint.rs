//! Checkpoint and restart (issue 7): [`ModelState`], the complete mutable state of a coupled
//! model, taken by [`Model::state`] and put back by [`Model::restore`] on a model built from the
//! same deck, so that a resumed run continues bit for bit.

use super::{Events, Method, Model};
use crate::coupling::substructure::Substructure;
use crate::pd::{PdState, RegionLog};
use crate::{Error, Result};

/// State of one substructure in a [`ModelState`].
#[derive(Debug, Clone, PartialEq)]
pub struct SubstructureState {
    /// Replaced master elements (sorted): the substructure is rebuilt from them.
    pub elements: Vec<usize>,
    /// The PD body's mutable state (displacements, ADR velocities and forces, broken bonds).
    pub body: PdState,
    /// Pre-cut bond pairs (a consistency check: a rebuilt body must have the same ones).
    pub precut: Vec<[usize; 2]>,
    /// Equilibrium solver: the bonds broken since the region's last factorisation, in order
    /// (replayed on restore so that the region is bit for bit the run's, docs/physics.md §5.7);
    /// empty under ADR.
    pub equilibrium_log: RegionLog,
}

/// The complete mutable state of a coupled model: with the deck that built the model, enough to
/// continue a run bit for bit (checkpoint/restart, issue 7).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelState {
    /// Master step n of D^n.
    pub step: u64,
    /// Master displacements D^n (2 per node).
    pub displacements: Vec<f64>,
    /// Master velocities Ḋ^{n−1/2}.
    pub velocities: Vec<f64>,
    /// Time step in use (s).
    pub time_step: f64,
    /// Critical step of the coupled model at the last change of the substructures (s).
    pub critical_time_step: f64,
    /// Work of the external loads so far (J).
    pub external_work: f64,
    /// Simulated time so far (s).
    pub time: f64,
    /// Events so far.
    pub events: Events,
    /// The loads' reactions of the last step (N; 0 for force loads), deck order.
    pub reactions: Vec<f64>,
    /// The force of an observation-controlled first load (N; 0 otherwise).
    pub controlled_force: f64,
    /// The explicit observation feedback's static compliance c (m/N; 0 without a feedback, or
    /// from a checkpoint that has none: solved afresh), docs/physics.md §5.10.
    pub control_compliance: f64,
    /// Bonds broken so far (sum of per-step counts).
    pub broken_total: usize,
    /// A through-crack search is pending.
    pub crack_check_pending: bool,
    /// The substructures, in model order.
    pub substructures: Vec<SubstructureState>,
    /// The quasi-static scheme's self-sized levels: the size of the next level (steps; 0 while
    /// it reaches the next bond's limit), docs/physics.md §5.8; None with fixed levels.
    pub level_size: Option<f64>,
}

impl Model {
    /// The complete mutable state, for a checkpoint (see [`ModelState`]).
    pub fn state(&self) -> ModelState {
        ModelState {
            step: self.master.step_count(),
            displacements: self.master.d().to_vec(),
            velocities: self.master.v().to_vec(),
            time_step: self.dt,
            critical_time_step: self.dt_critical,
            external_work: self.external_work,
            time: self.time,
            events: self.events.clone(),
            reactions: self.master.reactions().to_vec(),
            controlled_force: self.master.controlled_force(),
            control_compliance: self.feedback_compliance(),
            broken_total: self.broken_total,
            crack_check_pending: self.crack_check_pending,
            substructures: self
                .subs
                .iter()
                .map(|s| SubstructureState {
                    elements: s.elements().to_vec(),
                    body: s.body().state_vectors(),
                    precut: s.body().precut_pairs(),
                    equilibrium_log: match self.dist.stale_log(s.elements()) {
                        Some(log) => log.clone(),
                        None => s
                            .region()
                            .map_or_else(RegionLog::default, |r| r.update_log()),
                    },
                })
                .collect(),
            level_size: self.levels.map(|c| c.size()),
        }
    }

    /// Restore a state taken by [`Model::state`] from a model built from the same input: the
    /// substructures are rebuilt from their element lists (in the same order) and their PD
    /// states restored; the time step in use is the checkpoint's (not recomputed, since the
    /// coupled critical step depends on the bonds alive when it was computed). Errors found
    /// before any substructure is touched (sizes, non-finite values, element ids) leave the
    /// model unchanged; a later one (a mismatching rebuilt body) may leave it half-restored:
    /// rebuild the model then.
    pub fn restore(&mut self, s: &ModelState) -> Result<()> {
        let n_dofs = self.master.n_dofs();
        let n_el = self.master.mesh().n_elements();
        if s.displacements.len() != n_dofs || s.velocities.len() != n_dofs {
            return Err(Error::InvalidInput(format!(
                "checkpoint: the master has {n_dofs} DOFs, the state has {} displacements and {} velocities",
                s.displacements.len(),
                s.velocities.len()
            )));
        }
        if let Some(i) = s
            .displacements
            .iter()
            .chain(&s.velocities)
            .position(|v| !v.is_finite())
        {
            return Err(Error::InvalidInput(format!(
                "checkpoint: master state entry {i} is not finite"
            )));
        }
        for (what, v) in [
            ("time_step", s.time_step),
            ("critical_time_step", s.critical_time_step),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::InvalidInput(format!(
                    "checkpoint: {what} must be a positive number, got {v}"
                )));
            }
        }
        if !(s.external_work.is_finite()) {
            return Err(Error::InvalidInput(
                "checkpoint: external_work is not finite".into(),
            ));
        }
        // Σ Δt over `step` steps: zero exactly when no step was taken, positive otherwise.
        if !(s.time.is_finite() && s.time >= 0.0 && (s.time > 0.0) == (s.step > 0)) {
            return Err(Error::InvalidInput(format!(
                "checkpoint: time {} s does not fit step {} (it must be 0 at step 0 and positive after)",
                s.time, s.step
            )));
        }
        match (self.levels.is_some(), s.level_size) {
            (true, None) => {
                return Err(Error::InvalidInput(
                    "checkpoint: written with fixed quasi-static levels (before self-sized \
                     levels, or with record_every), and this deck has self-sized levels \
                     (analysis.levels): rerun from the start, or state analysis.levels = \
                     \"fixed\" with the record_every of that run"
                        .into(),
                ))
            }
            (false, Some(_)) => {
                return Err(Error::InvalidInput(
                    "checkpoint: written with self-sized quasi-static levels, and this deck has \
                     fixed levels (analysis.levels): rerun from the start"
                        .into(),
                ))
            }
            (true, Some(v)) if !(v.is_finite() && v >= 0.0) => {
                return Err(Error::InvalidInput(format!(
                    "checkpoint: level_size must be a number >= 0, got {v}"
                )))
            }
            _ => {}
        }
        // Rebuild (or reuse) the substructures.
        let mut subs: Vec<Substructure> = Vec::with_capacity(s.substructures.len());
        let mut replaced = vec![false; n_el];
        let current: Vec<Vec<usize>> = self.subs.iter().map(|x| x.elements().to_vec()).collect();
        match self.options.analysis.method() {
            Method::Fe if !s.substructures.is_empty() => {
                return Err(Error::InvalidInput(
                    "checkpoint: the state has PD substructures but the method is fe".into(),
                ))
            }
            Method::PdFem | Method::FullPd => {
                let given: Vec<&Vec<usize>> = s.substructures.iter().map(|x| &x.elements).collect();
                if given.len() != current.len() || given.iter().zip(&current).any(|(a, b)| *a != b)
                {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: method {} has fixed PD regions, and the state's differ",
                        self.options.analysis.method().name()
                    )));
                }
            }
            _ => {}
        }
        let mut seen = vec![false; n_el];
        for (k, st) in s.substructures.iter().enumerate() {
            if st.elements.is_empty() {
                return Err(Error::InvalidInput(format!(
                    "checkpoint: substructure {k} has no elements"
                )));
            }
            for &e in &st.elements {
                if e >= n_el {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: substructure {k} names element {e} (the mesh has {n_el})"
                    )));
                }
                if seen[e] {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: element {e} is in two substructures"
                    )));
                }
                seen[e] = true;
            }
        }
        let mut reuse: Vec<Option<Substructure>> = std::mem::take(&mut self.subs)
            .into_iter()
            .map(Some)
            .collect();
        let result = (|| -> Result<()> {
            for (k, st) in s.substructures.iter().enumerate() {
                let mut sub = match current.iter().position(|c| *c == st.elements) {
                    Some(i) if reuse[i].is_some() => reuse[i].take().expect("checked"),
                    _ => {
                        if self.options.analysis.method() != Method::Nsm {
                            return Err(Error::InvalidInput(format!(
                                "checkpoint: substructure {k} does not match the model"
                            )));
                        }
                        if self.layout.is_none() {
                            return Err(Error::InvalidInput(
                                "checkpoint: the model has no PD layout".into(),
                            ));
                        }
                        self.build_substructure(&st.elements)?
                    }
                };
                if sub.elements() != st.elements.as_slice() {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: substructure {k}'s elements are not sorted and unique"
                    )));
                }
                let mut precut = sub.body().precut_pairs();
                let mut want = st.precut.clone();
                precut.sort_unstable();
                want.sort_unstable();
                if precut != want {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: substructure {k} has {} pre-cut bonds, the state {}: the pre-cracks changed",
                        precut.len(),
                        want.len()
                    )));
                }
                sub.body_mut().restore_state(&st.body)?;
                sub.drop_region();
                self.equip(&mut sub, Some(&st.equilibrium_log))?;
                let fullpd_qs =
                    self.options.analysis.method() == Method::FullPd && self.is_quasistatic();
                if sub.region().is_none() && !fullpd_qs && !st.equilibrium_log.is_empty() {
                    return Err(Error::InvalidInput(format!(
                        "checkpoint: substructure {k} has an equilibrium log but the model's solver is {}",
                        self.options.analysis.solver().map_or("none", |s| s.name())
                    )));
                }
                for &e in sub.elements() {
                    replaced[e] = true;
                }
                subs.push(sub);
            }
            Ok(())
        })();
        if let Err(e) = result {
            // Keep every substructure we still have (the model stays usable but may mix old
            // and restored states): the caller should rebuild it from the deck.
            self.subs = subs;
            self.subs.extend(reuse.into_iter().flatten());
            self.subs.sort_by_key(|s| s.elements()[0]);
            return Err(e);
        }
        self.subs = subs;
        if self.options.analysis.method() == Method::FullPd {
            let log = s.substructures.first().map(|x| &x.equilibrium_log);
            self.equip_fullpd(log)?;
        }
        if self.options.analysis.method() == Method::Nsm {
            self.replaced = replaced;
        }
        self.route_forces_to_particles()?;
        self.master
            .set_state(&s.displacements, &s.velocities, s.step)?;
        if !s.reactions.is_empty() {
            self.master.set_reactions(&s.reactions)?;
        }
        self.master.set_controlled_force(s.controlled_force)?;
        // The forces shared by PD particles of the last step (docs/physics.md §5.11).
        self.set_particle_loads(s.step.saturating_sub(1))?;
        let d = self.master.d().to_vec();
        for sub in &mut self.subs {
            sub.reset_load_work(&d);
        }
        self.restore_feedback(s.control_compliance)?;
        self.dt = s.time_step;
        self.dt_critical = s.critical_time_step;
        self.external_work = s.external_work;
        self.time = s.time;
        self.events = s.events.clone();
        self.broken_total = s.broken_total;
        self.crack_check_pending = s.crack_check_pending;
        self.dist.forget();
        if let (Some(c), Some(v)) = (self.levels.as_mut(), s.level_size) {
            c.set_size(v);
        }
        Ok(())
    }
}
