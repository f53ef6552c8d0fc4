//! The deck table ([`crate::deck_keys`]) and the core's kernel quantities for Python: what
//! `pdnsm_rs.deck` validates with, without building a model.

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::config::DeckChoice;
use crate::deck_keys::{DeckKey, KeyDefault, KeyType, DECK_KEYS};
use crate::pd::{BondLaw, Failure, Kernel, PdParams, StrengthOf};

/// A number of deck key `k` as Python sees it: an int for integer keys, else a float.
fn number<'py>(py: Python<'py>, k: &DeckKey, v: f64) -> PyResult<Bound<'py, PyAny>> {
    Ok(match k.kind {
        KeyType::Int => (v as i64).into_pyobject(py)?.into_any(),
        _ => v.into_pyobject(py)?.into_any(),
    })
}

/// One key as a dict: `path`, `type`, `required`, `default` (None when required, unset or
/// derived), `derived` (the derivation's text or None), `gt`/`ge`/`lt`/`le` (pydantic's names of
/// the range's ends, None when open), `choices`, `default_text`, `range_text`, `meaning`.
fn key_dict<'py>(py: Python<'py>, k: &DeckKey) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("path", k.path)?;
    d.set_item("type", k.kind.name())?;
    d.set_item("required", k.default == KeyDefault::Required)?;
    let default: Bound<'py, PyAny> = match k.default {
        KeyDefault::Required | KeyDefault::Unset | KeyDefault::Derived(_) => {
            py.None().into_bound(py)
        }
        KeyDefault::Float(v) => number(py, k, v)?,
        KeyDefault::Int(v) => v.into_pyobject(py)?.into_any(),
        KeyDefault::Bool(v) => v.into_pyobject(py)?.to_owned().into_any(),
        KeyDefault::Str(s) => s.into_pyobject(py)?.into_any(),
        KeyDefault::Empty => PyList::empty(py).into_any(),
    };
    d.set_item("default", default)?;
    match k.default {
        KeyDefault::Derived(s) => d.set_item("derived", s)?,
        _ => d.set_item("derived", py.None())?,
    }
    let (lo, hi) = (k.min, k.max);
    let none = || py.None().into_bound(py);
    let end =
        |l: Option<crate::deck_keys::Limit>, inclusive: bool| -> PyResult<Bound<'py, PyAny>> {
            match l {
                Some(l) if l.inclusive == inclusive => number(py, k, l.value),
                _ => Ok(none()),
            }
        };
    d.set_item("gt", end(lo, false)?)?;
    d.set_item("ge", end(lo, true)?)?;
    d.set_item("lt", end(hi, false)?)?;
    d.set_item("le", end(hi, true)?)?;
    d.set_item("choices", PyList::new(py, k.choices)?)?;
    d.set_item("default_text", k.default_text())?;
    d.set_item("range_text", k.range_text())?;
    d.set_item("meaning", k.meaning)?;
    Ok(d)
}

/// Every deck key with its type, default and range (docs/deck.md is checked against it).
#[pyfunction]
pub fn deck_keys<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
    let list = PyList::empty(py);
    for k in DECK_KEYS {
        list.append(key_dict(py, k)?)?;
    }
    Ok(list)
}

/// (I2, I3) of a kernel (docs/physics.md §1.2, §1.4), as the core uses them.
#[pyfunction]
pub fn kernel_integrals(kernel: &str) -> PyResult<(f64, f64)> {
    let k = Kernel::from_deck(kernel)?;
    Ok((k.i2(), k.i3()))
}

/// The critical stretch s0 the core uses: `critical_stretch` itself, or from `fracture_energy`,
/// G0 = c0 s0² δ⁴ I3 with the areal c0 (given, or 2E/((1−ν)πδ³I2)) (docs/physics.md §1.4).
/// Exactly one of the two must be given; no other parameter enters s0.
#[pyfunction]
#[pyo3(signature = (kernel, youngs_modulus, poissons_ratio, horizon, micromodulus = None, critical_stretch = None, fracture_energy = None))]
#[allow(clippy::too_many_arguments)]
pub fn critical_stretch(
    kernel: &str,
    youngs_modulus: f64,
    poissons_ratio: f64,
    horizon: f64,
    micromodulus: Option<f64>,
    critical_stretch: Option<f64>,
    fracture_energy: Option<f64>,
) -> PyResult<f64> {
    let failure = match (critical_stretch, fracture_energy) {
        (Some(s), None) => Failure::CriticalStretch(s),
        (None, Some(g)) => Failure::FractureEnergy(g),
        _ => {
            return Err(super::errors::DeckError::new_err(
                "peridynamics: give exactly one of critical_stretch and fracture_energy",
            ))
        }
    };
    // The paper's parameters fill the fields that do not enter s0 (spacing, thickness, ...).
    let p = PdParams {
        youngs_modulus,
        poissons_ratio,
        horizon,
        kernel: Kernel::from_deck(kernel)?,
        micromodulus,
        bond_law: BondLaw::Brittle(failure),
        ..PdParams::paper()
    };
    Ok(p.critical_stretch())
}

/// A softening law's stretches (s0, s1) as the core computes them (docs/physics.md §1.7): the
/// elastic limit s0 (f_t/E, or f_t/(κ E) with `tensile_strength_of = "material"`) and the final
/// stretch s1 from G_F; a `DeckError` naming the keys when s1 ≤ s0.
#[pyfunction]
#[pyo3(signature = (kernel, youngs_modulus, poissons_ratio, horizon, tensile_strength, fracture_energy, micromodulus = None, bond_law = "bilinear", tensile_strength_of = "bond", spacing = None))]
#[allow(clippy::too_many_arguments)]
pub fn softening_stretches(
    kernel: &str,
    youngs_modulus: f64,
    poissons_ratio: f64,
    horizon: f64,
    tensile_strength: f64,
    fracture_energy: f64,
    micromodulus: Option<f64>,
    bond_law: &str,
    tensile_strength_of: &str,
    spacing: Option<f64>,
) -> PyResult<(f64, f64)> {
    let bond_law = match bond_law {
        "bilinear" => BondLaw::Bilinear {
            tensile_strength,
            fracture_energy,
        },
        "trilinear" => BondLaw::Trilinear {
            tensile_strength,
            fracture_energy,
        },
        other => {
            return Err(super::errors::DeckError::new_err(format!(
                "peridynamics.bond_law: {other:?} has no tensile strength (bilinear, trilinear)"
            )))
        }
    };
    let tensile_strength_of = match tensile_strength_of {
        "bond" => StrengthOf::Bond,
        "material" => StrengthOf::Material,
        other => {
            return Err(super::errors::DeckError::new_err(format!(
                "peridynamics.tensile_strength_of: {other:?} is not one of bond, material"
            )))
        }
    };
    let p = PdParams {
        youngs_modulus,
        poissons_ratio,
        horizon,
        spacing: spacing.unwrap_or(horizon / 3.0),
        kernel: Kernel::from_deck(kernel)?,
        micromodulus,
        bond_law,
        tensile_strength_of,
        ..PdParams::paper()
    };
    p.validate().map_err(|e| {
        super::errors::DeckError::new_err(match e {
            crate::Error::InvalidInput(m) => m,
            e => e.to_string(),
        })
    })?;
    Ok((p.critical_stretch(), p.final_stretch()))
}
