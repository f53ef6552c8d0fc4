//! The bond list of a body: the half stencil of bond offsets, the chunk-major (CSR-like) bond
//! index, the construction of the bonds of a particle lattice with its pre-crack cuts, and
//! finding, visiting and breaking single bonds (docs/physics.md §1.1, §1.3, §5.3, §8.2).
//!
//! A bond goes from slot s to s + off_k for one offset k of the half stencil (b > 0, or b = 0 and
//! a > 0), so each unique pair is stored once; its constants live chunk-major, tile by tile (see
//! `kernel`), and a bond's status code (`NONE`, `ALIVE`, `PRECUT`, `BROKEN`) says whether it
//! exists and carries force.

use super::body::PdBody;
use super::geometry::Notch;
use super::kernel::{self, ALIVE, BROKEN, NONE, PRECUT};

/// Index of the bond of offset k whose first end is slot s, chunk-major (see `kernel`).
#[inline]
pub(super) fn bond_index(
    k: usize,
    s: usize,
    w: usize,
    cr: usize,
    nk: usize,
    [lp, tl]: [usize; 2],
) -> usize {
    let c = s / w / cr;
    c * nk * lp + kernel::local_bond(k, s - c * cr * w, nk, tl)
}

impl PdBody {
    /// Create the bonds of the lattice (docs/physics.md §1.3, §5.3, §8.2): every stencil offset
    /// from a present particle to a present partner in the lattice, except pairs of two non-free
    /// particles (their force would act on prescribed DOFs only); a bond crossing a pre-crack is
    /// cut (`PRECUT`, no coefficient) when `cut`, otherwise it is intact with coefficient c0 g β A.
    /// Sets the status and coefficient arrays and the bond counts.
    pub(super) fn build_bonds(&mut self, notches: &[Notch], cut: bool) {
        let (ny, w, nk) = (self.ny, self.w, self.nk);
        let mut status = vec![NONE; self.nchunks * nk * self.lp];
        let mut bc = vec![0.0; self.nchunks * nk * self.lp];
        let (mut n_bonds, mut n_precut) = (0usize, 0usize);
        for r in 0..ny {
            let [c0, c1] = self.extent[r];
            for col in c0 as usize..c1 as usize {
                let si = r * w + col;
                let pi = self.pslot[si];
                if pi == u32::MAX {
                    continue;
                }
                for k in 0..nk {
                    let cj = col as isize + self.st.a[k];
                    if cj < 0 || cj >= w as isize {
                        continue;
                    }
                    let sj = (r + self.st.b[k]) * w + cj as usize;
                    let pj = self.pslot[sj];
                    if pj == u32::MAX || (self.free_mask[si] == 0.0 && self.free_mask[sj] == 0.0) {
                        continue;
                    }
                    let bi = self.bidx(k, si);
                    n_bonds += 1;
                    if cut
                        && notches
                            .iter()
                            .any(|n| n.cuts(self.x[pi as usize], self.x[pj as usize]))
                    {
                        status[bi] = PRECUT;
                        n_precut += 1;
                    } else {
                        status[bi] = ALIVE;
                        bc[bi] = self.st.cba[k];
                    }
                }
            }
        }
        self.status = status;
        self.bc = bc;
        self.n_bonds = n_bonds;
        self.n_precut = n_precut;
    }

    /// Index of the bond of offset k whose first end is slot s.
    #[inline]
    pub(super) fn bidx(&self, k: usize, s: usize) -> usize {
        bond_index(k, s, self.w, self.cr, self.nk, [self.lp, self.tl])
    }

    /// Visit every existing bond (any status but NONE) as (offset, bond index, slot i, slot j).
    pub(super) fn for_each_bond(&self, mut fun: impl FnMut(usize, usize, usize, usize, &PdBody)) {
        for r in 0..self.ny {
            let [c0, c1] = self.extent[r];
            for k in 0..self.nk {
                for col in c0 as usize..c1 as usize {
                    let si = r * self.w + col;
                    let bi = self.bidx(k, si);
                    if self.status[bi] == NONE {
                        continue;
                    }
                    fun(k, bi, si, si + self.st.off[k], self);
                }
            }
        }
    }

    /// c/|ξ| of every intact bond (after bulk coefficient changes); softened bonds carry the
    /// slow path's marker (`kernel::SOFTENED`, docs/physics.md §1.7).
    pub(super) fn refresh_bcl(&mut self) {
        let mut bcl = vec![0.0; self.bc.len()];
        self.for_each_bond(|k, bi, _, _, b| {
            if b.status[bi] == ALIVE {
                let softened = b.smax.as_ref().is_some_and(|v| v[bi] > 0.0);
                bcl[bi] = if softened {
                    kernel::SOFTENED
                } else {
                    b.bc[bi] * b.st.inv_len[k]
                };
            }
        });
        self.bcl = bcl;
    }

    /// The secant factor 1 − d of bond `bi` in tension (docs/physics.md §1.7): 1 for brittle
    /// bodies and elastic bonds.
    pub(super) fn secant(&self, bi: usize) -> f64 {
        match (self.soft, self.smax.as_ref()) {
            (Some(law), Some(v)) => law.secant_factor(v[bi]),
            _ => 1.0,
        }
    }

    /// Whether any bond of a softening body has passed its elastic limit s0 (docs/physics.md
    /// §1.7): a bond's largest stretch is booked only past s0, and a bond that jumps from below
    /// s0 to s1 in one solve breaks (the model's first failure), so this is "some bond's
    /// largest stretch is set". False for a brittle body. A scan of the bonds: the model asks
    /// it until the first bond softens ([`Events::first_softening`](crate::coupling::Events)).
    pub fn any_bond_softened(&self) -> bool {
        self.smax
            .as_ref()
            .is_some_and(|v| v.iter().any(|&s| s > 0.0))
    }

    /// Particle index pairs and largest stretches of the softened intact bonds (§1.7).
    pub(super) fn softened_bonds(&self) -> Vec<([usize; 2], f64)> {
        let mut out = Vec::new();
        if let Some(v) = self.smax.as_ref() {
            self.for_each_bond(|_, bi, si, sj, b| {
                if b.status[bi] == ALIVE && v[bi] > 0.0 {
                    out.push(([b.pslot[si] as usize, b.pslot[sj] as usize], v[bi]));
                }
            });
        }
        out
    }

    /// Set the largest stretch of the intact bond between p and q (a softening body's state,
    /// §1.7); false if there is no such bond or the body does not soften. Call
    /// [`PdBody::refresh_bcl`] after a batch.
    pub(super) fn set_max_stretch(&mut self, p: usize, q: usize, sm: f64) -> bool {
        if p >= self.x.len() || q >= self.x.len() {
            return false;
        }
        let Some((bi, ..)) = self.find_bond(p, q) else {
            return false;
        };
        match self.smax.as_mut() {
            Some(v) if self.status[bi] == ALIVE => {
                v[bi] = sm;
                true
            }
            _ => false,
        }
    }

    /// Number of bonds (unique pairs, including the pre-cut ones).
    pub fn n_bonds(&self) -> usize {
        self.n_bonds
    }

    /// Particle index pairs of the bonds with status `code`.
    pub(super) fn pairs_with(&self, code: u8) -> Vec<[usize; 2]> {
        let mut out = Vec::new();
        self.for_each_bond(|_, bi, si, sj, b| {
            if b.status[bi] == code {
                out.push([b.pslot[si] as usize, b.pslot[sj] as usize]);
            }
        });
        out
    }

    /// Particle index pairs of all pre-cut bonds.
    pub fn precut_pairs(&self) -> Vec<[usize; 2]> {
        self.pairs_with(PRECUT)
    }

    /// Particle index pairs of all existing bonds (any status).
    pub fn bond_pairs(&self) -> Vec<[usize; 2]> {
        let mut out = Vec::new();
        self.for_each_bond(|_, _, si, sj, b| {
            out.push([b.pslot[si] as usize, b.pslot[sj] as usize])
        });
        out
    }

    /// Locate the bond between particles p and q: (bond index, offset), in either order.
    pub(super) fn find_bond(&self, p: usize, q: usize) -> Option<(usize, usize, usize, usize)> {
        let (mut si, mut sj) = (self.slot[p], self.slot[q]);
        let (ri, ci) = ((si / self.w) as i64, (si % self.w) as i64);
        let (rj, cj) = ((sj / self.w) as i64, (sj % self.w) as i64);
        let (mut a, mut b) = (cj - ci, rj - ri);
        if b < 0 || (b == 0 && a < 0) {
            a = -a;
            b = -b;
            std::mem::swap(&mut si, &mut sj);
        }
        let k = (0..self.nk).find(|&k| self.st.a[k] as i64 == a && self.st.b[k] as i64 == b)?;
        let bi = self.bidx(k, si);
        (self.status[bi] != NONE).then_some((bi, k, si, sj))
    }

    /// Whether the bond between particles p and q exists and is intact.
    pub fn bond_alive(&self, p: usize, q: usize) -> bool {
        p < self.x.len()
            && q < self.x.len()
            && self
                .find_bond(p, q)
                .is_some_and(|(bi, ..)| self.status[bi] == ALIVE)
    }

    /// Break the bond between p and q (as if it had failed in the run); false if there is none alive.
    pub fn break_bond(&mut self, p: usize, q: usize) -> bool {
        self.set_bond_status(p, q, BROKEN)
    }

    /// Set the intact bond between p and q to `code` (`BROKEN` or `PRECUT`): its coefficients are
    /// cleared, the damage of its ends updated and the matching count raised; false if there is
    /// no intact bond between them.
    pub(super) fn set_bond_status(&mut self, p: usize, q: usize, code: u8) -> bool {
        if p >= self.x.len() || q >= self.x.len() {
            return false;
        }
        let Some((bi, ..)) = self.find_bond(p, q) else {
            return false;
        };
        if self.status[bi] != ALIVE {
            return false;
        }
        self.status[bi] = code;
        if let Some(v) = self.smax.as_mut() {
            v[bi] = 0.0;
        }
        self.bc[bi] = 0.0;
        self.bcl[bi] = 0.0;
        if let Some(v) = self.bcy.as_mut() {
            v[bi] = 0.0;
        }
        let (si, sj) = (self.slot[p], self.slot[q]);
        self.dmg[si] = self.slot_damage(si);
        self.dmg[sj] = self.slot_damage(sj);
        if code == BROKEN {
            self.n_broken += 1;
        } else {
            self.n_precut += 1;
        }
        true
    }
}
