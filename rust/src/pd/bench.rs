//! Bond-force throughput benchmark (docs/design.md §4.1, `pdnsm bench`).

use std::time::Instant;

use super::{BondLaw, Failure, Kernel, ParticleSet, PdBody, PdParams, SurfaceCorrection};
use crate::{Error, Result};

/// Result of [`bond_throughput`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchReport {
    /// Particles in the grid.
    pub particles: usize,
    /// Unique bonds (|ξ| ≤ δ; 14 per bulk particle at δ = 3 dx).
    pub bonds: usize,
    /// Timed bond passes.
    pub steps: usize,
    /// Wall time per bond pass (s).
    pub seconds_per_step: f64,
    /// bonds × steps / seconds.
    pub bond_updates_per_second: f64,
    /// Threads of the current team (`crate::par`).
    pub threads: usize,
}

/// Time `steps` bond passes (stretch, force, breakage check, accumulation) on an nx × ny square
/// grid, δ = 3 dx, constant kernel, all bonds intact (huge critical stretch), in the current
/// team (`crate::par`). The particles carry a small smooth displacement field so every bond is stretched.
pub fn bond_throughput(nx: usize, ny: usize, steps: usize) -> Result<BenchReport> {
    if nx == 0 || ny == 0 || steps == 0 {
        return Err(Error::InvalidInput(format!(
            "bench: need nx, ny, steps > 0, got {nx}, {ny}, {steps}"
        )));
    }
    if (nx as u64) * (ny as u64) > super::particles::MAX_GRID_CELLS {
        return Err(Error::InvalidInput(format!(
            "bench: {nx} x {ny} exceeds the grid cap"
        )));
    }
    let dx = 1e-3;
    let params = PdParams {
        spacing: dx,
        horizon: 3.0 * dx,
        kernel: Kernel::Constant,
        bond_law: BondLaw::Brittle(Failure::CriticalStretch(1e100)),
        surface_correction: SurfaceCorrection::None,
        ..PdParams::paper()
    };
    let mut body = PdBody::new(
        ParticleSet::grid_block(nx, ny, dx, [0.0, 0.0]),
        &params,
        &[],
    )?;
    body.initialize_free(&|x| [1e-6 * (x[0] * 37.0).sin(), 1e-6 * (x[1] * 23.0).cos()]);
    body.compute_forces(); // warm-up
    let t = Instant::now();
    for _ in 0..steps {
        body.compute_forces();
    }
    let secs = t.elapsed().as_secs_f64().max(1e-12);
    let bonds = body.n_bonds();
    Ok(BenchReport {
        particles: body.n_particles(),
        bonds,
        steps,
        seconds_per_step: secs / steps as f64,
        bond_updates_per_second: bonds as f64 * steps as f64 / secs,
        threads: crate::par::current_threads(),
    })
}
