//! `_core.bond_throughput`: the bond-force benchmark (docs/design.md §4.1); `_core.team_stats`: how
//! the thread teams' phases ran (docs/design.md §7).

use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::errors::to_pyerr;

/// PD bond-force throughput on a square grid (docs/design.md §4.1), on a team of `threads` threads.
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

/// How the phases of every thread team of this process ran so far (docs/design.md §7): parallel
/// phases, phases run serially because the team was starved, starved windows, and parts the
/// callers took over from late workers.
#[pyfunction]
pub fn team_stats<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let (parallel, serial, starved, taken) = crate::par::process_stats();
    let d = PyDict::new(py);
    d.set_item("parallel_phases", parallel)?;
    d.set_item("serial_phases", serial)?;
    d.set_item("starved_windows", starved)?;
    d.set_item("parts_taken_over", taken)?;
    Ok(d)
}
