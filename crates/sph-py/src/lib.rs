//! `granusph._core`: the thin PyO3 layer over `sph-core`.
//!
//! Every wrapper converts and validates its inputs, calls the core with the GIL released,
//! and converts back; no physics lives here. Engine errors become the exceptions of
//! `granusph.errors`.

mod error;
mod material;
mod simulation;

use pyo3::prelude::*;

/// The wall time (s) of `iterations` rounds of arithmetic-bound work run on each of
/// `threads` threads at once: a benchmark's probe of the parallel arithmetic the machine
/// gives at the moment (`sph_core::probe`). The GIL is released while it runs.
#[pyfunction]
fn compute_probe(py: Python<'_>, threads: usize, iterations: u64) -> PyResult<f64> {
    py.detach(|| sph_core::probe::compute_probe(threads, iterations))
        .map_err(error::to_py_err)
}

/// The wall time (s) of `passes` streaming updates over `megabytes` MB of arrays run on
/// each of `threads` threads at once, each over arrays of its own: a benchmark's probe
/// of the memory bandwidth the machine lets threads add up (`sph_core::probe`). The GIL
/// is released while it runs.
#[pyfunction]
fn memory_probe(py: Python<'_>, threads: usize, megabytes: usize, passes: usize) -> PyResult<f64> {
    py.detach(|| sph_core::probe::memory_probe(threads, megabytes, passes))
        .map_err(error::to_py_err)
}

/// The compiled core of granusph.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_SAFE_CFL", sph_core::simulation::MAX_SAFE_CFL)?;
    m.add("MAX_CFL", sph_core::simulation::MAX_CFL)?;
    m.add_class::<material::PyDruckerPrager>()?;
    m.add_class::<simulation::PySimulation>()?;
    m.add_function(wrap_pyfunction!(compute_probe, m)?)?;
    m.add_function(wrap_pyfunction!(memory_probe, m)?)?;
    Ok(())
}
