//! A PD body: particles on a row-major lattice (row padding only), chunk-major bond arrays per
//! half-stencil offset, corrections, failure, ADR state (docs/physics.md §1–3, §5.3).
//!
//! This file holds the [`PdBody`] struct, its construction and its plain accessors and inputs.
//! The jobs on it live beside, one file each (all `impl PdBody`):
//! `bonds` (stencil, bond index, bond list, find/break a bond), `corrections` (surface
//! correction, §2), `forces` (the bond pass, §1.1), `damage` (failure and damage, §1.4–1.5),
//! `adr` (adaptive dynamic relaxation, §3), `linear` (linearised bonds, boundary stiffness) and
//! `state` (checkpoint state, adaptive start, transfer on growth).

use std::sync::OnceLock;

use super::adr_state::AdrState;
use super::geometry::{Notch, Precrack};
use super::kernel::{self, LANES};
use super::params::{NotchMode, PdParams, Role};
use super::particles::ParticleSet;
use super::stencil::{build_stencil, Stencil};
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

/// A bond-based PD body (areal convention, docs/physics.md §1.3 Option A).
///
/// Fields by kind: the parameters and derived constants; the particles (particle order); the
/// lattice they sit on (slot order); the bonds (chunk-major, see `kernel`); the state (vector
/// fields, x block then y block, with the ADR state apart); the scratch of the passes; the bond
/// counts.
#[derive(Debug, Clone)]
pub struct PdBody {
    // --- parameters and derived constants
    /// Run the passes on the calling thread only (the coupled model sets this when it already
    /// runs one substructure per thread); results are bitwise the same either way.
    pub(super) serial: bool,
    pub(super) params: PdParams,
    /// Areal micromodulus c0 (N/m^5).
    pub(super) c0: f64,
    /// Critical stretch s0 (the elastic limit of softening bonds).
    pub(super) s0: f64,
    /// Softening bonds (docs/physics.md §1.7): [s0, s1]; `None` for brittle ones.
    pub(super) soft: Option<super::bond_law::Softening>,
    /// Particle volume dx² t (m³).
    pub(super) vol: f64,
    // --- particles (particle order)
    pub(super) x: Vec<[f64; 2]>,
    pub(super) key: Vec<[i64; 2]>,
    pub(super) role: Vec<Role>,
    pub(super) host: Vec<u32>,
    pub(super) natural: Vec<[f64; 2]>,
    /// Energy-method surface factors (h_x, h_y).
    pub(super) h: Vec<[f64; 2]>,
    /// Displacements per particle, gathered lazily (only outputs read them).
    pub(super) u_view: OnceLock<Vec<[f64; 2]>>,
    /// Bond forces (N) on the non-free particles at the latest pass.
    pub(super) fb_view: Vec<[f64; 2]>,
    /// Lattice slot of each particle.
    pub(super) slot: Vec<usize>,
    /// Per particle: index of its x component in the vector fields (y is + n).
    pub(super) fidx: Vec<usize>,
    /// The non-free particles.
    pub(super) non_free: Vec<usize>,
    // --- lattice (slot order)
    /// Lattice width (columns).
    pub(super) w: usize,
    /// Rows holding particles.
    pub(super) ny: usize,
    /// Stencil reach in rows/columns (⌊δ/dx⌋).
    pub(super) pad: usize,
    /// Rows per chunk.
    pub(super) cr: usize,
    pub(super) nchunks: usize,
    /// Field stride: x block [0, n), y block [n, 2n); covers every slot a pass touches.
    pub(super) n: usize,
    /// Bond slots per (chunk, offset): ntile·tl.
    pub(super) lp: usize,
    /// Tile length of the chunk streams (`kernel::Ctx::tl`).
    pub(super) tl: usize,
    /// Per row: the column range [first, end) holding particles.
    pub(super) extent: Vec<[u32; 2]>,
    /// Particle of each slot (`u32::MAX` for none).
    pub(super) pslot: Vec<u32>,
    pub(super) free_mask: Vec<f64>,
    pub(super) present_mask: Vec<f64>,
    /// Held DOFs of free particles (`held`, docs/physics.md §5.11): per particle, bit 0 for x,
    /// bit 1 for y.
    pub(super) held: Vec<u8>,
    /// The ADR's mask per DOF (x block, y block, 2n): the free mask with the held DOFs zeroed.
    pub(super) dof_free: Vec<f64>,
    pub(super) st: Stencil,
    /// Number of half-stencil offsets.
    pub(super) nk: usize,
    // --- bonds, chunk-major [(chunk·nk + k)·lp + j] (see `kernel`)
    /// Bond coefficient c (x component with the paper-literal factor); 0 unless intact.
    pub(super) bc: Vec<f64>,
    /// c/|ξ| per bond (0 unless intact): the bond pass's stream (`kernel::Chunk::bcl`).
    pub(super) bcl: Vec<f64>,
    /// Paper-literal y coefficients (§2.3), when that factor is chosen.
    pub(super) bcy: Option<Vec<f64>>,
    /// Status code per bond slot (`kernel::NONE`, `ALIVE`, `PRECUT`, `BROKEN`).
    pub(super) status: Vec<u8>,
    /// Softening bodies: the largest stretch of each bond once past s0 (0 while elastic),
    /// chunk-major like `bc` (docs/physics.md §1.7).
    pub(super) smax: Option<Vec<f64>>,
    /// Damage per slot (paper Eq. 4), kept up to date when a bond changes status.
    pub(super) dmg: Vec<f64>,
    // --- state, vector fields (x block, y block)
    /// Displacements (m).
    pub(super) u: Vec<f64>,
    /// Internal force densities of the latest bond pass (N/m³).
    pub(super) f: Vec<f64>,
    /// Body force densities of the external loads (N/m³), if any.
    pub(super) ext: Option<Vec<f64>>,
    /// The relaxation's own state: velocities, force history, flags (`adr`).
    pub(super) adr: AdrState,
    // --- scratch of the passes
    /// Private per-chunk accumulators (rows + spill), 2·acc_half each.
    pub(super) acc: Vec<f64>,
    pub(super) acc_half: usize,
    pub(super) chunk_broken: Vec<Vec<usize>>,
    // --- bond counts
    pub(super) n_bonds: usize,
    pub(super) n_precut: usize,
    pub(super) n_broken: usize,
}

/// Column and row range [imin, imax] × [jmin, jmax] of the particles' grid keys, after checking
/// that every particle sits at the centre of its grid cell (the anchor is inferred from the first).
fn key_bounds(ps: &ParticleSet, dx: f64) -> Result<[i64; 4]> {
    let np = ps.x.len();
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
    Ok([imin, imax, jmin, jmax])
}

/// Where the particles sit on the lattice: slot per particle, particle per slot, column extent
/// per row, free and present masks (each slot holds at most one particle).
struct Placement {
    slot: Vec<usize>,
    pslot: Vec<u32>,
    extent: Vec<[u32; 2]>,
    free_mask: Vec<f64>,
    present_mask: Vec<f64>,
}

/// Place the particles on a lattice of width w and `ny` rows, anchored at key (imin, jmin),
/// with `nf` slots per field; an error for two particles with one key.
fn place(
    ps: &ParticleSet,
    [imin, jmin]: [i64; 2],
    w: usize,
    ny: usize,
    nf: usize,
) -> Result<Placement> {
    let np = ps.x.len();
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
    Ok(Placement {
        slot,
        pslot,
        extent,
        free_mask,
        present_mask,
    })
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
        let [imin, imax, jmin, jmax] = key_bounds(ps, dx)?;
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
        let Placement {
            slot,
            pslot,
            extent,
            free_mask,
            present_mask,
        } = place(ps, [imin, jmin], w, ny, nf)?;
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
        let cut = params.notch == NotchMode::Cut;
        let mut body = PdBody {
            c0: params.micromodulus_areal(),
            s0: params.critical_stretch(),
            soft: params.softening_law(),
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
            held: vec![0; np],
            dof_free: Vec::new(),
            st,
            nk,
            bc: Vec::new(),
            bcl: Vec::new(),
            bcy: None,
            status: Vec::new(),
            smax: None,
            dmg: Vec::new(),
            u: vec![0.0; 2 * nf],
            f: vec![0.0; 2 * nf],
            ext: None,
            adr: AdrState::new(params, nf, nchunks),
            acc: vec![0.0; nchunks * 2 * acc_half],
            acc_half,
            chunk_broken: vec![Vec::new(); nchunks],
            n_bonds: 0,
            n_precut: 0,
            n_broken: 0,
            serial: false,
        };
        body.build_bonds(&notches, cut);
        if body.soft.is_some() {
            body.smax = Some(vec![0.0; body.bc.len()]);
        }
        body.non_free = (0..np).filter(|&p| body.role[p] != Role::Free).collect();
        body.dof_free = [body.free_mask.as_slice(), body.free_mask.as_slice()].concat();
        body.apply_surface_correction();
        body.refresh_bcl();
        body.refresh_damage_all();
        Ok(body)
    }

    /// Number of particles.
    pub fn n_particles(&self) -> usize {
        self.x.len()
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

    /// Displacements (m).
    pub fn displacements(&self) -> &[[f64; 2]] {
        self.u_view.get_or_init(|| self.gather(&self.u))
    }

    /// The displacement of particle `p` (m), read without building the whole view of
    /// [`PdBody::displacements`] (the explicit observation feedback reads it every step).
    pub fn displacement(&self, p: usize) -> [f64; 2] {
        let (i, j) = self.pidx(p);
        [self.u[i], self.u[j]]
    }

    /// ADR velocities per particle (pseudo-time units).
    pub fn velocities(&self) -> Vec<[f64; 2]> {
        self.gather(&self.adr.v)
    }

    /// A vector field (x block, y block) as one [x, y] per particle, in particle order.
    pub(super) fn gather(&self, field: &[f64]) -> Vec<[f64; 2]> {
        self.fidx
            .iter()
            .map(|&i| [field[i], field[i + self.n]])
            .collect()
    }

    /// Indices of the x and y components of slot s in a vector field.
    #[inline]
    pub(super) fn idx(&self, s: usize) -> (usize, usize) {
        (s, s + self.n)
    }

    /// Indices of the x and y components of particle p in a vector field.
    #[inline]
    pub(super) fn pidx(&self, p: usize) -> (usize, usize) {
        (self.fidx[p], self.fidx[p] + self.n)
    }

    /// The [x, y] value of slot s in a vector field.
    #[inline]
    pub(super) fn get(&self, field: &[f64], s: usize) -> [f64; 2] {
        let (i, j) = self.idx(s);
        [field[i], field[j]]
    }

    /// Write [x, y] at the component indices `ij` of a vector field.
    #[inline]
    pub(super) fn put(field: &mut [f64], ij: (usize, usize), v: [f64; 2]) {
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
}
