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
    /// Per offset: break length |ξ|(1 + s0): s ≥ s0 ⟺ l ≥ this.
    pub lcrit: &'a [f64],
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

/// Stretch and force of one row segment for one offset, into (tx, ty); returns whether some live
/// bond reached the critical stretch. f = c·s·e with s = (l − L)/L, e = d/l, i.e. c(1/L − 1/l)·d.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_forces(
    uix: &[f64],
    uiy: &[f64],
    ujx: &[f64],
    ujy: &[f64],
    bc: &[f64],
    tx: &mut [f64],
    ty: &mut [f64],
    xi: [f64; 2],
    inv_len: f64,
    lcrit: f64,
) -> bool {
    let n = bc.len();
    let (uix, uiy, ujx, ujy, tx, ty) = (
        &uix[..n],
        &uiy[..n],
        &ujx[..n],
        &ujy[..n],
        &mut tx[..n],
        &mut ty[..n],
    );
    let mut flag = 0u8;
    for i in 0..n {
        let dx = xi[0] + (ujx[i] - uix[i]);
        let dy = xi[1] + (ujy[i] - uiy[i]);
        let l = (dx * dx + dy * dy).sqrt();
        let c = bc[i];
        let t = if c != 0.0 {
            c * (inv_len - 1.0 / l)
        } else {
            0.0
        };
        tx[i] = t * dx;
        ty[i] = t * dy;
        flag |= ((l >= lcrit) as u8) & ((c != 0.0) as u8);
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
    for lr in 0..nrows {
        let r = chunk * ctx.cr + lr;
        let [c0, c1] = ctx.extent[r];
        let (c0, c1) = (c0 as usize, c1 as usize);
        if c0 >= c1 {
            continue;
        }
        let n = c1 - c0;
        let bx = 2 * r * w;
        for k in 0..nk {
            let a = ctx.a[k];
            let b = ctx.b[k];
            let bj = 2 * (r + b) * w;
            let cj = (c0 as isize + a) as usize;
            let bo = (lr * nk + k) * w + c0;
            let flag = {
                let uix = &ctx.u[bx + c0..bx + c1];
                let uiy = &ctx.u[bx + w + c0..bx + w + c1];
                let ujx = &ctx.u[bj + cj..bj + cj + n];
                let ujy = &ctx.u[bj + w + cj..bj + w + cj + n];
                let bck = &bc[bo..bo + n];
                row_forces(
                    uix,
                    uiy,
                    ujx,
                    ujy,
                    bck,
                    tx,
                    ty,
                    ctx.xi[k],
                    ctx.inv_len[k],
                    ctx.lcrit[k],
                )
            };
            if let Some(bcy) = bcy.as_deref_mut() {
                // Paper-literal factor: the y component carries k_y instead of k_x (§2.3).
                for i in 0..n {
                    let c = bc[bo + i];
                    if c != 0.0 {
                        ty[i] *= bcy[bo + i] / c;
                    }
                }
            }
            if flag {
                // Cold path: break bonds (irreversible, PHYSICS.md §1.1), recomputing the same l.
                for i in 0..n {
                    let c = bc[bo + i];
                    if c == 0.0 {
                        continue;
                    }
                    let dx = ctx.xi[k][0] + (ctx.u[bj + cj + i] - ctx.u[bx + c0 + i]);
                    let dy = ctx.xi[k][1] + (ctx.u[bj + w + cj + i] - ctx.u[bx + w + c0 + i]);
                    let l = (dx * dx + dy * dy).sqrt();
                    if l >= ctx.lcrit[k] {
                        let si = r * w + c0 + i;
                        let sj = (r + b) * w + cj + i;
                        if ctx.breakable_all || (ctx.free[si] != 0.0 && ctx.free[sj] != 0.0) {
                            bc[bo + i] = 0.0;
                            if let Some(bcy) = bcy.as_deref_mut() {
                                bcy[bo + i] = 0.0;
                            }
                            status[bo + i] = BROKEN;
                            tx[i] = 0.0;
                            ty[i] = 0.0;
                            broken += 1;
                        }
                    }
                }
            }
            // Own end: + f.
            let ox = 2 * lr * w;
            for (d, s) in f[ox + c0..ox + c1].iter_mut().zip(&tx[..n]) {
                *d += *s;
            }
            for (d, s) in f[ox + w + c0..ox + w + c1].iter_mut().zip(&ty[..n]) {
                *d += *s;
            }
            // Other end: − f (Newton's third law), into this chunk or its spill rows.
            let lt = lr + b;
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

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn chunk_avx2(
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

/// One chunk of the bond pass, with the widest vector unit available (same bits either way).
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
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { chunk_avx2(ctx, chunk, f, bc, bcy, status, scratch) };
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
