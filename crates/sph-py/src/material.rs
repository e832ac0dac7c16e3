//! The `DruckerPrager` material: parameters, derived constants, and the batched update.

use crate::error::IntoPy;
use numpy::ndarray::{Array1, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray3, PyReadonlyArray3};
use pyo3::prelude::*;
use sph_core::material::{DruckerPrager, DruckerPragerMatch, MaterialParams, ReturnBranch};
use sph_core::math::Mat3;
use sph_core::{Result, SphError};

/// Reads an `(N, 3, 3)` array into tensors, naming the argument on a shape error.
pub fn read_tensors(name: &str, a: &PyReadonlyArray3<'_, f64>) -> Result<Vec<Mat3>> {
    let view = a.as_array();
    let shape = view.shape();
    if shape[1] != 3 || shape[2] != 3 {
        return Err(SphError::InvalidInput(format!(
            "`{name}` must have shape (N, 3, 3), got {shape:?}"
        )));
    }
    Ok((0..shape[0])
        .map(|n| Mat3::from_fn(|i, j| view[[n, i, j]]))
        .collect())
}

/// Writes tensors as an `(N, 3, 3)` array.
pub fn write_tensors<'py>(py: Python<'py>, tensors: &[Mat3]) -> Bound<'py, PyArray3<f64>> {
    Array3::from_shape_fn((tensors.len(), 3, 3), |(n, i, j)| tensors[n][(i, j)]).into_pyarray(py)
}

/// `(tau, be_new, branch codes)` as returned to Python.
type UpdateArrays<'py> = (
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray1<u8>>,
);

fn branch_code(b: ReturnBranch) -> u8 {
    match b {
        ReturnBranch::Elastic => 0,
        ReturnBranch::Cone => 1,
        ReturnBranch::Apex => 2,
    }
}

/// Hencky hyperelasticity with Drucker–Prager perfect plasticity (the engine's material).
#[pyclass(name = "DruckerPrager", module = "granusph._core", subclass, frozen)]
#[derive(Clone)]
pub struct PyDruckerPrager {
    /// The validated core material.
    pub inner: DruckerPrager,
}

#[pymethods]
impl PyDruckerPrager {
    #[new]
    #[pyo3(signature = (*, density, youngs_modulus, poisson_ratio, friction_angle, dilation_angle=0.0, cohesion=0.0, r#match="plane_strain"))]
    fn new(
        density: f64,
        youngs_modulus: f64,
        poisson_ratio: f64,
        friction_angle: f64,
        dilation_angle: f64,
        cohesion: f64,
        r#match: &str,
    ) -> PyResult<Self> {
        let dp_match = DruckerPragerMatch::from_name(r#match).py()?;
        let inner = DruckerPrager::new(MaterialParams {
            density,
            youngs_modulus,
            poisson_ratio,
            friction_angle,
            dilation_angle,
            cohesion,
            dp_match,
        })
        .py()?;
        Ok(Self { inner })
    }

    /// Reference density rho_0 (kg/m^3).
    #[getter]
    fn density(&self) -> f64 {
        self.inner.density()
    }
    /// Young's modulus E (Pa).
    #[getter]
    fn youngs_modulus(&self) -> f64 {
        self.inner.params().youngs_modulus
    }
    /// Poisson's ratio nu.
    #[getter]
    fn poisson_ratio(&self) -> f64 {
        self.inner.params().poisson_ratio
    }
    /// Friction angle phi (degrees).
    #[getter]
    fn friction_angle(&self) -> f64 {
        self.inner.params().friction_angle
    }
    /// Dilation angle psi (degrees).
    #[getter]
    fn dilation_angle(&self) -> f64 {
        self.inner.params().dilation_angle
    }
    /// Cohesion c (Pa).
    #[getter]
    fn cohesion(&self) -> f64 {
        self.inner.params().cohesion
    }
    /// The Drucker–Prager match to Mohr–Coulomb, by name.
    #[getter(r#match)]
    fn dp_match(&self) -> &'static str {
        self.inner.params().dp_match.name()
    }
    /// Friction coefficient alpha_phi of the yield cone.
    #[getter]
    fn alpha_phi(&self) -> f64 {
        self.inner.alpha_phi()
    }
    /// Dilatancy coefficient alpha_psi of the plastic potential.
    #[getter]
    fn alpha_psi(&self) -> f64 {
        self.inner.alpha_psi()
    }
    /// Cohesion term kappa of the yield cone (Pa).
    #[getter]
    fn kappa(&self) -> f64 {
        self.inner.kappa()
    }
    /// Bulk modulus K (Pa).
    #[getter]
    fn bulk_modulus(&self) -> f64 {
        self.inner.bulk_modulus()
    }
    /// Shear modulus mu (Pa).
    #[getter]
    fn shear_modulus(&self) -> f64 {
        self.inner.shear_modulus()
    }
    /// Elastic wave speed sqrt(E / rho_0) (m/s).
    #[getter]
    fn wave_speed(&self) -> f64 {
        self.inner.wave_speed()
    }

    /// Batched update: `(N,3,3)` f and be -> (tau, be_new, branch codes 0/1/2).
    fn _update<'py>(
        &self,
        py: Python<'py>,
        f: PyReadonlyArray3<'py, f64>,
        be: PyReadonlyArray3<'py, f64>,
        plane_strain: bool,
    ) -> PyResult<UpdateArrays<'py>> {
        let fs = read_tensors("f", &f).py()?;
        let bes = read_tensors("be", &be).py()?;
        let mat = self.inner;
        let out = py
            .detach(move || mat.update_batch(&fs, &bes, plane_strain))
            .py()?;
        let taus: Vec<Mat3> = out.iter().map(|u| u.kirchhoff_stress).collect();
        let be_new: Vec<Mat3> = out.iter().map(|u| u.elastic_left_cauchy_green).collect();
        let codes: Array1<u8> = out.iter().map(|u| branch_code(u.branch)).collect();
        Ok((
            write_tensors(py, &taus),
            write_tensors(py, &be_new),
            codes.into_pyarray(py),
        ))
    }

    /// Yield function F of each `(N,3,3)` stress (Pa).
    fn _yield_function<'py>(
        &self,
        py: Python<'py>,
        tau: PyReadonlyArray3<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let taus = read_tensors("tau", &tau).py()?;
        if let Some(n) = taus.iter().position(|t| t.iter().any(|x| !x.is_finite())) {
            return Err(SphError::InvalidInput(format!(
                "`tau` entry {n} has a non-finite component"
            )))
            .py();
        }
        let values: Array1<f64> = taus.iter().map(|t| self.inner.yield_function(t)).collect();
        Ok(values.into_pyarray(py))
    }

    /// Elastic left Cauchy–Green tensors whose Hencky stress is each `(N,3,3)` tau.
    fn _elastic_state_from_stress<'py>(
        &self,
        py: Python<'py>,
        tau: PyReadonlyArray3<'py, f64>,
        plane_strain: bool,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let taus = read_tensors("tau", &tau).py()?;
        let bes = taus
            .iter()
            .map(|t| self.inner.elastic_state_from_stress(t, plane_strain))
            .collect::<Result<Vec<_>>>()
            .py()?;
        Ok(write_tensors(py, &bes))
    }
}
