//! The linearisation of a body's bonds (docs/physics.md §1.1, §5.6): each bond as a linear
//! spring along its reference direction, for a static reference solve ([`LinearBonds`]) and for
//! the stiffness the substructure's bonds give its boundary particles (the coupled stable step).
//! An equilibrium solver of the substructure (a linearised stiffness beside ADR) starts here.

use super::body::PdBody;
use super::kernel::{ALIVE, BROKEN, PRECUT};
use crate::{Error, Result};

/// The bonds of a body, linearised ([`PdBody::linear_bonds`]); one entry per bond.
#[derive(Debug, Clone, Default)]
pub struct LinearBonds {
    /// Particle indices of the two ends.
    pub i: Vec<usize>,
    /// See `i`.
    pub j: Vec<usize>,
    /// k = V c0 g β G / |ξ| (N/m): the pair force on `i` is k (n·(u_j − u_i)) n (0 unless intact).
    pub stiffness: Vec<f64>,
    /// |ξ| (m).
    pub length: Vec<f64>,
    /// n = ξ/|ξ|, from `i` to `j`.
    pub direction: Vec<[f64; 2]>,
    /// The bond's weight in the damage of its ends (partial-volume area fraction).
    pub weight: Vec<f64>,
    /// 1 intact, 2 cut by a pre-crack, 3 broken during the run.
    pub status: Vec<u8>,
}

/// The softening state of a body's bonds at the start of a quasi-static level
/// ([`PdBody::softening_marks`]).
#[derive(Debug, Clone)]
pub struct SofteningMarks {
    smax: Vec<f64>,
    status: Vec<u8>,
}

/// One intact bond, linearised: force on `i` is k (n·(u_j − u_i)) n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Spring {
    pub(super) i: usize,
    pub(super) j: usize,
    pub(super) k: f64,
    pub(super) n: [f64; 2],
    pub(super) len: f64,
}

impl Spring {
    /// The 2×2 block k n nᵀ.
    #[inline]
    pub(super) fn block(&self) -> [[f64; 2]; 2] {
        let (k, n) = (self.k, self.n);
        [
            [k * n[0] * n[0], k * n[0] * n[1]],
            [k * n[1] * n[0], k * n[1] * n[1]],
        ]
    }
}

impl PdBody {
    /// Every bond of the body (pre-cut and broken ones included), linearised for a static
    /// reference solve (docs/physics.md §1.1): the pair force on `i` is k (n·(u_j − u_i)) n with
    /// k = V c0 g β G / |ξ| (N/m), and the bond breaks when n·(u_j − u_i)/|ξ| ≥ s0. Refused for
    /// the paper-literal bond factor, whose y component differs (`bond_factor = "paper"`).
    pub fn linear_bonds(&self) -> Result<LinearBonds> {
        if self.bcy.is_some() {
            return Err(Error::NoSymmetricLinearisation(
                "linear_bonds: the paper-literal bond factor has no symmetric linearisation".into(),
            ));
        }
        let mut out = LinearBonds::default();
        let vol = self.vol;
        let soft = self.soft.is_some();
        self.for_each_bond(|kk, bi, si, sj, b| {
            let (pi, pj) = (b.pslot[si], b.pslot[sj]);
            if pi == u32::MAX || pj == u32::MAX {
                return;
            }
            let st = b.status[bi];
            out.i.push(pi as usize);
            out.j.push(pj as usize);
            out.length.push(1.0 / b.st.inv_len[kk]);
            out.direction.push([
                b.st.xi[kk][0] * b.st.inv_len[kk],
                b.st.xi[kk][1] * b.st.inv_len[kk],
            ]);
            out.weight.push(b.st.ba[kk]);
            out.status.push(match st {
                ALIVE => 1,
                PRECUT => 2,
                _ => 3,
            });
            // 0 for a cut or broken bond (its coefficient is cleared when it breaks); a softened
            // bond's secant c (1 − d) while its linearised stretch is not negative (§1.7).
            let secant = if soft && b.status[bi] == ALIVE && b.linear_stretch(kk, si, sj) >= 0.0 {
                b.secant(bi)
            } else {
                1.0
            };
            out.stiffness
                .push(vol * b.bc[bi] * secant * b.st.inv_len[kk]);
        });
        Ok(out)
    }

    /// The linearised stretch n·(u_j − u_i)/|ξ| of the bond of offset k from slot si to sj.
    pub(super) fn linear_stretch(&self, k: usize, si: usize, sj: usize) -> f64 {
        let (ui, uj) = (self.get(&self.u, si), self.get(&self.u, sj));
        let il = self.st.inv_len[k];
        let xi = self.st.xi[k];
        (xi[0] * (uj[0] - ui[0]) + xi[1] * (uj[1] - ui[1])) * il * il
    }

    /// One secant update of the softening bonds at the current displacements (docs/physics.md
    /// §1.7, decisions.md "Softening bonds at equilibrium"): every intact breakable bond whose
    /// linearised stretch exceeds both s0 and its largest stretch so far raises it (irreversible),
    /// and breaks at s ≥ s1. Returns (bonds raised, bonds broken, the largest raise over s1 − s0).
    /// Nothing for a brittle body.
    pub fn update_softening(&mut self) -> (usize, usize, f64) {
        let Some(super::bond_law::Softening { s0, s1, .. }) = self.soft else {
            return (0, 0, 0.0);
        };
        let all = self.params.boundary_bonds_breakable;
        let mut raise = Vec::new();
        self.for_each_bond(|k, bi, si, sj, b| {
            if b.status[bi] != ALIVE || !(all || (b.free_mask[si] != 0.0 && b.free_mask[sj] != 0.0))
            {
                return;
            }
            let s = b.linear_stretch(k, si, sj);
            let sm = b.smax.as_ref().map_or(0.0, |v| v[bi]);
            if s > s0 && s > sm {
                raise.push((bi, b.pslot[si] as usize, b.pslot[sj] as usize, s, sm));
            }
        });
        let (mut raised, mut broken, mut largest) = (0, 0, 0.0f64);
        for (bi, p, q, s, sm) in raise {
            largest = largest.max((s - sm.max(s0)) / (s1 - s0));
            if s >= s1 {
                self.set_bond_status(p, q, super::kernel::BROKEN);
                broken += 1;
            } else if let Some(v) = self.smax.as_mut() {
                v[bi] = s;
                raised += 1;
            }
        }
        self.refresh_bcl();
        (raised, broken, largest)
    }

    /// The softening state of every bond (its largest stretch, its status) at the start of a
    /// quasi-static level, for [`PdBody::softening_rise`]; None for a brittle body.
    pub fn softening_marks(&self) -> Option<SofteningMarks> {
        let smax = self.smax.as_ref()?;
        Some(SofteningMarks {
            smax: smax.clone(),
            status: self.status.clone(),
        })
    }

    /// s1 − s0 of a softening body's law (None for a brittle body).
    pub fn softening_range(&self) -> Option<f64> {
        self.soft.map(|l| l.s1 - l.s0)
    }

    /// The softening of a quasi-static level since `marks` (docs/physics.md §5.8, "Self-sized
    /// levels"): (the largest rise of a bond's largest stretch past max(s0, its largest before),
    /// over s1 − s0, a bond broken in the level rising to s1; the bonds that rose or broke).
    pub fn softening_rise(&self, marks: &SofteningMarks) -> (f64, usize) {
        let (Some(super::Softening { s0, s1, .. }), Some(smax)) = (self.soft, &self.smax) else {
            return (0.0, 0);
        };
        let (mut rise, mut changed) = (0.0f64, 0);
        for bi in 0..smax.len().min(marks.smax.len()) {
            let before = marks.smax[bi].max(s0);
            let now = if self.status[bi] == BROKEN && marks.status[bi] == ALIVE {
                s1
            } else if self.status[bi] == ALIVE {
                smax[bi]
            } else {
                continue;
            };
            if now > before {
                rise = rise.max((now - before) / (s1 - s0));
                changed += 1;
            }
        }
        (rise, changed)
    }

    /// The linearised spring of the bond between `p` and `q` as it was intact (its coefficient
    /// recomputed as a restart revives it), oriented as [`PdBody::linear_bonds`] orients it; None
    /// if there is no such bond or the bond factor is the paper's.
    pub(super) fn intact_spring(&self, p: usize, q: usize) -> Option<Spring> {
        if self.bcy.is_some() || p >= self.x.len() || q >= self.x.len() {
            return None;
        }
        let (_, k, si, sj) = self.find_bond(p, q)?;
        let (cx, _) = self.bond_coefficients(k, si, sj);
        let il = self.st.inv_len[k];
        Some(Spring {
            i: self.pslot[si] as usize,
            j: self.pslot[sj] as usize,
            k: self.vol * cx * il,
            n: [self.st.xi[k][0] * il, self.st.xi[k][1] * il],
            len: 1.0 / il,
        })
    }

    /// Linearised bond stiffness (k_xx, k_xy, k_yy) in N/m of each non-free particle over its alive
    /// bonds to free particles, k_i = Σ (c0 g β G A V_i/|ξ|) n nᵀ (docs/physics.md §5.6); 0 on free.
    pub fn boundary_stiffness(&self) -> Vec<[f64; 3]> {
        let mut k = vec![[0.0; 3]; self.x.len()];
        let vol = self.vol;
        self.for_each_bond(|kk, bi, si, sj, b| {
            if b.status[bi] != ALIVE {
                return;
            }
            let (fi, fj) = (b.free_mask[si] != 0.0, b.free_mask[sj] != 0.0);
            if fi == fj {
                return;
            }
            let cx = b.bc[bi];
            let cy = b.bcy.as_ref().map_or(cx, |v| v[bi]);
            let n = [
                b.st.xi[kk][0] * b.st.inv_len[kk],
                b.st.xi[kk][1] * b.st.inv_len[kk],
            ];
            let s = vol * b.st.inv_len[kk];
            let e = [
                cx * s * n[0] * n[0],
                0.5 * (cx + cy) * s * n[0] * n[1],
                cy * s * n[1] * n[1],
            ];
            let p = if fi { b.pslot[sj] } else { b.pslot[si] } as usize;
            for d in 0..3 {
                k[p][d] += e[d];
            }
        });
        k
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::body;
    use crate::pd::{BondLaw, Failure, PdParams};

    #[test]
    fn linear_bonds_reproduce_the_bond_pass_at_small_strain() {
        // The linearised pair forces of `linear_bonds` against the kernel's nonlinear ones at
        // strains of ~1e-4 (the linearisation error is O(strain)), with a few bonds broken.
        let params = PdParams {
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(7e-5)),
            ..PdParams::paper()
        };
        let mut b = body(30, 24, 3, &params);
        b.iterate(3);
        let lb = b.linear_bonds().unwrap();
        assert!(lb.status.contains(&3), "the test must break bonds");
        assert_eq!(lb.i.len(), b.n_bonds());
        b.compute_forces();
        let want = b.force_densities();
        let u = b.displacements().to_vec();
        let mut got = vec![[0.0; 2]; b.n_particles()];
        for k in 0..lb.i.len() {
            let (i, j, n) = (lb.i[k], lb.j[k], lb.direction[k]);
            let e = n[0] * (u[j][0] - u[i][0]) + n[1] * (u[j][1] - u[i][1]);
            for c in 0..2 {
                got[i][c] += lb.stiffness[k] * e * n[c];
                got[j][c] -= lb.stiffness[k] * e * n[c];
            }
            assert_eq!(lb.stiffness[k] == 0.0, lb.status[k] != 1);
            let len = ((b.positions()[j][0] - b.positions()[i][0]).powi(2)
                + (b.positions()[j][1] - b.positions()[i][1]).powi(2))
            .sqrt();
            assert!((lb.length[k] - len).abs() < 1e-12);
        }
        let vol = params.spacing * params.spacing * params.thickness;
        let scale = want
            .iter()
            .map(|v| v[0].abs().max(v[1].abs()))
            .fold(0.0, f64::max)
            * vol;
        for p in 0..b.n_particles() {
            for c in 0..2 {
                let w = want[p][c] * vol;
                assert!(
                    (got[p][c] - w).abs() <= 1e-3 * scale,
                    "particle {p} comp {c}: {} vs {w}",
                    got[p][c]
                );
            }
        }
    }
}
