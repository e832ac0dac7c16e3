//! Drucker–Prager perfect plasticity with non-associative flow and its closed-form
//! return map (Eqs. 31–32; physics.md, "Material").
//!
//! Yield function `F = q + alpha_phi p - kappa`, plastic potential `Q = q + alpha_psi p`.

use super::hencky;
use super::mohr_coulomb::MohrCoulomb;
use crate::error::{check, Result, SphError};
use crate::math::{radians, Mat3, Real};

/// How the Drucker–Prager cone is matched to the Mohr–Coulomb parameters (phi, c).
///
/// `alpha_psi` follows from the dilation angle psi by the same formula as `alpha_phi`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DruckerPragerMatch {
    /// Outer cone through the compression meridians:
    /// `alpha = 6 sin(phi)/(3 - sin(phi))`, `kappa = 6 c cos(phi)/(3 - sin(phi))`.
    /// The seed's choice in 3D.
    CompressionCone,
    /// Cone through the extension meridians:
    /// `alpha = 6 sin(phi)/(3 + sin(phi))`, `kappa = 6 c cos(phi)/(3 + sin(phi))`.
    ExtensionCone,
    /// Associative plane-strain match (equals the inscribed cone):
    /// `alpha = 3 tan(phi)/sqrt(3 + 4 tan^2(phi))`, `kappa = 3 c/sqrt(3 + 4 tan^2(phi))`.
    /// The seed's choice in 2D.
    PlaneStrain,
    /// Plane-strain match for non-dilatant flow (psi = 0):
    /// `alpha = sqrt(3) sin(phi)`, `kappa = sqrt(3) c cos(phi)`.
    PlaneStrainZeroDilation,
    /// No cone: the Mohr–Coulomb surface itself (`super::mohr_coulomb`), which
    /// mobilises phi at every Lode angle. An extension of physics.md. Its `alpha_phi`
    /// and `kappa` are reported as the compression cone's, the cone circumscribing it.
    MohrCoulomb,
}

impl DruckerPragerMatch {
    /// Every match, in documentation order.
    pub const ALL: [DruckerPragerMatch; 5] = [
        Self::CompressionCone,
        Self::ExtensionCone,
        Self::PlaneStrain,
        Self::PlaneStrainZeroDilation,
        Self::MohrCoulomb,
    ];

    /// The match's name as used in Python and in results files.
    pub fn name(self) -> &'static str {
        match self {
            Self::CompressionCone => "compression_cone",
            Self::ExtensionCone => "extension_cone",
            Self::PlaneStrain => "plane_strain",
            Self::PlaneStrainZeroDilation => "plane_strain_psi0",
            Self::MohrCoulomb => "mohr_coulomb",
        }
    }

    /// Parses a match name (see [`Self::name`]).
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| {
                SphError::InvalidInput(format!(
                    "unknown Drucker–Prager match `{name}`: must be one of compression_cone, extension_cone, plane_strain, plane_strain_psi0, mohr_coulomb"
                ))
            })
    }

    /// The default match of a dimension: plane strain in 2D, the compression cone in 3D.
    pub fn default_for_dim(dim: usize) -> Self {
        if dim == 2 {
            Self::PlaneStrain
        } else {
            Self::CompressionCone
        }
    }

    /// `(alpha, kappa)` for an angle (radians) and a cohesion (Pa).
    pub fn coefficients(self, angle: Real, cohesion: Real) -> (Real, Real) {
        let (s, c) = angle.sin_cos();
        match self {
            Self::CompressionCone | Self::MohrCoulomb => {
                (6.0 * s / (3.0 - s), 6.0 * cohesion * c / (3.0 - s))
            }
            Self::ExtensionCone => (6.0 * s / (3.0 + s), 6.0 * cohesion * c / (3.0 + s)),
            Self::PlaneStrain => {
                let t = angle.tan();
                let d = (3.0 + 4.0 * t * t).sqrt();
                (3.0 * t / d, 3.0 * cohesion / d)
            }
            Self::PlaneStrainZeroDilation => {
                let r3 = 3.0_f64.sqrt();
                (r3 * s, r3 * cohesion * c)
            }
        }
    }
}

/// The user-facing parameters of the material, in SI units and degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialParams {
    /// Reference (initial) density `rho_0` (kg/m^3), > 0.
    pub density: Real,
    /// Young's modulus `E` (Pa), > 0.
    pub youngs_modulus: Real,
    /// Poisson's ratio `nu`, in (-1, 0.5).
    pub poisson_ratio: Real,
    /// Friction angle `phi` (degrees), in [0, 90).
    pub friction_angle: Real,
    /// Dilation angle `psi` (degrees), in [0, phi].
    pub dilation_angle: Real,
    /// Cohesion `c` (Pa), >= 0.
    pub cohesion: Real,
    /// How the cone is matched to Mohr–Coulomb.
    pub dp_match: DruckerPragerMatch,
}

/// Which branch of the return map a state took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReturnBranch {
    /// The trial state is admissible and is kept unchanged.
    Elastic,
    /// Radial return onto the cone (with the Mohr–Coulomb surface: onto a face or an
    /// edge).
    Cone,
    /// The return passed the cone's apex: the tension cut-off (`tau = p_apex 1`).
    Apex,
}

/// The returned state in principal values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReturnMapping {
    /// Principal Kirchhoff stresses (Pa).
    pub stress: [Real; 3],
    /// Principal logarithmic elastic strains.
    pub elastic_strain: [Real; 3],
    /// Plastic multiplier increment `dgamma` (0 on the elastic branch).
    pub plastic_multiplier: Real,
    /// Which branch was taken.
    pub branch: ReturnBranch,
}

impl ReturnMapping {
    /// The trial state kept: the elastic branch.
    pub(crate) fn elastic(stress: [Real; 3], strain: [Real; 3]) -> Self {
        Self {
            stress,
            elastic_strain: strain,
            plastic_multiplier: 0.0,
            branch: ReturnBranch::Elastic,
        }
    }
}

/// A validated Drucker–Prager material with its derived constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DruckerPrager {
    params: MaterialParams,
    bulk_modulus: Real,
    shear_modulus: Real,
    alpha_phi: Real,
    alpha_psi: Real,
    kappa: Real,
    /// The Mohr–Coulomb surface, for `MohrCoulomb`.
    mohr_coulomb: Option<MohrCoulomb>,
}

/// Relative tolerance under which a trial state counts as on the yield surface, so that
/// returning a returned state changes nothing.
pub(crate) const YIELD_TOLERANCE: Real = 1e-12;

impl DruckerPrager {
    /// Validates the parameters and derives `K`, `mu`, `alpha_phi`, `alpha_psi`, `kappa`.
    pub fn new(params: MaterialParams) -> Result<Self> {
        let p = params;
        // Ranges far wider than any granular material's (sand: 1,300 to 2,700 kg/m^3,
        // 1 to 100 MPa), within which the wave speed and the time step stay far inside
        // the floating-point range.
        check(
            "density",
            p.density,
            (1.0..=1e5).contains(&p.density),
            "in [1, 1e5] (kg/m^3)",
        )?;
        check(
            "youngs_modulus",
            p.youngs_modulus,
            (1.0..=1e13).contains(&p.youngs_modulus),
            "in [1, 1e13] (Pa)",
        )?;
        check(
            "poisson_ratio",
            p.poisson_ratio,
            p.poisson_ratio > -1.0 && p.poisson_ratio < 0.5,
            "in (-1, 0.5)",
        )?;
        check(
            "friction_angle",
            p.friction_angle,
            (0.0..90.0).contains(&p.friction_angle),
            "in [0, 90) degrees",
        )?;
        check(
            "dilation_angle",
            p.dilation_angle,
            p.dilation_angle >= 0.0 && p.dilation_angle <= p.friction_angle,
            "in [0, friction_angle] degrees",
        )?;
        check(
            "cohesion",
            p.cohesion,
            (0.0..=1e10).contains(&p.cohesion),
            "in [0, 1e10] (Pa)",
        )?;
        let (alpha_phi, kappa) = p
            .dp_match
            .coefficients(radians(p.friction_angle), p.cohesion);
        let (alpha_psi, _) = p.dp_match.coefficients(radians(p.dilation_angle), 0.0);
        let bulk_modulus = p.youngs_modulus / (3.0 * (1.0 - 2.0 * p.poisson_ratio));
        let shear_modulus = p.youngs_modulus / (2.0 * (1.0 + p.poisson_ratio));
        let mohr_coulomb = (p.dp_match == DruckerPragerMatch::MohrCoulomb).then(|| {
            MohrCoulomb::new(
                radians(p.friction_angle),
                radians(p.dilation_angle),
                p.cohesion,
                bulk_modulus,
                shear_modulus,
            )
        });
        Ok(Self {
            params,
            bulk_modulus,
            shear_modulus,
            alpha_phi,
            alpha_psi,
            kappa,
            mohr_coulomb,
        })
    }

    /// The parameters it was built from.
    pub fn params(&self) -> &MaterialParams {
        &self.params
    }
    /// Bulk modulus `K = E / (3 (1 - 2 nu))` (Pa).
    pub fn bulk_modulus(&self) -> Real {
        self.bulk_modulus
    }
    /// Shear modulus `mu = E / (2 (1 + nu))` (Pa).
    pub fn shear_modulus(&self) -> Real {
        self.shear_modulus
    }
    /// Friction coefficient of the cone `alpha_phi`.
    pub fn alpha_phi(&self) -> Real {
        self.alpha_phi
    }
    /// Dilatancy coefficient of the potential `alpha_psi`.
    pub fn alpha_psi(&self) -> Real {
        self.alpha_psi
    }
    /// Cohesion term of the cone `kappa` (Pa).
    pub fn kappa(&self) -> Real {
        self.kappa
    }
    /// Reference density `rho_0` (kg/m^3).
    pub fn density(&self) -> Real {
        self.params.density
    }
    /// Elastic wave speed `c_v = sqrt(E / rho_0)` (m/s) of the time-step rule (Eq. 23).
    pub fn wave_speed(&self) -> Real {
        (self.params.youngs_modulus / self.params.density).sqrt()
    }
    /// The pressure-wave speed over the time-step rule's: `c_p / c_v =
    /// sqrt((K + 4 mu / 3) / E) = sqrt((1 - nu) / ((1 + nu) (1 - 2 nu)))`, 1.16 at
    /// `nu = 0.3`, growing without bound as `nu -> 0.5`.
    pub fn pressure_wave_ratio(&self) -> Real {
        Self::pressure_wave_ratio_at(self.params.poisson_ratio)
    }
    /// [`Self::pressure_wave_ratio`] of a material of Poisson's ratio `nu`.
    pub fn pressure_wave_ratio_at(nu: Real) -> Real {
        ((1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu))).sqrt()
    }
    /// Coefficient of earth pressure at rest `K0 = nu / (1 - nu)`.
    pub fn earth_pressure_at_rest(&self) -> Real {
        self.params.poisson_ratio / (1.0 - self.params.poisson_ratio)
    }

    /// Whether this is the Mohr–Coulomb surface rather than a cone.
    pub fn is_mohr_coulomb(&self) -> bool {
        self.mohr_coulomb.is_some()
    }

    /// Yield function `F = q + alpha_phi p - kappa` of a stress tensor (Pa); for the
    /// Mohr–Coulomb surface `F = (s1 - s3) + (s1 + s3) sin(phi) - 2 c cos(phi)` of its
    /// ordered principal values.
    ///
    /// `F` is a part positively homogeneous of degree one in `tau` less a strength
    /// (`kappa`, or `2 c cos(phi)`). A stress whose largest entry `s` passes 1e150 Pa is
    /// therefore evaluated as `s g(tau / s) - strength`, `g` that part, so that near the
    /// floating-point range (where the squares in `q` overflow and `q + alpha_phi p`
    /// would read `inf - inf`) `F` keeps its digits, or is its signed infinity; never
    /// NaN.
    pub fn yield_function(&self, tau: &Mat3) -> Real {
        let s = tau.amax();
        if s > 1e150 && s.is_finite() {
            let (g, strength) = self.yield_parts(&(tau / s));
            return s * g - strength;
        }
        let (g, strength) = self.yield_parts(tau);
        g - strength
    }

    /// The yield function's two parts at `tau`: the one homogeneous of degree one in the
    /// stress, and the strength it is compared with.
    fn yield_parts(&self, tau: &Mat3) -> (Real, Real) {
        if let Some(mc) = &self.mohr_coulomb {
            let sym = 0.5 * (tau + tau.transpose());
            let ev = sym.symmetric_eigenvalues();
            return (mc.homogeneous_part([ev[0], ev[1], ev[2]]), mc.strength());
        }
        (
            super::equivalent_stress(tau) + self.alpha_phi * super::mean_stress(tau),
            self.kappa,
        )
    }

    /// Yield function of principal stresses (Pa).
    pub fn yield_function_principal(&self, stress: [Real; 3]) -> Real {
        if let Some(mc) = &self.mohr_coulomb {
            return mc.yield_function(stress);
        }
        let (p, q) = hencky::invariants(stress);
        q + self.alpha_phi * p - self.kappa
    }

    /// The closed-form return map: from trial principal logarithmic strains to the
    /// returned principal stresses and elastic strains.
    ///
    /// A pure function. Elastic when `F_tr <= 0`; otherwise a radial return onto the
    /// cone with `dgamma = F_tr / (3 mu + K alpha_phi alpha_psi)`, or the apex
    /// (`q = 0`, `p = kappa / alpha_phi`) when that return would pass it.
    pub fn return_map(&self, trial_strain: [Real; 3]) -> ReturnMapping {
        if let Some(mc) = &self.mohr_coulomb {
            return mc.return_map(trial_strain);
        }
        let (k, mu) = (self.bulk_modulus, self.shear_modulus);
        let trial = hencky::principal_stress(k, mu, trial_strain);
        let (p_tr, q_tr) = hencky::invariants(trial);
        let f_tr = q_tr + self.alpha_phi * p_tr - self.kappa;
        let scale = q_tr.max(p_tr.abs()).max(self.kappa).max(Real::MIN_POSITIVE);
        if f_tr <= YIELD_TOLERANCE * scale {
            return ReturnMapping::elastic(trial, trial_strain);
        }
        let dgamma = f_tr / (3.0 * mu + k * self.alpha_phi * self.alpha_psi);
        let q = q_tr - 3.0 * mu * dgamma;
        let (stress, branch) = if q <= 0.0 {
            // The cone return overshoots the apex: tension cut-off. With alpha_phi = 0
            // (a pressure-independent cylinder) there is no apex and p is unchanged.
            let p = if self.alpha_phi > 0.0 {
                self.kappa / self.alpha_phi
            } else {
                p_tr
            };
            ([p; 3], ReturnBranch::Apex)
        } else {
            let p = p_tr - k * self.alpha_psi * dgamma;
            let ratio = q / q_tr;
            (trial.map(|t| p + (t - p_tr) * ratio), ReturnBranch::Cone)
        };
        ReturnMapping {
            stress,
            elastic_strain: hencky::principal_strain(k, mu, stress),
            plastic_multiplier: dgamma,
            branch,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn sand(dp_match: DruckerPragerMatch, phi: f64, psi: f64, c: f64) -> DruckerPrager {
        DruckerPrager::new(MaterialParams {
            density: 2016.0,
            youngs_modulus: 20.16e6,
            poisson_ratio: 0.3,
            friction_angle: phi,
            dilation_angle: psi,
            cohesion: c,
            dp_match,
        })
        .unwrap()
    }

    #[test]
    fn yield_function_of_a_stress_near_the_floating_point_range_is_not_nan() {
        // Unscaled, q's squares overflow from about 1e154 Pa, and a compression of 1e308
        // read q + alpha p = inf - inf.
        for m in [
            DruckerPragerMatch::PlaneStrain,
            DruckerPragerMatch::CompressionCone,
            DruckerPragerMatch::MohrCoulomb,
        ] {
            let mat = sand(m, 30.0, 0.0, 1e8);
            let shape = Mat3::from_diagonal(&nalgebra::Vector3::new(-1.0, -0.8, -0.9));
            // Homogeneity: at 1e200 and 1e300 F is 1e100 and 1e200 times F at 1e100
            // (a cohesion of 1e8 Pa negligible at that scale), to round-off.
            let f100 = mat.yield_function(&(shape * 1e100));
            assert!(f100 < 0.0, "{m:?}");
            for e in [100.0, 200.0] {
                let f = mat.yield_function(&(shape * 10f64.powf(100.0 + e)));
                assert!(
                    ((f / 10f64.powf(e)) / f100 - 1.0).abs() < 1e-12,
                    "{m:?} {e}"
                );
            }
            // At the range's end: a compression reads negative (finite or -inf), a
            // tension positive; never NaN.
            let f = mat.yield_function(&(shape * 1e308));
            assert!(f < 0.0, "{m:?}: {f}");
            let f = mat.yield_function(&(-shape * 1e308));
            assert!(f > 0.0, "{m:?}: {f}");
            // Below the threshold nothing changes: the cohesion's constant is kept.
            let small = mat.yield_function(&Mat3::zeros());
            assert!((small + mat.kappa()).abs() < 1e-9 || m == DruckerPragerMatch::MohrCoulomb);
        }
    }

    #[test]
    fn match_coefficients_follow_the_table() {
        let phi = 37f64.to_radians();
        let (s, c) = phi.sin_cos();
        let t = phi.tan();
        let coh = 1000.0;
        let cases = [
            (
                DruckerPragerMatch::CompressionCone,
                6.0 * s / (3.0 - s),
                6.0 * coh * c / (3.0 - s),
            ),
            (
                DruckerPragerMatch::ExtensionCone,
                6.0 * s / (3.0 + s),
                6.0 * coh * c / (3.0 + s),
            ),
            (
                DruckerPragerMatch::PlaneStrain,
                3.0 * t / (3.0 + 4.0 * t * t).sqrt(),
                3.0 * coh / (3.0 + 4.0 * t * t).sqrt(),
            ),
            (
                DruckerPragerMatch::PlaneStrainZeroDilation,
                3f64.sqrt() * s,
                3f64.sqrt() * coh * c,
            ),
        ];
        for (m, a, k) in cases {
            let mat = sand(m, 37.0, 10.0, coh);
            assert!((mat.alpha_phi() - a).abs() < 1e-15, "{m:?}");
            assert!((mat.kappa() - k).abs() < 1e-9, "{m:?}");
            let (a_psi, _) = m.coefficients(10f64.to_radians(), 0.0);
            assert_eq!(mat.alpha_psi(), a_psi);
            assert_eq!(DruckerPragerMatch::from_name(m.name()).unwrap(), m);
        }
        assert!(DruckerPragerMatch::from_name("circumscribed").is_err());
    }

    #[test]
    fn parameter_validation_names_the_parameter() {
        let good = *sand(DruckerPragerMatch::PlaneStrain, 30.0, 0.0, 0.0).params();
        let bad: [(&str, MaterialParams); 12] = [
            (
                "density",
                MaterialParams {
                    density: 0.0,
                    ..good
                },
            ),
            (
                "youngs_modulus",
                MaterialParams {
                    youngs_modulus: -1.0,
                    ..good
                },
            ),
            (
                "youngs_modulus",
                MaterialParams {
                    youngs_modulus: f64::NAN,
                    ..good
                },
            ),
            (
                "poisson_ratio",
                MaterialParams {
                    poisson_ratio: 0.5,
                    ..good
                },
            ),
            (
                "poisson_ratio",
                MaterialParams {
                    poisson_ratio: -1.0,
                    ..good
                },
            ),
            (
                "friction_angle",
                MaterialParams {
                    friction_angle: 90.0,
                    ..good
                },
            ),
            (
                "friction_angle",
                MaterialParams {
                    friction_angle: -1.0,
                    ..good
                },
            ),
            (
                "dilation_angle",
                MaterialParams {
                    dilation_angle: 31.0,
                    ..good
                },
            ),
            (
                "dilation_angle",
                MaterialParams {
                    dilation_angle: -0.1,
                    ..good
                },
            ),
            (
                "cohesion",
                MaterialParams {
                    cohesion: -1.0,
                    ..good
                },
            ),
            (
                "cohesion",
                MaterialParams {
                    cohesion: f64::INFINITY,
                    ..good
                },
            ),
            (
                "density",
                MaterialParams {
                    density: f64::NAN,
                    ..good
                },
            ),
        ];
        for (name, p) in bad {
            match DruckerPrager::new(p) {
                Err(SphError::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }

    #[test]
    fn apex_branch_gives_zero_stress_without_cohesion() {
        let mat = sand(DruckerPragerMatch::PlaneStrain, 33.0, 0.0, 0.0);
        let r = mat.return_map([1e-3, 5e-4, 0.0]);
        assert_eq!(r.branch, ReturnBranch::Apex);
        assert_eq!(r.stress, [0.0; 3]);
        assert_eq!(r.elastic_strain, [0.0; 3]);
    }

    #[test]
    fn zero_friction_without_cohesion_has_no_strength_but_stays_finite() {
        let mat = sand(DruckerPragerMatch::CompressionCone, 0.0, 0.0, 0.0);
        let r = mat.return_map([-1e-3, 2e-3, 0.0]);
        assert!(r.stress.iter().all(|s| s.is_finite()));
        let (_, q) = hencky::invariants(r.stress);
        assert!(q.abs() < 1e-6);
    }
}
