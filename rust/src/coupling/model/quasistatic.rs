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

use faer::linalg::solvers::Solve;
use faer::Mat;

use super::events::Event;
use super::{Method, Model, StopAt};
use crate::pd::equilibrium::{Columns, SECANT_MAX_ROUNDS, SECANT_TOL};
use crate::pd::CondensedRegion;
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
}

/// What a quasi-static level solves (module docs): what differs between the methods in the one
/// level loop, [`Model::level`].
enum Level {
    /// NSM and PD-FEM: the master with every substructure's superelement.
    Master(MasterLevel),
    /// Full PD: the body's region with its load columns.
    FullPd(FullPdLevel),
}

/// A level of the master (NSM, PD-FEM).
struct MasterLevel {
    /// The master's D at the round's equilibrium.
    d: Vec<f64>,
    /// Zero velocities of the master's state.
    zero: Vec<f64>,
    /// The loaded displacement beyond which the master ran away ([`MECHANISM_FACTOR`]).
    limit: f64,
    /// The last equilibrium before a run-away: D and the reactions.
    last_good: Option<(Vec<f64>, Vec<f64>)>,
    /// Whether the master ran away (or came apart) in the level.
    ran_away: bool,
    /// With `pause_at_collar`: the growth candidates at the level's start.
    reached: Option<Vec<usize>>,
    /// The load the level's events carry under displacement control.
    before: Option<f64>,
}

/// A level of full PD.
struct FullPdLevel {
    /// The magnitudes of the load columns.
    lam: Vec<f64>,
    /// The loads whose magnitude the level solves for ([`Model::fullpd_unknowns`]).
    unknowns: Vec<usize>,
}

/// One round of breaks or secant changes over a level's regions.
#[derive(Default)]
struct Round {
    /// Bonds broken in the round.
    broken: usize,
    /// Whether any bond's secant rose or any bond broke.
    changed: bool,
    /// The largest relative rise of a softening bond's stretch.
    largest: f64,
    /// Whether a region came apart.
    apart: bool,
}

impl Round {
    fn add(&mut self, broken: usize, changed: bool, largest: f64) {
        self.broken += broken;
        self.changed |= changed;
        self.largest = self.largest.max(largest);
    }
}

/// x of the small dense system a x = b (full PD's unknown column magnitudes: a plate's
/// displacement, the controlled force) by faer's LU with partial pivoting; None if it is
/// singular (a pivot below 1e-14 of the largest entry of `a`) or x is not finite.
fn solve_small(a: &Mat<f64>, b: &[f64]) -> Option<Vec<f64>> {
    let m = b.len();
    let scale = (0..m)
        .flat_map(|i| (0..m).map(move |j| (i, j)))
        .fold(0.0f64, |s, (i, j)| s.max(a[(i, j)].abs()));
    let lu = a.partial_piv_lu();
    let u = lu.U();
    if (0..m).any(|k| {
        let pivot = u[(k, k)].abs();
        pivot.is_nan() || pivot <= 1e-14 * scale
    }) {
        return None;
    }
    let x = lu.solve(Mat::from_fn(m, 1, |i, _| b[i]));
    let x: Vec<f64> = (0..m).map(|i| x[(i, 0)]).collect();
    x.iter().all(|v| v.is_finite()).then_some(x)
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
        self.options.scheme == super::Scheme::Quasistatic
    }

    /// Advance by `n` master steps in load levels (module docs); stop at `stop`. Returns the
    /// steps done (up to the level at which `stop` was reached).
    pub(super) fn advance_quasistatic(&mut self, n: u64, stop: StopAt) -> Result<u64> {
        let start = self.master.step_count();
        let end = start + n;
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
        self.master.external_force(n, &mut self.fext);
        self.set_particle_loads(n)?;
        let mut level = if self.options.method == Method::FullPd {
            self.fullpd_level(n)?
        } else {
            self.master_level(n, before)
        };
        let (newly, end) = self.level(&mut level, n)?;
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
        }
        self.detect_events(n, newly, 1, before);
        if let LevelEnd::ThroughCrack = end {
            // detect_events sets the elastic limit first (a through-crack is cracked).
            self.events.elastic_limit.get_or_insert(ev);
        }
        self.check_finite(n)?;
        Ok(())
    }

    /// The one level loop of the quasi-static scheme (module docs), for every method: solve the
    /// level's equilibrium at the damage so far ([`Model::level_solve`]), then either one secant
    /// round of the softening bonds at it (docs/physics.md §1.7: until no largest stretch rises)
    /// or break the bonds within `break_fraction` of the most critical one, and again, until no
    /// bond exceeds its limit. The loop stops within the level at the through-crack (checked
    /// every [`THROUGH_CHECK_ROUNDS`] rounds), at collapse (the system came apart, or more than a
    /// quarter of the bonds broke in the level) and, with `pause_at_collar`, when damage reaches
    /// a new collar (docs/physics.md §5.8, "Growth within a level"). `level` holds what differs
    /// between the master with its superelements and full PD's body with its load columns; `n`
    /// is the step whose load the level carries. Returns the bonds broken and how it ended.
    fn level(&mut self, level: &mut Level, n: u64) -> Result<(usize, LevelEnd)> {
        let bf = self.options.break_fraction;
        let total: usize = self.subs.iter().map(|s| s.body().n_bonds()).sum();
        let softening = self.subs.iter().any(|s| s.body().params().softening());
        let (mut newly, mut rounds) = (0, 0);
        let end = loop {
            if let Some(end) = self.level_solve(level, n)? {
                break end;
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

    /// A level of NSM or PD-FEM at the load of step `n`; `before`: the load the level's events
    /// carry under displacement control ([`Model::quasistatic_level`]).
    fn master_level(&self, n: u64, before: Option<f64>) -> Level {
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

    /// A level of full PD at the load of step `n`: the magnitudes of its load columns, the
    /// unknown ones (plates, the controlled load) starting from 0 at every level (affine
    /// constraints: one Newton step; the same start after a restart, so the same bits), and the
    /// body's external forces at them.
    fn fullpd_level(&mut self, n: u64) -> Result<Level> {
        let mut lam = self.master.load_magnitudes(n);
        let unknowns = self.fullpd_unknowns();
        for &k in &unknowns {
            lam[k] = 0.0;
        }
        let force = self.fullpd_force_of(&lam);
        self.subs[0].body_mut().set_external_forces(&force)?;
        Ok(Level::FullPd(FullPdLevel { lam, unknowns }))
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
    fn level_solve(&mut self, level: &mut Level, n: u64) -> Result<Option<LevelEnd>> {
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
    fn level_soften(&mut self, level: &mut Level) -> Result<Round> {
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
    fn level_max_ratio(&self, level: &Level) -> f64 {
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
    fn level_break(&mut self, level: &mut Level, cut: f64) -> Result<Round> {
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
    fn level_paused(&self, level: &Level) -> bool {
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
    fn level_settled(&mut self, level: &mut Level) -> LevelEnd {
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
    fn level_apart(&self, level: &mut Level) -> LevelEnd {
        match level {
            Level::Master(lv) => {
                lv.ran_away = true;
                self.separated_end(true)
            }
            Level::FullPd(_) => came_apart(&self.subs[0], self.options.crack_damage),
        }
    }

    /// How a level ends in which more than a quarter of the bonds broke.
    fn level_overbroken(&mut self, level: &mut Level) -> LevelEnd {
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
    fn level_settle(&mut self, level: &mut Level) -> Result<()> {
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
    fn level_through(&mut self, level: &mut Level, n: u64) -> Result<()> {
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
    fn level_finish(&mut self, level: &mut Level, n: u64, newly: usize) -> Result<()> {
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
    fn write_fullpd(&mut self, lam: &[f64]) {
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
    fn reached_new_collar(&self, reached: &[usize]) -> bool {
        self.growth_candidates()
            .iter()
            .any(|e| reached.binary_search(e).is_err())
    }

    /// How a level ends that stops breaking (no bond over its limit), or pauses at a collar
    /// (the state the last equilibrium, before the round whose breaks reached it, those breaks
    /// kept; the level is solved again once the region has grown): converged, unless it ran
    /// away on the way.
    fn settled_end(&self, ran_away: bool) -> LevelEnd {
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
    fn separated_end(&self, singular: bool) -> LevelEnd {
        let cd = self.options.crack_damage;
        let cracked = self.subs.iter().any(|s| s.max_run_damage() >= cd);
        if self.any_through_crack() || (singular && cracked) {
            LevelEnd::ThroughCrack
        } else {
            LevelEnd::Collapse
        }
    }

    fn any_through_crack(&self) -> bool {
        let cd = self.options.crack_damage;
        self.subs.iter().any(|s| s.has_through_crack(cd))
    }

    /// D of (K − K_s + Σ S) D = F^n on the free DOFs (module docs), F^n in `fext`, with the
    /// prescribed DOFs at their values of step `n` moved to the right-hand side
    /// (docs/physics.md §5.9), and the loads' reactions R = Σ_p sign·(K D − F^n)_p; None if the
    /// system is not positive definite (a mechanism: the structure came apart). DOFs without
    /// stiffness (nodes of replaced elements only, which no embedded particle follows) stay at 0.
    fn master_equilibrium(&self, n: u64) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        self.master_solve(n, true, None)
    }

    /// The equilibrium of a level at the load of step `n`: [`Model::master_equilibrium`], or
    /// under observation control [`Model::controlled_equilibrium`].
    fn level_equilibrium(&mut self, n: u64) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        if self.master.is_observation_controlled() {
            self.controlled_equilibrium(n)
        } else {
            self.master_equilibrium(n)
        }
    }

    /// Control by an observation (docs/physics.md §5.10), an arc-length-type solve: the force λ
    /// of the first load is the unknown, and the constraint is that the observation equals the
    /// load's ramp at step `n`. With one factor, D0 solves every other load (and the prescribed
    /// displacements) with λ = 0 and D1 the first load at unit force; the observation of
    /// D0 + λ D1 is affine in λ to second order in the displacements, so λ follows from the
    /// slope, corrected until the constraint holds to 1e-12. Returns D = D0 + λ D1 and the
    /// reactions, with the master's controlled force set to λ; None for a mechanism.
    fn controlled_equilibrium(&mut self, n: u64) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        let Some(obs) = self.options.observation else {
            return Err(Error::InvalidInput(
                "an observation-controlled load without its observation".into(),
            ));
        };
        let target = self.master.load_magnitude(n);
        self.master.set_controlled_force(0.0)?;
        self.master.external_force(n, &mut self.fext);
        self.set_particle_loads(n)?;
        let Some((d0, r0)) = self.master_solve(n, true, None)? else {
            return Ok(None);
        };
        // The controlled load at unit force: its share on master nodes, and the share that PD
        // particles carry (docs/physics.md §5.11).
        let unit = self.master.unit_force(0);
        let others = std::mem::replace(&mut self.fext, unit);
        let one = self.master_solve(n, false, Some(0));
        self.fext = others;
        let Some((d1, r1)) = one? else {
            return Ok(None);
        };
        let combine =
            |lam: f64| -> Vec<f64> { d0.iter().zip(&d1).map(|(a, b)| a + lam * b).collect() };
        let o0 = self.observe_state(&d0, &obs)?;
        self.set_controlled_particle_loads(n, 1.0)?;
        let slope = self.observe_state(&combine(1.0), &obs)? - o0;
        if !(slope.is_finite() && slope != 0.0) {
            return Err(Error::Instability {
                step: n,
                message: format!(
                    "observation control: the observation does not respond to the controlled \
                     load (slope {slope:e} m/N)"
                ),
            });
        }
        let (mut lam, mut o) = (0.0, o0);
        for _ in 0..4 {
            lam += (target - o) / slope;
            self.set_controlled_particle_loads(n, lam)?;
            o = self.observe_state(&combine(lam), &obs)?;
            if (o - target).abs() <= 1e-12 * target.abs().max(f64::MIN_POSITIVE) {
                break;
            }
        }
        self.set_controlled_particle_loads(n, lam)?;
        self.master.external_force(n, &mut self.fext);
        let r: Vec<f64> = r0.iter().zip(&r1).map(|(a, b)| a + lam * b).collect();
        Ok(Some((combine(lam), r)))
    }

    /// The controlled force at `lam` (N), also on the PD particles that share it.
    fn set_controlled_particle_loads(&mut self, n: u64, lam: f64) -> Result<()> {
        self.master.set_controlled_force(lam)?;
        self.set_particle_loads(n)
    }

    /// The observation `obs` with the master at `d` and the bodies written at it.
    fn observe_state(&mut self, d: &[f64], obs: &super::Observation) -> Result<f64> {
        let zero = vec![0.0; d.len()];
        let step = self.master.step_count();
        self.master.set_state(d, &zero, step)?;
        for s in &mut self.subs {
            s.mark_dirty();
        }
        self.sync_substructures();
        self.observe(obs)
    }

    /// [`Model::master_equilibrium`] with the prescribed displacements of step `n` and the
    /// forces shared by PD particles at their magnitudes or, if not `prescribed`, with both at
    /// zero (the response to the loads in `fext` alone) but for load `unit`'s shares on PD
    /// particles at unit magnitude (the unit response of a controlled load).
    pub(super) fn master_solve(
        &self,
        n: u64,
        prescribed: bool,
        unit: Option<usize>,
    ) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        let mut entries = crate::fe::direct::element_triplets(&self.master, &self.replaced);
        // The loads in fext and, if `prescribed`, the forces shared by PD particles, carried to
        // the nodes by their regions (−S_el λ, docs/physics.md §5.11).
        let mut f = self.fext.clone();
        for s in &self.subs {
            let Some(region) = s.region() else { continue };
            let (nodes, _) = s.contribution();
            let dof = |k: usize| 2 * nodes[k / 2] + k % 2;
            let nc = 2 * nodes.len();
            let lam: Vec<f64> = match (prescribed, unit) {
                (true, _) => s.particle_loads().1.to_vec(),
                (false, Some(k)) => s.unit_magnitudes(k),
                (false, None) => Vec::new(),
            };
            if lam.iter().any(|&v| v != 0.0) {
                let mut cols = vec![0.0; nc];
                cols.extend_from_slice(&lam);
                let mut fl = vec![0.0; nc];
                region.add_boundary_forces(&cols, &mut fl);
                for (k, v) in fl.into_iter().enumerate() {
                    f[dof(k)] += v;
                }
            }
            for a in 0..nc {
                for b in 0..nc {
                    // S is symmetric to rounding: its symmetric part.
                    let v = 0.5 * (region.s(a, b) + region.s(b, a));
                    entries.push((dof(a), dof(b), v));
                }
            }
        }
        crate::fe::direct::direct_solve(&self.master, &entries, &f, prescribed.then_some(n))
    }

    /// Full PD's loads whose column magnitude a level solves for (docs/physics.md §5.10,
    /// §5.11): every plate under a force (its common displacement) and, under observation
    /// control, the first load (its force, or its plate's displacement).
    fn fullpd_unknowns(&self) -> Vec<usize> {
        let loads = self.master.loads();
        (0..loads.len())
            .filter(|&k| {
                let l = &loads[k];
                (l.plate && !l.is_displacement()) || (k == 0 && l.is_observation())
            })
            .collect()
    }

    /// The constraints of the unknown column magnitudes `lam[k]`, k in `unknowns`, at the
    /// region's current factor: a plate's holding forces summed along its direction minus the
    /// load's force at step `n`, the observation minus the ramp at `n` (for the controlled first
    /// load). The body is written at `lam`.
    fn fullpd_constraints(&mut self, n: u64, unknowns: &[usize], lam: &[f64]) -> Result<Vec<f64>> {
        {
            let (body, region) = self.subs[0].body_and_region();
            region
                .expect("full PD quasi-static region")
                .write(body, lam);
        }
        let held = crate::pd::equilibrium::linear_held_reactions(self.subs[0].body())?;
        let loads = self.fullpd.as_ref().expect("full PD loads");
        let mut c = Vec::with_capacity(unknowns.len());
        for &k in unknowns {
            let l = &self.master.loads()[k];
            if l.is_observation() {
                let obs = self.options.observation.ok_or_else(|| {
                    Error::InvalidInput(
                        "an observation-controlled load without its observation".into(),
                    )
                })?;
                c.push(self.observe(&obs)? - l.magnitude(n));
            } else {
                let h = loads
                    .held_loads
                    .iter()
                    .find(|h| h.load == k)
                    .expect("a plate's particles");
                let r: f64 = h.sign * h.particles.iter().map(|&p| held[p][h.comp]).sum::<f64>();
                c.push(r - l.magnitude(n));
            }
        }
        Ok(c)
    }

    /// Solve the unknown column magnitudes of a full-PD level (module docs; docs/physics.md
    /// §5.10–5.11): Newton on [`Model::fullpd_constraints`] with the Jacobian from one
    /// perturbation per unknown (1 µm for a plate's displacement, 1 N for a force), until every
    /// constraint holds to 1e-12 of its scale; the reactions are affine in the magnitudes (one
    /// step), a gauge to second order. Under observation control the master's controlled force
    /// is set (the first load's force, or its plate's reaction). A Jacobian that is singular
    /// (a plate or a gauge that no longer responds: the body came apart) is a mechanism.
    fn fullpd_solve_unknowns(&mut self, n: u64, unknowns: &[usize], lam: &mut [f64]) -> Result<()> {
        let m = unknowns.len();
        let step: Vec<f64> = unknowns
            .iter()
            .map(|&k| {
                let l = &self.master.loads()[k];
                if l.plate {
                    1e-6
                } else {
                    1.0
                }
            })
            .collect();
        let scale: Vec<f64> = unknowns
            .iter()
            .map(|&k| {
                self.master.loads()[k]
                    .magnitude(n)
                    .abs()
                    .max(f64::MIN_POSITIVE)
            })
            .collect();
        let mut c = self.fullpd_constraints(n, unknowns, lam)?;
        for _ in 0..6 {
            if c.iter().zip(&scale).all(|(v, s)| v.abs() <= 1e-12 * s) {
                break;
            }
            let mut jac = Mat::<f64>::zeros(m, m);
            for j in 0..m {
                let k = unknowns[j];
                let keep = lam[k];
                lam[k] = keep + step[j];
                let cj = self.fullpd_constraints(n, unknowns, lam)?;
                lam[k] = keep;
                for i in 0..m {
                    jac[(i, j)] = (cj[i] - c[i]) / step[j];
                }
            }
            let minus: Vec<f64> = c.iter().map(|v| -v).collect();
            let delta = solve_small(&jac, &minus).ok_or_else(|| Error::Mechanism {
                step: n,
                message: "full PD: a plate or the controlling gauge no longer responds (the \
                              system is not positive definite)"
                    .into(),
            })?;
            for (j, &k) in unknowns.iter().enumerate() {
                lam[k] += delta[j];
            }
            c = self.fullpd_constraints(n, unknowns, lam)?;
        }
        if self.master.is_observation_controlled() {
            let force = if self.master.loads()[0].plate {
                let held = crate::pd::equilibrium::linear_held_reactions(self.subs[0].body())?;
                let loads = self.fullpd.as_ref().expect("full PD loads");
                let h = loads
                    .held_loads
                    .iter()
                    .find(|h| h.load == 0)
                    .expect("a plate");
                h.sign * h.particles.iter().map(|&p| held[p][h.comp]).sum::<f64>()
            } else {
                lam[0]
            };
            self.master.set_controlled_force(force)?;
        }
        Ok(())
    }

    /// Full PD in the quasi-static scheme: the body's region with one load column per deck load
    /// (the load's force at unit magnitude, spread as [`Model::step_fullpd`] spreads it); `log`
    /// on restart.
    pub(super) fn equip_fullpd(&mut self, log: Option<&[[usize; 2]]>) -> Result<()> {
        if !self.is_quasistatic() || self.options.method != Method::FullPd {
            return Ok(());
        }
        let m = self.master.n_loads();
        let columns: Vec<Vec<[f64; 2]>> = (0..m)
            .map(|k| {
                let mut lam = vec![0.0; m];
                lam[k] = 1.0;
                self.fullpd_force_of(&lam)
            })
            .collect();
        // A displacement-controlled load's column moves its held particles (§5.11).
        let held_cols: Vec<(usize, usize, usize, f64)> = self
            .fullpd
            .as_ref()
            .expect("full PD loads")
            .held_loads
            .iter()
            .flat_map(|h| h.particles.iter().map(|&p| (p, h.comp, h.load, h.sign)))
            .collect();
        let sub = &mut self.subs[0];
        let columns = Columns {
            held: held_cols,
            loads: columns,
            ..Columns::default()
        };
        let region = CondensedRegion::new(sub.body_mut(), columns, log.unwrap_or(&[])).map_err(
            |e| match e {
                Error::NoSymmetricLinearisation(_) => Error::NoSymmetricLinearisation(
                    "peridynamics.bond_factor = \"paper\" has no symmetric linearisation, so the \
                     quasi-static scheme cannot use it: use bond_factor = \"mo14\""
                        .into(),
                ),
                e => e,
            },
        )?;
        sub.set_region(region);
        Ok(())
    }
}
