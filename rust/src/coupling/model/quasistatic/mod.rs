//! The quasi-static scheme (`analysis.scheme = "quasistatic"`, docs/physics.md §5.8): static
//! equilibrium of the whole model at load levels, bonds broken and re-solved at each level.
//!
//! A level ends at every multiple of `level_steps` master steps (the deck's `record_every`) and at
//! the end of the steps asked for, and carries the load the explicit run applies in its last step
//! before it, so that records mean what they mean in explicit runs and the same `max_steps` covers
//! the same load range. At a level:
//!
//! - **NSM and PD-FEM**: the master's non-replaced elements plus every substructure's
//!   superelement S (docs/physics.md §5.7) are solved for D (K − K_s + Σ S) D = F on the free
//!   DOFs (a sparse LLᵀ of the master, faer); every substructure's bonds are evaluated at its
//!   D_b; the most critical ones, over all substructures, break (`break_fraction`); the master is
//!   solved again at the same load, until no bond exceeds s0;
//! - **full PD**: the body's region has one load column per deck load (u_f = G λ, λ the loads'
//!   magnitudes); the same loop without a master.
//!
//! The loop stops within the level at the through-crack (checked every 5 rounds, as the
//! independent reference `pdnsm_rs.quasistatic` does) and at collapse: the master or the body
//! turns into a mechanism (no positive definite factor), or more than a quarter of the bonds of a
//! level's substructures broke in the level.

mod controller;
mod fullpd;
mod level;
mod master;
mod sized;

pub use controller::{LevelController, LevelReport, Verdict};

use super::events::Event;
use super::{Method, Model, StopAt};
use crate::pd::equilibrium::SECANT_MAX_ROUNDS;
use crate::{Error, Result};

/// Rounds of breaking between two through-crack searches within a level.
const THROUGH_CHECK_ROUNDS: usize = 5;

/// A loaded displacement above this × its linear value within a level: the structure hangs on
/// the weak springs alone (1e-10 of the bond stiffness, docs/physics.md §5.7), a mechanism. A
/// cracked but intact structure stays orders of magnitude below; the deck's `collapse_factor`
/// is applied after the level, as in the explicit scheme.
const MECHANISM_FACTOR: f64 = 1e4;

/// Why a level's loop ended.
enum LevelEnd {
    /// No bond exceeds s0 at the level's equilibrium.
    Converged,
    /// The crack runs through the section (the state is the equilibrium with the damage so far).
    ThroughCrack,
    /// The model turned into a mechanism, or broke apart.
    Collapse,
    /// Self-sized levels: the secant rounds did not converge (the controller cuts the level
    /// back; the state is to be discarded).
    NotConverged,
}

/// Whether `e` says that a PD region came apart ([`Error::Mechanism`]): no free particle tied to
/// a prescribed one, a stiffness that no weak spring keeps positive definite, or a plate or gauge
/// that no longer responds.
fn is_mechanism(e: &Error) -> bool {
    matches!(e, Error::Mechanism { .. })
}

/// The error of a level whose softening bonds' secant iteration did not converge.
fn secant_not_converged(step: u64) -> Error {
    Error::Instability {
        step,
        message: format!(
            "quasi-static level: the secant iteration of softening bonds did not converge in \
             {SECANT_MAX_ROUNDS} rounds"
        ),
    }
}

/// How full PD's level ends when its body came apart (no free particle tied to a support, or
/// no weak spring holds it): at the through-crack if the crack runs through the section (its
/// ultimate load), else a collapse.
fn came_apart(sub: &crate::coupling::Substructure, crack_damage: f64) -> LevelEnd {
    if sub.has_through_crack(crack_damage) {
        LevelEnd::ThroughCrack
    } else {
        LevelEnd::Collapse
    }
}

impl Model {
    /// Whether the model runs the quasi-static scheme.
    pub fn is_quasistatic(&self) -> bool {
        self.options.analysis.is_quasistatic()
    }

    /// Advance by `n` master steps in load levels (module docs); stop at `stop`. Returns the
    /// steps done (up to the level at which `stop` was reached).
    pub(in crate::coupling::model) fn advance_quasistatic(
        &mut self,
        n: u64,
        stop: StopAt,
    ) -> Result<u64> {
        let start = self.master.step_count();
        let end = start + n;
        if self.levels.is_some() {
            let mut c = start;
            while c < end {
                c += self.advance_level(end)?;
                if self.events.reached(stop) {
                    break;
                }
            }
            return Ok(c - start);
        }
        let every = self.options.level_steps.max(1);
        let mut c = start;
        while c < end {
            let t = ((c / every + 1) * every).min(end);
            self.quasistatic_level(c, t)?;
            c = t;
            if self.events.reached(stop) {
                break;
            }
        }
        Ok(c - start)
    }

    /// Solve the last level again, from where its first solve left it (the quasi-static scheme,
    /// after substructures were created or grown at that level: adaptive NSM, docs/physics.md
    /// §5.8 "Growth within a level"). The level's first solve let a crack run only as far as
    /// the PD regions went: damage that reached a collar stopped at the linear elements
    /// beyond, which a crack cannot enter. With the grown regions the level's equilibrium goes
    /// on from that state (its breaks kept) until no bond exceeds its limit, so that the level's
    /// record is the equilibrium of the model that continues, whenever the policy grew it. The
    /// peak and the level's start load are those before the level ([`Events::level_start`](super::Events::level_start)):
    /// a first solve held by the linear elements must not stand as the peak. Returns the
    /// bonds broken by the new solve.
    pub fn resolve_level(&mut self) -> Result<usize> {
        if !self.is_quasistatic() {
            return Err(Error::Unsupported(
                "a level can be solved again only in the quasi-static scheme".into(),
            ));
        }
        let to = self.master.step_count();
        let Some(start) = self.events.level_start.filter(|_| to > 0) else {
            // no level solved yet: the first level solves with the regions as they are
            return Ok(0);
        };
        self.events.peak = start.peak;
        let before = self.broken_total;
        self.quasistatic_level_from(to, to, start.load)?;
        Ok(self.broken_total - before)
    }

    /// One level from step `from` to step `to`: the load of step `to − 1`.
    ///
    /// Under displacement control the events found in the level carry the reaction of the last
    /// equilibrium before it (docs/physics.md §5.9), the load the structure carried when they
    /// happened: its own reaction is the one after the level's breaks.
    fn quasistatic_level(&mut self, from: u64, to: u64) -> Result<()> {
        let before = self.has_peak().then(|| self.load_of_step(to - 1));
        self.events.level_start = Some(super::LevelStart {
            peak: self.events.peak,
            load: before,
        });
        self.quasistatic_level_from(from, to, before)
    }

    /// [`Model::quasistatic_level`] with the load its events carry (`before`, displacement or
    /// observation control) given: a level solved again keeps the load it started from.
    fn quasistatic_level_from(&mut self, from: u64, to: u64, before: Option<f64>) -> Result<()> {
        let n = to - 1;
        let mut level = self.prepare_level(n, before)?;
        let (newly, end) = self.level(&mut level, n, false)?;
        self.level_ended(from, to, before, newly, end)
    }

    /// A level at the load of step `n`: the loads of step `n` on the master and the particles,
    /// and what the level solves ([`Level`]); `before` the load its events carry.
    fn prepare_level(&mut self, n: u64, before: Option<f64>) -> Result<level::Level> {
        self.master.external_force(n, &mut self.fext);
        self.set_particle_loads(n)?;
        Ok(if self.options.analysis.method() == Method::FullPd {
            self.fullpd_level(n)?
        } else {
            self.master_level(n, before)
        })
    }

    /// After a level from step `from` to `to` that broke `newly` bonds and ended as `end`: the
    /// simulated time, the counts, the events.
    fn level_ended(
        &mut self,
        from: u64,
        to: u64,
        before: Option<f64>,
        newly: usize,
        end: LevelEnd,
    ) -> Result<()> {
        let n = to - 1;
        self.time += (to - from) as f64 * self.dt;
        self.broken_total += newly;
        let ev = Event {
            step: n,
            load: before.unwrap_or_else(|| self.load_of_step(n)),
        };
        match end {
            LevelEnd::Collapse => {
                self.events.collapse.get_or_insert(ev);
            }
            LevelEnd::ThroughCrack => {
                self.events.through_crack.get_or_insert(ev);
            }
            LevelEnd::Converged => {}
            LevelEnd::NotConverged => return Err(secant_not_converged(n)),
        }
        self.detect_events(n, newly, 1, before);
        if let LevelEnd::ThroughCrack = end {
            // detect_events sets the elastic limit first (a through-crack is cracked).
            self.events.elastic_limit.get_or_insert(ev);
        }
        self.check_finite(n)?;
        Ok(())
    }
}
