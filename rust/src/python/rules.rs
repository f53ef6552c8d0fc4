//! The core's rules of which method, scheme and solver go together, and of which failure keys
//! each bond law takes, for the deck's validation (`pdnsm_rs.deck`): one owner of each rule,
//! [`crate::coupling::model`]'s options and [`crate::pd::BondLaw`].

use pyo3::prelude::*;

use super::config::DeckChoice;
use super::errors::to_pyerr;
use crate::coupling::model::bond_factor_refusal;
use crate::coupling::{
    control_refusal, plane_refusal, scheme_refusal, Analysis, Method, Scheme, Solver,
};
use crate::fe::Plane;
use crate::pd::{BondFactor, BondLaw, BondLawKind, FailureKeys};

fn parsed(method: &str, scheme: &str) -> PyResult<(Method, Scheme)> {
    Ok((
        Method::parse(method).map_err(to_pyerr)?,
        Scheme::parse(scheme).map_err(to_pyerr)?,
    ))
}

/// The analysis of the deck's names, or None where the scheme cannot run the method (fe in the
/// quasi-static scheme, which `scheme_refusal_of` reports).
fn analysis(method: &str, scheme: &str, solver: &str) -> PyResult<Option<Analysis>> {
    let (m, s) = parsed(method, scheme)?;
    let asked = Solver::parse(solver).map_err(to_pyerr)?;
    Ok(Analysis::new(m, s, asked).ok())
}

/// The substructure solver that runs for `method` in `scheme` when `peridynamics.solver` is
/// `solver` (None without PD).
#[pyfunction]
pub fn effective_solver_of(
    method: &str,
    scheme: &str,
    solver: &str,
) -> PyResult<Option<&'static str>> {
    Ok(analysis(method, scheme, solver)?
        .and_then(|a| a.solver())
        .map(|v| v.name()))
}

/// Why `scheme` cannot run `method` (None if it can).
#[pyfunction]
pub fn scheme_refusal_of(method: &str, scheme: &str) -> PyResult<Option<&'static str>> {
    let (m, s) = parsed(method, scheme)?;
    Ok(scheme_refusal(m, s))
}

/// Why `method` cannot run in `material.plane` = `plane` (None if it can).
#[pyfunction]
pub fn plane_refusal_of(method: &str, plane: &str) -> PyResult<Option<&'static str>> {
    let m = Method::parse(method).map_err(to_pyerr)?;
    Ok(plane_refusal(m, <Plane as DeckChoice>::from_deck(plane)?))
}

/// Why `peridynamics.bond_factor` cannot be `bond_factor` for `method` in `scheme` with the
/// solver asked for (None if it can; the text follows the key's name).
#[pyfunction]
pub fn bond_factor_refusal_of(
    method: &str,
    scheme: &str,
    solver: &str,
    bond_factor: &str,
) -> PyResult<Option<&'static str>> {
    let factor = <BondFactor as super::config::DeckChoice>::from_deck(bond_factor)?;
    Ok(analysis(method, scheme, solver)?.and_then(|a| bond_factor_refusal(a, factor)))
}

/// Why the first load cannot be controlled by an observation with `method` in `scheme`, with
/// `damping` (None: the default, > 0) and the solver asked for (None if it can).
#[pyfunction]
#[pyo3(signature = (method, scheme, damping, solver))]
pub fn control_refusal_of(
    method: &str,
    scheme: &str,
    damping: Option<f64>,
    solver: &str,
) -> PyResult<Option<&'static str>> {
    Ok(match analysis(method, scheme, solver)? {
        Some(a) => a.control_refusal(damping),
        None => {
            let (m, s) = parsed(method, scheme)?;
            control_refusal(m, s, damping, None)
        }
    })
}

/// Why the failure keys given do not make the bond law `bond_law` (each a deck key and its
/// message; empty if they do): the refusals of [`BondLaw::key_refusals`], brittle bonds' s0 or G0
/// required only with `required_by` (the method, when it has PD).
#[pyfunction]
#[pyo3(signature = (bond_law, critical_stretch, fracture_energy, tensile_strength, tensile_strength_of, required_by))]
pub fn bond_law_refusals(
    bond_law: &str,
    critical_stretch: bool,
    fracture_energy: bool,
    tensile_strength: bool,
    tensile_strength_of: bool,
    required_by: Option<&str>,
) -> PyResult<Vec<(&'static str, String)>> {
    let given = FailureKeys {
        critical_stretch,
        fracture_energy,
        tensile_strength,
        tensile_strength_of,
    };
    Ok(BondLaw::key_refusals(
        BondLawKind::from_deck(bond_law)?,
        given,
        required_by,
    ))
}
