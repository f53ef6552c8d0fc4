//! The bond pass of a body (paper Eqs. 1–3, 7, docs/physics.md §1.1): the pairwise forces of all
//! intact bonds, their irreversible breakage at s ≥ s0, the force densities b_i, and what is read
//! from them (boundary forces, force sums, strain energy density).
//!
//! The pass runs over fixed chunks of rows (never depending on the thread count), each into a
//! private accumulator, in ONE parallel region; then each chunk's spill is added to the next
//! chunk's head rows in a fixed order: results are bitwise the same on any number of threads.
//! The vectorised loop over one chunk is `kernel::force_chunk`; the damping partial sums of ADR
//! are taken in the same pass (`adr::adr_partial`).

use super::adr::{adr_partial, AdrFields, AdrPartial};
use super::body::{PdBody, PARALLEL_MIN_SLOTS};
use super::damage::critical_q;
use super::kernel::{self, Chunk, Ctx, ALIVE};

/// Chunk index, its x and y force rows, and its ADR partials: the spill phase of a force pass.
type HeadRows<'a> = (usize, &'a mut [f64], &'a mut [f64], &'a mut [AdrPartial; 2]);

impl PdBody {
    /// Whether the passes of this body use the current team (`crate::par`).
    pub(super) fn parallel(&self) -> bool {
        !self.serial && self.pslot.len() >= PARALLEL_MIN_SLOTS && crate::par::current_threads() > 1
    }

    /// Keep every pass on the calling thread (true) or let large bodies use the current team (`crate::par`)
    /// (false, the default). Only the speed changes: the fixed-chunk reductions make the results
    /// identical for any setting and thread count.
    pub fn set_serial(&mut self, serial: bool) {
        self.serial = serial;
    }

    /// One bond pass: stretches, irreversible breakage at s ≥ s0, force densities b_i of all
    /// particles (docs/physics.md §1.1). Returns the number of bonds broken. Does not move particles.
    pub fn compute_forces(&mut self) -> usize {
        self.force_pass(false)
    }

    /// The bond pass fused with the ADR damping partial sums (docs/physics.md §1.1, §3 item 2), in ONE
    /// parallel region over the fixed chunks; then, sequentially in chunk order, each chunk's
    /// spill is added to the next chunk's head rows and their partials are taken, and the broken
    /// bonds are booked (damage of their ends). Returns the number of bonds broken. Without
    /// `partials` the damping sums are skipped (a bare force evaluation).
    pub(super) fn force_pass(&mut self, partials: bool) -> usize {
        let (w, n, cr, pad) = (self.w, self.n, self.cr, self.pad);
        let ctx = Ctx {
            u: &self.u,
            n,
            free: &self.free_mask,
            w,
            nk: self.nk,
            cr,
            tl: self.tl,
            off: &self.st.off,
            xi: &self.st.xi,
            inv_len: &self.st.inv_len,
            qcrit: critical_q(self.s0),
            short_series: critical_q(self.s0) <= kernel::Q_SERIES5_MAX,
            breakable_all: self.params.boundary_bonds_breakable,
        };
        let fields = AdrFields {
            u: &self.u,
            v: &self.adr.v,
            fo: &self.adr.fo,
            ext: self.ext.as_deref(),
            free: &self.free_mask,
            present: &self.present_mask,
            n,
            inv_lam: self.adr.inv_lam,
        };
        let par = self.parallel();
        let owned = self.ny * w;
        let cl = cr * w;
        let bl = self.nk * self.lp;
        let (fx, fy) = self.f.split_at_mut(n);
        let mut bcy_chunks: Vec<Option<&mut [f64]>> = match self.bcy.as_mut() {
            Some(v) => v.chunks_mut(bl).map(Some).collect(),
            None => (0..self.nchunks).map(|_| None).collect(),
        };
        let mut jobs: Vec<(Chunk, &mut [AdrPartial; 2])> = fx[..owned]
            .chunks_mut(cl)
            .zip(fy[..owned].chunks_mut(cl))
            .zip(self.acc.chunks_mut(2 * self.acc_half))
            .zip(self.bc.chunks_mut(bl).zip(self.bcl.chunks_mut(bl)))
            .zip(self.status.chunks_mut(bl))
            .zip(self.chunk_broken.iter_mut())
            .zip(bcy_chunks.iter_mut())
            .zip(self.adr.partials.iter_mut())
            .enumerate()
            .map(
                |(index, (((((((fx, fy), acc), (bc, bcl)), status), broken), bcy), p))| {
                    let ch = Chunk {
                        index,
                        fx,
                        fy,
                        acc,
                        bc,
                        bcl,
                        bcy: bcy.take(),
                        status,
                        broken,
                    };
                    (ch, p)
                },
            )
            .collect();
        let work = |(ch, p): &mut (Chunk, &mut [AdrPartial; 2])| {
            kernel::force_chunk(&ctx, ch);
            // Rows past the head are final: no other chunk adds to them.
            let rows = ch.fx.len() / w;
            let h = if ch.index == 0 { 0 } else { pad.min(rows) * w };
            let a = ch.index * cl;
            if partials {
                p[1] = adr_partial(&fields, a + h, &ch.fx[h..], &ch.fy[h..]);
            }
        };
        if par {
            crate::par::for_each_mut(&mut jobs, work);
        } else {
            jobs.iter_mut().for_each(work);
        }
        drop(jobs);
        // Spill of chunk c − 1 into the head rows of chunk c, and those rows' partials: each chunk
        // is summed in a fixed order (its own rows, then the spill), on the thread that owns it.
        let acc_all = &self.acc;
        let acc_half = self.acc_half;
        let mut heads: Vec<HeadRows> = fx[..owned]
            .chunks_mut(cl)
            .zip(fy[..owned].chunks_mut(cl))
            .zip(self.adr.partials.iter_mut())
            .enumerate()
            .map(|(c, ((x, y), p))| (c, x, y, p))
            .collect();
        let spill = |(c, hx, hy, p): &mut HeadRows| {
            let c = *c;
            if c == 0 {
                return;
            }
            let a = c * cl;
            let h = pad.min(hx.len() / w) * w;
            let acc = &acc_all[(c - 1) * 2 * acc_half..c * 2 * acc_half];
            let (sx, sy) = acc.split_at(acc_half);
            for (d, s) in hx[..h].iter_mut().zip(&sx[cl..cl + h]) {
                *d += *s;
            }
            for (d, s) in hy[..h].iter_mut().zip(&sy[cl..cl + h]) {
                *d += *s;
            }
            if partials {
                p[0] = adr_partial(&fields, a, &hx[..h], &hy[..h]);
            }
        };
        if par {
            crate::par::for_each_mut(&mut heads, spill);
        } else {
            heads.iter_mut().for_each(spill);
        }
        drop(heads);
        if let Some(p) = self.adr.partials.first_mut() {
            p[0] = AdrPartial::default();
        }
        // Book the broken bonds (damage of both ends), chunk by chunk in stream order.
        self.book_broken_bonds()
    }

    /// Renew the per-particle views after a pass: drop the gathered displacements and take the
    /// boundary forces F = b dx² t of the non-free particles from the latest forces.
    pub(super) fn refresh_views(&mut self) {
        self.u_view.take();
        let n = self.n;
        for &p in &self.non_free {
            let i = self.fidx[p];
            self.fb_view[p] = [self.f[i] * self.vol, self.f[i + n] * self.vol];
        }
    }

    /// Force (N) on each non-free particle from its bonds at the latest force pass (before that
    /// pass's ADR update); 0 on free particles (docs/physics.md §5.4 step 2.4).
    pub fn boundary_forces(&self) -> &[[f64; 2]] {
        &self.fb_view
    }

    /// Internal force density b per particle (N/m³) of the latest force pass.
    pub fn force_densities(&self) -> Vec<[f64; 2]> {
        self.gather(&self.f)
    }

    /// Σ over all particles of the internal nodal force F_i = b_i dx² t (N); ~0 by Newton's third law.
    pub fn internal_force_sum(&self) -> [f64; 2] {
        let mut s = [0.0; 2];
        for &sl in &self.slot {
            let b = self.get(&self.f, sl);
            s[0] += b[0] * self.vol;
            s[1] += b[1] * self.vol;
        }
        s
    }

    /// Σ over all particles of |F_i| (N), the scale for [`PdBody::internal_force_sum`].
    pub fn internal_force_abs_sum(&self) -> f64 {
        self.slot
            .iter()
            .map(|&sl| {
                let b = self.get(&self.f, sl);
                (b[0].abs() + b[1].abs()) * self.vol
            })
            .sum()
    }

    /// Strain energy density W_i = Σ_j ¼ μ c0 g β G s² |ξ| A_j (J/m³) at the current displacements
    /// (docs/physics.md §2.2 step 2; for PaperLiteral the mean of the two factors is used).
    pub fn strain_energy_density(&self) -> Vec<f64> {
        let mut wd = vec![0.0; self.pslot.len()];
        self.for_each_bond(|k, bi, si, sj, b| {
            if b.status[bi] != ALIVE {
                return;
            }
            let (ui, uj) = (b.get(&b.u, si), b.get(&b.u, sj));
            let d = [b.st.xi[k][0] + uj[0] - ui[0], b.st.xi[k][1] + uj[1] - ui[1]];
            let s = (d[0].hypot(d[1]) - b.st.len[k]) * b.st.inv_len[k];
            let c = b
                .bcy
                .as_ref()
                .map_or(b.bc[bi], |v| 0.5 * (v[bi] + b.bc[bi]));
            let e = 0.25 * c * s * s * b.st.len[k];
            wd[si] += e;
            wd[sj] += e;
        });
        self.slot.iter().map(|&s| wd[s]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{body, check_forces};
    use super::*;
    use crate::pd::params::{
        BondFactor, Failure, Kernel, PdParams, SurfaceCorrection, SurfaceReference,
    };

    #[test]
    fn stream_kernel_matches_direct_pair_sum_on_odd_shapes() {
        // Narrow lattices (off_k < LANES for b ≥ 1), a short last chunk, a horizon wider than
        // the chunk rows, and the constant kernel (offsets with |ξ| = δ).
        let p = PdParams::paper();
        // Also the long series (s0 = 1e-3: q_crit > Q_SERIES5_MAX).
        let wide = PdParams {
            horizon: 5.5 * p.spacing,
            kernel: Kernel::Constant,
            failure: Failure::CriticalStretch(1e-3),
            ..p.clone()
        };
        let deep = PdParams {
            horizon: 12.0 * p.spacing,
            ..p.clone()
        };
        let literal = PdParams {
            surface_correction: SurfaceCorrection::Energy {
                reference: SurfaceReference::Classical,
                combination: BondFactor::PaperLiteral,
            },
            ..p.clone()
        };
        for (nx, ny, collar, params) in [
            (1, 1, 0, &p),
            (2, 7, 0, &p),
            (7, 23, 3, &p),
            (56, 33, 3, &p),
            (9, 41, 2, &wide),
            (30, 31, 0, &deep),
            (21, 17, 3, &literal),
        ] {
            let mut b = body(nx, ny, collar, params);
            if b.n_bonds() == 0 {
                b.compute_forces();
                assert!(b.force_densities().iter().all(|f| *f == [0.0; 2]));
                continue;
            }
            check_forces(&mut b);
        }
    }

    #[test]
    fn simd_levels_and_threads_give_the_same_bits() {
        let params = PdParams {
            failure: Failure::CriticalStretch(6e-5),
            ..PdParams::paper()
        };
        let run = |level: u8, threads: usize| {
            kernel::SIMD_TEST_CAP.store(level, std::sync::atomic::Ordering::Relaxed);
            let team = crate::par::Team::new(threads).unwrap();
            let out = team.install(|| {
                let mut b = body(64, 90, 3, &params);
                let st = b.iterate(25);
                (b.state_vectors(), st.damping.to_bits(), b.damage())
            });
            kernel::SIMD_TEST_CAP.store(255, std::sync::atomic::Ordering::Relaxed);
            out
        };
        let reference = run(255, 1);
        assert!(!reference.0.broken.is_empty(), "the test must break bonds");
        for (level, threads) in [(0, 1), (1, 2), (255, 2), (0, 2)] {
            assert!(
                run(level, threads) == reference,
                "level {level}, {threads} threads"
            );
        }
    }
}
