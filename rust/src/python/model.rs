//! `pdnsm_rs._core.Model`: the coupled model (a thin wrapper over [`crate::coupling::Model`]).
//!
//! The methods that build, advance, isolate and query the model. Each one converts its arguments
//! and results (the configuration in [`super::config`], arrays in [`super::arrays`], the state in
//! [`super::state`]) and releases the GIL around the long calls (build, advance, isolate, restore).

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::arrays::{index_array, rows2, rows4, vec2_array};
use super::config::{DeckChoice, ModelConfig};
use super::errors::{to_pyerr, DeckError};
use super::state::{events_dict, state_dict, state_from_dict};
use crate::coupling::{Model, StopAt};
use crate::fe::master::Master;
use crate::fe::mesh::Mesh;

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
        let ModelConfig {
            material,
            density,
            supports,
            lead,
            loads,
            options,
            substructures,
            forced_time_step,
        } = ModelConfig::from_dict(config)?;
        let inner = py
            .detach(move || -> crate::Result<Model> {
                let mesh = Mesh::new(nodes, elements)?;
                let mut master = Master::new(mesh, material, density)?;
                for (node, dir) in supports {
                    master.try_fix(node, dir)?;
                }
                if let Some(l) = lead {
                    master.add_lead_load(l)?;
                }
                for l in loads {
                    master.add_load(l)?;
                }
                let mut model = Model::new(master, options, substructures)?;
                if let Some(dt) = forced_time_step {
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
        let stop = StopAt::from_deck(stop_at)?;
        // Quasi-static levels end at the chunk's end: one chunk, so that the levels depend on
        // the deck alone (the caller asks up to the next record).
        let chunk = if self.inner.is_quasistatic() {
            n.max(1)
        } else {
            chunk.max(1)
        };
        let mut done = 0;
        while done < n {
            let k = chunk.min(n - done);
            let model = &mut self.inner;
            let did = py.detach(|| model.advance(k, stop)).map_err(to_pyerr)?;
            done += did;
            if did < k || self.inner.events().reached(stop) {
                break;
            }
            py.check_signals()?;
        }
        Ok(done)
    }

    /// Self-sized quasi-static levels (docs/physics.md §5.8): one level from the current step,
    /// ending at step `limit` at the latest, with the GIL released; returns the steps it
    /// spanned (0 at `limit`).
    fn advance_level(&mut self, py: Python<'_>, limit: u64) -> PyResult<u64> {
        let model = &mut self.inner;
        py.detach(|| model.advance_level(limit)).map_err(to_pyerr)
    }

    /// Self-sized levels: the levels cut back and solved again since the model was built (0
    /// with fixed levels).
    #[getter]
    fn levels_redone(&self) -> u64 {
        self.inner.level_controller().map_or(0, |c| c.redone())
    }

    /// Whether the quasi-static levels size themselves (`analysis.levels = "self-sized"`).
    #[getter]
    fn self_sized_levels(&self) -> bool {
        self.inner.level_controller().is_some()
    }

    /// Whether the event that `stop_at` names has happened: the core's stop test
    /// (`Events::reached`), the one `advance` stops at.
    fn stop_reached(&self, stop_at: &str) -> PyResult<bool> {
        Ok(self.inner.events().reached(StopAt::from_deck(stop_at)?))
    }

    /// Replace `elements` by PD at run time (adaptive NSM); returns the number newly replaced.
    fn isolate(&mut self, py: Python<'_>, elements: Vec<usize>) -> PyResult<usize> {
        let model = &mut self.inner;
        py.detach(|| model.isolate(&elements)).map_err(to_pyerr)
    }

    /// Solve the last quasi-static level again with the substructures as they are now (after
    /// `isolate` at that level; GIL released); returns the bonds it broke.
    fn resolve_level(&mut self, py: Python<'_>) -> PyResult<usize> {
        let model = &mut self.inner;
        py.detach(|| model.resolve_level()).map_err(to_pyerr)
    }

    /// Auxiliary elements reached by damage (growth proposals).
    fn growth_candidates(&self) -> Vec<usize> {
        self.inner.growth_candidates()
    }

    /// Max principal strain per master element.
    fn element_strain<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.element_strain())
    }

    /// Max principal stress per master element (Pa).
    fn element_stress<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.element_stress())
    }

    /// Events so far: name -> (step, load) or None.
    fn events<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        events_dict(py, self.inner.events())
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

    /// Displacements (m) at the points `points` (K, 2) of the undeformed structure, (K, 2): the
    /// PD field where a region holds a point, else the master's (docs/physics.md §5.9).
    /// ValueError naming the first point outside the mesh.
    fn displacements_at<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let pts = rows2(&points)?;
        let mut out = Vec::with_capacity(pts.len());
        for p in pts {
            out.push(self.inner.displacement_at(p).map_err(to_pyerr)?);
        }
        vec2_array(py, &out)
    }

    /// Under displacement control, the first load's prescribed displacement at step `step` (m);
    /// None under force control.
    fn prescribed_displacement(&self, step: u64) -> Option<f64> {
        self.inner.prescribed_displacement(step)
    }

    /// Whether the first load prescribes a displacement (its load is then the reaction).
    #[getter]
    fn displacement_controlled(&self) -> bool {
        self.inner.master().is_displacement_controlled()
    }

    /// How the first load is given: "force", "displacement" or "observation" (docs/physics.md
    /// §5.9–5.10).
    #[getter]
    fn control(&self) -> &'static str {
        let m = self.inner.master();
        if m.is_displacement_controlled() {
            "displacement"
        } else if m.is_observation_controlled() {
            "observation"
        } else {
            "force"
        }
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

    /// Spread the substructures over the ranks of MPI_COMM_WORLD (every rank calls this on the
    /// model it built from the same deck; `pdnsm_rs.mpi`, issue 15). Returns the number of ranks.
    fn distribute(&mut self) -> PyResult<usize> {
        #[cfg(feature = "mpi")]
        {
            let world = crate::mpi::World::new().map_err(to_pyerr)?;
            let size = crate::coupling::Collective::size(&world);
            self.inner.distribute(std::sync::Arc::new(world));
            Ok(size)
        }
        #[cfg(not(feature = "mpi"))]
        {
            Err(super::errors::UnsupportedError::new_err(
                "this pdnsm_rs was built without MPI: install it with `bash scripts/install-mpi.sh`",
            ))
        }
    }

    /// (rank, ranks) of the distribution: (0, 1) in one process.
    fn ranks(&self) -> (usize, usize) {
        self.inner.ranks()
    }

    /// Owner rank of each substructure (model order).
    fn substructure_owners(&self) -> Vec<usize> {
        self.inner.substructure_owners()
    }

    /// Messages and bytes this rank sent to the exchanges so far (dict of ints).
    fn exchange_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.exchange_stats();
        let d = PyDict::new(py);
        d.set_item("step_exchanges", s.step_exchanges)?;
        d.set_item("step_bytes", s.step_bytes)?;
        d.set_item("event_exchanges", s.event_exchanges)?;
        d.set_item("state_exchanges", s.state_exchanges)?;
        d.set_item("state_bytes", s.state_bytes)?;
        Ok(d)
    }

    /// The complete mutable state (checkpoint/restart): a dict of numbers and numpy arrays,
    /// `substructures` a list of dicts (see `pdnsm_rs.checkpoint`).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        state_dict(py, self.inner.state())
    }

    /// Restore a state from `state()` into a model built from the same deck (DeckError if it
    /// does not fit: wrong sizes, changed mesh or pre-cracks, non-finite values).
    fn restore(&mut self, py: Python<'_>, state: &Bound<'_, PyDict>) -> PyResult<()> {
        let s = state_from_dict(state)?;
        let model = &mut self.inner;
        py.detach(|| model.restore(&s)).map_err(to_pyerr)
    }

    /// The master's kinetic energy over the loads' work at the peak's step (explicit scheme under
    /// displacement or observation control; None otherwise), docs/physics.md §5.12.
    #[getter]
    fn peak_kinetic_energy_ratio(&self) -> Option<f64> {
        self.inner.peak_kinetic_energy_ratio()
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
    /// The substructure solver in use ("equilibrium" or "adr"; full PD's explicit scheme is
    /// ADR; None for the fe method).
    #[getter]
    fn solver(&self) -> Option<&'static str> {
        self.inner.solver().map(|s| s.name())
    }
    /// The scheme ("explicit" or "quasistatic").
    #[getter]
    fn scheme(&self) -> &'static str {
        self.inner.scheme().name()
    }
    /// (linear, nonlinear) residual of the substructures' free particles, the largest over them,
    /// relative to the PD body-force scale; None without substructures.
    fn substructure_residuals(&self) -> PyResult<Option<(f64, f64)>> {
        self.inner.substructure_residuals().map_err(to_pyerr)
    }
    /// Per substructure with an equilibrium region: its counters, factor sizes and memory.
    fn equilibrium_stats<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let mut out = Vec::new();
        for s in self.inner.substructures() {
            let Some(r) = s.region() else { continue };
            let (st, f) = (r.stats(), r.solver().stats());
            let d = PyDict::new(py);
            d.set_item("breaks", st.breaks)?;
            d.set_item("rounds", st.rounds)?;
            d.set_item("factorisations", st.factorisations)?;
            d.set_item("updates", st.updates)?;
            d.set_item("evaluations", st.evaluations)?;
            d.set_item("skipped", st.skipped)?;
            d.set_item("update_seconds", st.update_seconds)?;
            d.set_item("factor_seconds", st.factor_seconds)?;
            d.set_item("free_dofs", f.n_free_dofs)?;
            d.set_item("columns", r.n_cols())?;
            let nnz = r.solver().factor_nnz();
            d.set_item("factor_nnz", nnz)?;
            d.set_item("factor_bytes", 16 * nnz)?;
            d.set_item("dense_bytes", r.dense_bytes())?;
            out.push(d);
        }
        Ok(out)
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
    fn feedback_rate(&self) -> f64 {
        self.inner.feedback_rate()
    }
    #[getter]
    fn feedback_compliance(&self) -> f64 {
        self.inner.feedback_compliance()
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
