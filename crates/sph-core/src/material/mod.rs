//! The constitutive model: Hencky hyperelasticity with Drucker–Prager perfect
//! plasticity, integrated by return mapping in principal logarithmic strains
//! (Eqs. 11–15 and 30–32 of the seed paper; physics.md, "Material").
//!
//! - [`hencky`]: the hyperelastic law in principal values and its inverse.
//! - [`drucker_prager`]: parameters, the Mohr–Coulomb matches, and the closed-form
//!   return map, a pure function from trial principal strains to the returned state.
//! - [`eigen`]: symmetric eigen-decompositions (closed form in plane strain, nalgebra
//!   with a Jacobi fallback in 3D).
//! - [`update`]: the per-particle update `(f, be_n) -> (tau, be_{n+1})` built on them.
//! - [`mohr_coulomb`]: the Mohr–Coulomb surface itself and its return, an option
//!   beside the cones (`DruckerPragerMatch::MohrCoulomb`).
//! - [`planar`]: the plane-strain update of eight particles at once, in vector
//!   instructions where the processor has them; [`update`] takes it in plane strain.

pub mod drucker_prager;
pub mod eigen;
pub mod hencky;
pub mod mohr_coulomb;
pub mod planar;
pub mod update;

pub use drucker_prager::{
    DruckerPrager, DruckerPragerMatch, MaterialParams, ReturnBranch, ReturnMapping,
};
pub use update::MaterialUpdate;

use crate::math::{Mat3, Real};

/// Mean stress `p = tr(tau)/3` (tension-positive, Pa).
#[inline]
pub fn mean_stress(tau: &Mat3) -> Real {
    tau.trace() / 3.0
}

/// Equivalent (von Mises) stress `q = sqrt(3 J2) = sqrt(3/2) |dev tau|` (Pa).
#[inline]
pub fn equivalent_stress(tau: &Mat3) -> Real {
    let p = mean_stress(tau);
    let s = tau - Mat3::identity() * p;
    (1.5 * s.component_mul(&s).sum()).sqrt()
}
