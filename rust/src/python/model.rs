//! `pdnsm_rs._core.Model`: the coupled model (thin wrapper over [`crate::coupling::Model`]).

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::errors::{to_pyerr, DeckError};
use crate::coupling::{AdrMode, Method, Model, ModelOptions, StopAt};
use crate::fe::master::{LoadKind, Master, NodalLoad};
use crate::fe::mesh::Mesh;
use crate::fe::q4::PlaneStress;
use crate::pd::{
    BondFactor, Failure, Kernel, NotchMode, PdParams, Precrack, SurfaceCorrection,
    SurfaceReference, VolumeCorrection,
};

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

fn vec2_array<'py>(py: Python<'py>, v: &[[f64; 2]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = v.iter().flat_map(|p| [p[0], p[1]]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([v.len(), 2])?
        .into_any())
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
        nodes: PyReadonlyArray2<'_, f64>,
        elements: PyReadonlyArray2<'_, i64>,
        config: &Bound<'_, PyDict>,
    ) -> PyResult<Self> {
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
            time_step: opt(config, "time_step")?,
            damping: opt(config, "damping")?,
            crack_damage: opt(config, "crack_damage")?.unwrap_or(0.35),
            collapse_factor: opt(config, "collapse_factor")?.unwrap_or(10.0),
            threads: opt(config, "threads")?.unwrap_or(0),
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
                Model::new(master, options, substructures)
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
            if did < k {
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

/// PD bond-force throughput on a square grid (DESIGN.md §4.1), in a pool of `threads` threads.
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
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| crate::Error::InvalidInput(format!("thread pool: {e}")))?;
            pool.install(|| crate::pd::bench::bond_throughput(nx, ny, steps))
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
