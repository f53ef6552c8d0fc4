//! Failure and damage (paper Eqs. 3–4, docs/physics.md §1.1, §1.4, §1.5): the break threshold
//! of the bond pass, the damage index of a particle from its own family, kept up to date as bonds
//! break, and the broken and pre-cut bond counts.
//!
//! The break itself (μ → 0 once s ≥ s0, irreversible) happens inside the bond pass (`kernel`);
//! here the broken bonds it reports are booked.

use super::body::PdBody;
use super::kernel::{self, ALIVE, NONE};

/// Break threshold on q = (l² − L²)/L² for the critical stretch s0: s ≥ s0 ⟺ q ≥ s0 (2 + s0)
/// (docs/physics.md §1.1), so the bond pass tests failure without a square root.
pub(super) fn critical_q(s0: f64) -> f64 {
    s0 * (2.0 + s0)
}

impl PdBody {
    /// Damage of the particle at slot s (paper Eq. 4, docs/physics.md §1.5) from its own family, in a
    /// fixed order (forward then backward bond of each offset): the value depends only on which
    /// bonds are intact, never on the order in which they broke.
    pub(super) fn slot_damage(&self, s: usize) -> f64 {
        let (mut alive, mut all) = (0.0, 0.0);
        let owned = self.ny * self.w;
        for k in 0..self.nk {
            let wgt = self.st.ba[k];
            let off = self.st.off[k];
            let mut visit = |si: usize| {
                let st = self.status[self.bidx(k, si)];
                if st != NONE {
                    all += wgt;
                    if st == ALIVE {
                        alive += wgt;
                    }
                }
            };
            if s < owned {
                visit(s);
            }
            if s >= off && s - off < owned {
                visit(s - off);
            }
        }
        if all > 0.0 {
            1.0 - alive / all
        } else {
            0.0
        }
    }

    /// Recompute the damage of every slot (after bulk status changes).
    pub(super) fn refresh_damage_all(&mut self) {
        let mut d = vec![0.0; self.pslot.len()];
        for &s in &self.slot {
            d[s] = self.slot_damage(s);
        }
        self.dmg = d;
    }

    /// Book the bonds the latest bond pass broke (docs/physics.md §1.5): the damage of both ends,
    /// chunk by chunk in stream order, and the run's broken count. Returns the number broken.
    pub(super) fn book_broken_bonds(&mut self) -> usize {
        let cl = self.cr * self.w;
        let mut broken = 0;
        for c in 0..self.nchunks {
            if self.chunk_broken[c].is_empty() {
                continue;
            }
            let list = std::mem::take(&mut self.chunk_broken[c]);
            for &b in &list {
                let (k, j) = kernel::local_bond_inv(b, self.nk, self.tl);
                let si = c * cl + j;
                let sj = si + self.st.off[k];
                self.dmg[si] = self.slot_damage(si);
                self.dmg[sj] = self.slot_damage(sj);
            }
            broken += list.len();
            self.chunk_broken[c] = list;
        }
        self.n_broken += broken;
        broken
    }

    /// Damage D_i = 1 − Σ μ β A / Σ β A over the initial family (paper Eq. 4, docs/physics.md §1.5);
    /// pre-cut bonds count as broken.
    /// O(N): the per-particle values are kept up to date as bonds change status.
    pub fn damage(&self) -> Vec<f64> {
        self.slot.iter().map(|&s| self.dmg[s]).collect()
    }

    /// Bonds broken during the run (pre-cuts not counted).
    pub fn broken_bonds(&self) -> usize {
        self.n_broken
    }

    /// Bonds cut by pre-cracks at t = 0.
    pub fn precut_bonds(&self) -> usize {
        self.n_precut
    }

    /// Critical stretch s0 in use.
    pub fn critical_stretch(&self) -> f64 {
        self.s0
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{body, check_forces};
    use super::*;
    use crate::pd::{BondLaw, Failure, PdParams};

    /// Damage by the first design's O(bonds) sum over all bonds.
    fn brute_damage(b: &PdBody) -> Vec<f64> {
        let ns = b.pslot.len();
        let (mut alive, mut all) = (vec![0.0; ns], vec![0.0; ns]);
        b.for_each_bond(|k, bi, si, sj, b| {
            let wgt = b.st.ba[k];
            all[si] += wgt;
            all[sj] += wgt;
            if b.status[bi] == ALIVE {
                alive[si] += wgt;
                alive[sj] += wgt;
            }
        });
        b.slot
            .iter()
            .map(|&s| {
                if all[s] > 0.0 {
                    1.0 - alive[s] / all[s]
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn incremental_damage_matches_full_recount() {
        let params = PdParams {
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(5e-5)),
            ..PdParams::paper()
        };
        let mut b = body(40, 37, 3, &params);
        assert_eq!(b.damage(), vec![0.0; b.n_particles()]);
        b.iterate(30);
        assert!(b.broken_bonds() > 0);
        // A bond broken by hand as well.
        let pairs = b.bond_pairs();
        let [p, q] = pairs[pairs.len() / 2];
        if b.bond_alive(p, q) {
            assert!(b.break_bond(p, q));
        }
        let (got, want) = (b.damage(), brute_damage(&b));
        assert!(got.iter().any(|&d| d > 0.0));
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-14, "{g} vs {w}");
        }
        // Forces of the remaining bonds still agree with the direct sum.
        check_forces(&mut b);
    }
}
