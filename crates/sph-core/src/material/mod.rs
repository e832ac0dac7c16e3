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
//! - [`spatial`]: the 3D update of eight particles at once in the same manner, with a
//!   closed-form decomposition without trigonometric functions; [`update`] takes it in
//!   3D for the cones.

/// A lane update's entry point `update(input, out)`, which calls the module's
/// `update_lanes` through the copy compiled for the widest instructions the processor
/// has (see `neighbors::simd`): `update_avx512` (AVX-512F, eight lanes an instruction),
/// `update_avx2` (AVX2, four, for processors without AVX-512; not FMA, since a fused
/// multiply-add would round differently from the other copies), or the baseline one.
/// The copies compute the same operations in the same order.
macro_rules! lane_copies {
    ($(#[$doc:meta])* $input:ty, $output:ty) => {
        $(#[$doc])*
        pub fn update(input: &$input, out: &mut $output) {
            #[cfg(target_arch = "x86_64")]
            {
                use crate::neighbors::SimdLevel;
                match crate::neighbors::simd_level() {
                    // SAFETY: `simd_level` checked that the processor has AVX-512F.
                    SimdLevel::Avx512 => return unsafe { update_avx512(input, out) },
                    // SAFETY: `simd_level` checked that the processor has AVX2.
                    SimdLevel::Avx2 => return unsafe { update_avx2(input, out) },
                    SimdLevel::Baseline => {}
                }
            }
            update_lanes(input, out);
        }

        /// `update_lanes` compiled for AVX-512F.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f")]
        unsafe fn update_avx512(input: &$input, out: &mut $output) {
            update_lanes(input, out);
        }

        /// `update_lanes` compiled for AVX2, not FMA.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn update_avx2(input: &$input, out: &mut $output) {
            update_lanes(input, out);
        }
    };
}

pub mod drucker_prager;
pub mod eigen;
pub mod hencky;
pub mod mohr_coulomb;
pub mod planar;
pub mod spatial;
pub mod update;

pub use drucker_prager::{
    DruckerPrager, DruckerPragerMatch, MaterialParams, ReturnBranch, ReturnMapping,
};
pub use update::MaterialUpdate;

use crate::math::{Mat3, Real, SymTensor};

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

/// The input of an update of [`planar::LANES`] particles at once ([`planar::PlanarInput`],
/// [`spatial::SpatialInput`]).
pub trait LaneInput: Default {
    /// Sets `lane`: the relative deformation gradient `f`, `be_n` (its symmetric
    /// entries), `rho_n / rho_0` and the material.
    fn set_lane(&mut self, lane: usize, f: &Mat3, be: &SymTensor, ratio: Real, m: &DruckerPrager);
}

/// The results of an update of [`planar::LANES`] particles at once
/// ([`planar::PlanarOutput`], [`spatial::SpatialOutput`]).
pub trait LaneOutput: Default {
    /// Whether the lane's input was valid (the other results of an invalid lane are
    /// meaningless).
    fn valid(&self, lane: usize) -> bool;
    /// `be_{n+1}`.
    fn elastic_left_cauchy_green(&self, lane: usize) -> SymTensor;
    /// Kirchhoff stress `tau_{n+1}` (Pa).
    fn kirchhoff_stress(&self, lane: usize) -> SymTensor;
    /// The return branch.
    fn branch(&self, lane: usize) -> ReturnBranch;
    /// Plastic multiplier increment (0 on the elastic branch).
    fn plastic_multiplier(&self, lane: usize) -> Real;
    /// The smallest eigenvalue of `be_tr`.
    fn min_eigenvalue(&self, lane: usize) -> Real;
    /// Entry `(r, c)` of the first Piola stress (Pa): `r, c < 2` in plane strain.
    fn piola(&self, r: usize, c: usize, lane: usize) -> Real;
    /// `det f`.
    fn det(&self, lane: usize) -> Real;
}

/// The lane traits for an input and an output type whose inherent methods have the
/// traits' meaning; `$stride` is the row length of the output's Piola stress.
macro_rules! lane_traits {
    ($input:ty, $output:ty, $stride:expr) => {
        impl LaneInput for $input {
            #[inline]
            fn set_lane(
                &mut self,
                lane: usize,
                f: &Mat3,
                be: &SymTensor,
                ratio: Real,
                m: &DruckerPrager,
            ) {
                self.set_state_symmetric(lane, f, be);
                self.density_ratio[lane] = ratio;
                self.set_material(lane, m);
            }
        }

        impl LaneOutput for $output {
            #[inline]
            fn valid(&self, lane: usize) -> bool {
                self.valid[lane]
            }
            #[inline]
            fn elastic_left_cauchy_green(&self, lane: usize) -> SymTensor {
                self.elastic_left_cauchy_green_symmetric(lane)
            }
            #[inline]
            fn kirchhoff_stress(&self, lane: usize) -> SymTensor {
                self.kirchhoff_stress_symmetric(lane)
            }
            #[inline]
            fn branch(&self, lane: usize) -> ReturnBranch {
                self.return_branch(lane)
            }
            #[inline]
            fn plastic_multiplier(&self, lane: usize) -> Real {
                self.plastic_multiplier[lane]
            }
            #[inline]
            fn min_eigenvalue(&self, lane: usize) -> Real {
                self.min_eigenvalue[lane]
            }
            #[inline]
            fn piola(&self, r: usize, c: usize, lane: usize) -> Real {
                self.piola[$stride * r + c][lane]
            }
            #[inline]
            fn det(&self, lane: usize) -> Real {
                self.det[lane]
            }
        }
    };
}

lane_traits!(planar::PlanarInput, planar::PlanarOutput, 2);
lane_traits!(spatial::SpatialInput, spatial::SpatialOutput, 3);
