//! One Python exception tree for [`crate::Error`] (cf. polars' exceptions.rs).

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

use crate::Error;

create_exception!(
    _core,
    PdnsmError,
    PyException,
    "Base class of every pdnsm-rs error."
);
create_exception!(
    _core,
    DeckError,
    PdnsmError,
    "Invalid input: a deck key, a mesh, a parameter."
);
create_exception!(_core, MeshError, DeckError, "A bad master mesh.");
create_exception!(
    _core,
    TimeStepError,
    DeckError,
    "A time step above the critical one."
);
create_exception!(
    _core,
    UnsupportedError,
    DeckError,
    "An unsupported combination of options."
);
create_exception!(
    _core,
    InstabilityError,
    PdnsmError,
    "The run became unstable."
);
create_exception!(
    _core,
    InterruptedError,
    PdnsmError,
    "Interrupted by a signal."
);

/// Convert a core error into its Python exception.
pub fn to_pyerr(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::InvalidInput(_) => DeckError::new_err(msg),
        Error::Mesh(_) => MeshError::new_err(msg),
        Error::TimeStep { .. } => TimeStepError::new_err(msg),
        Error::Unsupported(_) => UnsupportedError::new_err(msg),
        Error::Instability { .. } | Error::Mechanism { .. } => InstabilityError::new_err(msg),
        Error::NoSymmetricLinearisation(_) => UnsupportedError::new_err(msg),
        Error::Interrupted => InterruptedError::new_err(msg),
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("PdnsmError", py.get_type::<PdnsmError>())?;
    m.add("DeckError", py.get_type::<DeckError>())?;
    m.add("MeshError", py.get_type::<MeshError>())?;
    m.add("TimeStepError", py.get_type::<TimeStepError>())?;
    m.add("UnsupportedError", py.get_type::<UnsupportedError>())?;
    m.add("InstabilityError", py.get_type::<InstabilityError>())?;
    m.add("InterruptedError", py.get_type::<InterruptedError>())?;
    Ok(())
}
