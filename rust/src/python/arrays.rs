//! numpy conversions at the boundary: mesh arrays in, index and vector arrays out.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;

use super::errors::DeckError;

/// Master nodes (M, 2) float64 as points.
pub(crate) fn rows2(a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; 2]>> {
    let v = a.as_array();
    if v.ncols() != 2 {
        return Err(DeckError::new_err(format!(
            "nodes must have shape (M, 2), got {:?}",
            v.shape()
        )));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

/// Master elements (E, 4) int64 as node quadruples (negative indices refused).
pub(crate) fn rows4(a: &PyReadonlyArray2<'_, i64>) -> PyResult<Vec<[usize; 4]>> {
    let v = a.as_array();
    if v.ncols() != 4 {
        return Err(DeckError::new_err(format!(
            "elements must have shape (E, 4), got {:?}",
            v.shape()
        )));
    }
    let mut out = Vec::with_capacity(v.nrows());
    for (e, r) in v.rows().into_iter().enumerate() {
        let mut q = [0usize; 4];
        for a in 0..4 {
            if r[a] < 0 {
                return Err(DeckError::new_err(format!(
                    "element {e} has a negative node index {}",
                    r[a]
                )));
            }
            q[a] = r[a] as usize;
        }
        out.push(q);
    }
    Ok(out)
}

/// Indices as an int64 array (N,).
pub(crate) fn index_array<'py>(py: Python<'py>, v: &[usize]) -> Bound<'py, PyArray1<i64>> {
    PyArray1::from_vec(py, v.iter().map(|&x| x as i64).collect())
}

/// Points or vectors as a float64 array (N, 2).
pub(crate) fn vec2_array<'py>(py: Python<'py>, v: &[[f64; 2]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = v.iter().flat_map(|p| [p[0], p[1]]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([v.len(), 2])?
        .into_any())
}

/// Index pairs as an int64 array (K, 2).
pub(crate) fn pairs_array<'py>(py: Python<'py>, v: &[[usize; 2]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<i64> = v.iter().flat_map(|p| [p[0] as i64, p[1] as i64]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([v.len(), 2])?
        .into_any())
}
