//! The master step of NSM and PD-FEM (docs/design.md §2, docs/physics.md §5.4).
//!
//! One master step n → n+1: (1) every substructure, in parallel, receives D^n (no delay,
//! docs/physics.md §5.6) and returns Σ Nᵀ f (+ K_s D_s for NSM); (2) the contributions are summed in
//! substructure order (fixed order: results do not depend on the thread count); (3) the master's
//! central-difference update with F + F~ (Eqs. 25–26).
//!
//! The one place where the step calls the substructures is [`Model::substructure_phase`]: a
//! substructure solver (today: ADR iterations, [`AdrMode`]) is chosen there and nowhere else.

use super::{Method, Model, StopAt, ENERGY_CHECK_EVERY};
use crate::coupling::substructure::{AdrMode, Substructure};
use crate::Error;
use crate::Result;

/// The master's assembly of all force correctors into its right-hand side (the F + F~ of paper
/// Eq. 16, docs/physics.md §5.4 step 3): rhs += Σ_s F~_s, each substructure's corrector (Eq. 15)
/// on its own master nodes, summed in
/// substructure order so that the result does not depend on the thread count. Returns the
/// bonds broken in this step over all substructures.
fn assemble_correctors(rhs: &mut [f64], subs: &[Substructure]) -> usize {
    let mut newly = 0;
    for s in subs {
        let (nodes, f) = s.contribution();
        for (k, &node) in nodes.iter().enumerate() {
            rhs[2 * node] += f[2 * k];
            rhs[2 * node + 1] += f[2 * k + 1];
        }
        newly += s.newly_broken;
    }
    newly
}

impl Model {
    /// Advance one master step (docs/physics.md §5.4); the substructures' bodies are then up to
    /// date (`Model::sync_substructures`). In the quasi-static scheme: a level of one step.
    pub fn step(&mut self) -> Result<()> {
        if self.is_quasistatic() {
            return self.advance(1, StopAt::MaxSteps).map(|_| ());
        }
        self.refresh_owners()?;
        let r = self.step_inner();
        self.sync_substructures();
        let g = self.gather_substructures();
        r.and(g)
    }

    /// One master step without writing the equilibrium solutions into the bodies.
    fn step_inner(&mut self) -> Result<()> {
        let n = self.master.step_count();
        self.feedback_step(n)?;
        self.master.external_force(n, &mut self.fext);
        self.set_particle_loads(n)?;
        let newly = if self.options.analysis.method() == Method::FullPd {
            self.step_fullpd(n)?
        } else {
            self.step_master(n)?
        };
        self.time += self.dt;
        self.broken_total += newly;
        self.detect_events(n, newly, super::events::THROUGH_CRACK_EVERY, None);
        if n % 64 == 0 {
            self.check_finite(n)?;
        }
        if n % ENERGY_CHECK_EVERY == 0 {
            self.check_energy(n)?;
        }
        Ok(())
    }

    /// Steps 2–4 of docs/physics.md §5.4 for NSM, PD-FEM and fe, with F^n already in `fext`: the
    /// substructure phase, the assembly of the correctors into F_m^n = F^n + F~^n, and the
    /// master's central-difference update (Eqs. 25–26). Returns the bonds broken.
    fn step_master(&mut self, n: u64) -> Result<usize> {
        self.rhs.copy_from_slice(&self.fext);
        let mut newly = 0;
        if !self.subs.is_empty() {
            self.substructure_phase();
            self.exchange_step(n);
            if let Some(e) = self.subs.iter_mut().find_map(|s| s.take_failure()) {
                return Err(match e {
                    Error::Instability { message, .. } => Error::Instability { step: n, message },
                    Error::Mechanism { message, .. } => Error::Mechanism { step: n, message },
                    e => e,
                });
            }
            newly = assemble_correctors(&mut self.rhs, &self.subs);
            self.check_corrector_finite(n)?;
        }
        self.master.step(self.dt, self.alpha, &self.rhs);
        self.accumulate_external_work();
        Ok(newly)
    }

    /// docs/physics.md §5.4 step 2, every substructure in parallel: its embedded nodes receive
    /// D^n, its PD body is brought to equilibrium (`solver = "equilibrium"`) or relaxed by the
    /// options' [`AdrMode`] ([`Substructure::exchange`]), and it forms its corrector F~_s (with
    /// K_s D_s for NSM, without for PD-FEM). In the verification mode (`linear_substructures`) it
    /// answers with its own linear response instead.
    fn substructure_phase(&mut self) {
        let with_ks = self.options.analysis.method() == Method::Nsm;
        let adr: AdrMode = self.options.adr;
        let bf = self.options.break_fraction;
        let linear = self.options.linear_substructures;
        let master = &self.master;
        let d = master.d();
        let answer = |s: &mut Substructure| {
            if linear {
                s.exchange_linear(d, master)
            } else {
                s.exchange(d, master, with_ks, adr, bf)
            }
        };
        if !self.dist.active() {
            let subs = &mut self.subs;
            self.team.install(|| crate::par::for_each_mut(subs, answer));
            return;
        }
        // Distributed (issue 15): this rank's substructures only.
        let dist = &self.dist;
        let mut mine: Vec<&mut Substructure> = (self.subs.iter_mut().enumerate())
            .filter_map(|(k, s)| dist.owns(k).then_some(s))
            .collect();
        self.team
            .install(|| crate::par::for_each_mut(&mut mine, |s| answer(s)));
    }

    /// With at least as many substructures as threads, the parallel phase already keeps every
    /// thread busy: nested parallelism inside the bodies would only add hand-offs.
    pub(super) fn balance_parallelism(&mut self) {
        let serial = self.subs.len() >= self.team.threads().max(1) && self.subs.len() > 1;
        for s in &mut self.subs {
            s.body_mut().set_serial(serial);
        }
    }

    /// Advance up to `n` steps; stop early at the event named by `stop`. Returns the steps done.
    ///
    /// The whole chunk runs with the model's team current, so that the per-step parallel phase
    /// does not pay a cross-thread hand-off.
    /// The substructures' bodies are up to date on return, also after an error.
    pub fn advance(&mut self, n: u64, stop: StopAt) -> Result<u64> {
        if self.is_quasistatic() {
            let r = self.advance_quasistatic(n, stop);
            self.sync_substructures();
            return r;
        }
        self.refresh_owners()?;
        let team = std::sync::Arc::clone(&self.team);
        let r = team.install(|| self.advance_on_team(n, stop));
        self.sync_substructures();
        let g = self.gather_substructures();
        r.and_then(|done| g.map(|_| done))
    }

    /// Write every equilibrium substructure's solution at the current D into its body (the
    /// bodies lag between reads, docs/physics.md §5.7): after [`Model::advance`] and
    /// [`Model::step`], and before a state transfer.
    pub(super) fn sync_substructures(&mut self) {
        let d = self.master.d();
        for s in &mut self.subs {
            s.sync(d);
        }
    }

    fn advance_on_team(&mut self, n: u64, stop: StopAt) -> Result<u64> {
        for k in 0..n {
            self.step_inner()?;
            if self.events.reached(stop) {
                return Ok(k + 1);
            }
        }
        Ok(n)
    }
}
