//! `_core.mpi_*`: MPI set-up and the few collectives the Python run loop needs (issue 15). Built
//! without the feature `mpi`, `mpi_available()` is False and the others raise
//! `UnsupportedError` naming `scripts/install-mpi.sh`.

use pyo3::prelude::*;
use pyo3::types::PyList;

#[cfg(not(feature = "mpi"))]
use super::errors::UnsupportedError;

#[cfg(not(feature = "mpi"))]
fn missing() -> PyErr {
    UnsupportedError::new_err(
        "this pdnsm_rs was built without MPI: install it with `bash scripts/install-mpi.sh`",
    )
}

/// Whether this build has the feature `mpi`.
#[pyfunction]
fn mpi_available() -> bool {
    cfg!(feature = "mpi")
}

/// Initialise MPI (once; pdnsm owns MPI_Init/Finalize): (rank, size) of MPI_COMM_WORLD.
#[pyfunction]
fn mpi_init() -> PyResult<(usize, usize)> {
    #[cfg(feature = "mpi")]
    {
        crate::mpi::init().map_err(super::errors::to_pyerr)
    }
    #[cfg(not(feature = "mpi"))]
    {
        Err(missing())
    }
}

/// Finalise MPI if `mpi_init` initialised it (idempotent; the `atexit` hook).
#[pyfunction]
fn mpi_finalize() {
    #[cfg(feature = "mpi")]
    crate::mpi::finalize();
}

/// End every rank of the job with `code` (MPI_Abort).
#[pyfunction]
fn mpi_abort(code: i32) -> PyResult<()> {
    #[cfg(feature = "mpi")]
    {
        crate::mpi::abort(code)
    }
    #[cfg(not(feature = "mpi"))]
    {
        let _ = code;
        Err(missing())
    }
}

/// Every rank's `data` (bytes), in rank order, on every rank (GIL released while waiting).
#[pyfunction]
fn mpi_all_gather<'py>(py: Python<'py>, data: &[u8]) -> PyResult<Bound<'py, PyList>> {
    #[cfg(feature = "mpi")]
    {
        use crate::coupling::Collective;
        let world = crate::mpi::World::new().map_err(super::errors::to_pyerr)?;
        let mine = data.to_vec();
        let all = py.detach(move || world.all_gather(&mine));
        PyList::new(py, all.iter().map(|b| pyo3::types::PyBytes::new(py, b)))
    }
    #[cfg(not(feature = "mpi"))]
    {
        let _ = (py, data);
        Err(missing())
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(mpi_available, m)?)?;
    m.add_function(wrap_pyfunction!(mpi_init, m)?)?;
    m.add_function(wrap_pyfunction!(mpi_finalize, m)?)?;
    m.add_function(wrap_pyfunction!(mpi_abort, m)?)?;
    m.add_function(wrap_pyfunction!(mpi_all_gather, m)?)?;
    Ok(())
}
