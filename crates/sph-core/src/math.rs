//! Scalar, vector and matrix types used throughout the engine.
//!
//! Every tensor of the constitutive model is 3x3, also in plane strain (where the
//! out-of-plane axis is principal); positions and velocities have `D` components.

pub use nalgebra;

/// The floating-point type of the engine (double precision).
pub type Real = f64;

/// A 3x3 tensor (deformation gradient, stress, elastic left Cauchy–Green tensor).
pub type Mat3 = nalgebra::Matrix3<Real>;
/// A vector of three components (principal values, 3D positions).
pub type Vec3 = nalgebra::Vector3<Real>;
/// A vector of `D` components (position, velocity, acceleration).
pub type VecD<const D: usize> = nalgebra::SVector<Real, D>;
/// A `D`x`D` matrix.
pub type MatD<const D: usize> = nalgebra::SMatrix<Real, D, D>;

/// Degrees to radians.
#[inline]
pub fn radians(degrees: Real) -> Real {
    degrees.to_radians()
}
