//! The model's state as a dict of numbers and numpy arrays, both ways (checkpoint/restart,
//! `pdnsm_rs.checkpoint`; docs/design.md §4.3), and the events as a dict.

use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::arrays::{pairs_array, vec2_array};
use super::errors::DeckError;
use crate::coupling::model::{ModelState, SubstructureState};
use crate::coupling::{Event, Events, LevelStart};
use crate::pd::{PdState, RegionLog};

/// Events as a dict: name -> (step, load) or None.
pub(crate) fn events_dict<'py>(py: Python<'py>, e: &Events) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in [
        ("first_softening", e.first_softening),
        ("first_failure", e.first_failure),
        ("elastic_limit", e.elastic_limit),
        ("through_crack", e.through_crack),
        ("collapse", e.collapse),
        ("peak", e.peak),
        ("load_drop", e.load_drop),
    ] {
        match v {
            Some(ev) => d.set_item(k, (ev.step, ev.load))?,
            None => d.set_item(k, py.None())?,
        }
    }
    Ok(d)
}

/// A [`ModelState`] as the dict of `Model.state()`.
pub(crate) fn state_dict<'py>(py: Python<'py>, s: ModelState) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step", s.step)?;
    d.set_item("displacements", PyArray1::from_vec(py, s.displacements))?;
    d.set_item("velocities", PyArray1::from_vec(py, s.velocities))?;
    d.set_item("time_step", s.time_step)?;
    d.set_item("critical_time_step", s.critical_time_step)?;
    d.set_item("external_work", s.external_work)?;
    d.set_item("time", s.time)?;
    d.set_item("broken_total", s.broken_total)?;
    d.set_item("crack_check_pending", s.crack_check_pending)?;
    d.set_item("events", events_dict(py, &s.events)?)?;
    d.set_item("level_start", level_start_list(s.events.level_start))?;
    d.set_item(
        "peak_kinetic_energy_ratio",
        s.events.peak_kinetic_energy_ratio,
    )?;
    d.set_item("reactions", s.reactions.clone())?;
    d.set_item("controlled_force", s.controlled_force)?;
    d.set_item("control_compliance", s.control_compliance)?;
    // Only with self-sized levels: a fixed-level run's state is what it was before them.
    if let Some(v) = s.level_size {
        d.set_item("level_size", v)?;
    }
    let subs = PyList::empty(py);
    for sub in &s.substructures {
        let sd = PyDict::new(py);
        let els: Vec<i64> = sub.elements.iter().map(|&e| e as i64).collect();
        sd.set_item("elements", PyArray1::from_vec(py, els))?;
        sd.set_item("u", vec2_array(py, &sub.body.displacements)?)?;
        sd.set_item("v", vec2_array(py, &sub.body.velocities)?)?;
        sd.set_item("f_prev", vec2_array(py, &sub.body.previous_forces)?)?;
        sd.set_item("f", vec2_array(py, &sub.body.forces)?)?;
        sd.set_item("started", sub.body.started)?;
        sd.set_item("damping", sub.body.damping)?;
        sd.set_item("broken", pairs_array(py, &sub.body.broken)?)?;
        sd.set_item("softened", pairs_array(py, &sub.body.softened)?)?;
        sd.set_item(
            "max_stretch",
            PyArray1::from_vec(py, sub.body.max_stretch.clone()),
        )?;
        sd.set_item("precut", pairs_array(py, &sub.precut)?)?;
        let log = &sub.equilibrium_log;
        sd.set_item("eq_log", pairs_array(py, &log.broken)?)?;
        // A softening region's secant terms (docs/decisions.md "Softening bonds"): only when it
        // has some, so that a brittle run's checkpoint keeps its keys.
        if !log.secant.is_empty() {
            sd.set_item("eq_secant", pairs_array(py, &log.secant)?)?;
            sd.set_item("eq_secant_k", PyArray1::from_vec(py, log.secant_k.clone()))?;
            let batches: Vec<i64> = log.secant_batches.iter().map(|&b| b as i64).collect();
            sd.set_item("eq_secant_batches", PyArray1::from_vec(py, batches))?;
        }
        subs.append(sd)?;
    }
    d.set_item("substructures", subs)?;
    Ok(d)
}

/// The dict of `Model.state()` as a [`ModelState`] (DeckError naming the key that does not fit).
pub(crate) fn state_from_dict(state: &Bound<'_, PyDict>) -> PyResult<ModelState> {
    let evd: Bound<'_, PyDict> = get(state, "events")?
        .cast_into::<PyDict>()
        .map_err(|_| state_err("events", "expected a dict"))?;
    let mut events = Events::default();
    for (name, slot) in [
        ("first_failure", &mut events.first_failure),
        ("elastic_limit", &mut events.elastic_limit),
        ("through_crack", &mut events.through_crack),
        ("collapse", &mut events.collapse),
    ] {
        *slot = event_from(&get(&evd, name)?, name)?;
    }
    // Absent in checkpoints of the force-control-only versions (peak, load drop) and in those
    // written before softening runs had the event (first_softening: a resumed softening run
    // then books it at its first level or step, docs/decisions.md).
    for (name, slot) in [
        ("peak", &mut events.peak),
        ("load_drop", &mut events.load_drop),
        ("first_softening", &mut events.first_softening),
    ] {
        if let Some(v) = evd.get_item(name)? {
            *slot = event_from(&v, name)?;
        }
    }
    // Absent in checkpoints written before it was kept (a run's restart then reports no ratio
    // until its peak moves again), and None where it has no value.
    if let Some(v) = state.get_item("peak_kinetic_energy_ratio")? {
        events.peak_kinetic_energy_ratio = v
            .extract::<Option<f64>>()
            .map_err(|e| state_err("peak_kinetic_energy_ratio", e))?;
    }
    // Absent in checkpoints of the versions without a level solved again: nothing to restore.
    if let Some(v) = state.get_item("level_start")? {
        let a: Vec<f64> = v.extract().map_err(|e| state_err("level_start", e))?;
        events.level_start = level_start_from(&a).map_err(|e| state_err("level_start", e))?;
    }
    let list = get(state, "substructures")?;
    let list = list
        .cast_into::<PyList>()
        .map_err(|_| state_err("substructures", "expected a list"))?;
    let mut subs = Vec::with_capacity(list.len());
    for item in list.iter() {
        let sd = item
            .cast_into::<PyDict>()
            .map_err(|_| state_err("substructures", "expected a list of dicts"))?;
        subs.push(SubstructureState {
            elements: get_indices(&sd, "elements")?,
            body: PdState {
                displacements: get_vec2(&sd, "u")?,
                velocities: get_vec2(&sd, "v")?,
                previous_forces: get_vec2(&sd, "f_prev")?,
                forces: get_vec2(&sd, "f")?,
                started: get_bool(&sd, "started")?,
                damping: get_f64(&sd, "damping")?,
                broken: get_pairs(&sd, "broken")?,
                // Absent in checkpoints of the brittle-only versions: no softened bond.
                softened: get_or_empty(&sd, "softened", get_pairs)?,
                max_stretch: get_or_empty(&sd, "max_stretch", get_vec1)?,
            },
            precut: get_pairs(&sd, "precut")?,
            // Absent in checkpoints of the ADR-only versions (eq_log) and of those before the
            // secant terms were kept across levels (eq_secant*: their regions were refactorised
            // at every accepted state): nothing to replay.
            equilibrium_log: RegionLog {
                broken: get_or_empty(&sd, "eq_log", get_pairs)?,
                secant: get_or_empty(&sd, "eq_secant", get_pairs)?,
                secant_k: get_or_empty(&sd, "eq_secant_k", get_vec1)?,
                secant_batches: get_or_empty(&sd, "eq_secant_batches", get_indices)?,
            },
        });
    }
    Ok(ModelState {
        step: get_u64(state, "step")?,
        displacements: get_vec1(state, "displacements")?,
        velocities: get_vec1(state, "velocities")?,
        time_step: get_f64(state, "time_step")?,
        critical_time_step: get_f64(state, "critical_time_step")?,
        external_work: get_f64(state, "external_work")?,
        time: get_f64(state, "time")?,
        events,
        reactions: match state.get_item("reactions")? {
            Some(v) => v.extract().map_err(|e| state_err("reactions", e))?,
            None => Vec::new(),
        },
        controlled_force: match state.get_item("controlled_force")? {
            Some(v) => v.extract().map_err(|e| state_err("controlled_force", e))?,
            None => 0.0,
        },
        control_compliance: match state.get_item("control_compliance")? {
            Some(v) => v
                .extract()
                .map_err(|e| state_err("control_compliance", e))?,
            None => 0.0,
        },
        broken_total: get_u64(state, "broken_total")? as usize,
        crack_check_pending: get_bool(state, "crack_check_pending")?,
        substructures: subs,
        // Absent with fixed levels and in checkpoints of the versions before self-sized ones.
        level_size: match state.get_item("level_size")? {
            Some(v) => Some(v.extract().map_err(|e| state_err("level_size", e))?),
            None => None,
        },
    })
}

/// [`Events::level_start`] as a flat list of numbers (a checkpoint keeps it in its JSON):
/// empty for none, else [peak step (−1: no peak), peak load, 1 if a load else 0, load].
fn level_start_list(l: Option<LevelStart>) -> Vec<f64> {
    match l {
        None => Vec::new(),
        Some(l) => {
            let (ps, pl) = l.peak.map_or((-1.0, 0.0), |p| (p.step as f64, p.load));
            let (has, load) = l.load.map_or((0.0, 0.0), |v| (1.0, v));
            vec![ps, pl, has, load]
        }
    }
}

/// The inverse of [`level_start_list`].
fn level_start_from(a: &[f64]) -> Result<Option<LevelStart>, String> {
    match a {
        [] => Ok(None),
        &[ps, pl, has, load] => Ok(Some(LevelStart {
            peak: (ps >= 0.0).then_some(Event {
                step: ps as u64,
                load: pl,
            }),
            load: (has != 0.0).then_some(load),
        })),
        _ => Err(format!("expected 0 or 4 numbers, got {}", a.len())),
    }
}

fn state_err(key: &str, e: impl std::fmt::Display) -> PyErr {
    DeckError::new_err(format!("checkpoint state: key {key:?}: {e}"))
}

fn get<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    match d.get_item(key)? {
        Some(v) => Ok(v),
        None => Err(state_err(key, "missing")),
    }
}

fn get_f64(d: &Bound<'_, PyDict>, key: &str) -> PyResult<f64> {
    get(d, key)?.extract::<f64>().map_err(|e| state_err(key, e))
}

fn get_u64(d: &Bound<'_, PyDict>, key: &str) -> PyResult<u64> {
    get(d, key)?.extract::<u64>().map_err(|e| state_err(key, e))
}

fn get_bool(d: &Bound<'_, PyDict>, key: &str) -> PyResult<bool> {
    get(d, key)?
        .extract::<bool>()
        .map_err(|e| state_err(key, e))
}

fn get_vec1(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<f64>> {
    let a = get(d, key)?;
    let a = a
        .extract::<PyReadonlyArray1<'_, f64>>()
        .map_err(|e| state_err(key, e))?;
    Ok(a.as_array().iter().copied().collect())
}

fn get_vec2(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<[f64; 2]>> {
    let a = get(d, key)?;
    let a = a
        .extract::<PyReadonlyArray2<'_, f64>>()
        .map_err(|e| state_err(key, e))?;
    let v = a.as_array();
    if v.ncols() != 2 {
        return Err(state_err(
            key,
            format!("expected shape (N, 2), got {:?}", v.shape()),
        ));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

fn get_pairs(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<[usize; 2]>> {
    let a = get(d, key)?;
    let a = a
        .extract::<PyReadonlyArray2<'_, i64>>()
        .map_err(|e| state_err(key, e))?;
    let v = a.as_array();
    if v.ncols() != 2 {
        return Err(state_err(
            key,
            format!("expected shape (K, 2), got {:?}", v.shape()),
        ));
    }
    let mut out = Vec::with_capacity(v.nrows());
    for r in v.rows() {
        if r[0] < 0 || r[1] < 0 {
            return Err(state_err(key, "negative particle index"));
        }
        out.push([r[0] as usize, r[1] as usize]);
    }
    Ok(out)
}

/// `read(d, key)` if `d` has `key`, else an empty vector (a key that older checkpoints lack).
fn get_or_empty<T>(
    d: &Bound<'_, PyDict>,
    key: &str,
    read: fn(&Bound<'_, PyDict>, &str) -> PyResult<Vec<T>>,
) -> PyResult<Vec<T>> {
    if d.contains(key)? {
        read(d, key)
    } else {
        Ok(Vec::new())
    }
}

fn get_indices(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<usize>> {
    let a = get(d, key)?;
    let a = a
        .extract::<PyReadonlyArray1<'_, i64>>()
        .map_err(|e| state_err(key, e))?;
    a.as_array()
        .iter()
        .map(|&e| usize::try_from(e).map_err(|_| state_err(key, format!("negative index {e}"))))
        .collect()
}

fn event_from(v: &Bound<'_, PyAny>, name: &str) -> PyResult<Option<Event>> {
    if v.is_none() {
        return Ok(None);
    }
    let (step, load): (u64, f64) = v
        .extract()
        .map_err(|e| state_err(&format!("events.{name}"), e))?;
    Ok(Some(Event { step, load }))
}
