//! Particle sets on the global cell-centred grid: free particles over a region of master elements,
//! the embedded/fixed collar in the host elements around it (docs/physics.md §5.3, §8.1).

use std::collections::HashSet;

use super::geometry::{locate, Notch, Precrack, Quad};
use super::params::Role;
use crate::{Error, Result};

/// Largest number of candidate grid cells `ParticleSet::build` scans (16 million, i.e. about
/// 4000 × 4000 cells, a few GB of bond data): larger requests are refused with `InvalidInput`.
pub const MAX_GRID_CELLS: u64 = 16_000_000;
/// Largest horizon in grid cells (the family stencil is (2h+1)² offsets).
pub const MAX_HORIZON_CELLS: f64 = 64.0;
/// Largest distance of any region or host corner from the grid origin, in cells (keys are i64).
pub const MAX_GRID_INDEX: f64 = 1e12;

/// An auxiliary element around a PD region (Embedded) or a fictitious clamp quad (Fixed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Host {
    /// Element corners, counter-clockwise.
    pub quad: Quad,
    /// Role given to the collar particles inside it (Embedded or Fixed).
    pub role: Role,
    /// Caller's identifier of the element (e.g. master element index).
    pub id: usize,
}

/// Particles of one PD body, sorted by grid key (row-major: j, then i).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParticleSet {
    /// Reference positions (m).
    pub x: Vec<[f64; 2]>,
    /// Global grid index (i, j): x = origin + (i + ½, j + ½)·dx.
    pub key: Vec<[i64; 2]>,
    /// Role of each particle.
    pub role: Vec<Role>,
    /// Index into the hosts passed to `build`; `u32::MAX` for free particles.
    pub host: Vec<u32>,
    /// Natural coordinates ξ in the host quad (0 for free particles).
    pub natural: Vec<[f64; 2]>,
}

fn bbox_of(quads: &[Quad]) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for q in quads {
        for p in q {
            b[0] = b[0].min(p[0]);
            b[1] = b[1].min(p[1]);
            b[2] = b[2].max(p[0]);
            b[3] = b[3].max(p[1]);
        }
    }
    b
}

impl ParticleSet {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True if there are no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Build the particles of a substructure (docs/physics.md §5.3):
    /// free = cell centres inside any `region` quad, minus those inside a thickened pre-crack;
    /// collar = cell centres outside the region and the notches, inside some host quad (the first
    /// host wins), within horizon·(1 + 1e-9) of at least one free particle. Sorted by key (j, i).
    pub fn build(
        spacing: f64,
        horizon: f64,
        origin: [f64; 2],
        region: &[Quad],
        hosts: &[Host],
        precracks: &[Precrack],
    ) -> Result<ParticleSet> {
        if !(spacing.is_finite() && spacing > 0.0 && horizon.is_finite() && horizon >= spacing) {
            return Err(Error::InvalidInput(format!(
                "particles: need spacing > 0 and horizon >= spacing, got {spacing}, {horizon}"
            )));
        }
        if !(origin[0].is_finite() && origin[1].is_finite()) {
            return Err(Error::InvalidInput(
                "particles: origin must be finite".into(),
            ));
        }
        // Integer grid keys must not overflow: bound the horizon in cells and every coordinate's
        // distance from the origin in cells (far beyond any memory cap anyway).
        if horizon / spacing > MAX_HORIZON_CELLS {
            return Err(Error::InvalidInput(format!(
                "particles: horizon / spacing = {:.3e} exceeds {MAX_HORIZON_CELLS} cells",
                horizon / spacing
            )));
        }
        for (k, q) in region
            .iter()
            .chain(hosts.iter().map(|h| &h.quad))
            .enumerate()
        {
            if q.iter().any(|p| !(p[0].is_finite() && p[1].is_finite())) {
                return Err(Error::InvalidInput(format!(
                    "particles: quad {k} has non-finite corners"
                )));
            }
            if q.iter().any(|p| {
                ((p[0] - origin[0]) / spacing).abs() > MAX_GRID_INDEX
                    || ((p[1] - origin[1]) / spacing).abs() > MAX_GRID_INDEX
            }) {
                return Err(Error::InvalidInput(format!(
                    "particles: quad {k} lies more than {MAX_GRID_INDEX:e} grid cells from the origin"
                )));
            }
        }
        if let Some(h) = hosts.iter().find(|h| h.role == Role::Free) {
            return Err(Error::InvalidInput(format!(
                "particles: host {} has role Free",
                h.id
            )));
        }
        let notches: Vec<Notch> = precracks
            .iter()
            .enumerate()
            .map(|(k, p)| {
                Notch::new(p, spacing).ok_or_else(|| {
                    Error::InvalidInput(format!(
                        "particles: pre-crack {k} is degenerate or has width < 0"
                    ))
                })
            })
            .collect::<Result<_>>()?;
        if region.is_empty() {
            return Ok(ParticleSet::default());
        }
        let r = (horizon / spacing * (1.0 + 1e-9)).floor() as i64;
        let cell_range = |lo: f64, hi: f64, o: f64, pad: i64| -> (i64, i64) {
            let a = ((lo - o) / spacing - 0.5).ceil() as i64 - pad;
            let b = ((hi - o) / spacing - 0.5).floor() as i64 + pad;
            (a, b)
        };
        let bb = bbox_of(region);
        let (i0, i1) = cell_range(bb[0], bb[2], origin[0], r + 1);
        let (j0, j1) = cell_range(bb[1], bb[3], origin[1], r + 1);
        let ni = (i1 - i0 + 1).max(0) as u64;
        let nj = (j1 - j0 + 1).max(0) as u64;
        if ni.saturating_mul(nj) > MAX_GRID_CELLS {
            return Err(Error::InvalidInput(format!(
                "particles: {ni} x {nj} grid cells exceed the cap of {MAX_GRID_CELLS} (spacing too small for the region)"
            )));
        }
        let centre = |i: i64, j: i64| {
            [
                origin[0] + (i as f64 + 0.5) * spacing,
                origin[1] + (j as f64 + 0.5) * spacing,
            ]
        };
        let tol = 1e-9;
        let mut free: HashSet<[i64; 2]> = HashSet::new();
        let mut in_region: HashSet<[i64; 2]> = HashSet::new();
        let mut free_keys = Vec::new();
        for j in j0..=j1 {
            for i in i0..=i1 {
                let p = centre(i, j);
                if region.iter().any(|q| locate(q, p, tol).is_some()) {
                    in_region.insert([i, j]);
                    if !notches.iter().any(|n| n.removes(p)) {
                        free.insert([i, j]);
                        free_keys.push([i, j]);
                    }
                }
            }
        }
        // Stencil of integer offsets within the horizon.
        let mut stencil = Vec::new();
        for b in -r..=r {
            for a in -r..=r {
                if (a != 0 || b != 0)
                    && (((a * a + b * b) as f64).sqrt() * spacing) <= horizon * (1.0 + 1e-9)
                {
                    stencil.push([a, b]);
                }
            }
        }
        let mut collar: Vec<([i64; 2], u32, [f64; 2])> = Vec::new();
        if !hosts.is_empty() && !free_keys.is_empty() {
            let mut seen: HashSet<[i64; 2]> = HashSet::new();
            for k in &free_keys {
                for o in &stencil {
                    let c = [k[0] + o[0], k[1] + o[1]];
                    if in_region.contains(&c) || free.contains(&c) || !seen.insert(c) {
                        continue;
                    }
                    let p = centre(c[0], c[1]);
                    if notches.iter().any(|n| n.removes(p)) {
                        continue;
                    }
                    for (h, host) in hosts.iter().enumerate() {
                        if let Some(xi) = locate(&host.quad, p, tol) {
                            collar.push((c, h as u32, xi));
                            break;
                        }
                    }
                }
            }
        }
        let mut all: Vec<([i64; 2], Role, u32, [f64; 2])> = free_keys
            .into_iter()
            .map(|k| (k, Role::Free, u32::MAX, [0.0, 0.0]))
            .chain(
                collar
                    .into_iter()
                    .map(|(k, h, xi)| (k, hosts[h as usize].role, h, xi)),
            )
            .collect();
        all.sort_by_key(|e| (e.0[1], e.0[0]));
        let mut s = ParticleSet::default();
        for (k, role, h, xi) in all {
            s.x.push(centre(k[0], k[1]));
            s.key.push(k);
            s.role.push(role);
            s.host.push(h);
            s.natural.push(xi);
        }
        Ok(s)
    }

    /// An nx × ny block of free particles with keys (i, j), i < nx, j < ny (tests and benchmarks).
    pub fn grid_block(nx: usize, ny: usize, spacing: f64, origin: [f64; 2]) -> ParticleSet {
        let mut s = ParticleSet::default();
        for j in 0..ny {
            for i in 0..nx {
                s.x.push([
                    origin[0] + (i as f64 + 0.5) * spacing,
                    origin[1] + (j as f64 + 0.5) * spacing,
                ]);
                s.key.push([i as i64, j as i64]);
                s.role.push(Role::Free);
                s.host.push(u32::MAX);
                s.natural.push([0.0, 0.0]);
            }
        }
        s
    }
}
