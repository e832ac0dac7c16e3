//! `granusph._core`: the thin PyO3 layer over `sph-core`.
//!
//! Every wrapper converts and validates its inputs, calls the core with the GIL released,
//! and converts back; no physics lives here. Engine errors become the exceptions of
//! `granusph.errors`.

mod error;
mod material;
mod simulation;

use pyo3::prelude::*;

/// The compiled core of granusph.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_SAFE_CFL", sph_core::simulation::MAX_SAFE_CFL)?;
    m.add("MAX_CFL", sph_core::simulation::MAX_CFL)?;
    m.add_class::<material::PyDruckerPrager>()?;
    m.add_class::<simulation::PySimulation>()?;
    Ok(())
}
