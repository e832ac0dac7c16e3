//! Wendland C6 kernel (Eq. 27 of the seed paper, with the `1/H^D` factor it omits).

use super::Kernel;
use crate::error::{check, Result};
use crate::math::Real;
use std::f64::consts::PI;

/// Wendland C6: `W = sigma_D / H^D (1-q)^8 (1 + 8q + 25q^2 + 32q^3)`, `q = r/H`, `H = 2h`.
///
/// Normalisation `sigma_2 = 78/(7 pi)`, `sigma_3 = 1365/(64 pi)`; the gradient is
/// `-(22 sigma_D / H^(D+2)) (1-q)^7 (1 + 7q + 16q^2) (x_i - x_j)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WendlandC6 {
    support: Real,
    inv_support: Real,
    value_scale: Real,
    gradient_scale: Real,
}

impl WendlandC6 {
    /// A kernel for dimension `dim` (2 or 3) and smoothing length `h` (m); support `H = 2h`.
    pub fn new(dim: usize, smoothing_length: Real) -> Result<Self> {
        check("dim", dim as f64, dim == 2 || dim == 3, "2 or 3")?;
        check(
            "smoothing_length",
            smoothing_length,
            smoothing_length > 0.0,
            "> 0 (m)",
        )?;
        let support = 2.0 * smoothing_length;
        let sigma = if dim == 2 {
            78.0 / (7.0 * PI)
        } else {
            1365.0 / (64.0 * PI)
        };
        let hd = support.powi(dim as i32);
        Ok(Self {
            support,
            inv_support: 1.0 / support,
            value_scale: sigma / hd,
            gradient_scale: -22.0 * sigma / (hd * support * support),
        })
    }
}

impl WendlandC6 {
    /// `1 / H` (1/m).
    #[inline]
    pub fn inv_support(&self) -> Real {
        self.inv_support
    }

    /// The scale `sigma_D / H^D` of the value: `W = scale (1 - q)^8 (1 + 8q + 25q^2 + 32q^3)`.
    #[inline]
    pub fn value_scale(&self) -> Real {
        self.value_scale
    }

    /// The scale `-22 sigma_D / H^(D+2)` of the gradient factor.
    #[inline]
    pub fn gradient_scale(&self) -> Real {
        self.gradient_scale
    }

    /// [`Kernel::gradient_factor`] for `r` known to lie inside the support, without the
    /// test: the same value for `r < H`. `r` may equal `H`, since the square root of a
    /// squared distance below `H²` can round to `H`: there `q` is within an ulp of 1 and
    /// the factor, proportional to `(1 - q)^7`, is zero or below 1e-100 of its scale,
    /// where the tested version returns exactly zero.
    #[inline]
    pub fn gradient_factor_inside(&self, r: Real) -> Real {
        debug_assert!(
            r <= self.support,
            "r = {r:e} beyond the support {:e}",
            self.support
        );
        let q = r * self.inv_support;
        let u = 1.0 - q;
        let u2 = u * u;
        let u4 = u2 * u2;
        // `(1 - q)^7` as `((scale u) u2) u4`: the first two products wait only on `u`
        // and `u2`, so the chain from `q` is four products long, where `((scale u4) u2) u`
        // was five. The 3D pair sums, whose loop waits on this chain, take the same order.
        (((self.gradient_scale * u) * u2) * u4) * (1.0 + q * (7.0 + 16.0 * q))
    }
}

/// `q = r/H` at which the gradient's magnitude `|F(r)| r` peaks: the root in (0, 1) of
/// `160 q^3 + 15 q^2 - 6 q - 1` (the derivative of `q (1-q)^7 (1 + 7q + 16q^2)` over
/// `(1-q)^6`); about 0.646 dx at `h = 1.5 dx`. Closer than this a pair's kernel gradient
/// weakens as the pair closes.
pub const GRADIENT_PEAK_Q: Real = 0.215_286_037_874_699_13;

impl Kernel for WendlandC6 {
    #[inline]
    fn support_radius(&self) -> Real {
        self.support
    }

    #[inline]
    fn value(&self, r: Real) -> Real {
        let q = r * self.inv_support;
        if q >= 1.0 {
            return 0.0;
        }
        let u = 1.0 - q;
        let u2 = u * u;
        let u4 = u2 * u2;
        self.value_scale * u4 * u4 * (1.0 + q * (8.0 + q * (25.0 + 32.0 * q)))
    }

    #[inline]
    fn gradient_factor(&self, r: Real) -> Real {
        let q = r * self.inv_support;
        if q >= 1.0 {
            return 0.0;
        }
        let u = 1.0 - q;
        let u2 = u * u;
        let u4 = u2 * u2;
        // The product order of `gradient_factor_inside`.
        (((self.gradient_scale * u) * u2) * u4) * (1.0 + q * (7.0 + 16.0 * q))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::VecD;

    /// Lattice points within the support of the origin, spacing `dx`.
    fn lattice<const D: usize>(dx: f64, reach: i32) -> Vec<VecD<D>> {
        let mut pts = Vec::new();
        let n = (2 * reach + 1) as usize;
        for k in 0..n.pow(D as u32) {
            let mut p = VecD::<D>::zeros();
            let mut rest = k;
            for d in 0..D {
                p[d] = ((rest % n) as i32 - reach) as f64 * dx;
                rest /= n;
            }
            pts.push(p);
        }
        pts
    }

    fn lattice_sum<const D: usize>() -> f64 {
        let dx = 0.02;
        let k = WendlandC6::new(D, 1.5 * dx).unwrap();
        let vol = dx.powi(D as i32);
        lattice::<D>(dx, 4)
            .iter()
            .map(|p| vol * k.value(p.norm()))
            .sum()
    }

    #[test]
    fn lattice_sum_is_one_in_2d_and_3d() {
        // physics.md: a lattice sum at h = 1.5 dx gives 1.003.
        assert!(
            (lattice_sum::<2>() - 1.003).abs() < 1e-3,
            "{}",
            lattice_sum::<2>()
        );
        assert!(
            (lattice_sum::<3>() - 1.003).abs() < 1e-3,
            "{}",
            lattice_sum::<3>()
        );
    }

    #[test]
    fn integral_is_one_radially() {
        // Midpoint rule on the radial integral: 2 pi int W r dr (2D), 4 pi int W r^2 dr (3D).
        for dim in [2usize, 3] {
            let k = WendlandC6::new(dim, 0.7).unwrap();
            let n = 200_000;
            let dr = k.support_radius() / n as f64;
            let total: f64 = (0..n)
                .map(|i| {
                    let r = (i as f64 + 0.5) * dr;
                    let shell = if dim == 2 {
                        2.0 * PI * r
                    } else {
                        4.0 * PI * r * r
                    };
                    shell * k.value(r) * dr
                })
                .sum();
            assert!((total - 1.0).abs() < 1e-9, "dim {dim}: {total}");
        }
    }

    #[test]
    fn gradient_is_derivative_of_value() {
        let k = WendlandC6::new(3, 0.03).unwrap();
        for i in 1..60 {
            let r = i as f64 * 0.001;
            let e = 1e-7;
            let numeric = (k.value(r + e) - k.value(r - e)) / (2.0 * e);
            let analytic = k.gradient_factor(r) * r;
            assert!(
                (numeric - analytic).abs() <= 1e-6 * analytic.abs().max(1.0),
                "r = {r}: {numeric} vs {analytic}"
            );
        }
    }

    #[test]
    fn zero_beyond_support() {
        let k = WendlandC6::new(2, 0.03).unwrap();
        for r in [0.06, 0.0600001, 0.1, 1e3] {
            assert_eq!(k.value(r), 0.0);
            assert_eq!(k.gradient_factor(r), 0.0);
        }
        assert!(k.value(0.0599) > 0.0);
    }

    #[test]
    fn gradient_peak_is_where_the_gradient_is_largest() {
        let q = GRADIENT_PEAK_Q;
        assert!((160.0 * q * q * q + 15.0 * q * q - 6.0 * q - 1.0).abs() < 1e-14);
        let k = WendlandC6::new(2, 1.0).unwrap();
        let h = k.support_radius();
        let magnitude = |q: f64| -k.gradient_factor(q * h) * q * h;
        let peak = magnitude(q);
        for k in 1..1000 {
            let other = k as f64 / 1000.0;
            assert!(magnitude(other) <= peak * (1.0 + 1e-15), "q = {other}");
        }
        assert!(magnitude(q - 1e-4) < peak && magnitude(q + 1e-4) < peak);
    }

    #[test]
    fn gradient_factor_inside_the_support_is_the_same_function() {
        let k = WendlandC6::new(2, 0.03).unwrap();
        for i in 0..600 {
            let r = i as f64 * 1e-4;
            assert_eq!(k.gradient_factor_inside(r), k.gradient_factor(r), "r = {r}");
        }
    }

    fn gradient_sum_and_linear_field<const D: usize>() {
        let dx = 0.01;
        let k = WendlandC6::new(D, 1.5 * dx).unwrap();
        let vol = dx.powi(D as i32);
        let pts = lattice::<D>(dx, 4);
        // Zero gradient sum at an interior lattice point.
        let sum: VecD<D> = pts.iter().map(|p| k.gradient(&(-p)) * vol).sum();
        assert!(sum.norm() < 1e-10, "gradient sum {sum}");
        // Gradient of a linear field phi = c . x: sum_j V_j (phi_j - phi_i) grad_i W_ij,
        // exact after the first-order correction L = (sum V (x_j - x_i) (x) grad W)^-1.
        let mut c = VecD::<D>::zeros();
        for d in 0..D {
            c[d] = 1.0 + d as f64;
        }
        let mut moment = nalgebra::SMatrix::<f64, D, D>::zeros();
        let mut grad = VecD::<D>::zeros();
        for p in &pts {
            let g = k.gradient(&(-p));
            moment += vol * p * g.transpose();
            grad += vol * c.dot(p) * g;
        }
        // Uncorrected, the moment matrix is isotropic and under-reads by about 1%
        // (physics.md: 0.991 in 2D; the 3D lattice gives 0.994).
        let expected = if D == 2 { 0.991 } else { 0.994 };
        for a in 0..D {
            for b in 0..D {
                let want = if a == b { expected } else { 0.0 };
                assert!((moment[(a, b)] - want).abs() < 1e-3, "moment {moment}");
            }
        }
        let corrected = moment.transpose().try_inverse().unwrap() * grad;
        assert!((corrected - c).norm() < 1e-12, "{corrected} vs {c}");
    }

    #[test]
    fn gradient_sum_zero_and_linear_field_exact_2d() {
        gradient_sum_and_linear_field::<2>();
    }

    #[test]
    fn gradient_sum_zero_and_linear_field_exact_3d() {
        gradient_sum_and_linear_field::<3>();
    }

    #[test]
    fn neighbour_counts_match_spec() {
        let dx = 0.02;
        let k2 = WendlandC6::new(2, 1.5 * dx).unwrap();
        let k3 = WendlandC6::new(3, 1.5 * dx).unwrap();
        let n2 = lattice::<2>(dx, 4)
            .iter()
            .filter(|p| p.norm() > 0.0 && k2.value(p.norm()) > 0.0)
            .count();
        let n3 = lattice::<3>(dx, 4)
            .iter()
            .filter(|p| p.norm() > 0.0 && k3.value(p.norm()) > 0.0)
            .count();
        assert_eq!((n2, n3), (24, 92));
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(WendlandC6::new(1, 0.1).is_err());
        assert!(WendlandC6::new(2, 0.0).is_err());
        assert!(WendlandC6::new(3, f64::NAN).is_err());
    }
}
