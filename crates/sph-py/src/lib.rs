//! `granusph._core`: the thin PyO3 layer over `sph-core`.
//!
//! Every wrapper converts and validates its inputs, calls the core with the GIL released,
//! and converts back; no physics lives here. Engine errors become the exceptions of
//! `granusph.errors`.

mod error;
mod material;
mod simulation;

use pyo3::prelude::*;

/// A count from Python (any integer) as the engine's unsigned type: a negative one is
/// refused with the parameter's name and range, as the engine refuses one out of range.
fn count<T: TryFrom<i64>>(name: &'static str, value: i64, allowed: &'static str) -> PyResult<T> {
    T::try_from(value).map_err(|_| {
        error::to_py_err(sph_core::SphError::InvalidParameter {
            name,
            value: value as f64,
            allowed,
        })
    })
}

/// The wall time (s) of `iterations` rounds of arithmetic-bound work run on each of
/// `threads` threads at once: a benchmark's probe of the parallel arithmetic the machine
/// gives at the moment (`sph_core::probe`). The GIL is released while it runs.
#[pyfunction]
fn compute_probe(py: Python<'_>, threads: i64, iterations: i64) -> PyResult<f64> {
    let threads = count("threads", threads, "1 to 1024")?;
    let iterations = count("iterations", iterations, "1 to 1e12")?;
    py.detach(|| sph_core::probe::compute_probe(threads, iterations))
        .map_err(error::to_py_err)
}

/// The wall time (s) of `passes` streaming updates over `megabytes` MB of arrays run on
/// each of `threads` threads at once, each over arrays of its own: a benchmark's probe
/// of the memory bandwidth the machine lets threads add up (`sph_core::probe`). The GIL
/// is released while it runs.
#[pyfunction]
fn memory_probe(py: Python<'_>, threads: i64, megabytes: i64, passes: i64) -> PyResult<f64> {
    let threads = count("threads", threads, "1 to 1024")?;
    let megabytes = count("megabytes", megabytes, "1 to 4096")?;
    let passes = count("passes", passes, "1 to 1e6")?;
    py.detach(|| sph_core::probe::memory_probe(threads, megabytes, passes))
        .map_err(error::to_py_err)
}

/// The compiled core of granusph.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_SAFE_CFL", sph_core::simulation::MAX_SAFE_CFL)?;
    m.add("MAX_THREADS", sph_core::simulation::MAX_THREADS)?;
    m.add("MAX_CFL", sph_core::simulation::MAX_CFL)?;
    m.add_class::<material::PyDruckerPrager>()?;
    m.add_class::<simulation::PySimulation>()?;
    m.add_function(wrap_pyfunction!(compute_probe, m)?)?;
    m.add_function(wrap_pyfunction!(memory_probe, m)?)?;
    Ok(())
}
