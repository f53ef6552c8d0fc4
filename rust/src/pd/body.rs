//! A PD body: particles on a padded lattice, CSR-like bond arrays per half-stencil offset,
//! corrections, failure, ADR state (PHYSICS.md §1–3, §5.3).

use std::collections::HashMap;

use rayon::prelude::*;

use super::geometry::{Notch, Precrack};
use super::kernel::{self, AdrPartial, AdrRows, Ctx, ALIVE, BROKEN, NONE, PRECUT};
use super::params::{BondFactor, PdParams, Role, SurfaceCorrection, SurfaceReference};
use super::particles::ParticleSet;
use crate::{Error, Result};

/// Largest lattice (bounding box of the particles plus padding) a body accepts, in slots.
pub const MAX_LATTICE_SLOTS: usize = 64_000_000;
/// Largest number of bond slots (lattice slots × half-stencil offsets) a body accepts (~4 GB).
pub const MAX_BOND_SLOTS: usize = 512_000_000;
/// Below this many lattice slots a pass runs on the calling thread (rayon overhead dominates).
pub const PARALLEL_MIN_SLOTS: usize = 4_096;
/// Minimum rows per chunk of the bond pass (the chunking is fixed: results do not depend on threads).
const CHUNK_ROWS: usize = 16;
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
    /// c0 g β A per offset (N/m³ per unit stretch, before the surface factor).
    cba: Vec<f64>,
    /// β A per offset (damage weights).
    ba: Vec<f64>,
}

/// A bond-based PD body (areal convention, PHYSICS.md §1.3 Option A).
#[derive(Debug, Clone)]
pub struct PdBody {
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
    u_view: Vec<[f64; 2]>,
    fb_view: Vec<[f64; 2]>,
    slot: Vec<usize>,
    /// Per particle: index of its x component in the vector fields (y is + w).
    fidx: Vec<usize>,
    non_free: Vec<usize>,
    // lattice
    w: usize,
    ny: usize,
    pad: usize,
    cr: usize,
    nchunks: usize,
    extent: Vec<[u32; 2]>,
    pslot: Vec<u32>,
    free_mask: Vec<f64>,
    st: Stencil,
    nk: usize,
    /// Per offset: coefficient shared by the bulk bonds (uniform runs, see `kernel::pack_run`).
    cuni: Vec<f64>,
    // bonds, [(r·nk + k)·w + col]
    bc: Vec<f64>,
    bcy: Option<Vec<f64>>,
    status: Vec<u8>,
    // state, row-interleaved vector fields over (ny + pad) rows
    u: Vec<f64>,
    v: Vec<f64>,
    f: Vec<f64>,
    fo: Vec<f64>,
    ext: Option<Vec<f64>>,
    scratch: Vec<f64>,
    chunk_broken: Vec<usize>,
    partials: Vec<AdrPartial>,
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
        let w = nx + 2 * pad;
        let rows = ny + pad;
        let cr = CHUNK_ROWS.max(pad);
        let st = build_stencil(params, pad);
        let nk = st.a.len();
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
        let mut pslot = vec![u32::MAX; rows * w];
        let mut slot = vec![0usize; np];
        let mut extent = vec![[u32::MAX, 0u32]; ny];
        let mut free_mask = vec![0.0; rows * w];
        for p in 0..np {
            let k = ps.key[p];
            let r = (k[1] - jmin) as usize;
            let col = (k[0] - imin) as usize + pad;
            let s = r * w + col;
            if pslot[s] != u32::MAX {
                return Err(Error::InvalidInput(format!(
                    "PdBody: duplicate particle key {:?}",
                    k
                )));
            }
            pslot[s] = p as u32;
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
        let mut status = vec![NONE; ny * nk * w];
        let mut bc = vec![0.0; ny * nk * w];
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
                    let sj = (r + st.b[k]) * w + (col as isize + st.a[k]) as usize;
                    let pj = pslot[sj];
                    if pj == u32::MAX || (free_mask[si] == 0.0 && free_mask[sj] == 0.0) {
                        continue;
                    }
                    let bi = (r * nk + k) * w + col;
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
        let nchunks = ny.div_ceil(cr);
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
            u_view: vec![[0.0; 2]; np],
            fb_view: vec![[0.0; 2]; np],
            fidx: slot.iter().map(|&s| 2 * (s / w) * w + s % w).collect(),
            slot,
            non_free: Vec::new(),
            w,
            ny,
            pad,
            cr,
            nchunks,
            extent,
            pslot,
            free_mask,
            cuni: Vec::new(),
            st,
            nk,
            bc,
            bcy: None,
            status,
            u: vec![0.0; 2 * rows * w],
            v: vec![0.0; 2 * rows * w],
            f: vec![0.0; 2 * rows * w],
            fo: vec![0.0; 2 * rows * w],
            ext: None,
            scratch: vec![0.0; nchunks * (2 * pad + 2) * w],
            chunk_broken: vec![0; nchunks],
            partials: vec![AdrPartial::default(); nchunks],
            started: false,
            damping: 0.0,
            residual: 0.0,
            n_bonds,
            n_precut,
            n_broken: 0,
        };
        body.non_free = (0..np).filter(|&p| body.role[p] != Role::Free).collect();
        body.cuni = body.st.cba.clone();
        body.apply_surface_correction();
        body.refresh_uniform_runs();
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
        let hb = [factor(wbx, wbx, winf_x), factor(wby, wby, winf_y)];
        for k in 0..self.nk {
            self.cuni[k] = self.coefficient_for(k, hb, hb).0;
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

    /// For every (row, offset), store the longest run of intact bonds whose coefficient equals
    /// the bulk one, so the bond pass can skip reading their coefficients (paper-literal: none).
    fn refresh_uniform_runs(&mut self) {
        let w = self.w;
        for r in 0..self.ny {
            let [c0, c1] = self.extent[r];
            for k in 0..self.nk {
                let row = (r * self.nk + k) * w;
                let (mut best, mut start) = ((0usize, 0usize), None);
                if self.bcy.is_none() {
                    for col in c0 as usize..=c1 as usize {
                        let ok = col < c1 as usize
                            && self.status[row + col] == ALIVE
                            && self.bc[row + col] == self.cuni[k];
                        match (ok, start) {
                            (true, None) => start = Some(col),
                            (false, Some(s0)) => {
                                if col - s0 > best.1 - best.0 {
                                    best = (s0, col);
                                }
                                start = None;
                            }
                            _ => {}
                        }
                    }
                }
                self.bc[row] = kernel::pack_run(best.0, best.1);
            }
        }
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
                    let bi = (r * self.nk + k) * self.w + col;
                    if self.status[bi] == NONE {
                        continue;
                    }
                    let si = r * self.w + col;
                    let sj = (r + self.st.b[k]) * self.w + (col as isize + self.st.a[k]) as usize;
                    fun(k, bi, si, sj, self);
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
        &self.u_view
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
            .map(|&i| [field[i], field[i + self.w]])
            .collect()
    }

    #[inline]
    fn idx(&self, s: usize) -> (usize, usize) {
        let (r, col) = (s / self.w, s % self.w);
        let i = 2 * r * self.w + col;
        (i, i + self.w)
    }

    #[inline]
    fn pidx(&self, p: usize) -> (usize, usize) {
        (self.fidx[p], self.fidx[p] + self.w)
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
        self.u_view[i] = u;
        Ok(())
    }

    /// Adaptive NSM start: u = f(x) on free particles, at rest, ADR history reset (PHYSICS.md §5.4 step 5).
    pub fn initialize_free(&mut self, f: &dyn Fn([f64; 2]) -> [f64; 2]) {
        for p in 0..self.x.len() {
            let ij = self.pidx(p);
            if self.role[p] == Role::Free {
                let u = f(self.x[p]);
                Self::put(&mut self.u, ij, u);
                self.u_view[p] = u;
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
        self.pslot.len() >= PARALLEL_MIN_SLOTS && rayon::current_num_threads() > 1
    }

    /// One bond pass: stretches, irreversible breakage at s ≥ s0, force densities b_i of all
    /// particles (PHYSICS.md §1.1). Returns the number of bonds broken. Does not move particles.
    #[allow(clippy::type_complexity)]
    pub fn compute_forces(&mut self) -> usize {
        let w = self.w;
        let ctx = Ctx {
            u: &self.u,
            free: &self.free_mask,
            w,
            nk: self.nk,
            cr: self.cr,
            pad: self.pad,
            extent: &self.extent,
            a: &self.st.a,
            b: &self.st.b,
            xi: &self.st.xi,
            inv_len: &self.st.inv_len,
            qcrit: self.s0 * (2.0 + self.s0),
            cuni: &self.cuni,
            breakable_all: self.params.boundary_bonds_breakable,
        };
        let (fl, bl, sl) = (
            self.cr * 2 * w,
            self.cr * self.nk * w,
            (2 * self.pad + 2) * w,
        );
        let par = self.pslot.len() >= PARALLEL_MIN_SLOTS && rayon::current_num_threads() > 1;
        let owned = 2 * self.ny * w;
        let f = &mut self.f[..owned];
        let nb = self.bc.len();
        match self.bcy.as_mut() {
            None => {
                let work = |(c, ((((f, bc), st), sc), out)): (
                    usize,
                    (
                        (((&mut [f64], &mut [f64]), &mut [u8]), &mut [f64]),
                        &mut usize,
                    ),
                )| {
                    *out = kernel::force_chunk(&ctx, c, f, bc, None, st, sc);
                };
                if par {
                    f.par_chunks_mut(fl)
                        .zip(self.bc[..nb].par_chunks_mut(bl))
                        .zip(self.status.par_chunks_mut(bl))
                        .zip(self.scratch.par_chunks_mut(sl))
                        .zip(self.chunk_broken.par_iter_mut())
                        .enumerate()
                        .for_each(work);
                } else {
                    f.chunks_mut(fl)
                        .zip(self.bc[..nb].chunks_mut(bl))
                        .zip(self.status.chunks_mut(bl))
                        .zip(self.scratch.chunks_mut(sl))
                        .zip(self.chunk_broken.iter_mut())
                        .enumerate()
                        .for_each(work);
                }
            }
            Some(bcy) => {
                type Item<'a> = (
                    usize,
                    (
                        (
                            (
                                ((&'a mut [f64], &'a mut [f64]), &'a mut [f64]),
                                &'a mut [u8],
                            ),
                            &'a mut [f64],
                        ),
                        &'a mut usize,
                    ),
                );
                let work = |(c, (((((f, bc), by), st), sc), out)): Item| {
                    *out = kernel::force_chunk(&ctx, c, f, bc, Some(by), st, sc);
                };
                if par {
                    f.par_chunks_mut(fl)
                        .zip(self.bc.par_chunks_mut(bl))
                        .zip(bcy.par_chunks_mut(bl))
                        .zip(self.status.par_chunks_mut(bl))
                        .zip(self.scratch.par_chunks_mut(sl))
                        .zip(self.chunk_broken.par_iter_mut())
                        .enumerate()
                        .for_each(work);
                } else {
                    f.chunks_mut(fl)
                        .zip(self.bc.chunks_mut(bl))
                        .zip(bcy.chunks_mut(bl))
                        .zip(self.status.chunks_mut(bl))
                        .zip(self.scratch.chunks_mut(sl))
                        .zip(self.chunk_broken.iter_mut())
                        .enumerate()
                        .for_each(work);
                }
            }
        }
        // Spill rows into the next chunk, sequentially in chunk order (fixed summation order).
        for c in 0..self.nchunks.saturating_sub(1) {
            let sc = &self.scratch[c * sl..c * sl + 2 * self.pad * w];
            for q in 0..self.pad {
                let r = (c + 1) * self.cr + q;
                if r >= self.ny {
                    break;
                }
                let dst = &mut self.f[2 * r * w..2 * (r + 1) * w];
                for (d, s) in dst.iter_mut().zip(&sc[2 * q * w..2 * (q + 1) * w]) {
                    *d += *s;
                }
            }
        }
        let broken: usize = self.chunk_broken.iter().sum();
        self.n_broken += broken;
        broken
    }

    /// Damping reduction (§3 item 2) over fixed chunks; returns (c, max|b_free|, max|b_all|).
    #[allow(clippy::type_complexity)]
    fn adr_damping(&mut self) -> (f64, f64, f64) {
        let w = self.w;
        let rl = self.cr * 2 * w;
        let owned = 2 * self.ny * w;
        let inv_lam = self.inv_lam;
        let extent = &self.extent;
        let cr = self.cr;
        let ext = self.ext.as_deref();
        let work = |(c, ((((u, v), fo), f), p)): (
            usize,
            (
                (((&mut [f64], &mut [f64]), &mut [f64]), &[f64]),
                &mut AdrPartial,
            ),
        )| {
            let rows = AdrRows {
                u,
                v,
                fo,
                f,
                ext: ext.map(|e| &e[c * rl..(c * rl + rl).min(owned)]),
                free: &self.free_mask[c * cr * w..],
            };
            *p = kernel::adr_reduce(&rows, w, &extent[c * cr..], inv_lam);
        };
        if self.parallel() {
            self.u[..owned]
                .par_chunks_mut(rl)
                .zip(self.v[..owned].par_chunks_mut(rl))
                .zip(self.fo[..owned].par_chunks_mut(rl))
                .zip(self.f[..owned].par_chunks(rl))
                .zip(self.partials.par_iter_mut())
                .enumerate()
                .for_each(work);
        } else {
            self.u[..owned]
                .chunks_mut(rl)
                .zip(self.v[..owned].chunks_mut(rl))
                .zip(self.fo[..owned].chunks_mut(rl))
                .zip(self.f[..owned].chunks(rl))
                .zip(self.partials.iter_mut())
                .enumerate()
                .for_each(work);
        }
        let (mut num, mut den, mut rf, mut ra) = (0.0, 0.0, 0.0f64, 0.0f64);
        for p in &self.partials {
            num += p.num;
            den += p.den;
            rf = rf.max(p.res_free);
            ra = ra.max(p.res_all);
        }
        let mut c = if den != 0.0 && num / den > 0.0 {
            2.0 * (num / den).sqrt()
        } else {
            0.0
        };
        if c > 2.0 {
            c = 1.9;
        }
        (c, rf, ra)
    }

    /// ADR update of the free DOFs with damping c (§3 item 3).
    #[allow(clippy::type_complexity)]
    fn adr_step(&mut self, c: f64) {
        let w = self.w;
        let rl = self.cr * 2 * w;
        let owned = 2 * self.ny * w;
        let inv_lam = self.inv_lam;
        let first = !self.started;
        let extent = &self.extent;
        let cr = self.cr;
        let ext = self.ext.as_deref();
        let work =
            |(ci, (((u, v), fo), f)): (usize, (((&mut [f64], &mut [f64]), &mut [f64]), &[f64]))| {
                let mut rows = AdrRows {
                    u,
                    v,
                    fo,
                    f,
                    ext: ext.map(|e| &e[ci * rl..(ci * rl + rl).min(owned)]),
                    free: &self.free_mask[ci * cr * w..],
                };
                kernel::adr_update(&mut rows, w, &extent[ci * cr..], inv_lam, c, first);
            };
        if self.parallel() {
            self.u[..owned]
                .par_chunks_mut(rl)
                .zip(self.v[..owned].par_chunks_mut(rl))
                .zip(self.fo[..owned].par_chunks_mut(rl))
                .zip(self.f[..owned].par_chunks(rl))
                .enumerate()
                .for_each(work);
        } else {
            self.u[..owned]
                .chunks_mut(rl)
                .zip(self.v[..owned].chunks_mut(rl))
                .zip(self.fo[..owned].chunks_mut(rl))
                .zip(self.f[..owned].chunks(rl))
                .enumerate()
                .for_each(work);
        }
        self.started = true;
        self.damping = c;
    }

    fn refresh_views(&mut self) {
        let w = self.w;
        for (uv, &i) in self.u_view.iter_mut().zip(&self.fidx) {
            *uv = [self.u[i], self.u[i + w]];
        }
        for &p in &self.non_free {
            let i = self.fidx[p];
            self.fb_view[p] = [self.f[i] * self.vol, self.f[i + w] * self.vol];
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
            stats.newly_broken += self.compute_forces();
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
            stats.newly_broken += self.compute_forces();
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
    pub fn damage(&self) -> Vec<f64> {
        let ns = self.pslot.len();
        let (mut alive, mut all) = (vec![0.0; ns], vec![0.0; ns]);
        self.for_each_bond(|k, bi, si, sj, b| {
            let wgt = b.st.ba[k];
            all[si] += wgt;
            all[sj] += wgt;
            if b.status[bi] == ALIVE {
                alive[si] += wgt;
                alive[sj] += wgt;
            }
        });
        self.slot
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
        let (mut r, mut col) = (ri, ci);
        if b < 0 || (b == 0 && a < 0) {
            a = -a;
            b = -b;
            r = rj;
            col = cj;
            std::mem::swap(&mut si, &mut sj);
        }
        let k = (0..self.nk).find(|&k| self.st.a[k] as i64 == a && self.st.b[k] as i64 == b)?;
        let bi = (r as usize * self.nk + k) * self.w + col as usize;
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
        let row_start = bi - bi % self.w;
        self.bc[row_start] = kernel::pack_run(0, 0);
        if let Some(v) = self.bcy.as_mut() {
            v[bi] = 0.0;
        }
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
        for p in 0..self.x.len() {
            self.u_view[p] = self.get(&self.u, self.slot[p]);
        }
        self.refresh_uniform_runs();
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
        self.refresh_uniform_runs();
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
