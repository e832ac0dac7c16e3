//! Symmetric eigen-decompositions for the spectral form of the material update.
//!
//! Plane strain has the out-of-plane axis principal, so its decomposition is a closed-form
//! 2x2 problem plus the `zz` value. In 3D, nalgebra's symmetric QR is used, with a cyclic
//! Jacobi fallback that runs a bounded number of sweeps and never returns NaN for finite
//! input. Repeated eigenvalues (the undeformed state is the identity) are harmless: the
//! material response is isotropic, so any orthonormal basis of a repeated eigenspace gives
//! the same tensors.

use crate::math::{Mat3, Real, Vec3};

/// Eigenvalues and orthonormal eigenvectors (as columns) of a symmetric 3x3 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spectral {
    /// Eigenvalues.
    pub values: Vec3,
    /// Eigenvectors as the columns of an orthogonal matrix.
    pub vectors: Mat3,
    /// Whether the third axis is principal and the in-plane vectors are a rotation by
    /// `(cos, sin) = (vectors[(0,0)], vectors[(1,0)])` (the plane-strain case).
    pub planar: bool,
}

impl Spectral {
    /// Reassembles `sum_A g(lambda_A) n_A (x) n_A` for new principal values.
    #[inline]
    pub fn compose(&self, principal: [Real; 3]) -> Mat3 {
        if self.planar {
            // The in-plane rotation in closed form: ten flops instead of two 3x3 products.
            let (c, s) = (self.vectors[(0, 0)], self.vectors[(1, 0)]);
            let (l1, l2) = (principal[0], principal[1]);
            let off = c * s * (l1 - l2);
            return Mat3::new(
                c * c * l1 + s * s * l2,
                off,
                0.0,
                off,
                s * s * l1 + c * c * l2,
                0.0,
                0.0,
                0.0,
                principal[2],
            );
        }
        let v = &self.vectors;
        let d = Mat3::from_diagonal(&Vec3::from(principal));
        v * d * v.transpose()
    }
}

/// Closed-form decomposition of a symmetric matrix whose third axis is principal
/// (`m_13 = m_23 = 0`): the plane-strain case. Index 2 is the out-of-plane axis.
#[inline]
pub fn plane_strain(m: &Mat3) -> Spectral {
    let (a, b, d) = (m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]);
    let mean = 0.5 * (a + d);
    let half_diff = 0.5 * (a - d);
    let radius = (half_diff * half_diff + b * b).sqrt();
    // Rotation angle theta with cos(2 theta) = half_diff / radius, sin(2 theta) = b / radius,
    // from half-angle formulas on whichever of cos, sin is far from zero (no cancellation).
    let (c, s) = if radius == 0.0 {
        (1.0, 0.0)
    } else {
        let (c2, s2) = (half_diff / radius, b / radius);
        if c2 >= 0.0 {
            let c = (0.5 * (1.0 + c2)).sqrt();
            (c, s2 / (2.0 * c))
        } else {
            let s = (0.5 * (1.0 - c2)).sqrt().copysign(s2);
            let s = if s2 == 0.0 { 1.0 } else { s };
            (s2 / (2.0 * s), s)
        }
    };
    Spectral {
        values: Vec3::new(mean + radius, mean - radius, m[(2, 2)]),
        vectors: Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        planar: true,
    }
}

/// Decomposition of a general symmetric 3x3 matrix.
pub fn general(m: &Mat3) -> Spectral {
    let sym = 0.5 * (m + m.transpose());
    if let Some(e) = nalgebra::SymmetricEigen::try_new(sym, Real::EPSILON, 64) {
        if e.eigenvalues.iter().all(|x| x.is_finite())
            && e.eigenvectors.iter().all(|x| x.is_finite())
        {
            return Spectral {
                values: e.eigenvalues,
                vectors: e.eigenvectors,
                planar: false,
            };
        }
    }
    jacobi(&sym)
}

/// Cyclic Jacobi rotations, at most 32 sweeps: the fallback of [`general`].
pub fn jacobi(m: &Mat3) -> Spectral {
    let mut a = 0.5 * (m + m.transpose());
    let mut v = Mat3::identity();
    let scale = a.norm();
    for _ in 0..32 {
        let off = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
        if off.sqrt() <= Real::EPSILON * scale || off == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let apq = a[(p, q)];
            if apq == 0.0 {
                continue;
            }
            let theta = 0.5 * (a[(q, q)] - a[(p, p)]) / apq;
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            let mut rot = Mat3::identity();
            rot[(p, p)] = c;
            rot[(q, q)] = c;
            rot[(p, q)] = s;
            rot[(q, p)] = -s;
            a = rot.transpose() * a * rot;
            v *= rot;
        }
    }
    Spectral {
        values: a.diagonal(),
        vectors: v,
        planar: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(m: &Mat3, e: &Spectral) {
        let back = e.compose([e.values[0], e.values[1], e.values[2]]);
        assert!(
            (back - m).norm() <= 1e-12 * m.norm().max(1.0),
            "{m} vs {back}"
        );
        let ortho = e.vectors.transpose() * e.vectors - Mat3::identity();
        assert!(ortho.norm() < 1e-12);
    }

    #[test]
    fn decompositions_reassemble() {
        let m = Mat3::new(2.0, 0.3, -0.1, 0.3, 1.5, 0.2, -0.1, 0.2, 0.7);
        check(&m, &general(&m));
        check(&m, &jacobi(&m));
        let ps = Mat3::new(2.0, 0.3, 0.0, 0.3, 1.5, 0.0, 0.0, 0.0, 0.7);
        check(&ps, &plane_strain(&ps));
    }

    #[test]
    fn plane_strain_closed_form_covers_every_quadrant() {
        for (a, b, d) in [
            (2.0, 0.3, 1.5),
            (1.5, 0.3, 2.0),
            (1.5, -0.3, 2.0),
            (2.0, -0.3, 1.5),
            (1.0, 1e-12, 1.0 + 1e-3),
            (1.0 + 1e-3, -1e-14, 1.0),
            (1.0, 0.0, 2.0),
            (2.0, 0.0, 1.0),
            (1.0, 0.5, 1.0),
        ] {
            let m = Mat3::new(a, b, 0.0, b, d, 0.0, 0.0, 0.0, 0.9);
            let e = plane_strain(&m);
            check(&m, &e);
            assert!(e.values[0] >= e.values[1]);
        }
    }

    #[test]
    fn repeated_eigenvalues_are_exact() {
        for m in [
            Mat3::identity(),
            Mat3::identity() * 3.0,
            Mat3::from_diagonal(&Vec3::new(1.0, 1.0, 2.0)),
        ] {
            check(&m, &general(&m));
            check(&m, &jacobi(&m));
            check(&m, &plane_strain(&m));
        }
    }
}
