//! A PD body: particles on a row-major lattice (row padding only), chunk-major bond arrays per
//! half-stencil offset, corrections, failure, ADR state (PHYSICS.md §1–3, §5.3).

use std::collections::HashMap;
use std::sync::OnceLock;

use super::geometry::{Notch, Precrack};
use super::kernel::{self, AdrFields, AdrPartial, Chunk, Ctx, ALIVE, BROKEN, LANES, NONE, PRECUT};
use super::params::{BondFactor, PdParams, Role, SurfaceCorrection, SurfaceReference};
use super::particles::ParticleSet;
use crate::{Error, Result};

/// Largest lattice (bounding box of the particles plus padding) a body accepts, in slots.
pub const MAX_LATTICE_SLOTS: usize = 64_000_000;
/// Largest number of bond slots (lattice slots × half-stencil offsets) a body accepts (~4 GB).
pub const MAX_BOND_SLOTS: usize = 512_000_000;
/// Below this many lattice slots a pass runs on the calling thread (the hand-off would dominate).
pub const PARALLEL_MIN_SLOTS: usize = 4_096;
/// Minimum rows per chunk of the bond pass (the chunking is fixed: results do not depend on
/// threads). Small enough that the paper's 100-row substructure splits into evenly loaded halves
/// on two threads, large enough that the sequential spill (pad rows per chunk) stays small.
const CHUNK_ROWS: usize = 10;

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

/// Chunk index, its x and y force rows, and its ADR partials: the spill phase of a force pass.
type HeadRows<'a> = (usize, &'a mut [f64], &'a mut [f64], &'a mut [AdrPartial; 2]);

/// The rows [a, a + len) of both components of u, v and the previous forces: one part of the
/// ADR update (`PdBody::adr_step`).
struct AdrRows<'a> {
    a: usize,
    u: [&'a mut [f64]; 2],
    v: [&'a mut [f64]; 2],
    fo: [&'a mut [f64]; 2],
}
/// Strain ε̄ of the energy-method loadings (PHYSICS.md §2.2).
const SURFACE_STRAIN: f64 = 1e-3;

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

/// Full mutable state of a body, for checkpoints (particle order, densities in N/m³).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PdState {
    /// Displacements (m).
    pub displacements: Vec<[f64; 2]>,
    /// ADR velocities (pseudo-time, Δt = 1).
    pub velocities: Vec<[f64; 2]>,
    /// Internal force densities of the previous ADR update, F^{n−1}.
    pub previous_forces: Vec<[f64; 2]>,
    /// Internal force densities of the latest force pass.
    pub forces: Vec<[f64; 2]>,
    /// Whether the first ADR step has been taken since the last reset.
    pub started: bool,
    /// Last damping coefficient.
    pub damping: f64,
    /// Particle index pairs of the bonds broken in the run (not the pre-cuts).
    pub broken: Vec<[usize; 2]>,
}

/// Half stencil of unique-bond offsets (a, b): b > 0, or b = 0 and a > 0.
#[derive(Debug, Clone)]
struct Stencil {
    a: Vec<isize>,
    b: Vec<usize>,
    xi: Vec<[f64; 2]>,
    len: Vec<f64>,
    inv_len: Vec<f64>,
    /// Slot shift b·w + a per offset (set once the lattice width is known).
    off: Vec<usize>,
    /// c0 g β A per offset (N/m³ per unit stretch, before the surface factor).
    cba: Vec<f64>,
    /// β A per offset (damage weights).
    ba: Vec<f64>,
}

/// A bond-based PD body (areal convention, PHYSICS.md §1.3 Option A).
#[derive(Debug, Clone)]
pub struct PdBody {
    /// Run the passes on the calling thread only (the coupled model sets this when it already
    /// runs one substructure per thread); results are bitwise the same either way.
    serial: bool,
    params: PdParams,
    c0: f64,
    s0: f64,
    inv_lam: f64,
    vol: f64,
    // particle order
    x: Vec<[f64; 2]>,
    key: Vec<[i64; 2]>,
    role: Vec<Role>,
    host: Vec<u32>,
    natural: Vec<[f64; 2]>,
    h: Vec<[f64; 2]>,
    /// Displacements per particle, gathered lazily (only outputs read them).
    u_view: OnceLock<Vec<[f64; 2]>>,
    fb_view: Vec<[f64; 2]>,
    slot: Vec<usize>,
    /// Per particle: index of its x component in the vector fields (y is + n).
    fidx: Vec<usize>,
    non_free: Vec<usize>,
    // lattice
    w: usize,
    ny: usize,
    pad: usize,
    cr: usize,
    nchunks: usize,
    /// Field stride: x block [0, n), y block [n, 2n); covers every slot a pass touches.
    n: usize,
    /// Bond slots per (chunk, offset): ntile·tl.
    lp: usize,
    /// Tile length of the chunk streams (`kernel::Ctx::tl`).
    tl: usize,
    extent: Vec<[u32; 2]>,
    pslot: Vec<u32>,
    free_mask: Vec<f64>,
    present_mask: Vec<f64>,
    st: Stencil,
    nk: usize,
    // bonds, chunk-major [(chunk·nk + k)·lp + j] (see `kernel`)
    bc: Vec<f64>,
    /// c/|ξ| per bond (0 unless intact): the bond pass's stream (`kernel::Chunk::bcl`).
    bcl: Vec<f64>,
    bcy: Option<Vec<f64>>,
    status: Vec<u8>,
    /// Damage per slot (paper Eq. 4), kept up to date when a bond changes status.
    dmg: Vec<f64>,
    // state, vector fields (x block, y block)
    u: Vec<f64>,
    v: Vec<f64>,
    f: Vec<f64>,
    fo: Vec<f64>,
    ext: Option<Vec<f64>>,
    /// Private per-chunk accumulators (rows + spill), 2·acc_half each.
    acc: Vec<f64>,
    acc_half: usize,
    chunk_broken: Vec<Vec<usize>>,
    /// Per chunk: damping partials of its head rows (after the spill) and of the rest.
    partials: Vec<[AdrPartial; 2]>,
    started: bool,
    damping: f64,
    residual: f64,
    n_bonds: usize,
    n_precut: usize,
    n_broken: usize,
}

impl PdBody {
    /// Build the body: bonds with |ξ| ≤ δ(1 + 1e-9) and nonzero micromodulus, without pairs of two
    /// non-free particles (§5.3); pre-crack cut per `params.notch` (§8.2); then the surface
    /// correction (§2.2–2.3) on this notched bond set.
    pub fn new(
        particles: ParticleSet,
        params: &PdParams,
        precracks: &[Precrack],
    ) -> Result<PdBody> {
        params.validate()?;
        let np = particles.x.len();
        let ps = &particles;
        if ps.key.len() != np
            || ps.role.len() != np
            || ps.host.len() != np
            || ps.natural.len() != np
        {
            return Err(Error::InvalidInput(
                "PdBody: particle arrays have different lengths".into(),
            ));
        }
        if np == 0 {
            return Err(Error::InvalidInput("PdBody: no particles".into()));
        }
        let dx = params.spacing;
        let pad = (params.horizon / dx * (1.0 + 1e-9)).floor() as usize;
        // Infer the grid anchor and check that positions and keys agree.
        let origin = [
            ps.x[0][0] - (ps.key[0][0] as f64 + 0.5) * dx,
            ps.x[0][1] - (ps.key[0][1] as f64 + 0.5) * dx,
        ];
        let (mut imin, mut imax, mut jmin, mut jmax) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for p in 0..np {
            let k = ps.key[p];
            let e = [
                origin[0] + (k[0] as f64 + 0.5) * dx,
                origin[1] + (k[1] as f64 + 0.5) * dx,
            ];
            if !((ps.x[p][0] - e[0]).abs() <= 1e-6 * dx && (ps.x[p][1] - e[1]).abs() <= 1e-6 * dx) {
                return Err(Error::InvalidInput(format!(
                    "PdBody: particle {p} at {:?} is not at the centre of grid cell {:?}",
                    ps.x[p], k
                )));
            }
            imin = imin.min(k[0]);
            imax = imax.max(k[0]);
            jmin = jmin.min(k[1]);
            jmax = jmax.max(k[1]);
        }
        let nx = (imax - imin + 1) as usize;
        let ny = (jmax - jmin + 1) as usize;
        // No column padding: a bond whose partner column falls outside the lattice simply does
        // not exist (coefficient 0), even though its flat slot index wraps into the next row.
        // Only w > pad is needed, so that every slot shift b·w + a is positive.
        let w = nx.max(pad + 1);
        let rows = ny + pad;
        let cr = CHUNK_ROWS.max(pad);
        let mut st = build_stencil(params, pad);
        let nk = st.a.len();
        st.off = (0..nk)
            .map(|k| (st.b[k] * w) as isize + st.a[k])
            .map(|o| o as usize)
            .collect();
        let nchunks = ny.div_ceil(cr);
        let ntile = (cr * w).div_ceil(kernel::TILE);
        let tl = (cr * w).div_ceil(ntile).div_ceil(LANES) * LANES;
        let lp = ntile * tl;
        let nf = (ny + pad + 1) * w + LANES;
        let acc_half = (cr + pad + 1) * w + LANES;
        if rows.checked_mul(w).is_none_or(|s| s > MAX_LATTICE_SLOTS)
            || ny
                .checked_mul(w)
                .and_then(|s| s.checked_mul(nk.max(1)))
                .is_none_or(|s| s > MAX_BOND_SLOTS)
        {
            return Err(Error::InvalidInput(format!(
                "PdBody: lattice {w} x {rows} with {nk} offsets exceeds the memory cap ({MAX_LATTICE_SLOTS} slots, {MAX_BOND_SLOTS} bond slots)"
            )));
        }
        let mut pslot = vec![u32::MAX; nf];
        let mut slot = vec![0usize; np];
        let mut extent = vec![[u32::MAX, 0u32]; ny];
        let mut free_mask = vec![0.0; nf];
        let mut present_mask = vec![0.0; nf];
        for p in 0..np {
            let k = ps.key[p];
            let r = (k[1] - jmin) as usize;
            let col = (k[0] - imin) as usize;
            let s = r * w + col;
            if pslot[s] != u32::MAX {
                return Err(Error::InvalidInput(format!(
                    "PdBody: duplicate particle key {:?}",
                    k
                )));
            }
            pslot[s] = p as u32;
            present_mask[s] = 1.0;
            slot[p] = s;
            extent[r][0] = extent[r][0].min(col as u32);
            extent[r][1] = extent[r][1].max(col as u32 + 1);
            if ps.role[p] == Role::Free {
                free_mask[s] = 1.0;
            }
        }
        for e in extent.iter_mut() {
            if e[0] >= e[1] {
                *e = [0, 0];
            }
        }
        let notches: Vec<Notch> = precracks
            .iter()
            .enumerate()
            .map(|(k, p)| {
                Notch::new(p, dx).ok_or_else(|| {
                    Error::InvalidInput(format!(
                        "PdBody: pre-crack {k} is degenerate or has width < 0"
                    ))
                })
            })
            .collect::<Result<_>>()?;
        let cut = params.notch == super::params::NotchMode::Cut;
        // Bonds.
        let mut status = vec![NONE; nchunks * nk * lp];
        let mut bc = vec![0.0; nchunks * nk * lp];
        let (mut n_bonds, mut n_precut) = (0usize, 0usize);
        for r in 0..ny {
            let [c0, c1] = extent[r];
            for col in c0 as usize..c1 as usize {
                let si = r * w + col;
                let pi = pslot[si];
                if pi == u32::MAX {
                    continue;
                }
                for k in 0..nk {
                    let cj = col as isize + st.a[k];
                    if cj < 0 || cj >= w as isize {
                        continue;
                    }
                    let sj = (r + st.b[k]) * w + cj as usize;
                    let pj = pslot[sj];
                    if pj == u32::MAX || (free_mask[si] == 0.0 && free_mask[sj] == 0.0) {
                        continue;
                    }
                    let bi = bond_index(k, si, w, cr, nk, [lp, tl]);
                    n_bonds += 1;
                    if cut
                        && notches
                            .iter()
                            .any(|n| n.cuts(ps.x[pi as usize], ps.x[pj as usize]))
                    {
                        status[bi] = PRECUT;
                        n_precut += 1;
                    } else {
                        status[bi] = ALIVE;
                        bc[bi] = st.cba[k];
                    }
                }
            }
        }
        let mut body = PdBody {
            c0: params.micromodulus_areal(),
            s0: params.critical_stretch(),
            inv_lam: 1.0 / params.adr_density(),
            vol: dx * dx * params.thickness,
            params: params.clone(),
            x: particles.x,
            key: particles.key,
            role: particles.role,
            host: particles.host,
            natural: particles.natural,
            h: vec![[1.0, 1.0]; np],
            u_view: OnceLock::new(),
            fb_view: vec![[0.0; 2]; np],
            fidx: slot.clone(),
            slot,
            non_free: Vec::new(),
            w,
            ny,
            pad,
            cr,
            nchunks,
            n: nf,
            lp,
            tl,
            extent,
            pslot,
            free_mask,
            present_mask,
            st,
            nk,
            bc,
            bcl: Vec::new(),
            bcy: None,
            status,
            dmg: Vec::new(),
            u: vec![0.0; 2 * nf],
            v: vec![0.0; 2 * nf],
            f: vec![0.0; 2 * nf],
            fo: vec![0.0; 2 * nf],
            ext: None,
            acc: vec![0.0; nchunks * 2 * acc_half],
            acc_half,
            chunk_broken: vec![Vec::new(); nchunks],
            partials: vec![[AdrPartial::default(); 2]; nchunks],
            started: false,
            damping: 0.0,
            residual: 0.0,
            n_bonds,
            n_precut,
            n_broken: 0,
            serial: false,
        };
        body.non_free = (0..np).filter(|&p| body.role[p] != Role::Free).collect();
        body.apply_surface_correction();
        body.refresh_bcl();
        body.refresh_damage_all();
        Ok(body)
    }

    /// Energy-method factors h_x, h_y on free particles (§2.2) and bond coefficients (§2.3).
    fn apply_surface_correction(&mut self) {
        let SurfaceCorrection::Energy {
            reference,
            combination,
        } = self.params.surface_correction
        else {
            return;
        };
        let e = SURFACE_STRAIN;
        let nslots = self.pslot.len();
        let mut wx = vec![0.0; nslots];
        let mut wy = vec![0.0; nslots];
        let bond_w = |k: usize, dir: usize, st: &Stencil| -> f64 {
            let mut d = st.xi[k];
            d[dir] *= 1.0 + e;
            let s = (d[0].hypot(d[1]) - st.len[k]) * st.inv_len[k];
            0.25 * st.cba[k] * s * s * st.len[k]
        };
        self.for_each_bond(|k, bi, si, sj, body| {
            if body.status[bi] == ALIVE {
                let (a, b) = (bond_w(k, 0, &body.st), bond_w(k, 1, &body.st));
                wx[si] += a;
                wx[sj] += a;
                wy[si] += b;
                wy[sj] += b;
            }
        });
        let (winf_x, winf_y) = match reference {
            SurfaceReference::BulkPd => {
                let (mut a, mut b) = (0.0, 0.0);
                for k in 0..self.nk {
                    a += 2.0 * bond_w(k, 0, &self.st);
                    b += 2.0 * bond_w(k, 1, &self.st);
                }
                (a, b)
            }
            SurfaceReference::Classical => {
                let nu = self.params.poissons_ratio;
                let wc = self.params.youngs_modulus * e * e / (2.0 * (1.0 - nu * nu));
                (wc, wc)
            }
        };
        // W of a particle with a complete family, summed per offset; particles within round-off
        // of it get exactly the bulk factor, so that all bulk bonds share one coefficient.
        let (mut wbx, mut wby) = (0.0, 0.0);
        for k in 0..self.nk {
            wbx += 2.0 * bond_w(k, 0, &self.st);
            wby += 2.0 * bond_w(k, 1, &self.st);
        }
        let factor = |w: f64, wb: f64, winf: f64| {
            if (w - wb).abs() <= 1e-12 * wb {
                winf / wb
            } else if w > 0.0 {
                winf / w
            } else {
                1.0
            }
        };
        for p in 0..self.x.len() {
            let s = self.slot[p];
            if self.role[p] == Role::Free {
                self.h[p] = [factor(wx[s], wbx, winf_x), factor(wy[s], wby, winf_y)];
            }
        }
        if combination == BondFactor::PaperLiteral {
            self.bcy = Some(vec![0.0; self.bc.len()]);
        }
        let mut updates = Vec::new();
        self.for_each_bond(|k, bi, si, sj, body| {
            if body.status[bi] == ALIVE {
                updates.push((bi, body.bond_coefficients(k, si, sj)));
            }
        });
        for (bi, (cx, cy)) in updates {
            self.bc[bi] = cx;
            if let Some(bcy) = self.bcy.as_mut() {
                bcy[bi] = cy;
            }
        }
    }

    /// Damage of the particle at slot s (paper Eq. 4, PHYSICS.md §1.5) from its own family, in a
    /// fixed order (forward then backward bond of each offset): the value depends only on which
    /// bonds are intact, never on the order in which they broke.
    fn slot_damage(&self, s: usize) -> f64 {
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

    /// c/|ξ| of every intact bond (after bulk coefficient changes).
    fn refresh_bcl(&mut self) {
        let mut bcl = vec![0.0; self.bc.len()];
        self.for_each_bond(|k, bi, _, _, b| {
            if b.status[bi] == ALIVE {
                bcl[bi] = b.bc[bi] * b.st.inv_len[k];
            }
        });
        self.bcl = bcl;
    }

    /// Recompute the damage of every slot (after bulk status changes).
    fn refresh_damage_all(&mut self) {
        let mut d = vec![0.0; self.pslot.len()];
        for &s in &self.slot {
            d[s] = self.slot_damage(s);
        }
        self.dmg = d;
    }

    /// Index of the bond of offset k whose first end is slot s.
    #[inline]
    fn bidx(&self, k: usize, s: usize) -> usize {
        bond_index(k, s, self.w, self.cr, self.nk, [self.lp, self.tl])
    }

    /// Surface factors of the particle at slot s (1 for absent or non-free).
    fn h_slot(&self, s: usize) -> [f64; 2] {
        let p = self.pslot[s];
        if p == u32::MAX {
            [1.0, 1.0]
        } else {
            self.h[p as usize]
        }
    }

    /// (x, y) coefficients c0 g β A · factor of bond k from slot si to sj (§2.3).
    fn bond_coefficients(&self, k: usize, si: usize, sj: usize) -> (f64, f64) {
        self.coefficient_for(k, self.h_slot(si), self.h_slot(sj))
    }

    /// (x, y) coefficients of offset k between particles with factors hi and hj (§2.3).
    fn coefficient_for(&self, k: usize, hi: [f64; 2], hj: [f64; 2]) -> (f64, f64) {
        let base = self.st.cba[k];
        let SurfaceCorrection::Energy { combination, .. } = self.params.surface_correction else {
            return (base, base);
        };
        let g = [0.5 * (hi[0] + hj[0]), 0.5 * (hi[1] + hj[1])];
        match combination {
            BondFactor::Mo14 => {
                let n = [
                    self.st.xi[k][0] * self.st.inv_len[k],
                    self.st.xi[k][1] * self.st.inv_len[k],
                ];
                let (a, b) = (n[0] / g[0], n[1] / g[1]);
                let gij = 1.0 / (a * a + b * b).sqrt();
                (base * gij, base * gij)
            }
            BondFactor::PaperLiteral => (base * g[0], base * g[1]),
        }
    }

    /// Visit every existing bond (any status but NONE) as (offset, bond index, slot i, slot j).
    fn for_each_bond(&self, mut fun: impl FnMut(usize, usize, usize, usize, &PdBody)) {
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

    /// Number of particles.
    pub fn n_particles(&self) -> usize {
        self.x.len()
    }

    /// Number of bonds (unique pairs, including the pre-cut ones).
    pub fn n_bonds(&self) -> usize {
        self.n_bonds
    }

    /// Reference positions (m).
    pub fn positions(&self) -> &[[f64; 2]] {
        &self.x
    }

    /// Particle roles.
    pub fn roles(&self) -> &[Role] {
        &self.role
    }

    /// Global grid keys.
    pub fn keys(&self) -> &[[i64; 2]] {
        &self.key
    }

    /// Host index per particle (`u32::MAX` for free).
    pub fn hosts(&self) -> &[u32] {
        &self.host
    }

    /// Natural coordinates in the host quad.
    pub fn natural_coords(&self) -> &[[f64; 2]] {
        &self.natural
    }

    /// The parameters the body was built with.
    pub fn params(&self) -> &PdParams {
        &self.params
    }

    /// Areal micromodulus c0 in use (N/m^5).
    pub fn micromodulus(&self) -> f64 {
        self.c0
    }

    /// Critical stretch s0 in use.
    pub fn critical_stretch(&self) -> f64 {
        self.s0
    }

    /// Energy-method factors (h_x, h_y) per particle (1 on non-free, or without correction).
    pub fn surface_factors(&self) -> &[[f64; 2]] {
        &self.h
    }

    /// Displacements (m).
    pub fn displacements(&self) -> &[[f64; 2]] {
        self.u_view.get_or_init(|| self.gather(&self.u))
    }

    /// ADR velocities per particle (pseudo-time units).
    pub fn velocities(&self) -> Vec<[f64; 2]> {
        self.gather(&self.v)
    }

    /// Internal force density b per particle (N/m³) of the latest force pass.
    pub fn force_densities(&self) -> Vec<[f64; 2]> {
        self.gather(&self.f)
    }

    fn gather(&self, field: &[f64]) -> Vec<[f64; 2]> {
        self.fidx
            .iter()
            .map(|&i| [field[i], field[i + self.n]])
            .collect()
    }

    #[inline]
    fn idx(&self, s: usize) -> (usize, usize) {
        (s, s + self.n)
    }

    #[inline]
    fn pidx(&self, p: usize) -> (usize, usize) {
        (self.fidx[p], self.fidx[p] + self.n)
    }

    #[inline]
    fn get(&self, field: &[f64], s: usize) -> [f64; 2] {
        let (i, j) = self.idx(s);
        [field[i], field[j]]
    }

    #[inline]
    fn put(field: &mut [f64], ij: (usize, usize), v: [f64; 2]) {
        field[ij.0] = v[0];
        field[ij.1] = v[1];
    }

    /// Prescribe the displacement of a non-free particle (ignored for free particles or an index
    /// out of range; [`PdBody::try_set_prescribed`] reports those).
    pub fn set_prescribed(&mut self, i: usize, u: [f64; 2]) {
        let _ = self.try_set_prescribed(i, u);
    }

    /// As [`PdBody::set_prescribed`], with an error for a free particle, a bad index or a non-finite value.
    pub fn try_set_prescribed(&mut self, i: usize, u: [f64; 2]) -> Result<()> {
        if i >= self.x.len() {
            return Err(Error::InvalidInput(format!(
                "PdBody: particle {i} out of range"
            )));
        }
        if self.role[i] == Role::Free {
            return Err(Error::InvalidInput(format!(
                "PdBody: particle {i} is free, not prescribed"
            )));
        }
        if !(u[0].is_finite() && u[1].is_finite()) {
            return Err(Error::InvalidInput(format!(
                "PdBody: non-finite displacement for particle {i}"
            )));
        }
        let ij = self.pidx(i);
        Self::put(&mut self.u, ij, u);
        if let Some(view) = self.u_view.get_mut() {
            view[i] = u;
        }
        Ok(())
    }

    /// Adaptive NSM start: u = f(x) on free particles, at rest, ADR history reset (PHYSICS.md §5.4 step 5).
    pub fn initialize_free(&mut self, f: &dyn Fn([f64; 2]) -> [f64; 2]) {
        self.u_view.take();
        for p in 0..self.x.len() {
            let ij = self.pidx(p);
            if self.role[p] == Role::Free {
                let u = f(self.x[p]);
                Self::put(&mut self.u, ij, u);
            }
            Self::put(&mut self.v, ij, [0.0; 2]);
            Self::put(&mut self.fo, ij, [0.0; 2]);
        }
        self.started = false;
        self.damping = 0.0;
    }

    /// Nodal external forces (N per particle), applied as body force b = F/(dx² t) on free particles
    /// (full-PD loads). An all-zero slice removes them.
    pub fn set_external_forces(&mut self, f: &[[f64; 2]]) -> Result<()> {
        if f.len() != self.x.len() {
            return Err(Error::InvalidInput(format!(
                "PdBody: {} external forces for {} particles",
                f.len(),
                self.x.len()
            )));
        }
        if f.iter().any(|v| !(v[0].is_finite() && v[1].is_finite())) {
            return Err(Error::InvalidInput(
                "PdBody: non-finite external force".into(),
            ));
        }
        if f.iter().all(|v| v[0] == 0.0 && v[1] == 0.0) {
            self.ext = None;
            return Ok(());
        }
        let mut ext = self.ext.take().unwrap_or_else(|| vec![0.0; self.u.len()]);
        for p in 0..self.x.len() {
            let ij = self.pidx(p);
            Self::put(&mut ext, ij, [f[p][0] / self.vol, f[p][1] / self.vol]);
        }
        self.ext = Some(ext);
        Ok(())
    }

    fn parallel(&self) -> bool {
        !self.serial && self.pslot.len() >= PARALLEL_MIN_SLOTS && crate::par::current_threads() > 1
    }

    /// Keep every pass on the calling thread (true) or let large bodies use the current team (`crate::par`)
    /// (false, the default). Only the speed changes: the fixed-chunk reductions make the results
    /// identical for any setting and thread count.
    pub fn set_serial(&mut self, serial: bool) {
        self.serial = serial;
    }

    /// One bond pass: stretches, irreversible breakage at s ≥ s0, force densities b_i of all
    /// particles (PHYSICS.md §1.1). Returns the number of bonds broken. Does not move particles.
    pub fn compute_forces(&mut self) -> usize {
        self.force_pass(false)
    }

    /// The bond pass fused with the ADR damping partial sums (PHYSICS.md §1.1, §3 item 2), in ONE
    /// parallel region over the fixed chunks; then, sequentially in chunk order, each chunk's
    /// spill is added to the next chunk's head rows and their partials are taken, and the broken
    /// bonds are booked (damage of their ends). Returns the number of bonds broken. Without
    /// `partials` the damping sums are skipped (a bare force evaluation).
    fn force_pass(&mut self, partials: bool) -> usize {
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
            qcrit: self.s0 * (2.0 + self.s0),
            short_series: self.s0 * (2.0 + self.s0) <= kernel::Q_SERIES5_MAX,
            breakable_all: self.params.boundary_bonds_breakable,
        };
        let fields = AdrFields {
            u: &self.u,
            v: &self.v,
            fo: &self.fo,
            ext: self.ext.as_deref(),
            free: &self.free_mask,
            present: &self.present_mask,
            n,
            inv_lam: self.inv_lam,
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
            .zip(self.partials.iter_mut())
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
                p[1] = kernel::adr_partial(&fields, a + h, &ch.fx[h..], &ch.fy[h..]);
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
            .zip(self.partials.iter_mut())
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
                p[0] = kernel::adr_partial(&fields, a, &hx[..h], &hy[..h]);
            }
        };
        if par {
            crate::par::for_each_mut(&mut heads, spill);
        } else {
            heads.iter_mut().for_each(spill);
        }
        drop(heads);
        if let Some(p) = self.partials.first_mut() {
            p[0] = AdrPartial::default();
        }
        // Book the broken bonds (damage of both ends), chunk by chunk in stream order.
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

    /// Damping coefficient from the partials of the latest force pass (§3 item 2), summed in chunk
    /// order; returns (c, max|b_free|, max|b_all|).
    fn adr_damping(&self) -> (f64, f64, f64) {
        let mut t = AdrPartial::default();
        for p in &self.partials {
            t.add(&p[0]);
            t.add(&p[1]);
        }
        let (num, den) = (t.num, t.den);
        let mut c = if den != 0.0 && num / den > 0.0 {
            2.0 * (num / den).sqrt()
        } else {
            0.0
        };
        if c > 2.0 {
            c = 1.9;
        }
        (c, t.res_free, t.res_all)
    }

    /// ADR update of the free DOFs with damping c (§3 item 3). Element-wise, so any split gives the
    /// same bits; on a team it is split by the force pass's chunks, so that each thread updates
    /// the rows whose forces it has just computed (they are in its cache: done on one thread, the
    /// update cost 16 µs instead of 3 µs per case I step, from cross-core cache traffic).
    fn adr_step(&mut self, c: f64) {
        let (n, m) = (self.n, self.ny * self.w);
        let first = !self.started;
        let inv_lam = self.inv_lam;
        let cl = if self.parallel() {
            self.cr * self.w
        } else {
            m.max(1)
        };
        let (ux, uy) = self.u.split_at_mut(n);
        let (vx, vy) = self.v.split_at_mut(n);
        let (ox, oy) = self.fo.split_at_mut(n);
        let (fx, fy) = self.f.split_at(n);
        let (ex, ey) = match self.ext.as_deref() {
            Some(e) => {
                let (a, b) = e.split_at(n);
                (Some(&a[..m]), Some(&b[..m]))
            }
            None => (None, None),
        };
        let free = &self.free_mask[..m];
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
            for (comp, (f, e)) in [(fx, ex), (fy, ey)].into_iter().enumerate() {
                kernel::adr_update(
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
        self.started = true;
        self.damping = c;
    }

    fn refresh_views(&mut self) {
        self.u_view.take();
        let n = self.n;
        for &p in &self.non_free {
            let i = self.fidx[p];
            self.fb_view[p] = [self.f[i] * self.vol, self.f[i + n] * self.vol];
        }
    }

    /// n × (force pass, then ADR update of the free DOFs) (PHYSICS.md §3, §5.4 steps 2.3–2.5).
    pub fn iterate(&mut self, n: usize) -> AdrStats {
        let mut stats = AdrStats {
            iterations: 0,
            residual: self.residual,
            damping: self.damping,
            newly_broken: 0,
        };
        for _ in 0..n {
            stats.newly_broken += self.force_pass(true);
            let (c, rf, _) = self.adr_damping();
            let c = if self.started { c } else { 0.0 };
            self.adr_step(c);
            self.residual = rf;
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
    /// over free resp. all particles, internal + body force, PHYSICS.md §5.5), or `max_iter`
    /// updates. When the test passes, that pass's forces are kept and no update is made.
    pub fn iterate_to_tolerance(&mut self, tol: f64, max_iter: usize) -> AdrStats {
        let mut stats = AdrStats {
            iterations: 0,
            residual: self.residual,
            damping: self.damping,
            newly_broken: 0,
        };
        loop {
            stats.newly_broken += self.force_pass(true);
            let (c, rf, ra) = self.adr_damping();
            self.residual = rf;
            stats.residual = rf;
            if rf <= tol * ra || ra == 0.0 || stats.iterations >= max_iter {
                break;
            }
            let c = if self.started { c } else { 0.0 };
            self.adr_step(c);
            stats.iterations += 1;
            stats.damping = c;
        }
        self.refresh_views();
        stats
    }

    /// Force (N) on each non-free particle from its bonds at the latest force pass (before that
    /// pass's ADR update); 0 on free particles (PHYSICS.md §5.4 step 2.4).
    pub fn boundary_forces(&self) -> &[[f64; 2]] {
        &self.fb_view
    }

    /// Every bond of the body (pre-cut and broken ones included), linearised for a static
    /// reference solve (PHYSICS.md §1.1): the pair force on `i` is k (n·(u_j − u_i)) n with
    /// k = V c0 g β G / |ξ| (N/m), and the bond breaks when n·(u_j − u_i)/|ξ| ≥ s0. Refused for
    /// the paper-literal bond factor, whose y component differs (`bond_factor = "paper"`).
    pub fn linear_bonds(&self) -> Result<LinearBonds> {
        if self.bcy.is_some() {
            return Err(Error::Unsupported(
                "linear_bonds: the paper-literal bond factor has no symmetric linearisation".into(),
            ));
        }
        let mut out = LinearBonds::default();
        let vol = self.vol;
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
            // 0 for a cut or broken bond (its coefficient is cleared when it breaks).
            out.stiffness.push(vol * b.bc[bi] * b.st.inv_len[kk]);
        });
        Ok(out)
    }

    /// Linearised bond stiffness (k_xx, k_xy, k_yy) in N/m of each non-free particle over its alive
    /// bonds to free particles, k_i = Σ (c0 g β G A V_i/|ξ|) n nᵀ (PHYSICS.md §5.6); 0 on free.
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

    /// Damage D_i = 1 − Σ μ β A / Σ β A over the initial family (paper Eq. 4, PHYSICS.md §1.5);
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
    /// (PHYSICS.md §2.2 step 2; for PaperLiteral the mean of the two factors is used).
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

    /// Particle index pairs of the bonds with status `code`.
    fn pairs_with(&self, code: u8) -> Vec<[usize; 2]> {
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
    fn find_bond(&self, p: usize, q: usize) -> Option<(usize, usize, usize, usize)> {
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

    fn set_bond_status(&mut self, p: usize, q: usize, code: u8) -> bool {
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

    /// Growth/merge: copy u, ADR velocity and history of particles with equal keys from `old`, and
    /// break here every bond broken (or pre-cut) in `old`, matched by key pair. Call it after
    /// [`PdBody::initialize_free`] (which sets the new particles).
    pub fn transfer_state_from(&mut self, old: &PdBody) {
        let map: HashMap<[i64; 2], usize> =
            self.key.iter().enumerate().map(|(p, k)| (*k, p)).collect();
        let mut any = false;
        for (po, k) in old.key.iter().enumerate() {
            if let Some(&p) = map.get(k) {
                let (so, s) = (old.slot[po], self.slot[p]);
                let ij = self.idx(s);
                Self::put(&mut self.u, ij, old.get(&old.u, so));
                Self::put(&mut self.v, ij, old.get(&old.v, so));
                Self::put(&mut self.fo, ij, old.get(&old.fo, so));
                Self::put(&mut self.f, ij, old.get(&old.f, so));
                any = true;
            }
        }
        if any {
            self.started = old.started;
            self.damping = old.damping;
        }
        for (code, pairs) in [
            (BROKEN, old.pairs_with(BROKEN)),
            (PRECUT, old.pairs_with(PRECUT)),
        ] {
            for [a, b] in pairs {
                if let (Some(&p), Some(&q)) = (map.get(&old.key[a]), map.get(&old.key[b])) {
                    self.set_bond_status(p, q, code);
                }
            }
        }
        self.u_view.take();
        self.refresh_damage_all();
    }

    /// Full state for checkpoints.
    pub fn state_vectors(&self) -> PdState {
        PdState {
            displacements: self.gather(&self.u),
            velocities: self.gather(&self.v),
            previous_forces: self.gather(&self.fo),
            forces: self.gather(&self.f),
            started: self.started,
            damping: self.damping,
            broken: self.pairs_with(BROKEN),
        }
    }

    /// Restore a state taken from this body (same particles and pre-cuts).
    pub fn restore_state(&mut self, s: &PdState) -> Result<()> {
        let np = self.x.len();
        if s.displacements.len() != np
            || s.velocities.len() != np
            || s.previous_forces.len() != np
            || s.forces.len() != np
        {
            return Err(Error::InvalidInput(format!(
                "PdBody: state has wrong lengths for {np} particles"
            )));
        }
        if s.broken
            .iter()
            .any(|&[a, b]| a >= np || b >= np || self.find_bond(a, b).is_none())
        {
            return Err(Error::InvalidInput(
                "PdBody: state names a bond this body does not have".into(),
            ));
        }
        // Revive the run-broken bonds, then break the state's ones.
        let mut revive = Vec::new();
        self.for_each_bond(|k, bi, si, sj, b| {
            if b.status[bi] == BROKEN {
                revive.push((bi, b.bond_coefficients(k, si, sj)));
            }
        });
        for (bi, (cx, cy)) in revive {
            self.status[bi] = ALIVE;
            self.bc[bi] = cx;
            if let Some(v) = self.bcy.as_mut() {
                v[bi] = cy;
            }
        }
        self.refresh_bcl();
        self.n_broken = 0;
        for &[a, b] in &s.broken {
            self.set_bond_status(a, b, BROKEN);
        }
        for p in 0..np {
            let ij = self.pidx(p);
            Self::put(&mut self.u, ij, s.displacements[p]);
            Self::put(&mut self.v, ij, s.velocities[p]);
            Self::put(&mut self.fo, ij, s.previous_forces[p]);
            Self::put(&mut self.f, ij, s.forces[p]);
        }
        self.started = s.started;
        self.damping = s.damping;
        self.refresh_damage_all();
        self.refresh_views();
        Ok(())
    }
}

/// Half stencil with per-offset constants (§1.3 discretisation: offsets with c(|ξ|) = 0 are left out).
fn build_stencil(p: &PdParams, pad: usize) -> Stencil {
    let dx = p.spacing;
    let mut st = Stencil {
        a: vec![],
        b: vec![],
        xi: vec![],
        len: vec![],
        inv_len: vec![],
        off: vec![],
        cba: vec![],
        ba: vec![],
    };
    let r = pad as isize;
    for b in 0..=r {
        for a in -r..=r {
            if b == 0 && a <= 0 {
                continue;
            }
            let xi = [a as f64 * dx, b as f64 * dx];
            let len = xi[0].hypot(xi[1]);
            let c = p.micromodulus_at(len);
            let beta = p.beta(len);
            if len > p.horizon * (1.0 + 1e-9) || c == 0.0 || beta == 0.0 {
                continue;
            }
            st.a.push(a);
            st.b.push(b as usize);
            st.xi.push(xi);
            st.len.push(len);
            st.inv_len.push(1.0 / len);
            st.cba.push(c * beta * dx * dx);
            st.ba.push(beta * dx * dx);
        }
    }
    st
}

/// Index of the bond of offset k whose first end is slot s, chunk-major (see `kernel`).
#[inline]
fn bond_index(k: usize, s: usize, w: usize, cr: usize, nk: usize, [lp, tl]: [usize; 2]) -> usize {
    let c = s / w / cr;
    c * nk * lp + kernel::local_bond(k, s - c * cr * w, nk, tl)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pd::params::{Failure, Kernel};

    /// Body of nx × ny particles with the outer `collar` columns non-free, prescribed (or free
    /// and displaced) by a smooth field with stretches around ±1e-4.
    fn body(nx: usize, ny: usize, collar: usize, params: &PdParams) -> PdBody {
        let mut set = ParticleSet::grid_block(nx, ny, params.spacing, [0.0; 2]);
        for p in 0..set.x.len() {
            if (set.key[p][0] as usize) < collar || set.key[p][0] as usize >= nx - collar {
                set.role[p] = Role::Embedded;
            }
        }
        let mut b = PdBody::new(set, params, &[]).unwrap();
        let field = |x: [f64; 2]| {
            [
                1e-4 * x[0] + 3e-7 * (x[1] * 913.0).sin(),
                -4e-5 * x[1] + 2e-7 * (x[0] * 577.0).cos(),
            ]
        };
        b.initialize_free(&field);
        for p in 0..b.n_particles() {
            if b.roles()[p] != Role::Free {
                b.set_prescribed(p, field(b.positions()[p]));
            }
        }
        b
    }

    /// Force densities by a direct double loop over particle pairs (PHYSICS.md §1.1 with the
    /// body's own coefficients): f = c (1/L − 1/l) d on intact bonds.
    fn brute_forces(b: &PdBody) -> Vec<[f64; 2]> {
        let mut f = vec![[0.0; 2]; b.n_particles()];
        let u = b.displacements().to_vec();
        b.for_each_bond(|k, bi, si, sj, b| {
            if b.status[bi] != ALIVE {
                return;
            }
            let (p, q) = (b.pslot[si] as usize, b.pslot[sj] as usize);
            let d = [
                b.st.xi[k][0] + u[q][0] - u[p][0],
                b.st.xi[k][1] + u[q][1] - u[p][1],
            ];
            let l = d[0].hypot(d[1]);
            let t = b.bc[bi] * (b.st.inv_len[k] - 1.0 / l);
            // Paper-literal factor (§2.3): the y component carries k_y instead of k_x.
            let ty = b.bcy.as_ref().map_or(t, |v| t * v[bi] / b.bc[bi]);
            for (c, t) in [(0, t), (1, ty)] {
                f[p][c] += t * d[c];
                f[q][c] -= t * d[c];
            }
        });
        f
    }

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

    fn check_forces(b: &mut PdBody) {
        b.compute_forces();
        let got = b.force_densities();
        let want = brute_forces(b);
        let scale = want
            .iter()
            .map(|v| v[0].abs().max(v[1].abs()))
            .fold(0.0, f64::max);
        assert!(scale > 0.0);
        for (p, (g, w)) in got.iter().zip(&want).enumerate() {
            for c in 0..2 {
                assert!(
                    (g[c] - w[c]).abs() <= 1e-9 * scale,
                    "particle {p} comp {c}: {} vs {}",
                    g[c],
                    w[c]
                );
            }
        }
    }

    #[test]
    fn linear_bonds_reproduce_the_bond_pass_at_small_strain() {
        // The linearised pair forces of `linear_bonds` against the kernel's nonlinear ones at
        // strains of ~1e-4 (the linearisation error is O(strain)), with a few bonds broken.
        let params = PdParams {
            failure: Failure::CriticalStretch(7e-5),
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

    #[test]
    fn incremental_damage_matches_full_recount() {
        let params = PdParams {
            failure: Failure::CriticalStretch(5e-5),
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
