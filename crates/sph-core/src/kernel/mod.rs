//! Smoothing kernels.
//!
//! A kernel is radial: `W(r)` and its gradient `grad_i W_ij = gradient_factor(r) (x_i - x_j)`,
//! which is how every SPH sum of the engine uses it.

mod wendland;

pub use wendland::{WendlandC6, GRADIENT_PEAK_Q};

use crate::math::{Real, VecD};

/// A radial smoothing kernel with compact support.
pub trait Kernel: Send + Sync {
    /// Support radius `H` (m): the kernel and its gradient vanish for `r >= H`.
    fn support_radius(&self) -> Real;
    /// Kernel value `W(r)` (1/m^D).
    fn value(&self, r: Real) -> Real;
    /// The scalar `g(r)` such that `grad_i W_ij = g(r) (x_i - x_j)` (1/m^(D+2)).
    fn gradient_factor(&self, r: Real) -> Real;

    /// Kernel gradient with respect to `x_i`, given `x_ij = x_i - x_j`.
    #[inline]
    fn gradient<const D: usize>(&self, x_ij: &VecD<D>) -> VecD<D>
    where
        Self: Sized,
    {
        x_ij * self.gradient_factor(x_ij.norm())
    }
}
