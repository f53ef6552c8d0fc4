//! PyO3 bindings (feature `python`): the only place that touches pyo3. Each wrapper converts
//! arguments, releases the GIL around long calls, and maps [`crate::Error`] to the Python
//! exception tree rooted at `pdnsm_rs.PdnsmError`.

use pyo3::prelude::*;

mod errors;
mod model;

/// The extension module `pdnsm_rs._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    m.add_class::<model::PyModel>()?;
    m.add_function(wrap_pyfunction!(model::bond_throughput, m)?)?;
    Ok(())
}
