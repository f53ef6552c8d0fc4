//! The one level loop of the quasi-static scheme and its hooks (module docs of `quasistatic`,
//! docs/physics.md §5.8): what differs between the master with its superelements and full PD's
//! body with its load columns.

use super::{
    came_apart, is_mechanism, secant_not_converged, LevelEnd, MECHANISM_FACTOR,
    THROUGH_CHECK_ROUNDS,
};
use crate::coupling::model::events::Event;
use crate::coupling::model::Model;
use crate::pd::equilibrium::{SECANT_MAX_ROUNDS, SECANT_TOL};
use crate::{Error, Result};

/// What a quasi-static level solves (module docs): what differs between the methods in the one
/// level loop, [`Model::level`].
pub(super) enum Level {
    /// NSM and PD-FEM: the master with every substructure's superelement.
    Master(MasterLevel),
    /// Full PD: the body's region with its load columns.
    FullPd(FullPdLevel),
}

/// A level of the master (NSM, PD-FEM).
pub(super) struct MasterLevel {
    /// The master's D at the round's equilibrium.
    pub(super) d: Vec<f64>,
    /// Zero velocities of the master's state.
    pub(super) zero: Vec<f64>,
    /// The loaded displacement beyond which the master ran away ([`MECHANISM_FACTOR`]).
    pub(super) limit: f64,
    /// The last equilibrium before a run-away: D and the reactions.
    pub(super) last_good: Option<(Vec<f64>, Vec<f64>)>,
    /// Whether the master ran away (or came apart) in the level.
    pub(super) ran_away: bool,
    /// With `pause_at_collar`: the growth candidates at the level's start.
    pub(super) reached: Option<Vec<usize>>,
    /// The load the level's events carry under displacement control.
    pub(super) before: Option<f64>,
}

/// A level of full PD.
pub(super) struct FullPdLevel {
    /// The magnitudes of the load columns.
    pub(super) lam: Vec<f64>,
    /// The loads whose magnitude the level solves for ([`Model::fullpd_unknowns`]).
    pub(super) unknowns: Vec<usize>,
}

/// One round of breaks or secant changes over a level's regions.
#[derive(Default)]
pub(super) struct Round {
    /// Bonds broken in the round.
    pub(super) broken: usize,
    /// Whether any bond's secant rose or any bond broke.
    pub(super) changed: bool,
    /// The largest relative rise of a softening bond's stretch.
    pub(super) largest: f64,
    /// Whether a region came apart.
    pub(super) apart: bool,
}

impl Round {
    pub(super) fn add(&mut self, broken: usize, changed: bool, largest: f64) {
        self.broken += broken;
        self.changed |= changed;
        self.largest = self.largest.max(largest);
    }
}

impl Model {
    /// The one level loop of the quasi-static scheme (module docs), for every method: solve the
    /// level's equilibrium at the damage so far ([`Model::level_solve`]), then either one secant
    /// round of the softening bonds at it (docs/physics.md §1.7: until no largest stretch rises)
    /// or break the bonds within `break_fraction` of the most critical one, and again, until no
    /// bond exceeds its limit. The loop stops within the level at the through-crack (checked
    /// every [`THROUGH_CHECK_ROUNDS`] rounds), at collapse (the system came apart, or more than a
    /// quarter of the bonds broke in the level) and, with `pause_at_collar`, when damage reaches
    /// a new collar (docs/physics.md §5.8, "Growth within a level"). `level` holds what differs
    /// between the master with its superelements and full PD's body with its load columns; `n`
    /// is the step whose load the level carries; `solved`: the level's first equilibrium is
    /// already solved (a self-sized level's try, [`Model::sized_level`]). Returns the bonds
    /// broken and how it ended.
    pub(super) fn level(
        &mut self,
        level: &mut Level,
        n: u64,
        solved: bool,
    ) -> Result<(usize, LevelEnd)> {
        let bf = self.options.break_fraction;
        let total: usize = self.subs.iter().map(|s| s.body().n_bonds()).sum();
        let softening = self.subs.iter().any(|s| s.body().params().softening());
        let (mut newly, mut rounds) = (0, 0);
        let mut solved = solved;
        let end = loop {
            if !std::mem::take(&mut solved) {
                if let Some(end) = self.level_solve(level, n)? {
                    break end;
                }
            }
            if softening {
                let round = self.level_soften(level)?;
                newly += round.broken;
                if round.apart {
                    break self.level_apart(level);
                }
                if self.level_paused(level) {
                    break self.level_settled(level);
                }
                if !round.changed || round.largest <= SECANT_TOL {
                    break self.level_settled(level);
                }
                rounds += 1;
                if rounds > SECANT_MAX_ROUNDS {
                    if self.levels.is_some() {
                        // self-sized levels: the controller cuts the level back
                        return Ok((newly, LevelEnd::NotConverged));
                    }
                    return Err(secant_not_converged(n));
                }
                if rounds % THROUGH_CHECK_ROUNDS == 0 && newly > 0 && self.any_through_crack() {
                    self.level_settle(level)?;
                    break LevelEnd::ThroughCrack;
                }
                continue;
            }
            let rmax = self.level_max_ratio(level);
            if rmax.is_nan() {
                return Err(Error::Instability {
                    step: n,
                    message: "quasi-static level: a non-finite bond stretch".into(),
                });
            }
            if rmax < 1.0 {
                break self.level_settled(level);
            }
            let round = self.level_break(level, (1.0 - bf) * rmax)?;
            newly += round.broken;
            if round.apart {
                break self.level_apart(level);
            }
            if self.level_paused(level) {
                break self.level_settled(level);
            }
            rounds += 1;
            if 4 * newly > total {
                break self.level_overbroken(level);
            }
            if rounds % THROUGH_CHECK_ROUNDS == 0 && self.any_through_crack() {
                self.level_through(level, n)?;
                break LevelEnd::ThroughCrack;
            }
        };
        self.level_finish(level, n, newly)?;
        Ok((newly, end))
    }

    /// Self-sized levels: the stretches of every region's bonds at the level's start (the
    /// bodies at the last equilibrium), for [`Model::level_reach`].
    pub(super) fn level_start_stretches(&self) -> Vec<Option<Vec<f64>>> {
        self.subs
            .iter()
            .map(|s| s.level_start_stretches())
            .collect()
    }

    /// Self-sized levels (docs/physics.md §5.8): (α, rise) from `start` to the level's first
    /// solve, over every region ([`CondensedRegion::reach`](crate::pd::CondensedRegion::reach)):
    /// the fraction of the level at which the first bond reaches s0, and the largest rise of a
    /// bond's stretch.
    pub(super) fn level_reach(&self, level: &Level, start: &[Option<Vec<f64>>]) -> (f64, f64) {
        let (mut alpha, mut rise) = (f64::INFINITY, 0.0f64);
        for (s, st) in self.subs.iter().zip(start) {
            let Some(st) = st else { continue };
            let (a, r) = match level {
                Level::Master(lv) => s.level_reach(st, &lv.d),
                Level::FullPd(lv) => s
                    .region()
                    .map_or((f64::INFINITY, 0.0), |r| r.reach(st, &lv.lam)),
            };
            alpha = alpha.min(a);
            rise = rise.max(r);
        }
        (alpha, rise)
    }

    /// A level of NSM or PD-FEM at the load of step `n`; `before`: the load the level's events
    /// carry under displacement control ([`Model::quasistatic_level`]).
    pub(super) fn master_level(&self, n: u64, before: Option<f64>) -> Level {
        let load = self.master.load_magnitude(n).abs();
        // Growth within a level: the auxiliary elements already reached by damage when the
        // level starts (the policy could not take them); a round that reaches another pauses.
        let pause = self.options.pause_at_collar;
        Level::Master(MasterLevel {
            d: Vec::new(),
            zero: vec![0.0; self.master.n_dofs()],
            limit: MECHANISM_FACTOR * self.compliance * load,
            last_good: None,
            ran_away: false,
            reached: pause.then(|| self.growth_candidates()),
            before,
        })
    }

    /// The level's equilibrium at the damage so far: the master's D (with the superelements; its
    /// state and reactions set), or full PD's unknown column magnitudes. `Some(end)` if the
    /// level ends here: the system came apart (no positive definite factor).
    ///
    /// A run-away displacement of the master (above [`MECHANISM_FACTOR`] × its linear value: a
    /// mechanism) means the structure cannot carry the level's load: the level goes on
    /// breaking, as the independent reference does, until the crack runs through the section
    /// (or the system is no longer positive definite, or no bond exceeds s0), and the state kept
    /// is the last equilibrium before the run-away, marked collapsed ([`Model::level_finish`]).
    pub(super) fn level_solve(&mut self, level: &mut Level, n: u64) -> Result<Option<LevelEnd>> {
        match level {
            Level::Master(lv) => {
                let Some((d, reactions)) = self.level_equilibrium(n)? else {
                    lv.ran_away = true;
                    return Ok(Some(self.separated_end(true)));
                };
                self.master.set_state(&d, &lv.zero, n + 1)?;
                self.master.set_reactions(&reactions)?;
                if !lv.ran_away
                    && self.compliance > 0.0
                    && self.loaded_displacement().abs() > lv.limit
                {
                    lv.ran_away = true;
                }
                if !lv.ran_away {
                    lv.last_good = Some((d.clone(), reactions));
                }
                lv.d = d;
                Ok(None)
            }
            Level::FullPd(lv) => {
                if !lv.unknowns.is_empty() {
                    // The plates' displacements and the controlled force at this factor.
                    match self.fullpd_solve_unknowns(n, &lv.unknowns, &mut lv.lam) {
                        Ok(()) => {}
                        Err(e) if is_mechanism(&e) => return Ok(Some(self.level_apart(level))),
                        Err(e) => return Err(e),
                    }
                }
                Ok(None)
            }
        }
    }

    /// One secant round of the softening bonds of every region at the level's equilibrium
    /// (docs/physics.md §1.7).
    pub(super) fn level_soften(&mut self, level: &mut Level) -> Result<Round> {
        let mut round = Round::default();
        match level {
            Level::Master(lv) => {
                for s in &mut self.subs {
                    match s.level_soften(&lv.d) {
                        Ok((r, b, l)) => round.add(b, r + b > 0, l),
                        Err(e) if is_mechanism(&e) => round.apart = true,
                        Err(e) => return Err(e),
                    }
                }
            }
            Level::FullPd(lv) => {
                let (body, region) = self.subs[0].body_and_region();
                let region = region.expect("full PD quasi-static region");
                match region.soften(body, &lv.lam) {
                    // one region: its own largest rise (not folded from 0 as over several)
                    Ok((r, b, l)) => {
                        (round.broken, round.changed, round.largest) = (b, r + b > 0, l)
                    }
                    Err(e) if is_mechanism(&e) => round.apart = true,
                    Err(e) => return Err(e),
                }
            }
        }
        Ok(round)
    }

    /// The largest ratio of a bond's stretch to its limit at the level's equilibrium.
    pub(super) fn level_max_ratio(&self, level: &Level) -> f64 {
        match level {
            Level::Master(lv) => self
                .subs
                .iter()
                .map(|s| s.level_ratio(&lv.d))
                .fold(f64::NEG_INFINITY, f64::max),
            Level::FullPd(lv) => self.subs[0]
                .region()
                .expect("full PD quasi-static region")
                .max_ratio(&lv.lam),
        }
    }

    /// Break every bond whose ratio reaches `cut` at the level's equilibrium, and re-solve the
    /// regions (docs/physics.md §5.7).
    pub(super) fn level_break(&mut self, level: &mut Level, cut: f64) -> Result<Round> {
        let mut round = Round::default();
        match level {
            Level::Master(lv) => {
                for s in &mut self.subs {
                    match s.level_break(&lv.d, cut) {
                        Ok(k) => round.broken += k,
                        // A region that no weak spring holds together any more: it came apart.
                        Err(e) if is_mechanism(&e) => round.apart = true,
                        Err(e) => return Err(e),
                    }
                }
            }
            Level::FullPd(lv) => {
                let (body, region) = self.subs[0].body_and_region();
                let region = region.expect("full PD quasi-static region");
                match region.break_above(body, &lv.lam, cut) {
                    Ok(k) => round.broken += k,
                    // No free particle is tied to the clamp any more, or no weak spring holds
                    // the body together: it came apart.
                    Err(e) if is_mechanism(&e) => round.apart = true,
                    Err(e) => return Err(e),
                }
            }
        }
        Ok(round)
    }

    /// Whether the level pauses at a new collar (adaptive NSM with `pause_at_collar`).
    pub(super) fn level_paused(&self, level: &Level) -> bool {
        match level {
            Level::Master(MasterLevel {
                reached: Some(reached),
                ..
            }) => self.reached_new_collar(reached),
            _ => false,
        }
    }

    /// How a level ends that stops breaking (no bond over its limit, or no secant change), or
    /// pauses at a collar: converged unless the master ran away on the way; full PD's body is
    /// written at the level's magnitudes.
    pub(super) fn level_settled(&mut self, level: &mut Level) -> LevelEnd {
        match level {
            Level::Master(lv) => self.settled_end(lv.ran_away),
            Level::FullPd(lv) => {
                self.write_fullpd(&lv.lam);
                LevelEnd::Converged
            }
        }
    }

    /// How a level ends whose system came apart (a region no weak spring holds, a plate or a
    /// gauge that no longer responds): at the through-crack if the crack runs through the
    /// section, else a collapse.
    pub(super) fn level_apart(&self, level: &mut Level) -> LevelEnd {
        match level {
            Level::Master(lv) => {
                lv.ran_away = true;
                self.separated_end(true)
            }
            Level::FullPd(_) => came_apart(&self.subs[0], self.options.crack_damage),
        }
    }

    /// How a level ends in which more than a quarter of the bonds broke.
    pub(super) fn level_overbroken(&mut self, level: &mut Level) -> LevelEnd {
        match level {
            Level::Master(lv) => {
                lv.ran_away = true;
                self.separated_end(false)
            }
            Level::FullPd(lv) => {
                self.write_fullpd(&lv.lam);
                LevelEnd::Collapse
            }
        }
    }

    /// The state of a softening level that ends at the through-crack, the one a restart
    /// rebuilds: every region on a fresh factor of its secants.
    pub(super) fn level_settle(&mut self, level: &mut Level) -> Result<()> {
        for s in &mut self.subs {
            match s.level_settle() {
                Ok(()) => {}
                Err(e) if is_mechanism(&e) => {}
                Err(e) => return Err(e),
            }
        }
        if let Level::FullPd(lv) = level {
            self.write_fullpd(&lv.lam);
        }
        Ok(())
    }

    /// The state of a brittle level that ends at the through-crack: the equilibrium with the
    /// bonds broken so far.
    pub(super) fn level_through(&mut self, level: &mut Level, n: u64) -> Result<()> {
        match level {
            Level::Master(lv) => {
                if !lv.ran_away {
                    match self.level_equilibrium(n)? {
                        Some((d, r)) => {
                            self.master.set_state(&d, &lv.zero, n + 1)?;
                            self.master.set_reactions(&r)?;
                            lv.last_good = Some((d, r));
                        }
                        None => lv.ran_away = true,
                    }
                }
            }
            Level::FullPd(lv) => self.write_fullpd(&lv.lam),
        }
        Ok(())
    }

    /// After a level's loop: the master that ran away goes back to its last equilibrium, marked
    /// collapsed, and every body is written at the level's equilibrium (a level without breaks
    /// would otherwise leave them at the last level that broke a bond); full PD's reactions,
    /// forces and displayed field.
    pub(super) fn level_finish(&mut self, level: &mut Level, n: u64, newly: usize) -> Result<()> {
        let to = n + 1;
        match level {
            Level::Master(lv) => {
                if lv.ran_away {
                    if let Some((d, r)) = &lv.last_good {
                        self.master.set_state(d, &lv.zero, to)?;
                        self.master.set_reactions(r)?;
                    }
                    let ev = Event {
                        step: n,
                        load: lv.before.unwrap_or_else(|| self.load_of_step(n)),
                    };
                    self.events.collapse.get_or_insert(ev);
                }
                for s in &mut self.subs {
                    s.mark_dirty();
                }
                self.sync_substructures();
            }
            Level::FullPd(lv) => {
                self.subs[0].newly_broken = newly;
                if self.master.is_displacement_controlled() {
                    let held = crate::pd::equilibrium::linear_held_reactions(self.subs[0].body())?;
                    self.set_fullpd_reactions(&held)?;
                }
                if !lv.unknowns.is_empty() {
                    let force = self.fullpd_force_of(&lv.lam);
                    self.subs[0].body_mut().set_external_forces(&force)?;
                }
                self.display_fullpd_field(to)?;
            }
        }
        Ok(())
    }

    /// Full PD's body written at the region's solution for the magnitudes `lam`.
    pub(super) fn write_fullpd(&mut self, lam: &[f64]) {
        let (body, region) = self.subs[0].body_and_region();
        region
            .expect("full PD quasi-static region")
            .write(body, lam);
    }

    /// Whether damage has reached the collar of an auxiliary element that `reached` (the
    /// candidates at the level's start) does not hold: the crack has run into the linear
    /// elements' side of a PD region, and the level pauses there for the run loop to grow the
    /// region and solve the level again ([`Model::resolve_level`]; docs/physics.md §5.8,
    /// "Growth within a level"). Without the pause the crack would go on within the level
    /// along the PD–FE boundary, which it cannot cross: a path drawn by the region's shape.
    pub(super) fn reached_new_collar(&self, reached: &[usize]) -> bool {
        self.growth_candidates()
            .iter()
            .any(|e| reached.binary_search(e).is_err())
    }

    /// How a level ends that stops breaking (no bond over its limit), or pauses at a collar
    /// (the state the last equilibrium, before the round whose breaks reached it, those breaks
    /// kept; the level is solved again once the region has grown): converged, unless it ran
    /// away on the way.
    pub(super) fn settled_end(&self, ran_away: bool) -> LevelEnd {
        if ran_away {
            self.separated_end(false)
        } else {
            LevelEnd::Converged
        }
    }

    /// How a level ends when the structure came apart: at its through-crack if the crack runs
    /// through the section (the flood fill of the explicit scheme), or if the master lost its
    /// last load path (`singular`: no positive definite system) while cracked particles exist:
    /// then the cracks are what separated it, e.g. a block debonded all along a clamped face,
    /// whose first particles keep a damage just below `crack_damage`. Else a collapse.
    pub(super) fn separated_end(&self, singular: bool) -> LevelEnd {
        let cd = self.options.crack_damage;
        let cracked = self.subs.iter().any(|s| s.max_run_damage() >= cd);
        if self.any_through_crack() || (singular && cracked) {
            LevelEnd::ThroughCrack
        } else {
            LevelEnd::Collapse
        }
    }

    pub(super) fn any_through_crack(&self) -> bool {
        let cd = self.options.crack_damage;
        self.subs.iter().any(|s| s.has_through_crack(cd))
    }
}
