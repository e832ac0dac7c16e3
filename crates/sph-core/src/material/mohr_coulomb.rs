//! The Mohr–Coulomb surface itself, as an alternative to the Drucker–Prager cones
//! (`match = "mohr_coulomb"`): perfect plasticity with the non-associative potential of
//! dilation angle psi, returned in principal Kirchhoff stresses.
//!
//! A Drucker–Prager cone equals Mohr–Coulomb at one Lode angle only. Where a flow sits at
//! another one (the axisymmetric collapse at a Lode parameter of about 0.7, where the
//! compression cone mobilises about 50 degrees for phi = 37: docs/validation.md,
//! section 2), the cone's strength is not the sand's. This surface mobilises phi at every
//! Lode angle. It is an extension of physics.md, which specifies the cones.
//!
//! With the principal stresses ordered `s1 >= s2 >= s3` (tension positive), the yield
//! function is `F = (s1 - s3) + (s1 + s3) sin(phi) - 2 c cos(phi)` and the potential
//! `G = (s1 - s3) + (s1 + s3) sin(psi)`. Since Hencky's law is linear in the principal
//! logarithmic strains, the return is the small-strain one in principal space (de Souza
//! Neto, Perić and Owen 2008, section 8.2): onto the main plane; onto one of its two
//! edges (`s1 = s2`, triaxial compression, or `s2 = s3`, triaxial extension) where the
//! main-plane return leaves the ordering; onto the apex `p = c cot(phi)` where the edge
//! return would pass it. Each is a closed-form linear solve.

use super::drucker_prager::{ReturnBranch, ReturnMapping, YIELD_TOLERANCE};
use super::hencky;
use crate::math::Real;

/// The constants of the surface and of the elastic law in principal space, with the
/// three planes of its returns (functions of the material only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MohrCoulomb {
    /// `sin(phi)`.
    sin_phi: Real,
    /// `2 c cos(phi)` (Pa).
    strength: Real,
    /// The apex mean stress `c cot(phi)` (Pa; 0 without cohesion). Infinite for phi = 0.
    apex: Real,
    /// Bulk modulus (Pa).
    bulk: Real,
    /// Shear modulus (Pa).
    shear: Real,
    /// The main plane (`s1` with `s3`), and the second planes of the edges: `s2` with
    /// `s3` (triaxial compression, `s1 = s2`) and `s1` with `s2` (extension, `s2 = s3`).
    main: Plane,
    compression: Plane,
    extension: Plane,
}

/// A plane of the pyramid in the ordered principal space: the gradients of its yield
/// function (`m`) and of its potential (`n`), and the elastic image `D n`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plane {
    m: [Real; 3],
    dn: [Real; 3],
}

fn dot(a: &[Real; 3], b: &[Real; 3]) -> Real {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl MohrCoulomb {
    /// The surface of friction angle `phi`, dilation angle `psi` (radians) and cohesion
    /// `c` (Pa), with the elastic moduli `bulk` and `shear` (Pa).
    pub fn new(phi: Real, psi: Real, cohesion: Real, bulk: Real, shear: Real) -> Self {
        let (sin_phi, cos_phi) = phi.sin_cos();
        let sin_psi = psi.sin();
        // `D v` for the isotropic elasticity in principal space:
        // `lambda (v1 + v2 + v3) + 2 mu v_A`.
        let elastic = |v: [Real; 3]| {
            let lambda = bulk - 2.0 * shear / 3.0;
            let tr = v[0] + v[1] + v[2];
            v.map(|x| lambda * tr + 2.0 * shear * x)
        };
        // The plane through the larger principal stress `a` and the smaller `b`:
        // `F = (s_a - s_b) + (s_a + s_b) sin(phi) - 2 c cos(phi)`.
        let plane = |a: usize, b: usize| {
            let (mut m, mut n) = ([0.0; 3], [0.0; 3]);
            m[a] = 1.0 + sin_phi;
            m[b] = -(1.0 - sin_phi);
            n[a] = 1.0 + sin_psi;
            n[b] = -(1.0 - sin_psi);
            Plane { m, dn: elastic(n) }
        };
        Self {
            sin_phi,
            strength: 2.0 * cohesion * cos_phi,
            apex: if sin_phi > 0.0 {
                cohesion * cos_phi / sin_phi
            } else {
                Real::INFINITY
            },
            bulk,
            shear,
            main: plane(0, 2),
            compression: plane(1, 2),
            extension: plane(0, 1),
        }
    }

    /// The yield function of ordered principal stresses `s1 >= s2 >= s3` (Pa).
    pub fn yield_ordered(&self, s: [Real; 3]) -> Real {
        (s[0] - s[2]) + (s[0] + s[2]) * self.sin_phi - self.strength
    }

    /// The yield function's part homogeneous of degree one in the stresses, `(s1 - s3) +
    /// (s1 + s3) sin(phi)`, of principal stresses in any order (Pa): the function is it
    /// minus [`Self::strength`].
    pub fn homogeneous_part(&self, stress: [Real; 3]) -> Real {
        let mut s = stress;
        s.sort_by(|a, b| b.total_cmp(a));
        (s[0] - s[2]) + (s[0] + s[2]) * self.sin_phi
    }

    /// The strength `2 c cos(phi)` (Pa) the yield function compares with.
    pub fn strength(&self) -> Real {
        self.strength
    }

    /// The yield function of principal stresses in any order (Pa).
    pub fn yield_function(&self, stress: [Real; 3]) -> Real {
        self.homogeneous_part(stress) - self.strength
    }

    /// The return map from trial principal logarithmic strains (any order) to the
    /// returned principal stresses and elastic strains, in the same order.
    pub fn return_map(&self, trial_strain: [Real; 3]) -> ReturnMapping {
        let trial = hencky::principal_stress(self.bulk, self.shear, trial_strain);
        // Order the principal values, largest first (Hencky keeps the strains' order).
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| trial[b].total_cmp(&trial[a]));
        let st = order.map(|k| trial[k]);
        let f_tr = self.yield_ordered(st);
        let scale = st[0]
            .abs()
            .max(st[2].abs())
            .max(self.strength)
            .max(Real::MIN_POSITIVE);
        if f_tr <= YIELD_TOLERANCE * scale {
            return ReturnMapping::elastic(trial, trial_strain);
        }
        let (ordered, dgamma, branch) = self.return_ordered(st, f_tr);
        let mut stress = [0.0; 3];
        for (slot, &k) in order.iter().enumerate() {
            stress[k] = ordered[slot];
        }
        ReturnMapping {
            stress,
            elastic_strain: hencky::principal_strain(self.bulk, self.shear, stress),
            plastic_multiplier: dgamma,
            branch,
        }
    }

    /// The return of an inadmissible ordered trial state `st` (`F = f_tr > 0`):
    /// (ordered stresses, total plastic multiplier, branch).
    fn return_ordered(&self, st: [Real; 3], f_tr: Real) -> ([Real; 3], Real, ReturnBranch) {
        let main = self.main;
        let dgamma = f_tr / dot(&main.m, &main.dn);
        let s = sub(st, main.dn, dgamma);
        if s[0] >= s[1] && s[1] >= s[2] {
            return (s, dgamma, ReturnBranch::Cone);
        }
        // The main-plane return left the ordering: onto the edge it crossed, where the
        // second plane is that of s2 with s3 (triaxial compression, s1 = s2) or of s1
        // with s2 (triaxial extension, s2 = s3).
        let second = if s[1] > s[0] {
            self.compression
        } else {
            self.extension
        };
        let f2_tr = dot(&second.m, &st) - self.strength;
        // [m_a . D n_a, m_a . D n_b; m_b . D n_a, m_b . D n_b] [dg_a; dg_b] = [f_a; f_b].
        let (a11, a12) = (dot(&main.m, &main.dn), dot(&main.m, &second.dn));
        let (a21, a22) = (dot(&second.m, &main.dn), dot(&second.m, &second.dn));
        let det = a11 * a22 - a12 * a21;
        let (ga, gb) = (
            (f_tr * a22 - a12 * f2_tr) / det,
            (a11 * f2_tr - a21 * f_tr) / det,
        );
        let s = sub(sub(st, main.dn, ga), second.dn, gb);
        let mean = (s[0] + s[1] + s[2]) / 3.0;
        if ga >= 0.0 && gb >= 0.0 && mean <= self.apex {
            return (s, ga + gb, ReturnBranch::Cone);
        }
        // Past the apex: the isotropic state p = c cot(phi) (tau = 0 without cohesion).
        // With phi = 0 (a Tresca prism) there is no apex and p is kept.
        let p = if self.sin_phi > 0.0 {
            self.apex
        } else {
            (st[0] + st[1] + st[2]) / 3.0
        };
        ([p; 3], ga.max(0.0) + gb.max(0.0), ReturnBranch::Apex)
    }
}

/// `s - g v`.
fn sub(s: [Real; 3], v: [Real; 3], g: Real) -> [Real; 3] {
    [s[0] - g * v[0], s[1] - g * v[1], s[2] - g * v[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::drucker_prager::tests::sand;
    use crate::material::DruckerPragerMatch;

    /// A small linear congruential generator: trial strains in [-scale, scale].
    fn strains(seed: u64, count: usize, scale: Real) -> Vec<[Real; 3]> {
        let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut next = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
        };
        (0..count)
            .map(|_| [next() * scale, next() * scale, next() * scale])
            .collect()
    }

    fn mc(phi: Real, psi: Real, c: Real) -> crate::material::DruckerPrager {
        sand(DruckerPragerMatch::MohrCoulomb, phi, psi, c)
    }

    #[test]
    fn every_branch_returns_onto_the_surface_and_a_second_return_changes_nothing() {
        let mut seen = std::collections::HashMap::new();
        for (phi, psi, c) in [(37.0, 0.0, 0.0), (30.0, 10.0, 2000.0), (37.0, 37.0, 0.0)] {
            let m = mc(phi, psi, c);
            for e in strains(7, 4000, 2e-3) {
                let r = m.return_map(e);
                let scale = r.stress.iter().fold(1.0, |a: Real, s| a.max(s.abs()));
                let f = m.yield_function_principal(r.stress);
                assert!(f <= 1e-9 * scale, "{e:?}: F = {f:e} after {:?}", r.branch);
                if r.branch != ReturnBranch::Elastic {
                    assert!(f.abs() <= 1e-9 * scale, "{e:?}: off the surface, F = {f:e}");
                    let again = m.return_map(r.elastic_strain);
                    assert_eq!(again.branch, ReturnBranch::Elastic, "{e:?}");
                    for (a, b) in again.stress.iter().zip(r.stress) {
                        assert!((a - b).abs() <= 1e-9 * scale);
                    }
                }
                // Which plane(s): an edge leaves two equal principal stresses.
                let mut s = r.stress;
                s.sort_by(|a, b| b.total_cmp(a));
                let kind = match r.branch {
                    ReturnBranch::Cone if (s[0] - s[1]).abs() < 1e-9 * scale => "compression edge",
                    ReturnBranch::Cone if (s[1] - s[2]).abs() < 1e-9 * scale => "extension edge",
                    b => match b {
                        ReturnBranch::Elastic => "elastic",
                        ReturnBranch::Cone => "face",
                        ReturnBranch::Apex => "apex",
                    },
                };
                *seen.entry(kind).or_insert(0) += 1;
            }
        }
        for kind in [
            "elastic",
            "face",
            "compression edge",
            "extension edge",
            "apex",
        ] {
            assert!(
                seen.get(kind).copied().unwrap_or(0) > 20,
                "{kind}: {seen:?}"
            );
        }
    }

    #[test]
    fn without_dilation_the_return_keeps_the_volume() {
        let m = mc(37.0, 0.0, 0.0);
        for e in strains(11, 2000, 2e-3) {
            let r = m.return_map(e);
            if r.branch == ReturnBranch::Cone {
                let (before, after) = (
                    e.iter().sum::<Real>(),
                    r.elastic_strain.iter().sum::<Real>(),
                );
                assert!(
                    (before - after).abs() < 1e-15,
                    "{e:?}: {before:e} -> {after:e}"
                );
            }
        }
    }

    #[test]
    fn on_the_meridians_it_equals_the_cone_through_them() {
        // Triaxial compression (two larger stresses equal) is the compression cone's
        // meridian, triaxial extension the extension cone's: there the surface and the
        // cone coincide, and so do their returns (the potentials' flow directions agree
        // on the meridian for the same psi).
        for (cone, pair) in [
            (DruckerPragerMatch::CompressionCone, (0usize, 1usize)),
            (DruckerPragerMatch::ExtensionCone, (1, 2)),
        ] {
            for psi in [0.0, 10.0] {
                let m = mc(37.0, psi, 500.0);
                let dp = sand(cone, 37.0, psi, 500.0);
                for mut e in strains(3, 500, 3e-3) {
                    // The two principal strains of the meridian made equal, the third
                    // below (compression) or above (extension) them.
                    let mut s = e;
                    s.sort_by(|a, b| b.total_cmp(a));
                    e = s;
                    e[pair.1] = e[pair.0];
                    let (a, b) = (m.return_map(e), dp.return_map(e));
                    assert_eq!(a.branch, b.branch, "{cone:?} psi {psi}: {e:?}");
                    let scale = a.stress.iter().fold(1.0, |x: Real, s| x.max(s.abs()));
                    for (x, y) in a.stress.iter().zip(b.stress) {
                        assert!(
                            (x - y).abs() <= 1e-9 * scale,
                            "{cone:?} psi {psi}: {e:?}: {:?} vs {:?}",
                            a.stress,
                            b.stress
                        );
                    }
                }
            }
        }
    }
}
