//! The bond pass of a body (paper Eqs. 1–3, 7, docs/physics.md §1.1): the pairwise forces of all
//! intact bonds, their irreversible breakage at s ≥ s0, the force densities b_i, and what is read
//! from them (boundary forces, force sums, strain energy density).
//!
//! The pass runs over fixed chunks of rows (never depending on the thread count), each into a
//! private accumulator, in ONE parallel region; then each chunk's spill is added to the next
//! chunk's head rows in a fixed order: results are bitwise the same on any number of threads.
//! The vectorised loop over one chunk is `kernel::force_chunk`; the damping partial sums of ADR
//! are taken in the same pass (`adr::adr_partial`).

use super::adr::{adr_partial, AdrFields};
use super::adr_state::AdrPartial;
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
            soft: self.soft,
        };
        let fields = AdrFields {
            u: &self.u,
            v: &self.adr.v,
            fo: &self.adr.fo,
            ext: self.ext.as_deref(),
            free: &self.dof_free,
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
        let mut smax_chunks: Vec<Option<&mut [f64]>> = match self.smax.as_mut() {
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
            .zip(bcy_chunks.iter_mut().zip(smax_chunks.iter_mut()))
            .zip(self.adr.partials.iter_mut())
            .enumerate()
            .map(
                |(index, (((((((fx, fy), acc), (bc, bcl)), status), broken), (bcy, smax)), p))| {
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
                        smax: smax.take(),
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
    /// (docs/physics.md §2.2 step 2; for PaperLiteral the mean of the two factors is used;
    /// softened bonds in tension with their secant c (1 − d), §1.7: the recoverable energy).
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
            // Softened bonds store energy on their secant in tension (docs/physics.md §1.7).
            let c = if s > 0.0 { c * b.secant(bi) } else { c };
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
    use crate::pd::particles::ParticleSet;
    use crate::pd::{
        BondFactor, BondLaw, Failure, Kernel, PdParams, Role, SurfaceCorrection, SurfaceReference,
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
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(1e-3)),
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

    /// Concrete-like bilinear parameters without surface correction (c = c0 g β A exactly).
    fn bilinear() -> PdParams {
        PdParams {
            youngs_modulus: 30e9,
            bond_law: BondLaw::Bilinear {
                tensile_strength: 3e6,
                fracture_energy: 100.0,
            },
            surface_correction: SurfaceCorrection::None,
            ..PdParams::paper()
        }
    }

    /// The bilinear law of docs/physics.md §1.7 written out: force per c at stretch s with the
    /// largest stretch so far `sm` (envelope, secant unloading, compression undamaged).
    fn law(s: f64, sm: f64, s0: f64, s1: f64) -> f64 {
        law_knee(s, sm, s0, s1, None)
    }

    /// The softening laws of §1.7 written out, with the trilinear law's knee (s_k, f_k/c).
    fn law_knee(s: f64, sm: f64, s0: f64, s1: f64, knee: Option<[f64; 2]>) -> f64 {
        let env = |s: f64| {
            if s <= s0 {
                s
            } else if let Some([sk, fk]) = knee.filter(|k| s > k[0]) {
                fk * (s1 - s) / (s1 - sk)
            } else {
                let (sk, fk) = knee.map_or((s1, 0.0), |k| (k[0], k[1]));
                s0 + (fk - s0) * (s - s0) / (sk - s0)
            }
        };
        if sm >= s1 {
            0.0
        } else if s <= 0.0 || sm <= s0 {
            s
        } else {
            env(sm) / sm * s
        }
    }

    #[test]
    fn a_single_bond_follows_the_bilinear_law_and_unloads_on_the_secant() {
        let p = bilinear();
        let (s0, s1) = (p.critical_stretch(), p.final_stretch());
        assert_eq!(s0, 1e-4);
        // s1 from G_F = c0 s0 s1 δ⁴ I3 (§1.7) written out for the Huang kernel, ν = 1/3.
        let c0 = 2.0 * p.youngs_modulus
            / ((2.0 / 3.0) * std::f64::consts::PI * p.horizon.powi(3) * 8.0 / 105.0);
        let want_s1 = 100.0 / (c0 * p.horizon.powi(4) / 24.0 * s0);
        assert!((s1 / want_s1 - 1.0).abs() < 1e-12, "{s1} vs {want_s1}");
        assert!(s1 > 5.0 * s0);
        // Particle 0 fixed, particle 1 free one spacing to its right: one bond.
        let dx = p.spacing;
        let mut set = ParticleSet::grid_block(2, 1, dx, [0.0; 2]);
        set.role[0] = Role::Fixed;
        let mut b = PdBody::new(set, &p, &[]).unwrap();
        assert_eq!(b.n_bonds(), 1);
        let c = p.micromodulus_at(dx) * p.beta(dx) * dx * dx;
        let path = [
            0.5,
            1.0,
            2.0,
            3.5,
            1.0,
            -1.0,
            -3.0,
            0.5,
            3.5,
            0.5 * (s1 / s0 + 3.5),
            0.0,
            0.9 * s1 / s0,
            0.2,
            1.001 * s1 / s0,
            -1.0,
            0.5,
        ];
        let mut sm: f64 = 0.0;
        for r in path {
            let s = r * s0;
            b.initialize_free(&|_| [s * dx, 0.0]);
            b.compute_forces();
            sm = sm.max(s);
            // Force density on particle 1: −c·(law)·e_x (the bond pulls it back).
            let got = -b.force_densities()[1][0] / c;
            let want = law(s, sm, s0, s1);
            assert!(
                (got - want).abs() <= 1e-9 * s0,
                "s/s0 = {r}: {got:e} vs {want:e}"
            );
            assert_eq!(b.broken_bonds(), usize::from(sm >= s1), "s/s0 = {r}");
        }
        // The damage index counts the broken bond only (§1.7).
        assert_eq!(b.damage(), vec![1.0, 1.0]);
    }

    #[test]
    fn a_single_bond_follows_the_trilinear_law_and_unloads_on_the_secant() {
        let p = PdParams {
            bond_law: BondLaw::Trilinear {
                tensile_strength: 3e6,
                fracture_energy: 100.0,
            },
            ..bilinear()
        };
        let lin = bilinear().final_stretch();
        let law = p.softening_law().unwrap();
        let (s0, s1) = (law.s0, law.s1);
        assert_eq!(s0, 1e-4);
        // Petersson's proportions on the span of linear softening of the same G_F (§1.7).
        let span = lin - s0;
        assert!((s1 - (s0 + 1.8 * span)).abs() <= 1e-15 * s1, "{s1}");
        let [sk, fk] = law.knee.unwrap();
        assert!((sk - (s0 + 0.4 * span)).abs() <= 1e-15 * s1 && (fk - s0 / 3.0).abs() < 1e-18);
        // The same work to break as the bilinear law: ½ s0 s1_lin per c.
        let area = 0.5 * s0 * s0 + 0.5 * (s0 + fk) * (sk - s0) + 0.5 * fk * (s1 - sk);
        assert!((area / (0.5 * s0 * lin) - 1.0).abs() < 1e-12, "{area}");
        let dx = p.spacing;
        let mut set = ParticleSet::grid_block(2, 1, dx, [0.0; 2]);
        set.role[0] = Role::Fixed;
        let mut b = PdBody::new(set, &p, &[]).unwrap();
        let c = p.micromodulus_at(dx) * p.beta(dx) * dx * dx;
        let (rk, r1) = (sk / s0, s1 / s0);
        let path = [
            0.5,
            2.0,
            0.5 * (1.0 + rk),
            -1.0,
            0.3 * rk,
            0.999 * rk,
            1.001 * rk,
            0.0,
            0.5 * (rk + r1),
            0.2,
            0.9 * r1,
            -2.0,
            1.001 * r1,
            0.5,
        ];
        let mut sm: f64 = 0.0;
        for r in path {
            let st = r * s0;
            b.initialize_free(&|_| [st * dx, 0.0]);
            b.compute_forces();
            sm = sm.max(st);
            let got = -b.force_densities()[1][0] / c;
            let want = law_knee(st, sm, s0, s1, law.knee);
            assert!(
                (got - want).abs() <= 1e-9 * s0,
                "s/s0 = {r}: {got:e} vs {want:e}"
            );
            assert_eq!(b.broken_bonds(), usize::from(sm >= s1), "s/s0 = {r}");
        }
    }

    /// Pull the free right half of an nx × ny strip (left half fixed) rigidly apart in x until
    /// every bond across the cut is broken: the work (J, trapezoids over 3000 openings) and the
    /// energy Σ c A |ξ| V the crossing bonds need to break (J; A the area under the law per c,
    /// ½ s0 s1 for bilinear bonds, ½ s0² for brittle ones).
    fn separation_work(p: &PdParams, ny: usize) -> (f64, f64) {
        let m = (p.horizon / p.spacing).round() as usize;
        let nx = 2 * m + 2;
        let mut set = ParticleSet::grid_block(nx, ny, p.spacing, [0.0; 2]);
        for q in 0..set.x.len() {
            if (set.key[q][0] as usize) < nx / 2 {
                set.role[q] = Role::Fixed;
            }
        }
        let mut b = PdBody::new(set, p, &[]).unwrap();
        let vol = p.spacing * p.spacing * p.thickness;
        let (s0, s1) = (p.critical_stretch(), p.final_stretch());
        // The area under the law per c (brittle: ½ s0²).
        let area = p.softening_law().map_or(0.5 * s0 * s0, |l| l.work());
        let crossing: Vec<_> = b
            .bond_pairs()
            .into_iter()
            .filter(|&[i, j]| (b.roles()[i] == Role::Fixed) != (b.roles()[j] == Role::Fixed))
            .collect();
        let need: f64 = crossing
            .iter()
            .map(|&[i, j]| {
                let (xi, xj) = (b.positions()[i], b.positions()[j]);
                let len = (xj[0] - xi[0]).hypot(xj[1] - xi[1]);
                let c = p.micromodulus_at(len) * p.beta(len) * p.spacing * p.spacing;
                c * area * len * vol
            })
            .sum();
        // The longest crossing bond breaks by w ≈ (|ξ|²/(a dx)) s1 ≤ δ²/dx · s1.
        let w_end = 1.05 * p.horizon * p.horizon / p.spacing * s1;
        let steps = 3000;
        let (mut work, mut f_prev) = (0.0, 0.0);
        for i in 1..=steps {
            let w = w_end * i as f64 / steps as f64;
            b.initialize_free(&|_| [w, 0.0]);
            b.compute_forces();
            let fd = b.force_densities();
            let f = -(0..b.n_particles())
                .filter(|&q| b.roles()[q] == Role::Free)
                .map(|q| fd[q][0] * vol)
                .sum::<f64>();
            work += 0.5 * (f + f_prev) * (w_end / steps as f64);
            f_prev = f;
        }
        assert_eq!(
            b.broken_bonds(),
            crossing.len(),
            "every crossing bond must break"
        );
        assert_eq!(f_prev, 0.0);
        (work, need)
    }

    #[test]
    fn separating_a_crack_dissipates_the_fracture_energy() {
        // An independent check of s1 (and of the brittle s0 from G_F): the work of a full
        // separation per unit crack area, the strip's edge effects cancelled by two heights.
        // At δ = 3 dx the grid's crossing bonds hold 0.960 of the continuum G_F (the lattice
        // quadrature of the integral of §1.4, docs/physics.md §1.7), at δ = 5 dx 0.989.
        let p = bilinear();
        let brittle = PdParams {
            bond_law: BondLaw::Brittle(Failure::FractureEnergy(100.0)),
            ..p.clone()
        };
        let trilinear = PdParams {
            bond_law: BondLaw::Trilinear {
                tensile_strength: 3e6,
                fracture_energy: 100.0,
            },
            ..p.clone()
        };
        for params in [&p, &brittle, &trilinear] {
            let (h1, h2) = (20, 60);
            let (w1, n1) = separation_work(params, h1);
            let (w2, n2) = separation_work(params, h2);
            // The work done is the energy the bond law says the bonds need.
            for (w, n) in [(w1, n1), (w2, n2)] {
                assert!(
                    (w / n - 1.0).abs() < 1e-3,
                    "{:?}: {w} vs {n}",
                    params.bond_law
                );
            }
            let wide = PdParams {
                horizon: 5.0 * params.spacing,
                ..params.clone()
            };
            let g = (separation_work(&wide, h2).0 - separation_work(&wide, h1).0)
                / ((h2 - h1) as f64 * wide.spacing * wide.thickness);
            assert!(
                (g / 100.0 - 1.0).abs() < 0.02,
                "{:?}: dissipated {g} J/m² for G_F = 100",
                params.bond_law
            );
        }
    }

    /// The core's lattice sum of the homogeneous uniaxial response (§1.7) at the body's law.
    fn homogeneous_uniaxial_peak(p: &PdParams) -> (f64, f64) {
        p.homogeneous_uniaxial_peak(p.softening_law().unwrap())
    }

    /// docs/physics.md §1.7, docs/validation.md §9.2: with s0 = f_t/E the bilinear bonds' material
    /// is not as strong as f_t. A bar pulled at equilibrium (secant iteration, both ends held
    /// on the elastic uniaxial field) carries a peak mean stress equal to the homogeneous
    /// response of one bulk particle's bond family (an independent lattice sum), 1.37 f_t at
    /// the beam's parameters (E = 33.8 GPa, f_t = 3.5 MPa, G_F = 125.2 N/m, δ = 3 dx): a bond
    /// past s0 softens so slowly (s1/s0 = 176) that the bonds at other angles take up the load
    /// long after the first ones reached s0. The homogeneous response is nearly flat from 3 s0
    /// (1.33 f_t) to its peak at 9.9 s0; the bar localises on that plateau, at 3.7 s0, and then softens.
    /// The beam's concrete (docs/validation.md §9: E = 33.8 GPa, f_t = 3.5 MPa, G_F = 125.2 N/m,
    /// dx = 1.25 mm, δ = 3 dx) with the bond law (of G_F = 125.2 N/m) and strength meaning given.
    fn beam_concrete(bond_law: BondLaw, of: crate::pd::StrengthOf) -> PdParams {
        PdParams {
            youngs_modulus: 33.8e9,
            spacing: 0.00125,
            horizon: 0.00375,
            thickness: 0.05,
            bond_law,
            tensile_strength_of: of,
            ..PdParams::paper()
        }
    }

    /// A bar of 36 × 10 particles pulled at equilibrium (secant iteration), both ends held on the
    /// elastic uniaxial field, in `increments` steps of s0/3: (peak mean axial stress / f_t =
    /// 3.5 MPa, the axial strain at the peak / s0).
    fn bar_peak(p: &PdParams, increments: usize) -> (f64, f64) {
        use crate::pd::equilibrium::EquilibriumSolver;
        let s0 = p.critical_stretch();
        let (nx, ny, c) = (36usize, 10usize, 3usize);
        let dx = p.spacing;
        let mut set = ParticleSet::grid_block(nx + 2 * c, ny, dx, [0.0; 2]);
        for q in 0..set.x.len() {
            let i = set.key[q][0] as usize;
            if i < c {
                set.role[q] = Role::Fixed;
            } else if i >= nx + c {
                set.role[q] = Role::Embedded;
            }
        }
        let mut b = PdBody::new(set, p, &[]).unwrap();
        let x0 = (c as f64 - 0.5) * dx;
        let yc = 0.5 * ny as f64 * dx;
        let mut eq = EquilibriumSolver::new(&b).unwrap();
        let (mut peak, mut peak_at) = (0.0f64, 0.0);
        for inc in 1..=increments {
            let eps = s0 * inc as f64 / 3.0;
            let field = |x: [f64; 2]| [eps * (x[0] - x0), -eps / 3.0 * (x[1] - yc)];
            for q in 0..b.n_particles() {
                if b.roles()[q] != Role::Free {
                    let x = b.positions()[q];
                    b.set_prescribed(q, field(x));
                }
            }
            let st = eq.solve_secant(&mut b, 1e-6, 400).unwrap();
            assert!(st.converged, "increment {inc}: {st:?}");
            let f: f64 = eq.reaction(&b).unwrap().iter().map(|r| r[0]).sum();
            // Mean axial stress over the bar's section, per f_t.
            let sig = -f / (ny as f64 * dx * p.thickness) / 3.5e6;
            if sig > peak {
                peak = sig;
                peak_at = eps / s0;
            }
        }
        (peak, peak_at)
    }

    /// docs/physics.md §1.7, docs/validation.md §9.2: with s0 = f_t/E the bilinear bonds' material
    /// is not as strong as f_t. A bar pulled at equilibrium (secant iteration, both ends held
    /// on the elastic uniaxial field) carries a peak mean stress equal to the homogeneous
    /// response of one bulk particle's bond family (an independent lattice sum), 1.37 f_t at
    /// the beam's parameters (E = 33.8 GPa, f_t = 3.5 MPa, G_F = 125.2 N/m, δ = 3 dx): a bond
    /// past s0 softens so slowly (s1/s0 = 176) that the bonds at other angles take up the load
    /// long after the first ones reached s0. The homogeneous response is nearly flat from 3 s0
    /// (1.33 f_t) to its peak at 9.9 s0; the bar localises on that plateau, at 3.7 s0, and then softens.
    #[test]
    fn a_bar_of_bilinear_bonds_peaks_at_the_lattice_strength_not_at_ft() {
        let p = beam_concrete(
            BondLaw::Bilinear {
                tensile_strength: 3.5e6,
                fracture_energy: 125.2,
            },
            crate::pd::StrengthOf::Bond,
        );
        let (s0, s1) = (p.critical_stretch(), p.final_stretch());
        assert!((s1 / s0 - 176.5).abs() < 1.0, "s1/s0 = {}", s1 / s0);
        let (want, want_at) = homogeneous_uniaxial_peak(&p);
        // To 6 s0, past the bar's peak (at ~3.7 s0; it localises there, and the secant iteration
        // needs 175 solves at 6.3 s0 and more than 400 at 6.7 s0, where the load falls fastest).
        let (peak, peak_at) = bar_peak(&p, 18);
        eprintln!(
            "bar: peak {peak:.3} f_t at {peak_at:.1} s0; lattice homogeneous {want:.3} f_t at \
             {want_at:.1} s0"
        );
        assert!(
            (peak / want - 1.0).abs() < 0.02,
            "bar peak {peak} f_t, lattice {want} f_t"
        );
        assert!(peak_at < 5.0, "the bar's peak at {peak_at} s0");
        assert!(peak > 1.25, "the bar's strength is f_t × {peak}");
    }

    /// docs/physics.md §1.7: with `tensile_strength_of = "material"` the elastic limit is
    /// s0 = f_t/(κ E), κ from the lattice sum alone (a fixed point, s1 from G_F at that s0); the
    /// bar of the test above, pulled at equilibrium, then peaks at f_t itself, for both softening
    /// laws. The bar is the independent number: a body's secant solve, not the lattice sum.
    #[test]
    fn with_the_material_strength_a_bar_peaks_at_ft_for_both_softening_laws() {
        for law in [
            BondLaw::Bilinear {
                tensile_strength: 3.5e6,
                fracture_energy: 125.2,
            },
            BondLaw::Trilinear {
                tensile_strength: 3.5e6,
                fracture_energy: 125.2,
            },
        ] {
            let bond = beam_concrete(law, crate::pd::StrengthOf::Bond);
            let p = beam_concrete(law, crate::pd::StrengthOf::Material);
            let kappa = p.material_strength_factor();
            let s0 = p.critical_stretch();
            assert!((s0 * kappa * 33.8e9 / 3.5e6 - 1.0).abs() < 1e-12);
            // The fixed point: κ is the homogeneous peak of the law at its own s0.
            let (again, _) = homogeneous_uniaxial_peak(&p);
            assert!((again / kappa - 1.0).abs() < 1e-9, "{again} vs {kappa}");
            // G_F is kept: s0 s1 (bilinear) or the law's area is the bond-strength law's.
            let work = |q: &PdParams| q.softening_law().unwrap().work();
            assert!((work(&p) / work(&bond) - 1.0).abs() < 1e-12);
            let (peak, at) = bar_peak(&p, 24);
            eprintln!(
                "{:?}: κ = {kappa:.4} (bond strength: {:.4}), bar peak {peak:.3} f_t at {at:.1} s0",
                p.bond_law,
                homogeneous_uniaxial_peak(&bond).0
            );
            assert!(
                (peak - 1.0).abs() < 0.03,
                "{:?}: bar peak {peak} f_t",
                p.bond_law
            );
        }
    }

    #[test]
    fn simd_levels_and_threads_give_the_same_bits() {
        let brittle = PdParams {
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(6e-5)),
            ..PdParams::paper()
        };
        // Softening bonds too (s0 = 6e-5 of E = 22 GPa, s1 ≈ 2.6 s0): softened and broken bonds.
        let soft = PdParams {
            bond_law: BondLaw::Bilinear {
                tensile_strength: 6e-5 * 22e9,
                fracture_energy: 0.6,
            },
            ..PdParams::paper()
        };
        for params in [brittle, soft] {
            same_bits_on_every_level(&params);
        }
    }

    fn same_bits_on_every_level(params: &PdParams) {
        let run = |level: u8, threads: usize| {
            kernel::SIMD_TEST_CAP.store(level, std::sync::atomic::Ordering::Relaxed);
            let team = crate::par::Team::new(threads).unwrap();
            let out = team.install(|| {
                let mut b = body(64, 90, 3, params);
                let st = b.iterate(25);
                (b.state_vectors(), st.damping.to_bits(), b.damage())
            });
            kernel::SIMD_TEST_CAP.store(255, std::sync::atomic::Ordering::Relaxed);
            out
        };
        let reference = run(255, 1);
        assert!(!reference.0.broken.is_empty(), "the test must break bonds");
        assert_eq!(
            reference.0.softened.is_empty(),
            !params.softening(),
            "a softening body must soften bonds"
        );
        for (level, threads) in [(0, 1), (1, 2), (255, 2), (0, 2)] {
            assert!(
                run(level, threads) == reference,
                "level {level}, {threads} threads"
            );
        }
    }
}
