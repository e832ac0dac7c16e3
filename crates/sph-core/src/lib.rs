//! # sph-core
//!
//! The engine of granusph: Smoothed Particle Hydrodynamics in an updated Lagrangian form
//! with finite-strain multiplicative elastoplasticity (Hencky hyperelasticity and a
//! Drucker–Prager yield surface), after Fávero Neto & Borja (2018), with the corrections
//! of the project's method specification.
//!
//! Conventions: SI units, stress tension-positive, `p = tr(tau)/3` (negative in
//! compression), `q = sqrt(3 J2)`. In 2D the problem is plane strain: every tensor is
//! 3x3 with the out-of-plane axis principal.
#![warn(missing_docs)]

pub mod boundary;
pub mod error;
pub mod kernel;
pub mod material;
pub mod math;
pub mod neighbors;
mod pair_sums;
mod pair_sums_2d;
mod parallel;
pub mod particles;
pub mod probe;
pub mod simulation;
pub mod symmetry;
mod wall_sums;

pub use error::{Result, SphError};
