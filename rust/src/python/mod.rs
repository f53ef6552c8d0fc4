//! PyO3 bindings (feature `python`): the only place that touches pyo3. The wrappers only convert:
//! arguments in, results out, [`crate::Error`] to the Python exception tree rooted at
//! `pdnsm_rs.PdnsmError`; the GIL is released around the long calls.
//!
//! - `config.rs`: the configuration dict -> the core's options (defaults from [`crate::deck_keys`]).
//! - `model.rs`: `_core.Model`, the methods that build, advance, isolate and query.
//! - `state.rs`: `Model.state()` / `Model.restore()` dicts (checkpoints) and the events dict.
//! - `arrays.rs`: numpy conversions.
//! - `deck_keys.rs`: `_core.deck_keys()`, `_core.kernel_integrals()`, `_core.critical_stretch()`,
//!   `_core.softening_stretches()`.
//! - `rules.rs`: `_core.effective_solver_of()`, `_core.scheme_refusal_of()`, `_core.plane_refusal_of()`,
//!   `_core.control_refusal_of()`, `_core.bond_factor_refusal_of()` (which method, scheme, solver
//!   and bond factor go together), `_core.bond_law_refusals()` (which failure keys each bond law
//!   takes).
//! - `bench.rs`: `_core.bond_throughput()`, `_core.team_stats()`.
//! - `errors.rs`: the exception types.
//! - `mpi.rs`: `_core.mpi_*` (MPI set-up and the collectives the run loop needs; feature `mpi`).

use pyo3::prelude::*;

mod arrays;
mod bench;
mod config;
mod deck_keys;
mod errors;
mod model;
mod mpi;
mod rules;
mod state;

/// The extension module `pdnsm_rs._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add(
        "DYNAMIC_PEAK_RATIO",
        crate::coupling::model::DYNAMIC_PEAK_RATIO,
    )?;
    errors::register(m)?;
    m.add_class::<model::PyModel>()?;
    m.add_function(wrap_pyfunction!(bench::bond_throughput, m)?)?;
    m.add_function(wrap_pyfunction!(bench::team_stats, m)?)?;
    m.add_function(wrap_pyfunction!(deck_keys::deck_keys, m)?)?;
    m.add_function(wrap_pyfunction!(rules::effective_solver_of, m)?)?;
    m.add_function(wrap_pyfunction!(rules::bond_factor_refusal_of, m)?)?;
    m.add_function(wrap_pyfunction!(rules::scheme_refusal_of, m)?)?;
    m.add_function(wrap_pyfunction!(rules::plane_refusal_of, m)?)?;
    m.add_function(wrap_pyfunction!(rules::control_refusal_of, m)?)?;
    m.add_function(wrap_pyfunction!(rules::bond_law_refusals, m)?)?;
    m.add_function(wrap_pyfunction!(deck_keys::kernel_integrals, m)?)?;
    m.add_function(wrap_pyfunction!(deck_keys::critical_stretch, m)?)?;
    m.add_function(wrap_pyfunction!(deck_keys::softening_stretches, m)?)?;
    mpi::register(m)?;
    Ok(())
}
