//! The engine's one error type.

use thiserror::Error;

/// Everything that can go wrong in the engine, reported before or instead of a NaN.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SphError {
    /// A parameter outside its allowed range, detected before any work starts.
    #[error("invalid parameter `{name}` = {value}: must be {allowed}")]
    InvalidParameter {
        /// The parameter's name as the user spells it.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// A deformation gradient or elastic state that no material update can take.
    #[error("invalid deformation: {0}")]
    InvalidDeformation(String),
    /// A scene or input that is inconsistent (shapes, empty scenes, particles outside walls).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// The time step asked for is larger than the stable limit.
    #[error("time step dt = {requested:.6e} s (from `{parameter}`) exceeds the safe limit {limit:.6e} s (CFL alpha = {}){note}; pass a smaller dt or cfl, or allow_large_dt=True", four_digits(*.alpha))]
    TimeStepTooLarge {
        /// The parameter that set the time step: `dt`, or `cfl` where no `dt` was given.
        parameter: &'static str,
        /// The requested time step (s).
        requested: f64,
        /// The stable limit (s).
        limit: f64,
        /// The CFL number of the limit (the time step's `cfl` that reaches it).
        alpha: f64,
        /// Why the limit is below `MAX_SAFE_CFL`, as a clause starting with "; " (may be
        /// empty).
        note: String,
    },
    /// A non-finite value appeared during a step: the run is stopped with a diagnosis.
    #[error("simulation went unstable at step {step}, particle {particle}: {quantity}{detail}")]
    NonFinite {
        /// Step index (counted from 0) at which the value appeared.
        step: u64,
        /// Index of the particle (in insertion order).
        particle: usize,
        /// What went wrong, and in which quantity, as a clause ("the acceleration is not
        /// finite").
        quantity: &'static str,
        /// The particle's state at the start of that step (position, density), and a
        /// remedy where one is known, as a clause starting with "; " (may be empty).
        detail: String,
    },
}

/// Result alias of the engine.
pub type Result<T> = std::result::Result<T, SphError>;

/// Checks `lo <= value <= hi` style constraints and names the parameter on failure.
pub(crate) fn check(name: &'static str, value: f64, ok: bool, allowed: &'static str) -> Result<()> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name,
            value,
            allowed,
        })
    }
}

/// `x` with four decimals, or in exponent form where those would show no digit.
fn four_digits(x: f64) -> String {
    if x != 0.0 && x.abs() < 1e-3 {
        format!("{x:.4e}")
    } else {
        format!("{x:.4}")
    }
}
