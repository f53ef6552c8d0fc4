//! Adaptive dynamic relaxation (ADR) of a PD substructure (paper Eqs. 17–22, docs/physics.md §3):
//! the free DOFs relax towards static equilibrium under the prescribed embedded/fixed particles
//! in pseudo-time (Δt = 1), with a fictitious diagonal density and a damping coefficient
//! estimated from the local stiffness at every step.
//!
//! One ADR step, in the order of [`PdBody::iterate`]:
//! 1. the bond pass (`forces`), fused with the partial sums of the damping estimate
//!    ([`adr_partial`], over fixed slot ranges);
//! 2. the damping coefficient from those sums ([`damping_coefficient`], Eqs. 21–22);
//! 3. the velocity/displacement update of the free DOFs ([`velocity_update`], Eqs. 19–20).
//!
//! The fictitious density λ is [`PdParams::adr_density`](super::params::PdParams::adr_density)
//! (§3 item 1). Everything ADR needs is in
//! this file; the bond pass and the body's layout are used through `PdBody`'s fields only.

use super::adr_state::AdrPartial;
use super::body::PdBody;
use super::kernel::{simd_level, LANES};

/// Statistics of an ADR call.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AdrStats {
    /// ADR updates performed.
    pub iterations: usize,
    /// max |b| over free DOFs (N/m³) at the last force pass.
    pub residual: f64,
    /// Damping coefficient c of the last update.
    pub damping: f64,
    /// Bonds broken during the call.
    pub newly_broken: usize,
}

/// Damping coefficient c = 2 sqrt(Σ U² K_ii / Σ U²) (paper Eq. 21, docs/physics.md §3 item 2),
/// 0 unless that ratio is positive, and 1.9 when it exceeds 2 (the cap of MO14 and
/// Peridynamics.jl, for Δt = 1).
fn damping_coefficient(num: f64, den: f64) -> f64 {
    let mut c = if den != 0.0 && num / den > 0.0 {
        2.0 * (num / den).sqrt()
    } else {
        0.0
    };
    if c > 2.0 {
        c = 1.9;
    }
    c
}

/// ADR state fields (x block then y block, stride `n`, as in `kernel::Ctx`).
pub(crate) struct AdrFields<'a> {
    /// Displacements.
    pub u: &'a [f64],
    /// Velocities.
    pub v: &'a [f64],
    /// Previous internal forces F^{n−1}.
    pub fo: &'a [f64],
    /// Body force (None = zero).
    pub ext: Option<&'a [f64]>,
    /// Free mask per DOF (x block, y block: length 2n; held DOFs are not free).
    pub free: &'a [f64],
    /// Present mask (length n).
    pub present: &'a [f64],
    /// Field stride.
    pub n: usize,
    /// 1/λ (ADR mass, docs/physics.md §3 item 1).
    pub inv_lam: f64,
}

/// U² K_ii of one DOF, the numerator term of the damping estimate (paper Eq. 22, docs/physics.md
/// §3 item 2): the local stiffness K_ii = −(F^n − F^{n−1})/(λ v^{n−1/2}) from the change of the
/// internal force over the last step. The caller skips DOFs with v = 0.
#[inline(always)]
fn stiffness_term(u: f64, f: f64, fo: f64, v: f64, inv_lam: f64) -> f64 {
    u * u * (-(f - fo) * inv_lam / v)
}

/// Damping partial over slots [a, a + fx.len()) with the current forces `fx`, `fy` of those
/// slots: K_ii = −(F^n − F^{n−1})/(λ v^{n−1/2}), skipped where v = 0 (docs/physics.md §3 item 2).
/// Explicit 8-lane sums (x then y), lanes added in order: the same bits at every SIMD level.
#[inline(always)]
fn partial_impl(fl: &AdrFields, a: usize, fx: &[f64], fy: &[f64]) -> AdrPartial {
    type B = [f64; LANES];
    /// Lane accumulators: Σ U² K_ii, Σ U², max |b| free, max |b| present.
    #[derive(Default)]
    struct Acc {
        num: B,
        den: B,
        rf: B,
        ra: B,
    }
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn block(acc: &mut Acc, f: &B, u: &B, v: &B, fo: &B, e: &B, free: &B, pres: &B, il: f64) {
        for l in 0..LANES {
            let fi = f[l];
            let ft = fi + e[l];
            let fr = free[l] != 0.0;
            let (ui, vi) = (u[l], v[l]);
            let t = stiffness_term(ui, fi, fo[l], vi, il);
            acc.num[l] += if fr & (vi != 0.0) { t } else { 0.0 };
            acc.den[l] += if fr { ui * ui } else { 0.0 };
            let x = if fr { ft.abs() } else { 0.0 };
            acc.rf[l] = if x > acc.rf[l] { x } else { acc.rf[l] };
            let y = if pres[l] != 0.0 { ft.abs() } else { 0.0 };
            acc.ra[l] = if y > acc.ra[l] { y } else { acc.ra[l] };
        }
    }
    let mut acc = Acc::default();
    let m = fx.len();
    let zero = [0.0; LANES];
    for (comp, f) in [(0usize, fx), (1usize, fy)] {
        let base = comp * fl.n + a;
        let (u, v, fo) = (
            &fl.u[base..base + m],
            &fl.v[base..base + m],
            &fl.fo[base..base + m],
        );
        let (free, pres) = (&fl.free[base..base + m], &fl.present[a..a + m]);
        let ext = fl.ext.map(|e| &e[base..base + m]);
        let full = m / LANES * LANES;
        let arr = |x: &[f64], i: usize| -> B { x[i..i + LANES].try_into().unwrap() };
        let mut i = 0;
        while i < full {
            let e = ext.map_or(zero, |e| arr(e, i));
            let (bf, bu, bv, bo) = (arr(f, i), arr(u, i), arr(v, i), arr(fo, i));
            let (bfr, bpr) = (arr(free, i), arr(pres, i));
            block(&mut acc, &bf, &bu, &bv, &bo, &e, &bfr, &bpr, fl.inv_lam);
            i += LANES;
        }
        if full < m {
            // Tail as a block whose missing lanes are absent slots (no contribution).
            let pad = |x: &[f64]| -> B {
                let mut b = zero;
                b[..m - full].copy_from_slice(&x[full..m]);
                b
            };
            let e = ext.map_or(zero, pad);
            let (bf, bu, bv, bo) = (pad(f), pad(u), pad(v), pad(fo));
            let (bfr, bpr) = (pad(free), pad(pres));
            block(&mut acc, &bf, &bu, &bv, &bo, &e, &bfr, &bpr, fl.inv_lam);
        }
    }
    let mut p = AdrPartial::default();
    for l in 0..LANES {
        p.num += acc.num[l];
        p.den += acc.den[l];
        p.res_free = p.res_free.max(acc.rf[l]);
        p.res_all = p.res_all.max(acc.ra[l]);
    }
    p
}

macro_rules! partial_variant {
    ($name:ident, $feat:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        fn $name(fl: &AdrFields, a: usize, fx: &[f64], fy: &[f64]) -> AdrPartial {
            partial_impl(fl, a, fx, fy)
        }
    };
}
partial_variant!(partial_avx2, "avx2");
partial_variant!(partial_avx512, "avx512f,avx512vl,avx512dq,avx2");

/// Damping partial over slots [a, a + fx.len()), widest vector unit (same bits at every level).
pub(crate) fn adr_partial(fl: &AdrFields, a: usize, fx: &[f64], fy: &[f64]) -> AdrPartial {
    #[cfg(target_arch = "x86_64")]
    {
        match simd_level() {
            // SAFETY: simd_level() checked that the CPU supports these features.
            2 => return unsafe { partial_avx512(fl, a, fx, fy) },
            // SAFETY: as above, AVX2.
            1 => return unsafe { partial_avx2(fl, a, fx, fy) },
            _ => {}
        }
    }
    partial_impl(fl, a, fx, fy)
}

/// ADR update of one DOF (paper Eqs. 19–20, docs/physics.md §3 item 3) with Δt = 1 and the
/// constants k = [1/λ, 2 − c, 2 + c, _]: the first step v^{1/2} = F^0/(2λ), MO14's half step
/// (not Eq. 19 with v^{−1/2} = 0, which would give F^0/λ: docs/decisions.md), afterwards v^{n+1/2} = ((2 − c) v^{n−1/2} + 2F^n/λ)/(2 + c); then
/// U ← U + v on a free DOF (`fr` ≠ 0; a prescribed one keeps U and v), and F^{n−1} ← F^n.
/// F is the internal force `fi` plus the body force `e`; the history keeps the internal part.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn velocity_update(
    u: &mut f64,
    v: &mut f64,
    fo: &mut f64,
    fi: f64,
    e: f64,
    fr: f64,
    k: [f64; 4],
    first: bool,
) {
    let [inv_lam, a, d, _] = k;
    let ft = fi + e;
    let vn = if first {
        0.5 * ft * inv_lam
    } else {
        (a * *v + 2.0 * ft * inv_lam) / d
    };
    let fr = fr != 0.0;
    *v = if fr { vn } else { *v };
    *u = if fr { *u + vn } else { *u };
    *fo = fi;
}

/// ADR update of one component block (paper Eqs. 19–20, docs/physics.md §3 item 3) with Δt = 1:
/// [`velocity_update`] per DOF. Element-wise: no order dependence.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn update_impl(
    u: &mut [f64],
    v: &mut [f64],
    fo: &mut [f64],
    f: &[f64],
    ext: Option<&[f64]>,
    free: &[f64],
    inv_lam: f64,
    c: f64,
    first: bool,
) {
    let m = f.len();
    let (u, v, fo, free) = (&mut u[..m], &mut v[..m], &mut fo[..m], &free[..m]);
    let (a, d) = (2.0 - c, 2.0 + c);
    let k = [inv_lam, a, d, 0.0];
    let it = u
        .iter_mut()
        .zip(v.iter_mut())
        .zip(fo.iter_mut())
        .zip(f)
        .zip(free);
    match ext {
        None => {
            for ((((u, v), fo), &fi), &fr) in it {
                velocity_update(u, v, fo, fi, 0.0, fr, k, first);
            }
        }
        Some(e) => {
            for (((((u, v), fo), &fi), &fr), &e) in it.zip(&e[..m]) {
                velocity_update(u, v, fo, fi, e, fr, k, first);
            }
        }
    }
}

macro_rules! update_variant {
    ($name:ident, $feat:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        #[allow(clippy::too_many_arguments)]
        fn $name(
            u: &mut [f64],
            v: &mut [f64],
            fo: &mut [f64],
            f: &[f64],
            ext: Option<&[f64]>,
            free: &[f64],
            inv_lam: f64,
            c: f64,
            first: bool,
        ) {
            update_impl(u, v, fo, f, ext, free, inv_lam, c, first)
        }
    };
}
update_variant!(update_avx2, "avx2");
update_variant!(update_avx512, "avx512f,avx512vl,avx512dq,avx2");

/// ADR update of one component block over slots [0, f.len()), widest vector unit (element-wise
/// IEEE operations: same bits at every level).
#[allow(clippy::too_many_arguments)]
pub(crate) fn adr_update(
    u: &mut [f64],
    v: &mut [f64],
    fo: &mut [f64],
    f: &[f64],
    ext: Option<&[f64]>,
    free: &[f64],
    inv_lam: f64,
    c: f64,
    first: bool,
) {
    #[cfg(target_arch = "x86_64")]
    {
        match simd_level() {
            // SAFETY: simd_level() checked that the CPU supports these features.
            2 => return unsafe { update_avx512(u, v, fo, f, ext, free, inv_lam, c, first) },
            // SAFETY: as above, AVX2.
            1 => return unsafe { update_avx2(u, v, fo, f, ext, free, inv_lam, c, first) },
            _ => {}
        }
    }
    update_impl(u, v, fo, f, ext, free, inv_lam, c, first)
}

/// The rows [a, a + len) of both components of u, v and the previous forces: one part of the
/// ADR update (`PdBody::adr_step`).
struct AdrRows<'a> {
    a: usize,
    u: [&'a mut [f64]; 2],
    v: [&'a mut [f64]; 2],
    fo: [&'a mut [f64]; 2],
}

impl PdBody {
    /// n × (force pass, then ADR update of the free DOFs) (docs/physics.md §3, §5.4 steps 2.3–2.5).
    pub fn iterate(&mut self, n: usize) -> AdrStats {
        let mut stats = AdrStats {
            iterations: 0,
            residual: self.adr.residual,
            damping: self.adr.damping,
            newly_broken: 0,
        };
        for _ in 0..n {
            stats.newly_broken += self.force_pass(true);
            let (c, rf, _) = self.adr_damping();
            let c = if self.adr.started { c } else { 0.0 };
            self.adr_step(c);
            self.adr.residual = rf;
            stats.iterations += 1;
            stats.residual = rf;
            stats.damping = c;
        }
        if n > 0 {
            self.refresh_views();
        }
        stats
    }

    /// Iterate until max_free |b_i| ≤ tol · max_all |b_i| (infinity norms of the force densities
    /// over free resp. all particles, internal + body force, docs/physics.md §5.5), or `max_iter`
    /// updates. When the test passes, that pass's forces are kept and no update is made.
    pub fn iterate_to_tolerance(&mut self, tol: f64, max_iter: usize) -> AdrStats {
        let mut stats = AdrStats {
            iterations: 0,
            residual: self.adr.residual,
            damping: self.adr.damping,
            newly_broken: 0,
        };
        loop {
            stats.newly_broken += self.force_pass(true);
            let (c, rf, ra) = self.adr_damping();
            self.adr.residual = rf;
            stats.residual = rf;
            if rf <= tol * ra || ra == 0.0 || stats.iterations >= max_iter {
                break;
            }
            let c = if self.adr.started { c } else { 0.0 };
            self.adr_step(c);
            stats.iterations += 1;
            stats.damping = c;
        }
        self.refresh_views();
        stats
    }

    /// Damping coefficient from the partials of the latest force pass (§3 item 2), summed in chunk
    /// order; returns (c, max|b_free|, max|b_all|).
    fn adr_damping(&self) -> (f64, f64, f64) {
        let mut t = AdrPartial::default();
        for p in &self.adr.partials {
            t.add(&p[0]);
            t.add(&p[1]);
        }
        (damping_coefficient(t.num, t.den), t.res_free, t.res_all)
    }

    /// ADR update of the free DOFs with damping c (§3 item 3). Element-wise, so any split gives the
    /// same bits; on a team it is split by the force pass's chunks, so that each thread updates
    /// the rows whose forces it has just computed (they are in its cache: done on one thread, the
    /// update cost 16 µs instead of 3 µs per case I step, from cross-core cache traffic).
    fn adr_step(&mut self, c: f64) {
        let (n, m) = (self.n, self.ny * self.w);
        let first = !self.adr.started;
        let inv_lam = self.adr.inv_lam;
        let cl = if self.parallel() {
            self.cr * self.w
        } else {
            m.max(1)
        };
        let (ux, uy) = self.u.split_at_mut(n);
        let (vx, vy) = self.adr.v.split_at_mut(n);
        let (ox, oy) = self.adr.fo.split_at_mut(n);
        let (fx, fy) = self.f.split_at(n);
        let (ex, ey) = match self.ext.as_deref() {
            Some(e) => {
                let (a, b) = e.split_at(n);
                (Some(&a[..m]), Some(&b[..m]))
            }
            None => (None, None),
        };
        let (free_x, free_y) = (&self.dof_free[..m], &self.dof_free[n..n + m]);
        let mut parts: Vec<AdrRows> = ux[..m]
            .chunks_mut(cl)
            .zip(uy[..m].chunks_mut(cl))
            .zip(vx[..m].chunks_mut(cl).zip(vy[..m].chunks_mut(cl)))
            .zip(ox[..m].chunks_mut(cl).zip(oy[..m].chunks_mut(cl)))
            .enumerate()
            .map(|(c, (((u0, u1), (v0, v1)), (o0, o1)))| AdrRows {
                a: c * cl,
                u: [u0, u1],
                v: [v0, v1],
                fo: [o0, o1],
            })
            .collect();
        let work = |p: &mut AdrRows| {
            let r = p.a..p.a + p.u[0].len();
            for (comp, (f, e, free)) in [(fx, ex, free_x), (fy, ey, free_y)].into_iter().enumerate()
            {
                adr_update(
                    p.u[comp],
                    p.v[comp],
                    p.fo[comp],
                    &f[r.clone()],
                    e.map(|e| &e[r.clone()]),
                    &free[r.clone()],
                    inv_lam,
                    c,
                    first,
                );
            }
        };
        crate::par::for_each_mut(&mut parts, work);
        self.adr.started = true;
        self.adr.damping = c;
    }
}
