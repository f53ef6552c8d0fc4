//! The controller of self-sized levels (`analysis.levels = "self-sized"`, docs/physics.md §5.8,
//! "Self-sized levels"): how many master steps of the load ramp the next quasi-static level
//! spans, from what the last level reports.
//!
//! A level is a whole number of steps of the ramp (the deck's increment per step is the finest
//! level). The rules:
//!
//! - **Elastic stretches go straight to the next bond's limit.** After a level in which no bond
//!   changed state (and at the start) the controller *reaches*: the level is tried over all the
//!   steps left, and with the stiffness frozen every stretch is linear along it, so the fraction
//!   α of the way at which the first bond reaches s0 is a ratio of the level's first solve and
//!   the last equilibrium; the level is cut to ⌊α k⌋ steps before any bond changes, the last
//!   equilibrium before the limit (under displacement control the peak can be there), and the
//!   next level, of one step, crosses it ([`LevelController::reach_steps`]). Brittle bonds always reach: a level's breaks all
//!   happen at its load (the break-and-re-solve rounds), so no smaller level would break them
//!   at another load.
//! - **Softening levels are sized by their rise**: the largest rise of a bond's largest stretch
//!   in the level, over its softening range s1 − s0 (a bond that starts softening rises from
//!   s0, one that breaks to s1), must stay within the tolerance τ. A level whose rise exceeds
//!   [`REDO_FACTOR`] τ, or whose secant rounds did not converge, is cut back and solved again
//!   from the state before it; otherwise the next level is sized by the ratio τ / rise (times
//!   [`SAFETY`], within [[`SHRINK_MIN`], [`GROWTH_MAX`]]) and by the linear prediction: no
//!   bond's stretch may rise by more than τ (s1 − s0) in the level's linear response.
//!
//! The state is one number, the size of the next level (0 while reaching), saved in the
//! checkpoint (`ModelState::level_size`) so that a restart continues bit for bit.

/// The next level is at most this many times the last one.
pub const GROWTH_MAX: f64 = 2.0;
/// The next level after an accepted one is at least this fraction of it.
pub const SHRINK_MIN: f64 = 0.5;
/// A level whose rise exceeds this × the tolerance is cut back and solved again.
pub const REDO_FACTOR: f64 = 2.0;
/// The size that the rise predicts is taken times this (the rise grows faster than the level
/// near a peak).
pub const SAFETY: f64 = 0.8;
/// A level cut back is at least this fraction of the one it replaces.
pub const CUT_MIN: f64 = 0.1;
/// A level whose secant rounds did not converge is solved again at this fraction of its steps.
pub const CUT_ON_FAILURE: f64 = 0.25;

/// What a quasi-static level reports to the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelReport {
    /// The master steps the level spanned.
    pub steps: u64,
    /// Whether the model's bonds soften (else brittle).
    pub softening: bool,
    /// The largest rise of a bond's largest stretch in the level over s1 − s0.
    pub rise: f64,
    /// The bonds that changed state in the level (broke, started or continued softening).
    pub changed: usize,
    /// The largest rise of a bond's stretch in the level's linear response (its first solve),
    /// over s1 − s0, per step.
    pub rate: f64,
    /// Whether the level's secant rounds converged.
    pub converged: bool,
}

/// What the controller makes of a level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The level stands; the controller sized the next one.
    Accept,
    /// Solve the level again from the state before it, over this many steps.
    Redo(u64),
}

/// The controller of self-sized levels (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelController {
    tolerance: f64,
    /// Steps of the next level; 0: reach (straight to the next bond's limit).
    size: f64,
    /// Levels solved again since the model was built (a diagnostic, not the checkpoint's).
    redone: u64,
}

impl LevelController {
    /// A controller with tolerance `tolerance` (> 0), reaching at first.
    pub fn new(tolerance: f64) -> LevelController {
        LevelController {
            tolerance,
            size: 0.0,
            redone: 0,
        }
    }

    /// The tolerance τ.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The size of the next level in steps (0: it reaches), the checkpoint's state.
    pub fn size(&self) -> f64 {
        self.size
    }

    /// Restore the size (a checkpoint's, or a level solved again).
    pub fn set_size(&mut self, size: f64) {
        self.size = size;
    }

    /// Levels cut back and solved again since the model was built (a diagnostic: a restarted
    /// model counts from 0).
    pub fn redone(&self) -> u64 {
        self.redone
    }

    /// Whether the next level goes straight to the next bond's limit.
    pub fn reaches(&self) -> bool {
        self.size == 0.0
    }

    /// The steps of the next level's first try with `room` steps left (≥ 1): all of them while
    /// reaching, else the size (at least one step).
    pub fn try_steps(&self, room: u64) -> u64 {
        let room = room.max(1);
        if self.reaches() {
            room
        } else {
            (self.size.floor() as u64).clamp(1, room)
        }
    }

    /// A level of `steps` whose first bond reaches its limit at the fraction `alpha` of the
    /// way: cut to ⌊α steps⌋, the last step before the bond reaches it (an equilibrium in which
    /// nothing changed: under displacement control the peak may be there), or to one step if
    /// it reaches it within the first (the level that crosses it); `steps` if none reaches.
    pub fn reach_steps(steps: u64, alpha: f64) -> u64 {
        if alpha.is_nan() || alpha >= 1.0 {
            return steps;
        }
        let k = (alpha.max(0.0) * steps as f64).floor();
        (k as u64).clamp(1, steps)
    }

    /// Judge a level (module docs): accept it and size the next, or cut it back.
    pub fn judge(&mut self, r: &LevelReport) -> Verdict {
        if !r.softening {
            self.size = 0.0;
            return Verdict::Accept;
        }
        let k = r.steps as f64;
        let tol = self.tolerance;
        if r.steps > 1 && !r.converged {
            self.redone += 1;
            return Verdict::Redo(cut(k * CUT_ON_FAILURE, r.steps));
        }
        if r.steps > 1 && r.rise > REDO_FACTOR * tol {
            self.redone += 1;
            let f = (SAFETY * tol / r.rise).max(CUT_MIN);
            return Verdict::Redo(cut(k * f, r.steps));
        }
        if r.changed == 0 {
            self.size = 0.0;
            return Verdict::Accept;
        }
        let f = if r.rise > 0.0 {
            (SAFETY * tol / r.rise).clamp(SHRINK_MIN, GROWTH_MAX)
        } else {
            GROWTH_MAX
        };
        let mut next = k * f;
        if r.rate > 0.0 {
            next = next.min(tol / r.rate);
        }
        self.size = next.max(1.0);
        Verdict::Accept
    }
}

/// A level of `steps` cut back to `to` steps: at least 1, fewer than `steps`.
fn cut(to: f64, steps: u64) -> u64 {
    (to.floor() as u64).clamp(1, steps - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(steps: u64, rise: f64, changed: usize) -> LevelReport {
        LevelReport {
            steps,
            softening: true,
            rise,
            changed,
            rate: 0.0,
            converged: true,
        }
    }

    #[test]
    fn a_level_reaches_the_next_bonds_limit_and_no_further() {
        // The first bond reaches s0 at 0.3005 of 1000 steps: the level ends at step 300, the
        // last before it; the next level (nothing changed: it reaches again) crosses it.
        assert_eq!(LevelController::reach_steps(1000, 0.3005), 300);
        assert_eq!(LevelController::reach_steps(1000, 0.3), 300);
        // Within the first step: the level of one step that crosses it.
        assert_eq!(LevelController::reach_steps(1000, 1e-9), 1);
        assert_eq!(LevelController::reach_steps(1000, 0.0), 1);
        assert_eq!(LevelController::reach_steps(1000, f64::INFINITY), 1000);
        assert_eq!(LevelController::reach_steps(7, 1.0), 7);
        let c = LevelController::new(0.05);
        assert!(c.reaches());
        assert_eq!(c.try_steps(5000), 5000);
    }

    #[test]
    fn brittle_levels_always_reach() {
        let mut c = LevelController::new(0.05);
        let r = LevelReport {
            softening: false,
            changed: 40,
            ..report(10, 0.0, 40)
        };
        assert_eq!(c.judge(&r), Verdict::Accept);
        assert!(c.reaches());
    }

    #[test]
    fn a_level_that_rises_too_far_is_cut_back() {
        let mut c = LevelController::new(0.05);
        c.set_size(100.0);
        // rise 0.2 = 4 τ > 2 τ: redo at 100 × 0.8 × 0.05 / 0.2 = 20 steps
        assert_eq!(c.judge(&report(100, 0.2, 30)), Verdict::Redo(20));
        // the size is untouched by a redo (the caller sets the retry's)
        assert_eq!(c.size(), 100.0);
        // a far overshoot is cut to CUT_MIN of the level at most
        assert_eq!(c.judge(&report(100, 50.0, 30)), Verdict::Redo(10));
        // rounds that did not converge: a quarter
        let r = LevelReport {
            converged: false,
            ..report(100, 0.01, 3)
        };
        assert_eq!(c.judge(&r), Verdict::Redo(25));
        // a level of one step stands whatever it did (nothing smaller exists)
        assert_eq!(c.judge(&report(1, 0.5, 30)), Verdict::Accept);
        assert_eq!(c.judge(&report(2, 50.0, 30)), Verdict::Redo(1));
    }

    #[test]
    fn a_level_grows_when_little_changes_and_shrinks_when_much_does() {
        let mut c = LevelController::new(0.05);
        // rise τ / 10: grows, at most twice
        assert_eq!(c.judge(&report(100, 0.005, 3)), Verdict::Accept);
        assert_eq!(c.size(), 200.0);
        // rise 0.8 τ: the same size (0.8 τ / 0.8 τ = 1)
        assert_eq!(c.judge(&report(100, 0.04, 3)), Verdict::Accept);
        assert!((c.size() - 100.0).abs() < 1e-9);
        // rise 1.6 τ (within the redo bound): half
        assert_eq!(c.judge(&report(100, 0.08, 3)), Verdict::Accept);
        assert!((c.size() - 50.0).abs() < 1e-9);
        // nothing changed: the next level reaches again
        assert_eq!(c.judge(&report(100, 0.0, 0)), Verdict::Accept);
        assert!(c.reaches());
        // bonds broke without a rise measured (rise 0): grows
        assert_eq!(c.judge(&report(10, 0.0, 2)), Verdict::Accept);
        assert_eq!(c.size(), 20.0);
    }

    #[test]
    fn the_linear_response_caps_the_next_level() {
        let mut c = LevelController::new(0.05);
        // the level's linear response raises a stretch by 1e-3 (s1 − s0) per step: at most
        // τ / 1e-3 = 50 steps, though its rise alone would double it
        let r = LevelReport {
            rate: 1e-3,
            ..report(100, 0.001, 5)
        };
        assert_eq!(c.judge(&r), Verdict::Accept);
        assert!((c.size() - 50.0).abs() < 1e-9);
        assert_eq!(c.try_steps(1000), 50);
        assert_eq!(c.try_steps(20), 20);
        // never below one step
        let r = LevelReport {
            rate: 10.0,
            ..report(3, 0.001, 5)
        };
        c.judge(&r);
        assert_eq!(c.size(), 1.0);
        assert_eq!(c.try_steps(1000), 1);
    }
}
