//! Rank-1 (Sherman–Morrison) updates of G and S for a broken bond, and their replay from the
//! restart log (docs/physics.md §5.7, steps 4–5, "Restart").

use std::time::Instant;

use faer::Mat;

use super::partition::DofClass;
use super::region::{dot, CondensedRegion, Update};
use crate::pd::body::PdBody;
use crate::pd::linear::Spring;
use crate::{Error, Result};

/// Rank-1 updates after which the region is factorised afresh: each Woodbury term adds one pass
/// over the free DOFs to every later solve, and 256 of them cost about what one solve of the
/// case-I region does (docs/performance.md).
pub const REFACTOR_AFTER: usize = 256;

/// 1 − k c_fᵀ w below this: the broken bond held (nearly) a mechanism, and the update would
/// amplify rounding by 1/(1 − k c_fᵀ w); factorise afresh.
pub(super) const DEGENERATE: f64 = 1e-6;

impl CondensedRegion {
    /// The springs of the logged bonds, recomputed by the body (they must be broken in it).
    pub(super) fn revived(body: &PdBody, log: &[[usize; 2]]) -> Result<Vec<Spring>> {
        log.iter()
            .map(|&[i, j]| {
                body.intact_spring(i, j)
                    .filter(|s| (s.i, s.j) == (i, j) && !body.bond_alive(i, j))
                    .ok_or_else(|| {
                        Error::InvalidInput(format!(
                            "equilibrium restart log: ({i}, {j}) is not a broken bond of the body"
                        ))
                    })
            })
            .collect()
    }

    /// Break the `revived` bonds again by the same rank-1 updates, in order.
    pub(super) fn replay(&mut self, body: &mut PdBody, revived: &[Spring]) -> Result<()> {
        for sp in revived {
            let b = self
                .watched
                .iter()
                .position(|w| w.alive && (w.spring.i, w.spring.j) == (sp.i, sp.j))
                .ok_or_else(|| {
                    Error::InvalidInput(format!(
                        "equilibrium restart log: bond ({}, {}) is not a watched bond",
                        sp.i, sp.j
                    ))
                })?;
            self.apply_break(body, b)?;
        }
        Ok(())
    }

    /// The seam of a bond's change in K: c_f (−n on i, +n on j, on the unknowns; a held
    /// component is none, docs/physics.md §5.11) and ℓ = c_fᵀ G + c_eᵀ N, its elongation per
    /// unit D (held components read their rows of G: their values per column).
    pub(super) fn bond_seam(&self, s: &Spring) -> (Vec<(usize, f64)>, Vec<f64>) {
        let nc = self.n_cols;
        let classes = self.solver.classes();
        let mut cf: Vec<(usize, f64)> = Vec::with_capacity(4);
        let mut ell = vec![0.0; nc];
        for (p, sign) in [(s.i, -1.0), (s.j, 1.0)] {
            for c in 0..2 {
                let f = sign * s.n[c];
                if let DofClass::Free(r) = classes[p] {
                    if !self.solver.is_held(p, c) {
                        cf.push((2 * r + c, f));
                    }
                }
                self.add_u_row(p, c, f, &mut ell);
            }
        }
        (cf, ell)
    }

    /// The rank-1 update for watched bond `b`, already broken in `body` (module docs, step 3).
    pub(super) fn apply_break(&mut self, body: &mut PdBody, b: usize) -> Result<()> {
        let t0 = Instant::now();
        let nc = self.n_cols;
        let s = self.watched[b].spring;
        self.watched[b].alive = false;
        self.stats.breaks += 1;
        let classes = self.solver.classes();
        let (cf, ell) = self.bond_seam(&s);
        if cf.is_empty() {
            // Both ends prescribed: only S changes, by the spring itself.
            for x in 0..nc {
                for y in 0..nc {
                    self.s[x * nc + y] -= s.k * ell[x] * ell[y];
                }
            }
            self.log.push(s);
            self.stats.updates += 1;
            self.stats.update_seconds += t0.elapsed().as_secs_f64();
            return Ok(());
        }
        let nf = self.g.len() / nc.max(1);
        let mut rhs = Mat::<f64>::zeros(nf, 1);
        for &(r, v) in &cf {
            rhs[(r, 0)] += v;
        }
        self.solver.solve_columns(&mut rhs);
        let mut w: Vec<f64> = rhs.col_as_slice(0).to_vec();
        for u in &self.updates {
            let f = u.beta * cf.iter().map(|&(r, v)| u.w[r] * v).sum::<f64>();
            for (x, &y) in w.iter_mut().zip(&u.w) {
                *x += f * y;
            }
        }
        let cw: f64 = cf.iter().map(|&(r, v)| w[r] * v).sum();
        let denom = 1.0 - s.k * cw;
        if denom <= DEGENERATE || self.updates.len() + 1 > REFACTOR_AFTER {
            self.stats.update_seconds += t0.elapsed().as_secs_f64();
            return self.refactor(body);
        }
        let beta = s.k / denom;
        // G ← G + β w ℓ.
        for (r, &wr) in w.iter().enumerate() {
            if wr != 0.0 {
                let f = beta * wr;
                for (x, &l) in self.g[r * nc..(r + 1) * nc].iter_mut().zip(&ell) {
                    *x += f * l;
                }
            }
        }
        // S ← S − β ℓᵀ ℓ.
        for x in 0..nc {
            for y in 0..nc {
                self.s[x * nc + y] -= beta * ell[x] * ell[y];
            }
        }
        // The watch's bounds: a_m changes by β (c_mᵀ w / |ξ_m|) ℓ.
        let ell_norm = dot(&ell, &ell).sqrt();
        for (m, wm) in self.watched.iter().enumerate() {
            if !wm.alive {
                continue;
            }
            let sp = wm.spring;
            let mut e = 0.0;
            for (p, sign) in [(sp.i, -1.0), (sp.j, 1.0)] {
                if let DofClass::Free(r) = classes[p] {
                    e += sign * (sp.n[0] * w[2 * r] + sp.n[1] * w[2 * r + 1]);
                }
            }
            self.a_norm[m] += (beta * e / sp.len).abs() * ell_norm;
        }
        self.updates.push(Update { w, beta });
        self.log.push(s);
        self.radius = -1.0;
        self.stats.updates += 1;
        self.stats.update_seconds += t0.elapsed().as_secs_f64();
        Ok(())
    }
}
