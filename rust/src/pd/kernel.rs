//! The hot loop of the bond pass over one chunk of rows: stretch, breakage, force accumulation
//! (docs/physics.md §1.1), vectorised; the lattice and bond layout it reads; the bond status codes; the
//! SIMD level detection shared with the ADR loops (`adr`). The pass around it is `forces`.
//!
//! Layout. Particles live on a row-major lattice of width `w`: slot s = r·w + col. A
//! vector field stores all x components first, then all y components: `v[s]`, `v[n + s]` (n =
//! field stride ≥ all slots a pass can touch). Unique bonds are the half stencil (b > 0, or b = 0
//! and a > 0); a bond goes from slot s to s + off_k with off_k = b·w + a, a constant per offset,
//! so for one chunk of rows and one offset the bonds form ONE contiguous stream over the chunk's
//! slots (slots without a bond, e.g. partners past the row end whose flat index wraps into the
//! next row, have coefficient 0). Per-bond constants live chunk-major, tile by tile (see
//! [`Ctx::tl`]), so the pass reads them as one sequential stream. Why: the paper's substructure is only ~56
//! particles wide, so per-row segments (the first design) spent much of the time in segment set-up
//! and vector remainders; whole-chunk streams of ~1000 bonds do not.
//!
//! Vector blocks. The stream is processed in blocks of [`LANES`] bonds written as fixed-size array
//! loops, so the compiler maps one block to one AVX-512 register (or two AVX2, or four SSE2 ones)
//! with the SAME operations in the same order: the results are bitwise identical at every SIMD
//! level (no FMA contraction happens in Rust; sqrt/div are exact IEEE operations). A block first
//! adds its forces to its own ends, then subtracts them at the other ends, which is well defined
//! even when off_k < LANES (then the two ranges overlap).
//!
//! Determinism. Rows are cut into chunks of a fixed number of rows (never depending on the thread
//! count); the stream of a chunk is cut into fixed tiles of [`TILE`] slots (all offsets of a tile
//! before the next tile: the working set stays in L1 for wide lattices). A chunk accumulates its
//! bonds' forces into a private buffer that also holds the `pad` rows beyond the chunk (spill);
//! the spill is added to the next chunk's head rows afterwards, sequentially, in chunk order.
//! Damping sums (`adr`) are explicit 8-lane partials over fixed slot ranges, summed in a fixed order.
//! Results are therefore bitwise identical for any number of threads.

/// Bonds per vector block (one AVX-512 register of f64).
pub(crate) const LANES: usize = 8;
/// Largest tile of a chunk stream (multiple of [`LANES`]).
pub(crate) const TILE: usize = 512;

/// Local bond index in a chunk of the bond of offset k at stream position j (see [`Ctx::tl`]).
#[inline]
pub(crate) fn local_bond(k: usize, j: usize, nk: usize, tl: usize) -> usize {
    ((j / tl) * nk + k) * tl + j % tl
}

/// Inverse of [`local_bond`]: (k, j).
#[inline]
pub(crate) fn local_bond_inv(b: usize, nk: usize, tl: usize) -> (usize, usize) {
    let (t, r) = (b / (nk * tl), b % (nk * tl));
    (r / tl, t * tl + r % tl)
}

/// Read-only context of a bond pass.
pub(crate) struct Ctx<'a> {
    /// Displacements: x block [0, n), y block [n, 2n).
    pub u: &'a [f64],
    /// Field stride (start of the y block).
    pub n: usize,
    /// 1.0 on free slots, 0.0 elsewhere (length n).
    pub free: &'a [f64],
    /// Lattice width (columns incl. padding).
    pub w: usize,
    /// Number of half-stencil offsets.
    pub nk: usize,
    /// Rows per chunk.
    pub cr: usize,
    /// Tile length (multiple of LANES, ≤ TILE): the chunk stream is ntile tiles of tl slots,
    /// and a chunk's bond constants are stored tile by tile, offset by offset: local bond
    /// index (t·nk + k)·tl + jj for stream position j = t·tl + jj (one sequential stream).
    pub tl: usize,
    /// Per offset: slot shift off_k = b·w + a (> 0).
    pub off: &'a [usize],
    /// Per offset: reference bond vector ξ (m).
    pub xi: &'a [[f64; 2]],
    /// Per offset: 1/|ξ|.
    pub inv_len: &'a [f64],
    /// Break threshold on q = (l² − L²)/L²: s ≥ s0 ⟺ q ≥ s0 (2 + s0).
    pub qcrit: f64,
    /// Whether q_crit ≤ [`Q_SERIES5_MAX`]: then the shorter series φ₅ is used (see there).
    pub short_series: bool,
    /// Whether bonds with a non-free end may break.
    pub breakable_all: bool,
    /// Softening law (docs/physics.md §1.7); `None` for brittle bonds (then `qcrit` is the
    /// break threshold).
    pub soft: Option<super::bond_law::Softening>,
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
/// Largest |q| evaluated by the series to q⁵: the first omitted term, 231/1024 q⁶, is below
/// 0.5 ulp of φ (≈ q/2) for |q| ≤ 7e-4 (0.451 q⁵ ≤ 7.6e-17). Bodies whose bonds break before
/// that (q_crit ≤ 7e-4, s0 ≤ 3.5e-4, e.g. the paper's concrete, s0 = 8e-5) use it: one
/// multiply and one add less per bond; larger |q| (strong compression) take the exact path.
pub(crate) const Q_SERIES5_MAX: f64 = 7e-4;

/// φ(q) = 1 − (1 + q)^(−1/2) by its Taylor series to q⁶; the first omitted term,
/// 429/2048 q⁷, is < 3e-20 for |q| ≤ 2e-3, i.e. below the last bit of φ (≥ 1e-3·|q|/2).
/// With it the bond force f = c (1/L − 1/l) d = (c/L) φ(q) d needs no sqrt or division, and it
/// avoids the cancellation of 1/L − 1/l (docs/physics.md §1.1: s = (l − L)/L, e = d/l).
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

/// φ(q) by its Taylor series to q⁵, for |q| ≤ [`Q_SERIES5_MAX`].
#[inline(always)]
fn phi_series5(q: f64) -> f64 {
    const C1: f64 = 0.5;
    const C2: f64 = -3.0 / 8.0;
    const C3: f64 = 5.0 / 16.0;
    const C4: f64 = -35.0 / 128.0;
    const C5: f64 = 63.0 / 256.0;
    q * (C1 + q * (C2 + q * (C3 + q * (C4 + q * C5))))
}

/// Exact force factor t with f = t·d for a bond of reference length L (1/L = `inv_len`) and
/// current squared-length ratio q: t = c (1/L − 1/l) = c q L / (l (l + L)), cancellation-free.
#[inline(always)]
pub(crate) fn exact_factor(c: f64, q: f64, inv_len: f64) -> f64 {
    let len = 1.0 / inv_len;
    let l = len * (1.0 + q).sqrt();
    c * q * len / (l * (l + len))
}

/// Mutable data of one chunk of the bond pass.
pub(crate) struct Chunk<'a> {
    /// Chunk index.
    pub index: usize,
    /// Final force densities of the chunk's rows: x part.
    pub fx: &'a mut [f64],
    /// Final force densities of the chunk's rows: y part.
    pub fy: &'a mut [f64],
    /// Private accumulator: x block then y block, each `acc.len()/2` long (rows + spill).
    pub acc: &'a mut [f64],
    /// Bond coefficients c of the chunk (x, or both without the paper-literal factor), nk·lp.
    pub bc: &'a mut [f64],
    /// c/|ξ| of the same bonds: the only stream the fast path reads (t = (c/|ξ|)·φ(q)).
    pub bcl: &'a mut [f64],
    /// Paper-literal y coefficients (§2.3), nk·lp.
    pub bcy: Option<&'a mut [f64]>,
    /// Bond status of the chunk, nk·lp.
    pub status: &'a mut [u8],
    /// Local bond indices (k·lp + j) broken in this pass, in stream order.
    pub broken: &'a mut Vec<usize>,
    /// Softening bodies: the largest stretch each bond has reached beyond s0 (0 while elastic),
    /// nk·lp (docs/physics.md §1.7).
    pub smax: Option<&'a mut [f64]>,
}

/// The marker of a softened bond in the c/|ξ| stream (negative: the fast path leaves it to
/// the slow one, which reads c and the bond's largest stretch).
pub(crate) const SOFTENED: f64 = -1.0;

/// Forces that replace the fast path's ones in some lanes of a block.
type Override = ([bool; LANES], [f64; LANES], [f64; LANES]);

/// Slow path of one block: lanes with c ≠ 0 that left the series range or reached q ≥ q_crit
/// (they got zero force so far). Break them (irreversible, docs/physics.md §1.1; booked in `broken`
/// and applied to the bond arrays after the chunk, as nothing reads them again in this pass) or
/// give them the exact force (outside the series range, or unbreakable). Softening bodies
/// (§1.7): a bond past s0 raises its largest stretch (`smax`; newly softened bonds are booked in
/// `soft` and marked in the c/|ξ| stream after the chunk), breaks at s1, and carries the secant
/// force c (1 − d) s in tension, c s in compression. Returns the replacement forces by value
/// (the fast path's arrays stay in registers).
#[cold]
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn cold_block(
    ctx: &Ctx,
    bc: &[f64],
    broken: &mut Vec<usize>,
    mut smax: Option<&mut [f64]>,
    soft: &mut Vec<usize>,
    cls: &[f64; LANES],
    k: usize,
    b0: usize,
    s: usize,
) -> Override {
    let n = ctx.n;
    let off = ctx.off[k];
    let (xk, il) = (ctx.xi[k], ctx.inv_len[k]);
    let qmax = if ctx.short_series {
        Q_SERIES5_MAX
    } else {
        Q_SERIES_MAX
    };
    let mut out: Override = ([false; LANES], [0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        let c = bc[b0 + l];
        if c == 0.0 {
            continue;
        }
        let (si, sj) = (s + l, s + l + off);
        let ex = ctx.u[sj] - ctx.u[si];
        let ey = ctx.u[n + sj] - ctx.u[n + si];
        let q = (2.0 * (xk[0] * ex + xk[1] * ey) + (ex * ex + ey * ey)) * (il * il);
        if q < ctx.qcrit && q.abs() <= qmax && cls[l] >= 0.0 {
            continue;
        }
        out.0[l] = true;
        let breakable = ctx.breakable_all || (ctx.free[si] != 0.0 && ctx.free[sj] != 0.0);
        let mut c = c;
        if let (Some(law), Some(sm)) = (ctx.soft, smax.as_deref_mut()) {
            let b = b0 + l;
            // s = √(1 + q) − 1 without cancellation.
            let st = q / (1.0 + (1.0 + q).sqrt());
            if breakable && st > law.s0 && st > sm[b] {
                if st >= law.s1 {
                    broken.push(b);
                    continue;
                }
                if sm[b] == 0.0 {
                    soft.push(b);
                }
                sm[b] = st;
            }
            if st > 0.0 {
                c *= law.secant_factor(sm[b]);
            }
        } else if q >= ctx.qcrit && breakable {
            broken.push(b0 + l);
            continue;
        }
        let t = exact_factor(c, q, il);
        out.1[l] = t * (xk[0] + ex);
        out.2[l] = t * (xk[1] + ey);
    }
    out
}

/// One chunk of the bond pass into its private accumulator, then its rows copied to `fx`/`fy`.
/// Returns the number of bonds broken in this pass.
#[inline(always)]
fn chunk_impl<const SHORT: bool, const SOFT: bool>(ctx: &Ctx, ch: &mut Chunk) -> usize {
    let (w, nk, tl, n) = (ctx.w, ctx.nk, ctx.tl, ctx.n);
    let Chunk {
        index,
        fx: out_x,
        fy: out_y,
        acc,
        bc,
        bcl,
        bcy,
        status,
        broken,
        smax,
    } = ch;
    let mut soft = Vec::new();
    let s0 = *index * ctx.cr * w;
    let len = out_x.len();
    let ln = len.div_ceil(LANES) * LANES;
    let half = acc.len() / 2;
    acc.fill(0.0);
    broken.clear();
    let (ux, uy) = ctx.u.split_at(n);
    let (ax, ay) = acc.split_at_mut(half);
    let qcrit = ctx.qcrit;
    let qmax = if SHORT { Q_SERIES5_MAX } else { Q_SERIES_MAX };
    let mut t0 = 0;
    while t0 < ln {
        let t1 = (t0 + tl).min(ln);
        let m = t1 - t0;
        for k in 0..nk {
            let tb = ((t0 / tl) * nk + k) * tl;
            let off = ctx.off[k];
            let xi = ctx.xi[k];
            let il = ctx.inv_len[k];
            let il2 = il * il;
            // Per (tile, offset) streams, sliced once: no bounds checks in the block loop.
            let (a, b) = (s0 + t0, s0 + t0 + off);
            let (uix, uiy) = (&ux[a..a + m], &uy[a..a + m]);
            let (ujx, ujy) = (&ux[b..b + m], &uy[b..b + m]);
            let cls = &bcl[tb..tb + m];
            let blocks = uix
                .chunks_exact(LANES)
                .zip(uiy.chunks_exact(LANES))
                .zip(ujx.chunks_exact(LANES).zip(ujy.chunks_exact(LANES)))
                .zip(cls.chunks_exact(LANES))
                .enumerate();
            for (bk, (((uix, uiy), (ujx, ujy)), cc)) in blocks {
                let cc: &[f64; LANES] = cc.try_into().unwrap();
                if *cc == [0.0; LANES] {
                    // No bond in the block (collar pairs, outside columns, broken).
                    continue;
                }
                let (uix, uiy): (&[f64; LANES], &[f64; LANES]) =
                    (uix.try_into().unwrap(), uiy.try_into().unwrap());
                let (ujx, ujy): (&[f64; LANES], &[f64; LANES]) =
                    (ujx.try_into().unwrap(), ujy.try_into().unwrap());
                let mut fx = [0.0; LANES];
                let mut fy = [0.0; LANES];
                let mut bad = [false; LANES];
                for l in 0..LANES {
                    let ex = ujx[l] - uix[l];
                    let ey = ujy[l] - uiy[l];
                    let q = (2.0 * (xi[0] * ex + xi[1] * ey) + (ex * ex + ey * ey)) * il2;
                    // Non-short-circuit `&`/`|`: branch-free, so one block is one vector.
                    let ok = (q < qcrit) & (q.abs() <= qmax);
                    // Softened bonds (negative marker) take the slow path.
                    let ok = if SOFT { ok & (cc[l] >= 0.0) } else { ok };
                    let t = cc[l] * if SHORT { phi_series5(q) } else { phi_series(q) };
                    let t = if ok { t } else { 0.0 };
                    fx[l] = t * (xi[0] + ex);
                    fy[l] = t * (xi[1] + ey);
                    bad[l] = !ok & (cc[l] != 0.0);
                }
                let j = t0 + bk * LANES;
                let b0 = tb + bk * LANES;
                if bad.iter().fold(false, |a, &b| a | b) {
                    let (mk, x, y) = cold_block(
                        ctx,
                        bc,
                        broken,
                        smax.as_deref_mut(),
                        &mut soft,
                        cc,
                        k,
                        b0,
                        s0 + j,
                    );
                    for l in 0..LANES {
                        fx[l] = if mk[l] { x[l] } else { fx[l] };
                        fy[l] = if mk[l] { y[l] } else { fy[l] };
                    }
                }
                if let Some(bcy) = bcy.as_deref() {
                    // Paper-literal factor: the y component carries k_y instead of k_x (§2.3).
                    for l in 0..LANES {
                        let cx = bc[b0 + l];
                        if cx != 0.0 {
                            fy[l] *= bcy[b0 + l] / cx;
                        }
                    }
                }
                // Own end: + f.
                let ox: &mut [f64; LANES] = (&mut ax[j..j + LANES]).try_into().unwrap();
                for l in 0..LANES {
                    ox[l] += fx[l];
                }
                let oy: &mut [f64; LANES] = (&mut ay[j..j + LANES]).try_into().unwrap();
                for l in 0..LANES {
                    oy[l] += fy[l];
                }
                // Other end: − f (Newton's third law).
                let px: &mut [f64; LANES] = (&mut ax[j + off..j + off + LANES]).try_into().unwrap();
                for l in 0..LANES {
                    px[l] -= fx[l];
                }
                let py: &mut [f64; LANES] = (&mut ay[j + off..j + off + LANES]).try_into().unwrap();
                for l in 0..LANES {
                    py[l] -= fy[l];
                }
            }
        }
        t0 = t1;
    }
    // Bonds that softened in this pass: the slow path from the next pass on.
    for &bi in &soft {
        bcl[bi] = SOFTENED;
    }
    // Breaks of this pass: irreversible from the next pass on.
    for &bi in broken.iter() {
        bc[bi] = 0.0;
        bcl[bi] = 0.0;
        if let Some(bcy) = bcy.as_deref_mut() {
            bcy[bi] = 0.0;
        }
        status[bi] = BROKEN;
    }
    out_x.copy_from_slice(&acc[..len]);
    out_y.copy_from_slice(&acc[half..half + len]);
    broken.len()
}

/// Instantiates `chunk_impl` for one set of target features (no FMA: same bits as baseline).
macro_rules! chunk_variant {
    ($name:ident, $feat:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        fn $name(ctx: &Ctx, ch: &mut Chunk) -> usize {
            match (ctx.short_series, ctx.soft.is_some()) {
                (true, false) => chunk_impl::<true, false>(ctx, ch),
                (false, false) => chunk_impl::<false, false>(ctx, ch),
                (true, true) => chunk_impl::<true, true>(ctx, ch),
                (false, true) => chunk_impl::<false, true>(ctx, ch),
            }
        }
    };
}
chunk_variant!(chunk_avx2, "avx2");
chunk_variant!(chunk_avx512, "avx512f,avx512vl,avx512dq,avx2");

/// Test hook: a further cap on the vector level (255 = none), so one process can compare levels.
#[cfg(test)]
pub(crate) static SIMD_TEST_CAP: std::sync::atomic::AtomicU8 =
    std::sync::atomic::AtomicU8::new(255);

/// Vector level used by the bond pass: 2 = AVX-512, 1 = AVX2, 0 = baseline. Detected once;
/// `PDNSM_SIMD=avx2|baseline` caps it (results are the same bits at every level).
pub(crate) fn simd_level() -> u8 {
    #[cfg(test)]
    {
        let cap = SIMD_TEST_CAP.load(std::sync::atomic::Ordering::Relaxed);
        detected_level().min(cap)
    }
    #[cfg(not(test))]
    detected_level()
}

fn detected_level() -> u8 {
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
pub(crate) fn force_chunk(ctx: &Ctx, ch: &mut Chunk) -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        match simd_level() {
            // SAFETY: simd_level() checked that the CPU supports these features.
            2 => return unsafe { chunk_avx512(ctx, ch) },
            // SAFETY: as above, AVX2.
            1 => return unsafe { chunk_avx2(ctx, ch) },
            _ => {}
        }
    }
    match (ctx.short_series, ctx.soft.is_some()) {
        (true, false) => chunk_impl::<true, false>(ctx, ch),
        (false, false) => chunk_impl::<false, false>(ctx, ch),
        (true, true) => chunk_impl::<true, true>(ctx, ch),
        (false, true) => chunk_impl::<false, true>(ctx, ch),
    }
}
