//! The exact failure watch and the break-and-re-solve rounds of a brittle region
//! (docs/physics.md §5.7, steps 2–3).

use std::time::Instant;

use super::partition::DofClass;
use super::region::{dot, CondensedRegion, Watched};
use crate::pd::body::PdBody;
use crate::pd::linear::Spring;
use crate::pd::params::Role;
use crate::{Error, Result};

impl CondensedRegion {
    /// The watched bonds and the norms of their stretch rows, from G (after a factorisation).
    pub(super) fn watch_rows(&mut self, roles: &[Role], t0: Instant) -> Result<()> {
        let nc = self.n_cols;
        self.watched = self
            .solver
            .springs()
            .iter()
            .filter(|s| {
                let fixed = |p: usize| roles[p] == Role::Fixed;
                let free = |p: usize| roles[p] == Role::Free;
                !(fixed(s.i) && fixed(s.j)) && (self.breakable_all || (free(s.i) && free(s.j)))
            })
            .map(|&spring| Watched {
                spring,
                alive: true,
            })
            .collect();
        let mut emb_rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); roles.len()];
        for &(p, slot, w) in &self.basis {
            emb_rows[p].push((slot, w));
        }
        self.emb_rows = emb_rows;
        self.a_norm = if self.soft_watchless {
            // Softening bonds: no watch (every bond is evaluated every round), so no bounds; an
            // infinite one makes the radius 0 should anything read it.
            vec![f64::INFINITY; self.watched.len()]
        } else {
            // The stretch rows a_b (for their norms: the watch's bound).
            let mut a = vec![0.0; self.watched.len() * nc];
            for (b, wb) in self.watched.iter().enumerate() {
                let s = wb.spring;
                let row = &mut a[b * nc..(b + 1) * nc];
                for (p, sign) in [(s.i, -1.0), (s.j, 1.0)] {
                    for c in 0..2 {
                        self.add_u_row(p, c, sign * s.n[c] / s.len, row);
                    }
                }
            }
            a.chunks(nc.max(1)).map(|r| dot(r, r).sqrt()).collect()
        };
        self.terms = None;
        self.updates.clear();
        self.log.clear();
        self.radius = -1.0;
        self.stats.factorisations += 1;
        self.stats.factor_seconds += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// The stretch of every watched bond at `d` (−∞ for the broken ones), from u_f = G d and the
    /// embedded u = N d: exact for the current G, whatever updates it had.
    pub(super) fn stretches(&self, d: &[f64]) -> Vec<f64> {
        let uf = self.free_solution(d);
        let classes = self.solver.classes();
        let u = |p: usize| -> [f64; 2] {
            match classes[p] {
                DofClass::Free(r) => [uf[2 * r], uf[2 * r + 1]],
                DofClass::Embedded(_) => self.embedded_u(p, d),
                _ => [0.0; 2],
            }
        };
        self.watched
            .iter()
            .map(|w| {
                if !w.alive {
                    return f64::NEG_INFINITY;
                }
                let s = w.spring;
                let (ui, uj) = (u(s.i), u(s.j));
                (s.n[0] * (uj[0] - ui[0]) + s.n[1] * (uj[1] - ui[1])) / s.len
            })
            .collect()
    }

    /// Whether no watched bond can have reached s0 at `d` (module docs, step 1).
    pub(super) fn can_skip(&self, d: &[f64]) -> bool {
        if !self.watch || self.radius <= 0.0 {
            return false;
        }
        let dist: f64 = d
            .iter()
            .zip(&self.d_ref)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt();
        dist * (1.0 + 1e-12) < self.radius
    }

    /// Bring the region to equilibrium at boundary displacements `d` (2 per node slot): watch,
    /// break and re-solve until no bond exceeds s0 (module docs). Bonds are broken in `body`
    /// too (its damage follows); its displacements are not written ([`CondensedRegion::write`]).
    /// Returns the bonds broken.
    pub fn equilibrate(
        &mut self,
        body: &mut PdBody,
        d: &[f64],
        break_fraction: f64,
    ) -> Result<usize> {
        if body.params().softening() {
            return self.equilibrate_secant(body, d);
        }
        if self.can_skip(d) {
            self.stats.skipped += 1;
            return Ok(0);
        }
        self.stats.evaluations += 1;
        self.d_now.copy_from_slice(d);
        let mut broken = 0;
        loop {
            let stretch = self.stretches(d);
            let rmax = stretch.iter().fold(f64::NEG_INFINITY, |m, &s| m.max(s)) / self.s0;
            if rmax.is_nan() {
                return Err(Error::Instability {
                    step: 0,
                    message: "equilibrium region: a non-finite bond stretch".into(),
                });
            }
            if rmax < 1.0 {
                self.d_ref.copy_from_slice(d);
                let margin = 1e-10 * self.s0;
                self.radius = self
                    .watched
                    .iter()
                    .zip(&stretch)
                    .zip(&self.a_norm)
                    .filter(|((w, _), &n)| w.alive && n > 0.0)
                    .map(|((_, &s), &n)| (self.s0 - s - margin) / n)
                    .fold(f64::INFINITY, f64::min);
                return Ok(broken);
            }
            let cut = (1.0 - break_fraction) * rmax;
            self.stats.rounds += 1;
            broken += self.break_hits(body, &stretch, cut)?;
        }
    }

    /// The largest s/s0 of the watched bonds at `d`, every bond evaluated (−∞ without one): the
    /// quasi-static scheme's test across substructures.
    pub fn max_ratio(&self, d: &[f64]) -> f64 {
        self.stretches(d)
            .iter()
            .fold(f64::NEG_INFINITY, |m, &s| m.max(s))
            / self.s0
    }

    /// One round of breaking at `d`: every watched bond with s/s0 ≥ max(1, `cut`) breaks (in
    /// `body` and by a rank-1 update here). Returns the bonds broken.
    pub fn break_above(&mut self, body: &mut PdBody, d: &[f64], cut: f64) -> Result<usize> {
        self.d_now.copy_from_slice(d);
        let stretch = self.stretches(d);
        self.stats.rounds += 1;
        self.break_hits(body, &stretch, cut)
    }

    /// Break the watched bonds whose `stretch` (at `d_now`) has s/s0 ≥ max(1, `cut`).
    pub(super) fn break_hits(
        &mut self,
        body: &mut PdBody,
        stretch: &[f64],
        cut: f64,
    ) -> Result<usize> {
        let mut broken = 0;
        let hit: Vec<(usize, Spring)> = (0..self.watched.len())
            .filter(|&b| {
                let r = stretch[b] / self.s0;
                r >= 1.0 && r >= cut
            })
            .map(|b| (b, self.watched[b].spring))
            .collect();
        for (b, s) in hit {
            if !body.break_bond(s.i, s.j) {
                return Err(Error::InvalidInput(format!(
                    "equilibrium region: watched bond ({}, {}) is not intact in the body",
                    s.i, s.j
                )));
            }
            // A refactor inside may have rebuilt the watch list: find the bond again.
            let b = if self
                .watched
                .get(b)
                .is_some_and(|w| w.alive && w.spring == s)
            {
                b
            } else {
                match self.watched.iter().position(|w| w.alive && w.spring == s) {
                    Some(b) => b,
                    None => {
                        // Not under watch any more: factorise the body as it is.
                        self.stats.breaks += 1;
                        broken += 1;
                        self.refactor(body)?;
                        continue;
                    }
                }
            };
            self.apply_break(body, b)?;
            broken += 1;
        }
        self.radius = -1.0;
        Ok(broken)
    }
}

impl CondensedRegion {
    /// The stretch of every watched bond (−∞ for the broken ones) at the displacements that
    /// `body` holds: the last equilibrium, at the start of a quasi-static level (self-sized
    /// levels, [`CondensedRegion::reach`]).
    pub fn body_stretches(&self, body: &PdBody) -> Vec<f64> {
        self.watched
            .iter()
            .map(|w| {
                if !w.alive {
                    return f64::NEG_INFINITY;
                }
                let s = w.spring;
                let (ui, uj) = (body.displacement(s.i), body.displacement(s.j));
                (s.n[0] * (uj[0] - ui[0]) + s.n[1] * (uj[1] - ui[1])) / s.len
            })
            .collect()
    }

    /// The quasi-static scheme's self-sized levels (docs/physics.md §5.8, "Self-sized
    /// levels"): with the stiffness frozen, every bond's stretch is linear along a level, from
    /// `start` ([`CondensedRegion::body_stretches`] at the level's start, with the same factor)
    /// to its value at `d` (the level's first solve, before any bond changed). Returns
    /// (α, rise): α the fraction of the way to `d` at which the first bond below s0 reaches it
    /// (∞ if none does), and the largest rise of a bond's stretch over the way (0 if none
    /// rises).
    pub fn reach(&self, start: &[f64], d: &[f64]) -> (f64, f64) {
        let now = self.stretches(d);
        let (mut alpha, mut rise) = (f64::INFINITY, 0.0f64);
        for ((w, &a), &b) in self.watched.iter().zip(start).zip(&now) {
            let up = b - a;
            if !w.alive || up.is_nan() || up <= 0.0 {
                continue;
            }
            rise = rise.max(up);
            if a < self.s0 && b >= self.s0 {
                alpha = alpha.min((self.s0 - a) / up);
            }
        }
        (alpha, rise)
    }
}
