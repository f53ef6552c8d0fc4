//! What the adaptive dynamic relaxation keeps of a body between steps (docs/physics.md §3): its
//! state ([`AdrState`]) and the damping partials of a bond pass ([`AdrPartial`]); the
//! relaxation itself is `adr`.

use super::params::PdParams;

/// The relaxation's state of a body (docs/physics.md §3): velocities and force history of
/// every DOF (vector fields like the displacements: x block, then y block), the inverse
/// fictitious density, the damping partials of the latest bond pass and the flags of the
/// iteration. Everything ADR keeps between steps, and nothing else.
#[derive(Debug, Clone)]
pub(super) struct AdrState {
    /// Velocities v^{n−1/2} (pseudo-time, Δt = 1).
    pub(super) v: Vec<f64>,
    /// Internal force densities of the previous update, F^{n−1}.
    pub(super) fo: Vec<f64>,
    /// 1/λ ([`PdParams::adr_density`]).
    pub(super) inv_lam: f64,
    /// Per chunk of the bond pass: damping partials of its head rows (after the spill) and of
    /// the rest.
    pub(super) partials: Vec<[AdrPartial; 2]>,
    /// Whether the first step has been taken since the last reset.
    pub(super) started: bool,
    /// Damping coefficient of the last update.
    pub(super) damping: f64,
    /// max |b| over free DOFs (N/m³) at the last force pass.
    pub(super) residual: f64,
}

impl AdrState {
    /// At rest, without history, for vector fields of stride `nf` and a bond pass of `nchunks`
    /// chunks.
    pub(super) fn new(params: &PdParams, nf: usize, nchunks: usize) -> AdrState {
        AdrState {
            v: vec![0.0; 2 * nf],
            fo: vec![0.0; 2 * nf],
            inv_lam: 1.0 / params.adr_density(),
            partials: vec![[AdrPartial::default(); 2]; nchunks],
            started: false,
            damping: 0.0,
            residual: 0.0,
        }
    }
}

/// Partial sums of the ADR damping estimate and residuals over a slot range (docs/physics.md §3 item 2).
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

impl AdrPartial {
    /// Add another partial (sums in call order; maxima are order-free).
    pub fn add(&mut self, o: &AdrPartial) {
        self.num += o.num;
        self.den += o.den;
        self.res_free = self.res_free.max(o.res_free);
        self.res_all = self.res_all.max(o.res_all);
    }
}
