//! The run's limits (docs/design.md §4.5): the energy guard's constants, the PD memory estimate and
//! its cap (`PDNSM_MEMORY_LIMIT`).

use crate::{Error, Result};

/// Steps between energy-guard checks (each is O(master DOFs)).
pub const ENERGY_CHECK_EVERY: u64 = 16;

/// The energy guard trips when the master's kinetic energy exceeds this multiple of the work
/// done by the external loads so far. Energy balance of a passive, damped system
/// (docs/physics.md §5.2, Eqs. 25–26): T + U + dissipated = W_ext, so T ≤ W_ext whatever the
/// cracking; a stable run stays below 1. An integration above the critical step creates energy
/// and grows geometrically (|λ| ≈ 7 per step at 1.5 × Δt_cr), so the factor only sets how many
/// steps of growth are allowed, not whether it is caught.
pub const ENERGY_GUARD_FACTOR: f64 = 10.0;

/// A peak of the explicit scheme is dynamic, not the structure's, when the master's kinetic
/// energy at its step exceeds this fraction of the work of the loads so far
/// ([`Model::peak_kinetic_energy_ratio`](super::Model::peak_kinetic_energy_ratio), docs/physics.md
/// §5.12): the run warns and names the quasi-static scheme.
pub const DYNAMIC_PEAK_RATIO: f64 = 1e-2;

/// Default cap on the estimated memory of the PD bodies of one model (bytes, 4 GiB); override
/// with the environment variable `PDNSM_MEMORY_LIMIT` (bytes, e.g. `16e9`).
pub const DEFAULT_MEMORY_LIMIT: u64 = 4 << 30;

/// Estimated bytes per lattice slot of a PD body, besides its bonds: positions, keys, views,
/// the four state vector fields (u, v, F, F_prev: 2 × 8 B each), masks and indices.
pub(super) const BYTES_PER_SLOT: u64 = 200;
/// Estimated bytes per bond slot: coefficient (8 B), status (1 B), y-coefficient (8 B).
pub(super) const BYTES_PER_BOND_SLOT: u64 = 17;

pub(super) fn memory_limit_from_env() -> Result<u64> {
    match std::env::var("PDNSM_MEMORY_LIMIT") {
        Err(_) => Ok(DEFAULT_MEMORY_LIMIT),
        Ok(s) => match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 1.0 => Ok(v.min(u64::MAX as f64) as u64),
            _ => Err(Error::InvalidInput(format!(
                "PDNSM_MEMORY_LIMIT must be a number of bytes >= 1 (e.g. 16e9), got {s:?}"
            ))),
        },
    }
}

/// Memory estimate of one PD body over a set of master quads (bytes), before anything is
/// allocated: the body's lattice is the bounding box of the region grown by a horizon plus a
/// spacing (collar and clamp layers, docs/physics.md §5.3), padded by a horizon, in slots of
/// `spacing`; each slot costs `BYTES_PER_SLOT` plus one bond slot per half-stencil offset
/// (≈ π (δ/Δx)² / 2 of them) at `BYTES_PER_BOND_SLOT`. Saturates instead of overflowing.
pub fn pd_memory_estimate(quads: &[[[f64; 2]; 4]], spacing: f64, horizon: f64) -> u64 {
    if quads.is_empty() || !(spacing > 0.0 && horizon > 0.0) {
        return 0;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for q in quads {
        for p in q {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
    }
    let grow = horizon + spacing;
    let r = (horizon / spacing).ceil();
    let w = ((x1 - x0 + 2.0 * grow) / spacing).ceil() + 2.0 * r;
    let h = ((y1 - y0 + 2.0 * grow) / spacing).ceil() + r;
    let slots = w * h;
    let offsets = (std::f64::consts::PI * r * r / 2.0).ceil() + r;
    let bytes = slots * (BYTES_PER_SLOT as f64 + offsets * BYTES_PER_BOND_SLOT as f64);
    if bytes.is_finite() && bytes < u64::MAX as f64 {
        bytes as u64
    } else {
        u64::MAX
    }
}

pub(super) fn fmt_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else {
        format!("{:.1} MB", b / 1e6)
    }
}
