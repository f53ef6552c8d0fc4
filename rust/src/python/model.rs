//! `pdnsm_rs._core.Model`: the coupled model (thin wrapper over [`crate::coupling::Model`]).

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::errors::{to_pyerr, DeckError};
use crate::coupling::model::{ModelState, SubstructureState};
use crate::coupling::{AdrMode, Event, Events, Method, Model, ModelOptions, StopAt};
use crate::fe::master::{LoadKind, Master, NodalLoad};
use crate::fe::mesh::Mesh;
use crate::fe::q4::PlaneStress;
use crate::pd::{
    BondFactor, Failure, Kernel, NotchMode, PdParams, PdState, Precrack, SurfaceCorrection,
    SurfaceReference, VolumeCorrection,
};

/// Largest worker-thread count accepted (a thread pool of millions would exhaust the machine).
pub const MAX_THREADS: usize = 1024;
/// Largest ADR iteration count per master step accepted (`adr_iterations`, `adr_max_iterations`).
pub const MAX_ADR_ITERATIONS: usize = 1_000_000;

fn missing(key: &str) -> PyErr {
    DeckError::new_err(format!("model configuration: missing key {key:?}"))
}

fn req<'py, T: for<'a> FromPyObject<'a, 'py>>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<T> {
    match d.get_item(key)? {
        Some(v) if !v.is_none() => v.extract::<T>().map_err(|e| {
            let e: PyErr = e.into();
            DeckError::new_err(format!("model configuration: key {key:?}: {e}"))
        }),
        _ => Err(missing(key)),
    }
}

fn opt<'py, T: for<'a> FromPyObject<'a, 'py>>(
    d: &Bound<'py, PyDict>,
    key: &str,
) -> PyResult<Option<T>> {
    match d.get_item(key)? {
        Some(v) if !v.is_none() => v.extract::<T>().map(Some).map_err(|e| {
            let e: PyErr = e.into();
            DeckError::new_err(format!("model configuration: key {key:?}: {e}"))
        }),
        _ => Ok(None),
    }
}

fn bad(key: &str, value: &str, expected: &str) -> PyErr {
    DeckError::new_err(format!(
        "model configuration: {key} = {value:?}: expected {expected}"
    ))
}

fn pd_params(d: &Bound<'_, PyDict>, mat: &PlaneStress) -> PyResult<PdParams> {
    let kernel = match req::<String>(d, "kernel")?.as_str() {
        "constant" => Kernel::Constant,
        "conical" => Kernel::Conical,
        "huang" => Kernel::Huang,
        k => return Err(bad("peridynamics.kernel", k, "constant, conical or huang")),
    };
    let failure = match (
        opt::<f64>(d, "critical_stretch")?,
        opt::<f64>(d, "fracture_energy")?,
    ) {
        (Some(s), None) => Failure::CriticalStretch(s),
        (None, Some(g)) => Failure::FractureEnergy(g),
        _ => {
            return Err(DeckError::new_err(
                "peridynamics: give exactly one of critical_stretch and fracture_energy",
            ))
        }
    };
    let volume_correction = match opt::<String>(d, "volume_correction")?.as_deref() {
        None | Some("mo14") => VolumeCorrection::Mo14Linear,
        Some("none") => VolumeCorrection::None,
        Some(v) => return Err(bad("peridynamics.volume_correction", v, "mo14 or none")),
    };
    let reference = match opt::<String>(d, "surface_reference")?.as_deref() {
        None | Some("bulk") => SurfaceReference::BulkPd,
        Some("classical") => SurfaceReference::Classical,
        Some(v) => {
            return Err(bad(
                "peridynamics.surface_reference",
                v,
                "bulk or classical",
            ))
        }
    };
    let combination = match opt::<String>(d, "bond_factor")?.as_deref() {
        None | Some("mo14") => BondFactor::Mo14,
        Some("paper") => BondFactor::PaperLiteral,
        Some(v) => return Err(bad("peridynamics.bond_factor", v, "mo14 or paper")),
    };
    let surface_correction = match opt::<String>(d, "surface_correction")?.as_deref() {
        None | Some("energy") => SurfaceCorrection::Energy {
            reference,
            combination,
        },
        Some("none") => SurfaceCorrection::None,
        Some(v) => return Err(bad("peridynamics.surface_correction", v, "none or energy")),
    };
    let notch = match opt::<String>(d, "notch")?.as_deref() {
        None | Some("cut") => NotchMode::Cut,
        Some("removal_only") => NotchMode::RemovalOnly,
        Some(v) => return Err(bad("peridynamics.notch", v, "cut or removal_only")),
    };
    Ok(PdParams {
        youngs_modulus: mat.youngs_modulus,
        poissons_ratio: mat.poissons_ratio,
        thickness: mat.thickness,
        spacing: req(d, "spacing")?,
        horizon: req(d, "horizon")?,
        kernel,
        micromodulus: opt(d, "micromodulus")?,
        failure,
        volume_correction,
        surface_correction,
        notch,
        boundary_bonds_breakable: opt(d, "boundary_bonds_breakable")?.unwrap_or(true),
        adr_mass_factor: opt(d, "adr_mass_factor")?.unwrap_or(5.0),
    })
}

fn rows2(a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; 2]>> {
    let v = a.as_array();
    if v.ncols() != 2 {
        return Err(DeckError::new_err(format!(
            "nodes must have shape (M, 2), got {:?}",
            v.shape()
        )));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

fn rows4(a: &PyReadonlyArray2<'_, i64>) -> PyResult<Vec<[usize; 4]>> {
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

fn index_array<'py>(py: Python<'py>, v: &[usize]) -> Bound<'py, PyArray1<i64>> {
    PyArray1::from_vec(py, v.iter().map(|&x| x as i64).collect())
}

fn vec2_array<'py>(py: Python<'py>, v: &[[f64; 2]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = v.iter().flat_map(|p| [p[0], p[1]]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([v.len(), 2])?
        .into_any())
}

/// Whether the event named by `stop` has happened (the same test as the core's advance loop).
fn stop_reached(e: &Events, stop: StopAt) -> bool {
    match stop {
        StopAt::ThroughCrack => e.through_crack.is_some() || e.collapse.is_some(),
        StopAt::Collapse => e.collapse.is_some(),
        StopAt::MaxSteps => false,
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

fn pairs_array<'py>(py: Python<'py>, v: &[[usize; 2]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<i64> = v.iter().flat_map(|p| [p[0] as i64, p[1] as i64]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([v.len(), 2])?
        .into_any())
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

/// The coupled model (`nsm`, `pdfem`, `fullpd`, `fe`), built from arrays and a configuration
/// dict (see `pdnsm_rs.build`).
#[pyclass(name = "Model", module = "pdnsm_rs._core")]
pub struct PyModel {
    inner: Model,
}

#[pymethods]
impl PyModel {
    #[new]
    fn new(
        py: Python<'_>,
        nodes: &Bound<'_, PyAny>,
        elements: &Bound<'_, PyAny>,
        config: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        // Arguments of the wrong kind are input errors too (DeckError, not TypeError).
        let nodes: PyReadonlyArray2<'_, f64> = nodes.extract().map_err(|_| {
            DeckError::new_err("nodes must be a float64 numpy array of shape (M, 2)")
        })?;
        let elements: PyReadonlyArray2<'_, i64> = elements.extract().map_err(|_| {
            DeckError::new_err("elements must be an int64 numpy array of shape (E, 4)")
        })?;
        let config = config
            .cast::<PyDict>()
            .map_err(|_| DeckError::new_err("config must be a dict"))?;
        let nodes = rows2(&nodes)?;
        let elements = rows4(&elements)?;
        let mat_d: Bound<'_, PyDict> = req(config, "material")?;
        let material = PlaneStress {
            youngs_modulus: req(&mat_d, "youngs_modulus")?,
            poissons_ratio: req(&mat_d, "poissons_ratio")?,
            thickness: req(&mat_d, "thickness")?,
        };
        let density: f64 = req(&mat_d, "density")?;
        let method = Method::parse(&req::<String>(config, "method")?).map_err(to_pyerr)?;
        let supports: Vec<(usize, usize)> = opt(config, "supports")?.unwrap_or_default();
        let loads: Vec<Bound<'_, PyDict>> = opt(config, "loads")?.unwrap_or_default();
        let pd = match opt::<Bound<'_, PyDict>>(config, "pd")? {
            Some(d) if method != Method::Fe => Some(pd_params(&d, &material)?),
            _ => None,
        };
        let precracks: Vec<(f64, f64, f64, f64, f64)> =
            opt(config, "precracks")?.unwrap_or_default();
        let substructures: Vec<Vec<usize>> = opt(config, "substructures")?.unwrap_or_default();
        let adr = match opt::<f64>(config, "adr_tolerance")? {
            Some(tol) => AdrMode::Tolerance {
                tol,
                max_iterations: opt(config, "adr_max_iterations")?.unwrap_or(1000),
            },
            None => AdrMode::Fixed(opt(config, "adr_iterations")?.unwrap_or(1)),
        };
        // TEST-ONLY escape hatch (issue 7): `unsafe_time_step = True` imposes `time_step` without
        // the stability check, so that the instability guards can be exercised.
        let unsafe_dt: bool = opt(config, "unsafe_time_step")?.unwrap_or(false);
        let time_step: Option<f64> = opt(config, "time_step")?;
        if unsafe_dt && time_step.is_none() {
            return Err(DeckError::new_err(
                "model configuration: unsafe_time_step needs a time_step",
            ));
        }
        let threads: usize = opt(config, "threads")?.unwrap_or(0);
        if threads > MAX_THREADS {
            return Err(DeckError::new_err(format!(
                "analysis.threads = {threads}: at most {MAX_THREADS} worker threads"
            )));
        }
        let adr_n = match adr {
            AdrMode::Fixed(k) => k,
            AdrMode::Tolerance { max_iterations, .. } => max_iterations,
        };
        if adr_n > MAX_ADR_ITERATIONS {
            return Err(DeckError::new_err(format!(
                "peridynamics: {adr_n} ADR iterations per step is above the limit of {MAX_ADR_ITERATIONS}"
            )));
        }
        let options = ModelOptions {
            method,
            pd,
            adr,
            precracks: precracks
                .iter()
                .map(|&(x0, y0, x1, y1, w)| Precrack {
                    from: [x0, y0],
                    to: [x1, y1],
                    width: w,
                })
                .collect(),
            time_step: if unsafe_dt { None } else { time_step },
            damping: opt(config, "damping")?,
            crack_damage: opt(config, "crack_damage")?.unwrap_or(0.35),
            collapse_factor: opt(config, "collapse_factor")?.unwrap_or(10.0),
            threads,
            linear_substructures: false,
        };
        let mut load_list = Vec::new();
        for l in &loads {
            let nodes: Vec<usize> = req(l, "nodes")?;
            let direction: (f64, f64) = req(l, "direction")?;
            let kind = match (opt::<f64>(l, "increment")?, opt::<f64>(l, "value")?) {
                (Some(i), None) => LoadKind::Ramp { increment: i },
                (None, Some(v)) => LoadKind::Constant(v),
                _ => {
                    return Err(DeckError::new_err(
                        "load: give exactly one of increment and value",
                    ))
                }
            };
            load_list.push(NodalLoad {
                nodes,
                direction: [direction.0, direction.1],
                kind,
            });
        }
        let inner = py
            .detach(move || -> crate::Result<Model> {
                let mesh = Mesh::new(nodes, elements)?;
                let mut master = Master::new(mesh, material, density)?;
                for (node, dir) in supports {
                    master.try_fix(node, dir)?;
                }
                for l in load_list {
                    master.add_load(l)?;
                }
                let mut model = Model::new(master, options, substructures)?;
                if let (true, Some(dt)) = (unsafe_dt, time_step) {
                    model.force_time_step(dt)?;
                }
                Ok(model)
            })
            .map_err(to_pyerr)?;
        Ok(PyModel { inner })
    }

    /// Advance up to `n` master steps with the GIL released, checking signals every `chunk`
    /// steps; stop early at `stop_at` ("through_crack" | "collapse" | "max_steps").
    /// Returns the number of steps done.
    #[pyo3(signature = (n, stop_at = "max_steps", chunk = 500))]
    fn advance(&mut self, py: Python<'_>, n: u64, stop_at: &str, chunk: u64) -> PyResult<u64> {
        let stop = match stop_at {
            "through_crack" => StopAt::ThroughCrack,
            "collapse" => StopAt::Collapse,
            "max_steps" => StopAt::MaxSteps,
            s => {
                return Err(bad(
                    "analysis.stop_at",
                    s,
                    "through_crack, collapse or max_steps",
                ))
            }
        };
        let chunk = chunk.max(1);
        let mut done = 0;
        while done < n {
            let k = chunk.min(n - done);
            let model = &mut self.inner;
            let did = py.detach(|| model.advance(k, stop)).map_err(to_pyerr)?;
            done += did;
            if did < k || stop_reached(self.inner.events(), stop) {
                break;
            }
            py.check_signals()?;
        }
        Ok(done)
    }

    /// Replace `elements` by PD at run time (adaptive NSM); returns the number newly replaced.
    fn isolate(&mut self, py: Python<'_>, elements: Vec<usize>) -> PyResult<usize> {
        let model = &mut self.inner;
        py.detach(|| model.isolate(&elements)).map_err(to_pyerr)
    }

    /// Auxiliary elements reached by damage (growth proposals).
    fn growth_candidates(&self) -> Vec<usize> {
        self.inner.growth_candidates()
    }

    /// Max principal strain per master element.
    fn element_strain<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.element_strain())
    }

    /// Events so far: name -> (step, load) or None.
    fn events<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let e = self.inner.events();
        let d = PyDict::new(py);
        for (k, v) in [
            ("first_failure", e.first_failure),
            ("elastic_limit", e.elastic_limit),
            ("through_crack", e.through_crack),
            ("collapse", e.collapse),
        ] {
            match v {
                Some(ev) => d.set_item(k, (ev.step, ev.load))?,
                None => d.set_item(k, py.None())?,
            }
        }
        Ok(d)
    }

    /// Free PD particles of all substructures: (x (N,2), u (N,2), damage (N,)).
    fn pd_fields<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (x, u, d) = self.inner.pd_fields();
        Ok((
            vec2_array(py, &x)?,
            vec2_array(py, &u)?,
            PyArray1::from_vec(py, d).into_any(),
        ))
    }

    /// Master node coordinates (M, 2).
    fn fe_nodes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        vec2_array(py, self.inner.master().mesh().nodes())
    }

    /// Master elements (E, 4), counter-clockwise.
    fn fe_elements<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let els = self.inner.master().mesh().elements();
        let flat: Vec<i64> = els.iter().flat_map(|e| e.map(|n| n as i64)).collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([els.len(), 4])?
            .into_any())
    }

    /// Master displacements (M, 2).
    fn fe_u<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = self.inner.master().d();
        let m = d.len() / 2;
        Ok(PyArray1::from_vec(py, d.to_vec())
            .reshape([m, 2])?
            .into_any())
    }

    /// The bonds of substructure `sub`, linearised, for a static reference solve
    /// (`pdnsm_rs.quasistatic`): a dict of arrays `i`, `j`, `stiffness` (N/m), `length` (m),
    /// `direction` (M, 2), `weight`, `status` (1 intact, 2 pre-cut, 3 broken), and per particle
    /// `x` (N, 2), `u` (N, 2) and `role` (0 free, 1 embedded, 2 fixed).
    fn pd_bonds<'py>(&self, py: Python<'py>, sub: usize) -> PyResult<Bound<'py, PyDict>> {
        let s = self.substructure(sub)?;
        let body = s.body();
        let lb = body.linear_bonds().map_err(to_pyerr)?;
        let d = PyDict::new(py);
        let idx = |v: &[usize]| index_array(py, v);
        d.set_item("i", idx(&lb.i))?;
        d.set_item("j", idx(&lb.j))?;
        d.set_item("stiffness", PyArray1::from_vec(py, lb.stiffness))?;
        d.set_item("length", PyArray1::from_vec(py, lb.length))?;
        d.set_item("direction", vec2_array(py, &lb.direction)?)?;
        d.set_item("weight", PyArray1::from_vec(py, lb.weight))?;
        d.set_item("status", PyArray1::from_vec(py, lb.status))?;
        d.set_item("x", vec2_array(py, body.positions())?)?;
        d.set_item("u", vec2_array(py, body.displacements())?)?;
        let role: Vec<u8> = body.roles().iter().map(|&r| r as u8).collect();
        d.set_item("role", PyArray1::from_vec(py, role))?;
        Ok(d)
    }

    /// The embedding of substructure `sub` (Eq. 11, CSR): `particle` (R,), `offsets` (R + 1,),
    /// `node` and `weight` (nnz,): u_particle = Σ weight · D_node.
    fn embedding<'py>(&self, py: Python<'py>, sub: usize) -> PyResult<Bound<'py, PyDict>> {
        let s = self.substructure(sub)?;
        let e = s.embedding();
        let idx = |v: &[usize]| index_array(py, v);
        let d = PyDict::new(py);
        d.set_item("particle", idx(&e.particle))?;
        d.set_item("offsets", idx(&e.offsets))?;
        d.set_item("node", idx(&e.node))?;
        d.set_item("weight", PyArray1::from_vec(py, e.weight.clone()))?;
        Ok(d)
    }

    /// (K_e (E, 8, 8), DOFs (E, 8)): every master element's stiffness and its global DOF numbers.
    fn element_stiffness<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let m = self.inner.master();
        let ne = m.mesh().elements().len();
        let mut k: Vec<f64> = Vec::with_capacity(ne * 64);
        let mut dofs = Vec::with_capacity(ne * 8);
        for e in 0..ne {
            k.extend(m.element_stiffness(e).iter().flatten());
            dofs.extend(m.dofs_of(e).iter().map(|&g| g as i64));
        }
        Ok((
            PyArray1::from_vec(py, k).reshape([ne, 8, 8])?.into_any(),
            PyArray1::from_vec(py, dofs).reshape([ne, 8])?.into_any(),
        ))
    }

    /// Supported master DOFs (2M,) bool.
    fn fixed_dofs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_vec(py, self.inner.master().fixed().to_vec())
    }

    /// The external master force vector (2M,) at master step `step` (ramped loads included).
    fn external_force<'py>(&self, py: Python<'py>, step: u64) -> Bound<'py, PyArray1<f64>> {
        let mut f = vec![0.0; self.inner.master().n_dofs()];
        self.inner.master().external_force(step, &mut f);
        PyArray1::from_vec(py, f)
    }

    /// The applied load (N, as reported in `summary.json`) at master step `step`.
    fn load_at(&self, step: u64) -> f64 {
        self.inner.master().load_magnitude(step)
    }

    /// Full PD: (node, particles) for each loaded master node, its force being spread equally
    /// over those particles; empty for the other methods.
    fn fullpd_load_particles(&self) -> Vec<(usize, Vec<usize>)> {
        self.inner
            .fullpd_load_particles()
            .map(|v| v.to_vec())
            .unwrap_or_default()
    }

    /// Replaced-element flags (E,).
    fn replaced(&self) -> Vec<bool> {
        self.inner.replaced().to_vec()
    }

    /// List of substructures' element lists.
    fn substructure_elements<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        PyList::new(
            py,
            self.inner
                .substructures()
                .iter()
                .map(|s| s.elements().to_vec()),
        )
    }

    /// The complete mutable state (checkpoint/restart): a dict of numbers and numpy arrays,
    /// `substructures` a list of dicts (see `pdnsm_rs.checkpoint`).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.state();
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
        let ev = PyDict::new(py);
        for (k, v) in [
            ("first_failure", s.events.first_failure),
            ("elastic_limit", s.events.elastic_limit),
            ("through_crack", s.events.through_crack),
            ("collapse", s.events.collapse),
        ] {
            match v {
                Some(e) => ev.set_item(k, (e.step, e.load))?,
                None => ev.set_item(k, py.None())?,
            }
        }
        d.set_item("events", ev)?;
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
            sd.set_item("precut", pairs_array(py, &sub.precut)?)?;
            subs.append(sd)?;
        }
        d.set_item("substructures", subs)?;
        Ok(d)
    }

    /// Restore a state from `state()` into a model built from the same deck (DeckError if it
    /// does not fit: wrong sizes, changed mesh or pre-cracks, non-finite values).
    fn restore(&mut self, py: Python<'_>, state: &Bound<'_, PyDict>) -> PyResult<()> {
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
                },
                precut: get_pairs(&sd, "precut")?,
            });
        }
        let s = ModelState {
            step: get_u64(state, "step")?,
            displacements: get_vec1(state, "displacements")?,
            velocities: get_vec1(state, "velocities")?,
            time_step: get_f64(state, "time_step")?,
            critical_time_step: get_f64(state, "critical_time_step")?,
            external_work: get_f64(state, "external_work")?,
            time: get_f64(state, "time")?,
            events,
            broken_total: get_u64(state, "broken_total")? as usize,
            crack_check_pending: get_bool(state, "crack_check_pending")?,
            substructures: subs,
        };
        let model = &mut self.inner;
        py.detach(|| model.restore(&s)).map_err(to_pyerr)
    }

    /// Kinetic energy of the master (J).
    #[getter]
    fn kinetic_energy(&self) -> f64 {
        self.inner.kinetic_energy()
    }
    /// Work of the external loads so far (J); the energy guard compares the kinetic energy with it.
    #[getter]
    fn external_work(&self) -> f64 {
        self.inner.external_work()
    }
    /// Memory cap of the PD bodies (bytes; PDNSM_MEMORY_LIMIT).
    #[getter]
    fn memory_limit(&self) -> u64 {
        self.inner.memory_limit()
    }

    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method().name()
    }
    #[getter]
    fn step(&self) -> u64 {
        self.inner.step_count()
    }
    #[getter]
    fn time_step(&self) -> f64 {
        self.inner.time_step()
    }
    /// Simulated time so far, the sum of the steps taken (s).
    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }
    #[getter]
    fn critical_time_step(&self) -> f64 {
        self.inner.critical_time_step()
    }
    #[getter]
    fn critical_time_step_fe(&self) -> f64 {
        self.inner.critical_time_step_fe()
    }
    #[getter]
    fn damping(&self) -> f64 {
        self.inner.damping()
    }
    #[getter]
    fn compliance(&self) -> f64 {
        self.inner.compliance()
    }
    #[getter]
    fn load(&self) -> f64 {
        self.inner.load()
    }
    #[getter]
    fn loaded_displacement(&self) -> f64 {
        self.inner.loaded_displacement()
    }
    #[getter]
    fn n_substructures(&self) -> usize {
        self.inner.substructures().len()
    }
    #[getter]
    fn pd_nodes(&self) -> usize {
        self.inner.pd_nodes()
    }
    #[getter]
    fn bonds(&self) -> usize {
        self.inner.bonds()
    }
    #[getter]
    fn broken_bonds(&self) -> usize {
        self.inner.broken_bonds()
    }
    #[getter]
    fn max_damage(&self) -> f64 {
        self.inner.max_damage()
    }
}

impl PyModel {
    fn substructure(&self, sub: usize) -> PyResult<&crate::coupling::Substructure> {
        let subs = self.inner.substructures();
        subs.get(sub).ok_or_else(|| {
            to_pyerr(crate::Error::InvalidInput(format!(
                "substructure {sub} out of range (the model has {})",
                subs.len()
            )))
        })
    }
}

/// PD bond-force throughput on a square grid (DESIGN.md §4.1), on a team of `threads` threads.
#[pyfunction]
#[pyo3(signature = (nx, ny, steps, threads = 0))]
pub fn bond_throughput<'py>(
    py: Python<'py>,
    nx: usize,
    ny: usize,
    steps: usize,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let r = py
        .detach(|| -> crate::Result<crate::pd::bench::BenchReport> {
            let team = crate::par::Team::new(threads)?;
            team.install(|| crate::pd::bench::bond_throughput(nx, ny, steps))
        })
        .map_err(to_pyerr)?;
    let d = PyDict::new(py);
    d.set_item("particles", r.particles)?;
    d.set_item("bonds", r.bonds)?;
    d.set_item("steps", r.steps)?;
    d.set_item("seconds_per_step", r.seconds_per_step)?;
    d.set_item("bond_updates_per_second", r.bond_updates_per_second)?;
    d.set_item("threads", r.threads)?;
    Ok(d)
}
