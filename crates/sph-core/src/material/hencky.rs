//! Hencky hyperelasticity in principal values (Eq. 30).
//!
//! `tau_A = K eps_v + 2 mu (eps_A - eps_v/3)` with `eps_v = sum_A eps_A`, where `eps_A`
//! are the principal logarithmic elastic strains and `tau_A` the principal Kirchhoff
//! stresses.

use crate::math::Real;

/// Principal Kirchhoff stresses (Pa) from principal logarithmic strains.
#[inline]
pub fn principal_stress(bulk_modulus: Real, shear_modulus: Real, strain: [Real; 3]) -> [Real; 3] {
    let ev = strain[0] + strain[1] + strain[2];
    let hydro = bulk_modulus * ev - 2.0 * shear_modulus * ev / 3.0;
    strain.map(|e| hydro + 2.0 * shear_modulus * e)
}

/// Principal logarithmic strains from principal Kirchhoff stresses (inverse of
/// [`principal_stress`]): `eps_A = s_A / (2 mu) + p / (3 K)`.
#[inline]
pub fn principal_strain(bulk_modulus: Real, shear_modulus: Real, stress: [Real; 3]) -> [Real; 3] {
    let p = (stress[0] + stress[1] + stress[2]) / 3.0;
    let vol = p / (3.0 * bulk_modulus);
    stress.map(|t| (t - p) / (2.0 * shear_modulus) + vol)
}

/// Mean stress `p` and equivalent stress `q` of principal stresses.
#[inline]
pub fn invariants(stress: [Real; 3]) -> (Real, Real) {
    let p = (stress[0] + stress[1] + stress[2]) / 3.0;
    let s2: Real = stress.iter().map(|t| (t - p) * (t - p)).sum();
    (p, (1.5 * s2).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_round_trips() {
        let (k, mu) = (16.8e6, 7.75e6);
        let eps = [-1e-3, 2e-4, 5e-5];
        let back = principal_strain(k, mu, principal_stress(k, mu, eps));
        for a in 0..3 {
            assert!((back[a] - eps[a]).abs() < 1e-18);
        }
    }

    #[test]
    fn small_strain_is_linear_elasticity() {
        // Uniaxial strain: sigma_11 = (lambda + 2 mu) e, sigma_22 = lambda e.
        let (e_mod, nu) = (20.16e6_f64, 0.3_f64);
        let k = e_mod / (3.0 * (1.0 - 2.0 * nu));
        let mu = e_mod / (2.0 * (1.0 + nu));
        let lambda = k - 2.0 * mu / 3.0;
        let t = principal_stress(k, mu, [1e-6, 0.0, 0.0]);
        assert!((t[0] - (lambda + 2.0 * mu) * 1e-6).abs() < 1e-9);
        assert!((t[1] - lambda * 1e-6).abs() < 1e-9);
    }
}
