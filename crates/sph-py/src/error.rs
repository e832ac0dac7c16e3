//! The one conversion from engine errors to Python exceptions.
//!
//! The exception classes live in `granusph.errors` (so that they can subclass both the
//! package's base error and `ValueError` or `RuntimeError`); this module looks them up
//! when an error is raised, which is rare and never on a hot path.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use sph_core::SphError;

fn exception_name(e: &SphError) -> &'static str {
    match e {
        SphError::InvalidParameter { .. } => "ParameterError",
        SphError::TimeStepTooLarge { .. } => "TimeStepError",
        SphError::InvalidDeformation(_) => "DeformationError",
        SphError::InvalidInput(_) => "InputError",
        SphError::NonFinite { .. } => "InstabilityError",
    }
}

/// Builds the Python exception of an engine error, with its fields as attributes.
pub fn to_py_err(e: SphError) -> PyErr {
    Python::attach(|py| {
        let message = e.to_string();
        let built = (|| -> PyResult<PyErr> {
            let class = py.import("granusph.errors")?.getattr(exception_name(&e))?;
            let exc = class.call1((message.clone(),))?;
            match &e {
                SphError::InvalidParameter {
                    name,
                    value,
                    allowed,
                } => {
                    exc.setattr("parameter", *name)?;
                    exc.setattr("value", *value)?;
                    exc.setattr("allowed", *allowed)?;
                }
                SphError::TimeStepTooLarge {
                    parameter,
                    requested,
                    limit,
                    alpha,
                    ..
                } => {
                    exc.setattr("parameter", *parameter)?;
                    exc.setattr("value", *requested)?;
                    exc.setattr("limit", *limit)?;
                    exc.setattr("cfl", *alpha)?;
                }
                SphError::NonFinite {
                    step,
                    particle,
                    quantity,
                    ..
                } => {
                    exc.setattr("step", *step)?;
                    exc.setattr("particle", *particle)?;
                    exc.setattr("quantity", *quantity)?;
                }
                _ => {}
            }
            Ok(PyErr::from_value(exc))
        })();
        built.unwrap_or_else(|_| match e {
            SphError::NonFinite { .. } => PyRuntimeError::new_err(message),
            _ => PyValueError::new_err(message),
        })
    })
}

/// `Result` of the engine into `PyResult`.
pub trait IntoPy<T> {
    /// Converts the error, if any, into the matching Python exception.
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for Result<T, SphError> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py_err)
    }
}
