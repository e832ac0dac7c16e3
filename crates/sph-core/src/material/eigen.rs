//! Symmetric eigen-decompositions for the spectral form of the material update.
//!
//! Plane strain has the out-of-plane axis principal, so its decomposition is a closed-form
//! 2x2 problem plus the `zz` value. In 3D the decomposition is closed-form too
//! ([`closed_form`]: the trigonometric roots of the deviator's characteristic cubic locate
//! the most separated eigenvalue, whose eigenvector comes from cross products; the other
//! two from the 2x2 problem in its orthogonal complement), with a cyclic Jacobi fallback
//! that runs a bounded number of sweeps and never returns NaN for finite input.
//! Repeated eigenvalues (the undeformed state is the identity) are harmless: the material
//! response is isotropic, so any orthonormal basis of a repeated eigenspace gives the same
//! tensors.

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
        // sum_A g_A n_A (x) n_A entry by entry, the upper triangle mirrored: the
        // result is symmetric exactly, in 18 products instead of two 3x3 products.
        let v = &self.vectors;
        let mut out = Mat3::zeros();
        for r in 0..3 {
            for c in r..3 {
                let x = (0..3).fold(0.0, |acc, k| acc + v[(r, k)] * principal[k] * v[(c, k)]);
                out[(r, c)] = x;
                out[(c, r)] = x;
            }
        }
        out
    }
}

/// Closed-form decomposition of a symmetric matrix whose third axis is principal
/// (`m_13 = m_23 = 0`): the plane-strain case. Index 2 is the out-of-plane axis.
#[inline]
pub fn plane_strain(m: &Mat3) -> Spectral {
    let (a, b, d) = (m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]);
    let (values, c, s) = symmetric_2x2(a, b, d);
    Spectral {
        values: Vec3::new(values[0], values[1], m[(2, 2)]),
        vectors: Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        planar: true,
    }
}

/// Eigenvalues (larger first) of `[[a, b], [b, d]]` and the rotation `(cos, sin)` whose
/// columns `(c, s)`, `(-s, c)` are their eigenvectors.
#[inline]
fn symmetric_2x2(a: Real, b: Real, d: Real) -> ([Real; 2], Real, Real) {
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
    ([mean + radius, mean - radius], c, s)
}

/// Decomposition of a general symmetric 3x3 matrix: [`closed_form`], or Jacobi
/// rotations should it fail (non-finite input).
pub fn general(m: &Mat3) -> Spectral {
    let sym = 0.5 * (m + m.transpose());
    closed_form(&sym).unwrap_or_else(|| jacobi(&sym))
}

/// Closed-form decomposition of a symmetric 3x3 matrix, `None` for non-finite input.
///
/// With `m = mean 1 + p B` (`B` the deviator scaled to `|B|^2 = 6`), the eigenvalues of
/// `B` are `2 cos(phi + 2 pi k / 3)`, `phi = acos(det(B) / 2) / 3`. Near a repeated pair
/// these roots lose half their digits, so only the most separated one is used: the
/// largest when `phi < pi/6`, else the smallest. Its eigenvector is the largest cross
/// product of two rows of `B - lambda 1` (accurate to round-off relative to the gap,
/// which is at least `sqrt(3) p`); its eigenvalue is then the Rayleigh quotient, and the
/// other two pairs come from the closed-form 2x2 problem in the plane orthogonal to it,
/// which keeps full accuracy however close they are.
pub fn closed_form(m: &Mat3) -> Option<Spectral> {
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    let mean = m.trace() / 3.0;
    let a = m - Mat3::identity() * mean;
    let p = (a.norm_squared() / 6.0).sqrt();
    if p == 0.0 {
        return Some(Spectral {
            values: Vec3::repeat(mean),
            vectors: Mat3::identity(),
            planar: false,
        });
    }
    let b = a * (1.0 / p);
    let phi = (0.5 * b.determinant()).clamp(-1.0, 1.0).acos() / 3.0;
    let root = if phi < std::f64::consts::FRAC_PI_6 {
        2.0 * phi.cos()
    } else {
        2.0 * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos()
    };
    let shifted = b - Mat3::identity() * root;
    let rows = [
        shifted.row(0).transpose(),
        shifted.row(1).transpose(),
        shifted.row(2).transpose(),
    ];
    let v = [
        rows[0].cross(&rows[1]),
        rows[0].cross(&rows[2]),
        rows[1].cross(&rows[2]),
    ]
    .into_iter()
    .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let v = v * (1.0 / v.norm());
    // An orthonormal basis (u, w) of the plane orthogonal to v.
    let k = v.iamin();
    let mut axis = Vec3::zeros();
    axis[k] = 1.0;
    let u = v.cross(&axis);
    let u = u * (1.0 / u.norm());
    let w = v.cross(&u);
    let (au, aw) = (a * u, a * w);
    let (values, c, s) = symmetric_2x2(u.dot(&au), 0.5 * (u.dot(&aw) + w.dot(&au)), w.dot(&aw));
    let (e2, e3) = (u * c + w * s, w * c - u * s);
    let spectral = Spectral {
        values: Vec3::new(mean + v.dot(&(a * v)), mean + values[0], mean + values[1]),
        vectors: Mat3::from_columns(&[v, e2, e3]),
        planar: false,
    };
    (spectral.values.iter().all(|x| x.is_finite())
        && spectral.vectors.iter().all(|x| x.is_finite()))
    .then_some(spectral)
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

    /// A rotation from three angles.
    fn rotation(a: Real, b: Real, c: Real) -> Mat3 {
        let rx = nalgebra::Rotation3::from_axis_angle(&Vec3::x_axis(), a);
        let ry = nalgebra::Rotation3::from_axis_angle(&Vec3::y_axis(), b);
        let rz = nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), c);
        *(rx * ry * rz).matrix()
    }

    #[test]
    fn closed_form_matches_given_spectra_also_when_nearly_repeated() {
        // Spectra near the identity (the elastic states of sand are strains of 1e-6 to
        // 1e-2), with pairs that nearly repeat, in rotated frames.
        let spectra = [
            [1.3, 0.9, 0.7],
            [1.0 + 1e-4, 1.0 - 2e-4, 1.0 + 3e-5],
            [1.0 + 1e-4, 1.0 + 1e-4 + 1e-13, 1.0 - 5e-4],
            [1.0 - 1e-4, 1.0 + 2e-4, 1.0 + 2e-4 - 1e-15],
            [1.0, 1.0 + 1e-9, 1.0 - 1e-9],
            [2.0, 2.0, 2.0 + 1e-12],
            [0.5, 1e3, 1e-3],
        ];
        for (k, spec) in spectra.iter().enumerate() {
            for r in [
                Mat3::identity(),
                rotation(0.3, -1.1, 2.0),
                rotation(1e-7, 0.0, 0.5),
                rotation(0.7 + k as Real, 0.2, -0.4),
            ] {
                let m = r * Mat3::from_diagonal(&Vec3::from(*spec)) * r.transpose();
                let m = 0.5 * (m + m.transpose());
                let e = closed_form(&m).unwrap();
                check(&m, &e);
                let mut got: Vec<Real> = e.values.iter().copied().collect();
                let mut want = spec.to_vec();
                got.sort_by(Real::total_cmp);
                want.sort_by(Real::total_cmp);
                for (g, w) in got.iter().zip(&want) {
                    // The rounding of m itself limits every method to about eps |m|.
                    assert!(
                        (g - w).abs() <= 8.0 * Real::EPSILON * m.norm(),
                        "{got:?} {want:?}"
                    );
                }
            }
        }
        assert!(closed_form(&Mat3::from_element(Real::NAN)).is_none());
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
