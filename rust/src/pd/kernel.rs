//! The hot loops: the fused bond pass (stretch, breakage, force accumulation) and the two ADR
//! passes (damping reduction, update), over a padded lattice of slots (PHYSICS.md §1.1, §3).
//!
//! Layout. Particles live on a padded row-major lattice of width `w`; a per-slot vector field is
//! stored row-interleaved: `v[(2 r + c)·w + col]` (component c of row r), so that one row of one
//! component is contiguous. Unique bonds are the half stencil (b > 0, or b = 0 and a > 0), a bond
//! goes from slot s to s + off_k, and its constants live at `[(r·nk + k)·w + col]`. For one row and
//! one offset the inner loop is a contiguous, branch-free, vectorisable stream.
//!
//! Determinism. Rows are cut into chunks of a fixed number of rows (never depending on the thread
//! count). A chunk accumulates its own bonds' forces in a fixed order; reactions landing beyond the
//! chunk go to a spill buffer that is added afterwards, sequentially, in chunk order. Global sums
//! (damping num/den) are per-chunk partials summed in chunk order. Results are therefore bitwise
//! identical for any number of threads. No FMA contraction happens in Rust, and sqrt/div are exact
//! IEEE operations, so the AVX2 build of the loop gives the same bits as the baseline one.

/// Read-only context of a bond pass.
pub(crate) struct Ctx<'a> {
    /// Displacements, row-interleaved vector field over all lattice rows (owned + padding).
    pub u: &'a [f64],
    /// 1.0 on free slots, 0.0 elsewhere (per slot, r·w + col).
    pub free: &'a [f64],
    /// Lattice width (columns incl. padding).
    pub w: usize,
    /// Number of half-stencil offsets.
    pub nk: usize,
    /// Rows per chunk.
    pub cr: usize,
    /// Padding / stencil reach R (rows and columns).
    pub pad: usize,
    /// Present column range [c0, c1) per owned row.
    pub extent: &'a [[u32; 2]],
    /// Per offset: column shift a.
    pub a: &'a [isize],
    /// Per offset: row shift b ≥ 0.
    pub b: &'a [usize],
    /// Per offset: reference bond vector ξ (m).
    pub xi: &'a [[f64; 2]],
    /// Per offset: 1/|ξ|.
    pub inv_len: &'a [f64],
    /// Break threshold on q = (l² − L²)/L²: s ≥ s0 ⟺ q ≥ s0 (2 + s0).
    pub qcrit: f64,
    /// Per offset: the coefficient of the uniform runs.
    pub cuni: &'a [f64],
    /// Whether bonds with a non-free end may break.
    pub breakable_all: bool,
}

/// Bond status codes.
pub(crate) const NONE: u8 = 0;
/// Intact bond.
pub(crate) const ALIVE: u8 = 1;
/// Cut at t = 0 by a pre-crack.
pub(crate) const PRECUT: u8 = 2;
/// Broken during the run.
pub(crate) const BROKEN: u8 = 3;

/// Largest |q| (q = (l² − L²)/L², i.e. stretch up to ~1e-3) evaluated by the series below.
pub(crate) const Q_SERIES_MAX: f64 = 2e-3;

/// φ(q) = 1 − (1 + q)^(−1/2) by its Taylor series to q⁶; the first omitted term,
/// 429/2048 q⁷, is < 3e-20 for |q| ≤ 2e-3, i.e. below the last bit of φ (≥ 1e-3·|q|/2).
/// With it the bond force f = c (1/L − 1/l) d = (c/L) φ(q) d needs no sqrt or division, and it
/// avoids the cancellation of 1/L − 1/l (PHYSICS.md §1.1: s = (l − L)/L, e = d/l).
#[inline(always)]
fn phi_series(q: f64) -> f64 {
    const C1: f64 = 0.5;
    const C2: f64 = -3.0 / 8.0;
    const C3: f64 = 5.0 / 16.0;
    const C4: f64 = -35.0 / 128.0;
    const C5: f64 = 63.0 / 256.0;
    const C6: f64 = -231.0 / 1024.0;
    q * (C1 + q * (C2 + q * (C3 + q * (C4 + q * (C5 + q * C6)))))
}

/// Exact force factor t with f = t·d for a bond of reference length L (1/L = `inv_len`) and
/// current squared-length ratio q: t = c (1/L − 1/l) = c q L / (l (l + L)), cancellation-free.
#[inline(always)]
pub(crate) fn exact_factor(c: f64, q: f64, inv_len: f64) -> f64 {
    let len = 1.0 / inv_len;
    let l = len * (1.0 + q).sqrt();
    c * q * len / (l * (l + len))
}

/// Bond coefficients of a row segment: a slice, or one constant for a uniform run.
trait Coef: Copy {
    /// Restrict to n entries (lets the compiler drop bounds checks).
    fn take(self, n: usize) -> Self;
    /// Coefficient of entry i.
    fn at(self, i: usize) -> f64;
}

impl Coef for &[f64] {
    #[inline(always)]
    fn take(self, n: usize) -> Self {
        &self[..n]
    }
    #[inline(always)]
    fn at(self, i: usize) -> f64 {
        self[i]
    }
}

/// All bonds of the run are intact with the same coefficient (the bulk: no stream to read).
#[derive(Clone, Copy)]
struct Uniform(f64);

impl Coef for Uniform {
    #[inline(always)]
    fn take(self, _: usize) -> Self {
        self
    }
    #[inline(always)]
    fn at(self, _: usize) -> f64 {
        self.0
    }
}

/// Packs the uniform column run [u0, u1) of a (row, offset) into the unused padding column 0 of
/// its coefficient row (column 0 never holds a bond: present columns start at `pad` ≥ 1).
#[inline(always)]
pub(crate) fn pack_run(u0: usize, u1: usize) -> f64 {
    f64::from_bits((u0 as u64) | ((u1 as u64) << 32))
}

#[inline(always)]
fn unpack_run(v: f64) -> (usize, usize) {
    let b = v.to_bits();
    ((b & 0xffff_ffff) as usize, (b >> 32) as usize)
}

/// Bond geometry of one row segment for one offset: relative displacement η = u_j − u_i.
struct Seg<'a> {
    uix: &'a [f64],
    uiy: &'a [f64],
    ujx: &'a [f64],
    ujy: &'a [f64],
}

/// Stretch/force of one row segment for one offset, accumulated into (ox, oy) with + and into
/// (px, py) with − (Newton's third law), or into (tx, ty) only when `P` is false. Bonds that
/// reach q ≥ q_crit (s ≥ s0) or leave the series range get zero force here and a flag; the cold
/// path decides (break, or add the exact force). Returns whether any live bond was flagged.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_forces<const P: bool, C: Coef>(
    g: &Seg,
    bc: C,
    n: usize,
    ox: &mut [f64],
    oy: &mut [f64],
    px: &mut [f64],
    py: &mut [f64],
    xi: [f64; 2],
    inv_len: f64,
    qcrit: f64,
) -> bool {
    let bc = bc.take(n);
    let (uix, uiy, ujx, ujy) = (&g.uix[..n], &g.uiy[..n], &g.ujx[..n], &g.ujy[..n]);
    let (ox, oy) = (&mut ox[..n], &mut oy[..n]);
    let (px, py) = if P {
        (&mut px[..n], &mut py[..n])
    } else {
        (&mut px[..0], &mut py[..0])
    };
    let inv_len2 = inv_len * inv_len;
    let mut flag = 0u8;
    for i in 0..n {
        let ex = ujx[i] - uix[i];
        let ey = ujy[i] - uiy[i];
        let q = (2.0 * (xi[0] * ex + xi[1] * ey) + (ex * ex + ey * ey)) * inv_len2;
        let c = bc.at(i);
        let ok = q < qcrit && q.abs() <= Q_SERIES_MAX;
        let t = if ok { c * inv_len * phi_series(q) } else { 0.0 };
        let fx = t * (xi[0] + ex);
        let fy = t * (xi[1] + ey);
        flag |= ((!ok) as u8) & ((c != 0.0) as u8);
        if P {
            ox[i] += fx;
            oy[i] += fy;
            px[i] -= fx;
            py[i] -= fy;
        } else {
            ox[i] = fx;
            oy[i] = fy;
        }
    }
    flag != 0
}

/// One chunk of the bond pass. `f` are the chunk's force rows (zeroed here), `bc`/`bcy`/`status`
/// its bonds, `scratch` its spill rows (2·pad·w) followed by a 2·w temporary row. Returns the
/// number of bonds broken in this pass.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn chunk_impl(
    ctx: &Ctx,
    chunk: usize,
    f: &mut [f64],
    bc: &mut [f64],
    mut bcy: Option<&mut [f64]>,
    status: &mut [u8],
    scratch: &mut [f64],
) -> usize {
    let w = ctx.w;
    let nk = ctx.nk;
    let nrows = f.len() / (2 * w);
    f.fill(0.0);
    let (spill, tmp) = scratch.split_at_mut(2 * ctx.pad * w);
    spill.fill(0.0);
    let (tx, ty) = tmp.split_at_mut(w);
    let mut broken = 0usize;
    let literal = bcy.is_some();
    for lr in 0..nrows {
        let r = chunk * ctx.cr + lr;
        let [e0, e1] = ctx.extent[r];
        let (e0, e1) = (e0 as usize, e1 as usize);
        if e0 >= e1 {
            continue;
        }
        let bx = 2 * r * w;
        let mut run = (e1, e1);
        for piece in 0..3 * nk {
            let k = piece / 3;
            if piece % 3 == 0 {
                // Read once per offset: a break below invalidates the stored run, not this one.
                let (u0, u1) = unpack_run(bc[(lr * nk + k) * w]);
                run = if u0 < u1 {
                    (u0.max(e0), u1.min(e1).max(u0.max(e0)))
                } else {
                    (e1, e1)
                };
            }
            let (u0, u1) = run;
            let (c0, c1, uniform) = match piece % 3 {
                0 => (e0, u0.max(e0), false),
                1 => (u0, u1, true),
                _ => (u1.max(e0), e1, false),
            };
            if c0 >= c1 {
                continue;
            }
            let n = c1 - c0;
            let a = ctx.a[k];
            let b = ctx.b[k];
            let bj = 2 * (r + b) * w;
            let cj = (c0 as isize + a) as usize;
            let bo = (lr * nk + k) * w + c0;
            let seg = Seg {
                uix: &ctx.u[bx + c0..bx + c1],
                uiy: &ctx.u[bx + w + c0..bx + w + c1],
                ujx: &ctx.u[bj + cj..bj + cj + n],
                ujy: &ctx.u[bj + w + cj..bj + w + cj + n],
            };
            let lt = lr + b;
            let ox = 2 * lr * w;
            // Fused path: the other end lies in another row (b > 0), central forces.
            let fused = b > 0 && !literal;
            let flag = if fused {
                let (head, tail) = f.split_at_mut(2 * (lr + 1) * w);
                let (own_x, own_y) = head[ox..].split_at_mut(w);
                let (dst, base) = if lt < nrows {
                    (tail, 2 * (lt - lr - 1) * w)
                } else {
                    (&mut *spill, 2 * (lt - nrows) * w)
                };
                let (oth_x, oth_y) = dst[base..base + 2 * w].split_at_mut(w);
                let (ox_, oy_) = (&mut own_x[c0..c1], &mut own_y[c0..c1]);
                let (px_, py_) = (&mut oth_x[cj..cj + n], &mut oth_y[cj..cj + n]);
                let (xk, il) = (ctx.xi[k], ctx.inv_len[k]);
                if uniform {
                    row_forces::<true, _>(
                        &seg,
                        Uniform(ctx.cuni[k]),
                        n,
                        ox_,
                        oy_,
                        px_,
                        py_,
                        xk,
                        il,
                        ctx.qcrit,
                    )
                } else {
                    row_forces::<true, _>(
                        &seg,
                        &bc[bo..bo + n],
                        n,
                        ox_,
                        oy_,
                        px_,
                        py_,
                        xk,
                        il,
                        ctx.qcrit,
                    )
                }
            } else {
                let (z0, z1) = (&mut [][..], &mut [][..]);
                row_forces::<false, _>(
                    &seg,
                    &bc[bo..bo + n],
                    n,
                    tx,
                    ty,
                    z0,
                    z1,
                    ctx.xi[k],
                    ctx.inv_len[k],
                    ctx.qcrit,
                )
            };
            // Flagged bonds (rare): break them (irreversible, PHYSICS.md §1.1), or give them the
            // exact force (outside the series range, or unbreakable). Zero force was used so far.
            if flag {
                for i in 0..n {
                    let c = bc[bo + i];
                    if c == 0.0 {
                        continue;
                    }
                    let ex = seg.ujx[i] - seg.uix[i];
                    let ey = seg.ujy[i] - seg.uiy[i];
                    let (xk, il) = (ctx.xi[k], ctx.inv_len[k]);
                    let q = (2.0 * (xk[0] * ex + xk[1] * ey) + (ex * ex + ey * ey)) * (il * il);
                    if q < ctx.qcrit && q.abs() <= Q_SERIES_MAX {
                        continue;
                    }
                    let si = r * w + c0 + i;
                    let sj = (r + b) * w + cj + i;
                    if q >= ctx.qcrit
                        && (ctx.breakable_all || (ctx.free[si] != 0.0 && ctx.free[sj] != 0.0))
                    {
                        bc[bo + i] = 0.0;
                        if let Some(bcy) = bcy.as_deref_mut() {
                            bcy[bo + i] = 0.0;
                        }
                        status[bo + i] = BROKEN;
                        broken += 1;
                        // The run is no longer uniform: later passes read the coefficients.
                        bc[(lr * nk + k) * w] = pack_run(0, 0);
                        continue;
                    }
                    let t = exact_factor(c, q, il);
                    let (fx, fy) = (t * (xk[0] + ex), t * (xk[1] + ey));
                    if fused {
                        f[ox + c0 + i] += fx;
                        f[ox + w + c0 + i] += fy;
                        let (dst, base) = if lt < nrows {
                            (&mut *f, 2 * lt * w)
                        } else {
                            (&mut *spill, 2 * (lt - nrows) * w)
                        };
                        dst[base + cj + i] -= fx;
                        dst[base + w + cj + i] -= fy;
                    } else {
                        tx[i] = fx;
                        ty[i] = fy;
                    }
                }
            }
            if fused {
                continue;
            }
            if let Some(bcy) = bcy.as_deref_mut() {
                // Paper-literal factor: the y component carries k_y instead of k_x (§2.3).
                for i in 0..n {
                    let c = bc[bo + i];
                    if c != 0.0 {
                        ty[i] *= bcy[bo + i] / c;
                    }
                }
            }
            // Own end: + f.
            for (d, s) in f[ox + c0..ox + c1].iter_mut().zip(&tx[..n]) {
                *d += *s;
            }
            for (d, s) in f[ox + w + c0..ox + w + c1].iter_mut().zip(&ty[..n]) {
                *d += *s;
            }
            // Other end: − f (Newton's third law), into this chunk or its spill rows.
            let (dst, base) = if lt < nrows {
                (&mut *f, 2 * lt * w)
            } else {
                (&mut *spill, 2 * (lt - nrows) * w)
            };
            for (d, s) in dst[base + cj..base + cj + n].iter_mut().zip(&tx[..n]) {
                *d -= *s;
            }
            for (d, s) in dst[base + w + cj..base + w + cj + n]
                .iter_mut()
                .zip(&ty[..n])
            {
                *d -= *s;
            }
        }
    }
    broken
}

/// Instantiates `chunk_impl` for one set of target features (no FMA: same bits as baseline).
macro_rules! chunk_variant {
    ($name:ident, $feat:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        #[allow(clippy::too_many_arguments)]
        fn $name(
            ctx: &Ctx,
            chunk: usize,
            f: &mut [f64],
            bc: &mut [f64],
            bcy: Option<&mut [f64]>,
            status: &mut [u8],
            scratch: &mut [f64],
        ) -> usize {
            chunk_impl(ctx, chunk, f, bc, bcy, status, scratch)
        }
    };
}
chunk_variant!(chunk_avx2, "avx2");
chunk_variant!(chunk_avx512, "avx512f,avx512vl,avx512dq,avx2");

/// Vector level used by the bond pass: 2 = AVX-512, 1 = AVX2, 0 = baseline. Detected once;
/// `PDNSM_SIMD=avx2|baseline` caps it (results are the same bits at every level).
pub(crate) fn simd_level() -> u8 {
    static LEVEL: std::sync::OnceLock<u8> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let cap = match std::env::var("PDNSM_SIMD").as_deref() {
                Ok("baseline") => 0,
                Ok("avx2") => 1,
                _ => 2,
            };
            let avx512 = std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512dq");
            let level = if avx512 {
                2
            } else if std::arch::is_x86_feature_detected!("avx2") {
                1
            } else {
                0
            };
            level.min(cap)
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            0
        }
    })
}

/// One chunk of the bond pass, with the widest vector unit available (same bits either way:
/// only IEEE add/mul/div/sqrt are used and Rust never contracts them into FMA).
#[allow(clippy::too_many_arguments)]
pub(crate) fn force_chunk(
    ctx: &Ctx,
    chunk: usize,
    f: &mut [f64],
    bc: &mut [f64],
    bcy: Option<&mut [f64]>,
    status: &mut [u8],
    scratch: &mut [f64],
) -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        match simd_level() {
            // SAFETY: simd_level() checked that the CPU supports these features.
            2 => return unsafe { chunk_avx512(ctx, chunk, f, bc, bcy, status, scratch) },
            // SAFETY: as above, AVX2.
            1 => return unsafe { chunk_avx2(ctx, chunk, f, bc, bcy, status, scratch) },
            _ => {}
        }
    }
    chunk_impl(ctx, chunk, f, bc, bcy, status, scratch)
}

/// Per-chunk partial sums of the ADR damping estimate and residuals (PHYSICS.md §3 item 2).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct AdrPartial {
    /// Σ U² K_ii over free DOFs with v ≠ 0.
    pub num: f64,
    /// Σ U² over free DOFs.
    pub den: f64,
    /// max |b| over free DOFs (internal + body force).
    pub res_free: f64,
    /// max |b| over all present DOFs.
    pub res_all: f64,
}

/// ADR inputs of one chunk of rows (row-interleaved fields, slices of the chunk's rows).
pub(crate) struct AdrRows<'a> {
    /// Displacement rows.
    pub u: &'a mut [f64],
    /// Velocity rows.
    pub v: &'a mut [f64],
    /// Previous internal force rows.
    pub fo: &'a mut [f64],
    /// Current internal force rows.
    pub f: &'a [f64],
    /// Body force rows (None = zero).
    pub ext: Option<&'a [f64]>,
    /// Free mask of the chunk's slots.
    pub free: &'a [f64],
}

/// Damping reduction of one chunk: K_ii = −(F^n − F^{n−1})/(λ v^{n−1/2}), skipped where v = 0.
pub(crate) fn adr_reduce(
    rows: &AdrRows,
    w: usize,
    extent: &[[u32; 2]],
    inv_lam: f64,
) -> AdrPartial {
    let mut p = AdrPartial::default();
    let nrows = rows.f.len() / (2 * w);
    for lr in 0..nrows {
        let [c0, c1] = extent[lr];
        for comp in 0..2 {
            let o = (2 * lr + comp) * w;
            for col in c0 as usize..c1 as usize {
                let i = o + col;
                let fi = rows.f[i];
                let ft = fi + rows.ext.map_or(0.0, |e| e[i]);
                if rows.free[lr * w + col] != 0.0 {
                    let u = rows.u[i];
                    let v = rows.v[i];
                    if v != 0.0 {
                        p.num += u * u * (-(fi - rows.fo[i]) * inv_lam / v);
                    }
                    p.den += u * u;
                    p.res_free = p.res_free.max(ft.abs());
                }
                p.res_all = p.res_all.max(ft.abs());
            }
        }
    }
    p
}

/// ADR update of one chunk (paper Eqs. 19–20, PHYSICS.md §3 item 3) with Δt = 1:
/// first step v = F/(2λ); then v ← ((2 − c) v + 2F/λ)/(2 + c); U ← U + v; F^{n−1} ← F^n.
pub(crate) fn adr_update(
    rows: &mut AdrRows,
    w: usize,
    extent: &[[u32; 2]],
    inv_lam: f64,
    c: f64,
    first: bool,
) {
    let nrows = rows.f.len() / (2 * w);
    let (a, d) = (2.0 - c, 2.0 + c);
    for lr in 0..nrows {
        let [c0, c1] = extent[lr];
        for comp in 0..2 {
            let o = (2 * lr + comp) * w;
            for col in c0 as usize..c1 as usize {
                let i = o + col;
                let fi = rows.f[i];
                if rows.free[lr * w + col] != 0.0 {
                    let ft = fi + rows.ext.map_or(0.0, |e| e[i]);
                    let vn = if first {
                        0.5 * ft * inv_lam
                    } else {
                        (a * rows.v[i] + 2.0 * ft * inv_lam) / d
                    };
                    rows.v[i] = vn;
                    rows.u[i] += vn;
                }
                rows.fo[i] = fi;
            }
        }
    }
}
