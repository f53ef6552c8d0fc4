//! Self-sized levels (`analysis.levels = "self-sized"`, docs/physics.md §5.8): one level of the
//! size the controller ([`LevelController`]) chooses, cut to the next bond's limit while it
//! reaches, judged after its rounds and solved again from the state before it when the
//! controller cuts it back.

use super::controller::{LevelController, LevelReport, Verdict};
use super::LevelEnd;
use crate::coupling::model::{LevelStart, Model};
use crate::pd::SofteningMarks;
use crate::{Error, Result};

/// What a self-sized level did ([`Model::sized_level`]).
struct Sized {
    /// The steps it spanned.
    steps: u64,
    /// The largest rise of a bond's stretch in its linear response over s1 − s0, per step.
    rate: f64,
    /// The bonds it broke.
    newly: usize,
    /// How it ended.
    end: LevelEnd,
    /// The load its events carry (displacement or observation control).
    before: Option<f64>,
}

impl Model {
    /// The controller of self-sized levels, if the model has them.
    pub fn level_controller(&self) -> Option<&LevelController> {
        self.levels.as_ref()
    }

    /// One self-sized level from the current step, ending at step `limit` at the latest
    /// (docs/physics.md §5.8, "Self-sized levels"); returns the steps it spanned (0 at
    /// `limit`). A level that the controller cuts back is solved again, smaller, from the state
    /// before it ([`Model::state`], [`Model::restore`]: the restart's bits).
    pub fn advance_level(&mut self, limit: u64) -> Result<u64> {
        let Some(mut ctl) = self.levels else {
            return Err(Error::Unsupported(
                "advance_level needs the quasi-static scheme's self-sized levels".into(),
            ));
        };
        let from = self.master.step_count();
        if from >= limit {
            return Ok(0);
        }
        let softening = self.subs.iter().any(|s| s.body().params().softening());
        let mut steps = ctl.try_steps(limit - from);
        let mut reach = ctl.reaches() || !softening;
        loop {
            let saved = (softening && steps > 1).then(|| self.state());
            let marks: Vec<Option<SofteningMarks>> = self
                .subs
                .iter()
                .map(|s| s.body().softening_marks())
                .collect();
            let done = self.sized_level(from, steps, reach)?;
            let (mut rise, mut changed) = (0.0f64, 0);
            for (s, m) in self.subs.iter().zip(&marks) {
                if let Some(m) = m {
                    let (r, c) = s.body().softening_rise(m);
                    rise = rise.max(r);
                    changed += c;
                }
            }
            let converged = !matches!(done.end, LevelEnd::NotConverged);
            let report = LevelReport {
                steps: done.steps,
                softening,
                rise,
                changed: changed + done.newly,
                rate: done.rate,
                converged,
            };
            match (ctl.judge(&report), saved) {
                (Verdict::Redo(k), Some(saved)) => {
                    self.restore(&saved)?;
                    steps = k;
                    reach = false;
                }
                _ => {
                    self.levels = Some(ctl);
                    self.level_ended(from, from + done.steps, done.before, done.newly, done.end)?;
                    return Ok(done.steps);
                }
            }
        }
    }

    /// A self-sized level from step `from` over `steps` steps: its first solve, cut while
    /// `reach` to the steps at which the first bond reaches s0 (the stretches linear along the
    /// level, [`Model::level_reach`]), then the level's rounds ([`Model::level`]).
    fn sized_level(&mut self, from: u64, steps: u64, reach: bool) -> Result<Sized> {
        self.sync_substructures();
        let start = self.level_start_stretches();
        let mut steps = steps;
        let mut n = from + steps - 1;
        let before = self.has_peak().then(|| self.load_of_step(n));
        self.events.level_start = Some(LevelStart {
            peak: self.events.peak,
            load: before,
        });
        let mut level = self.prepare_level(n, before)?;
        let mut solved = self.level_solve(&mut level, n)?.is_none();
        let range = self
            .subs
            .iter()
            .find_map(|s| s.body().softening_range())
            .unwrap_or(1.0);
        let mut rate = 0.0;
        if solved {
            let (alpha, rise) = self.level_reach(&level, &start);
            rate = rise / (steps as f64 * range);
            if reach {
                let k = LevelController::reach_steps(steps, alpha);
                if k < steps {
                    steps = k;
                    n = from + k - 1;
                    level = self.prepare_level(n, before)?;
                    solved = false;
                }
            }
        }
        let (newly, end) = self.level(&mut level, n, solved)?;
        Ok(Sized {
            steps,
            rate,
            newly,
            end,
            before,
        })
    }
}
