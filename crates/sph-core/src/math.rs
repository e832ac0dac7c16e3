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

/// The entries of a slice of fixed-size matrices (vectors included) as one slice,
/// column-major within each: `R * C` numbers a matrix.
#[inline]
pub fn flat<const R: usize, const C: usize>(m: &[nalgebra::SMatrix<Real, R, C>]) -> &[Real] {
    // SAFETY: `SMatrix` is `repr(C)` over `ArrayStorage`, a `repr(transparent)`
    // `[[Real; R]; C]` (and zero-sized markers): `R * C` contiguous numbers, no padding.
    unsafe { std::slice::from_raw_parts(m.as_ptr() as *const Real, m.len() * R * C) }
}

/// Degrees to radians.
#[inline]
pub fn radians(degrees: Real) -> Real {
    degrees.to_radians()
}

/// A symmetric 3x3 tensor stored by its six independent entries in Voigt order
/// `[t11, t22, t33, t23, t13, t12]`: the storage of the particles' `be` and Kirchhoff
/// stress (48 bytes instead of a 3x3 matrix's 72).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SymTensor(pub [Real; 6]);

impl SymTensor {
    /// The symmetric tensor of the upper triangle of `m` (`m` is taken to be symmetric;
    /// its lower triangle is not read).
    #[inline]
    pub fn from_upper(m: &Mat3) -> Self {
        Self([
            m[(0, 0)],
            m[(1, 1)],
            m[(2, 2)],
            m[(1, 2)],
            m[(0, 2)],
            m[(0, 1)],
        ])
    }

    /// The plane-strain tensor with in-plane block `[[t11, t12], [t12, t22]]` and
    /// out-of-plane entry `t33`.
    #[inline]
    pub fn planar(t11: Real, t12: Real, t22: Real, t33: Real) -> Self {
        Self([t11, t22, t33, 0.0, 0.0, t12])
    }

    /// The full 3x3 matrix.
    #[inline]
    pub fn to_mat3(&self) -> Mat3 {
        let [a, b, c, d, e, f] = self.0;
        Mat3::new(a, f, e, f, b, d, e, d, c)
    }

    /// The trace.
    #[inline]
    pub fn trace(&self) -> Real {
        self.0[0] + self.0[1] + self.0[2]
    }

    /// The tensor reflected across the plane normal to `axis` (0, 1 or 2): the entries
    /// with exactly one index on that axis change sign.
    #[inline]
    pub fn reflected(&self, axis: usize) -> Self {
        // Voigt entries 3, 4, 5 are (2,3), (1,3), (1,2) in one-based indices: entry
        // 3 + k couples the two axes other than k.
        let mut t = self.0;
        for (k, x) in t.iter_mut().enumerate().skip(3) {
            if k - 3 != axis {
                *x = -*x;
            }
        }
        Self(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_tensor_round_trips_and_reflects_like_the_matrix() {
        let m = Mat3::new(1.0, 6.0, 5.0, 6.0, 2.0, 4.0, 5.0, 4.0, 3.0);
        let t = SymTensor::from_upper(&m);
        assert_eq!(t.to_mat3(), m);
        assert_eq!(t.trace(), 6.0);
        for axis in 0..3 {
            // The reflection Q m Q with Q = diag(1, 1, 1) but -1 on `axis`.
            let mut q = Vec3::repeat(1.0);
            q[axis] = -1.0;
            let expected = Mat3::from_diagonal(&q) * m * Mat3::from_diagonal(&q);
            assert_eq!(t.reflected(axis).to_mat3(), expected, "axis {axis}");
        }
        assert_eq!(
            SymTensor::planar(1.0, 2.0, 3.0, 4.0).to_mat3(),
            Mat3::new(1.0, 2.0, 0.0, 2.0, 3.0, 0.0, 0.0, 0.0, 4.0)
        );
    }
}
