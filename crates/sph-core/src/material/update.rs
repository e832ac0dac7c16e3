//! The per-particle material update: from the relative deformation gradient `f` and the
//! previous elastic left Cauchy–Green tensor `be_n` to the Kirchhoff stress and `be_{n+1}`.
//!
//! Elastic predictor `be_tr = f be_n f^T`, spectral decomposition
//! `be_tr = sum lambda_A^2 n_A (x) n_A`, trial strains `eps_A = ln lambda_A`, the return
//! map of [`DruckerPrager::return_map`], then `tau = sum tau_A n_A (x) n_A` and
//! `be_{n+1} = sum exp(2 eps_A^e) n_A (x) n_A`.

use super::drucker_prager::{DruckerPrager, ReturnBranch};
use super::eigen::{self, Spectral};
use super::hencky;
use super::planar::{self, LANES};
use super::spatial;
use super::{LaneInput, LaneOutput};
use crate::error::{Result, SphError};
use crate::math::{Mat3, Real, SymTensor};

/// The state after one material update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialUpdate {
    /// Kirchhoff stress `tau_{n+1}` (Pa).
    pub kirchhoff_stress: Mat3,
    /// Elastic left Cauchy–Green tensor `be_{n+1}`.
    pub elastic_left_cauchy_green: Mat3,
    /// Plastic multiplier increment of the return.
    pub plastic_multiplier: Real,
    /// Which return branch was taken.
    pub branch: ReturnBranch,
}

fn spectral(m: &Mat3, plane_strain: bool) -> Spectral {
    if plane_strain {
        eigen::plane_strain(m)
    } else {
        eigen::general(m)
    }
}

/// The symmetric entries of `(m + m^T) / 2`.
fn symmetric_part(m: &Mat3) -> SymTensor {
    SymTensor::from_upper(&(0.5 * (m + m.transpose())))
}

fn has_out_of_plane_coupling(m: &Mat3) -> bool {
    m[(0, 2)] != 0.0 || m[(1, 2)] != 0.0 || m[(2, 0)] != 0.0 || m[(2, 1)] != 0.0
}

fn check_deformation(f: &Mat3, be_n: &Mat3, plane_strain: bool) -> Result<()> {
    if !f.iter().all(|x| x.is_finite()) {
        return Err(SphError::InvalidDeformation(
            "the deformation gradient `f` has a non-finite entry".into(),
        ));
    }
    if !be_n.iter().all(|x| x.is_finite()) {
        return Err(SphError::InvalidDeformation(
            "the elastic left Cauchy–Green tensor `be` has a non-finite entry".into(),
        ));
    }
    let det = f.determinant();
    if !(det > 0.0 && det.is_finite()) {
        return Err(SphError::InvalidDeformation(format!(
            "det(f) = {det:e}: the deformation gradient `f` must have a finite, positive \
             determinant"
        )));
    }
    let asymmetry = (be_n - be_n.transpose()).norm();
    if asymmetry > 1e-10 * be_n.norm() {
        return Err(SphError::InvalidDeformation(format!(
            "the elastic left Cauchy–Green tensor `be` must be symmetric, got a skew part \
             of norm {asymmetry:e} (its own norm is {:e})",
            be_n.norm()
        )));
    }
    if plane_strain && (has_out_of_plane_coupling(f) || has_out_of_plane_coupling(be_n)) {
        return Err(SphError::InvalidDeformation(
            "plane strain needs f_13 = f_23 = f_31 = f_32 = 0 and the same for `be`".into(),
        ));
    }
    Ok(())
}

impl DruckerPrager {
    /// One material update (physics.md, "One time step", point 3).
    ///
    /// `plane_strain` selects the closed-form 2x2 spectral path (the third axis is
    /// principal); otherwise a general 3x3 decomposition is used. Errors on a
    /// non-finite input, `det f <= 0`, or a `be_n` that is not positive definite.
    pub fn update(&self, f: &Mat3, be_n: &Mat3, plane_strain: bool) -> Result<MaterialUpdate> {
        self.updates(
            std::slice::from_ref(f),
            std::slice::from_ref(be_n),
            plane_strain,
        )
        .map(|mut v| v.remove(0))
        .map_err(|(_, e)| e)
    }

    /// The update of [`Self::update`] one particle at a time, on the general 3x3 path
    /// (nalgebra products, [`eigen::general`] or the plane-strain closed form, the
    /// standard library's `ln` and `exp`): the path of the Mohr–Coulomb surface, and a
    /// reference for the lane updates. Errors as [`Self::update`] does.
    pub fn update_general(
        &self,
        f: &Mat3,
        be_n: &Mat3,
        plane_strain: bool,
    ) -> Result<MaterialUpdate> {
        check_deformation(f, be_n, plane_strain)?;
        let b = f * be_n * f.transpose();
        let be_trial = 0.5 * (b + b.transpose());
        let spec = spectral(&be_trial, plane_strain);
        let lambda2 = spec.values;
        if lambda2.min().is_nan() || lambda2.min() <= 0.0 {
            return Err(SphError::InvalidDeformation(format!(
                "the trial elastic left Cauchy–Green tensor has eigenvalue {:e}: `be` must be positive definite",
                lambda2.min()
            )));
        }
        let trial_strain = [lambda2[0], lambda2[1], lambda2[2]].map(|l| 0.5 * l.ln());
        let r = self.return_map(trial_strain);
        // The apex state is isotropic: build it without the eigenvectors, exactly.
        let (tau, be_new) = match r.branch {
            ReturnBranch::Elastic => (spec.compose(r.stress), be_trial),
            ReturnBranch::Cone => (
                spec.compose(r.stress),
                spec.compose(r.elastic_strain.map(|e| (2.0 * e).exp())),
            ),
            ReturnBranch::Apex => (
                Mat3::identity() * r.stress[0],
                Mat3::identity() * (2.0 * r.elastic_strain[0]).exp(),
            ),
        };
        Ok(MaterialUpdate {
            kirchhoff_stress: tau,
            elastic_left_cauchy_green: be_new,
            plastic_multiplier: r.plastic_multiplier,
            branch: r.branch,
        })
    }

    /// [`Self::update`] of each pair `(f[n], be_n[n])`: [`planar::LANES`] at a time
    /// through the lane updates (the simulation's arithmetic, the same results as one
    /// at a time), the per-particle general path for the Mohr–Coulomb surface. An error
    /// names the first entry that fails; a `GRANUSPH_SIMD` value that the lanes' dispatch
    /// would ignore is an error too, as in `Simulation::new`.
    pub fn update_batch(
        &self,
        f: &[Mat3],
        be_n: &[Mat3],
        plane_strain: bool,
    ) -> Result<Vec<MaterialUpdate>> {
        crate::neighbors::simd::check_environment().map_err(SphError::InvalidInput)?;
        if f.len() != be_n.len() {
            return Err(SphError::InvalidInput(format!(
                "`f` and `be` must hold the same number of tensors, got {} and {}",
                f.len(),
                be_n.len()
            )));
        }
        self.updates(f, be_n, plane_strain)
            .map_err(|(n, e)| match e {
                SphError::InvalidDeformation(m) => {
                    SphError::InvalidDeformation(format!("entry {n}: {m}"))
                }
                other => other,
            })
    }

    /// The updates of [`Self::update_batch`] for inputs of equal length: the lanes for
    /// the cones (which are all they know), the general path for the Mohr–Coulomb
    /// surface; an error comes with the index of its entry.
    fn updates(
        &self,
        f: &[Mat3],
        be_n: &[Mat3],
        plane_strain: bool,
    ) -> std::result::Result<Vec<MaterialUpdate>, (usize, SphError)> {
        if self.is_mohr_coulomb() {
            f.iter()
                .zip(be_n)
                .enumerate()
                .map(|(n, (f, be))| self.update_general(f, be, plane_strain).map_err(|e| (n, e)))
                .collect()
        } else if plane_strain {
            self.lane_batch(f, be_n, true, planar::update)
        } else {
            self.lane_batch(f, be_n, false, spatial::update)
        }
    }

    /// The lane updates of [`Self::updates`] (a cone), `run` taking eight at a time; an
    /// error comes with the index of its entry.
    fn lane_batch<I: LaneInput, O: LaneOutput>(
        &self,
        f: &[Mat3],
        be_n: &[Mat3],
        plane_strain: bool,
        run: fn(&I, &mut O),
    ) -> std::result::Result<Vec<MaterialUpdate>, (usize, SphError)> {
        let mut out = Vec::with_capacity(f.len());
        for (chunk, (fs, bes)) in f.chunks(LANES).zip(be_n.chunks(LANES)).enumerate() {
            let base = chunk * LANES;
            let mut input = I::default();
            for (l, (f, be)) in fs.iter().zip(bes).enumerate() {
                check_deformation(f, be, plane_strain).map_err(|e| (base + l, e))?;
                input.set_lane(l, f, &symmetric_part(be), 1.0, self);
            }
            let mut res = O::default();
            run(&input, &mut res);
            for l in 0..fs.len() {
                if !res.valid(l) {
                    return Err((
                        base + l,
                        SphError::InvalidDeformation(format!(
                            "the trial elastic left Cauchy–Green tensor has eigenvalue {:e}: `be` must be positive definite",
                            res.min_eigenvalue(l)
                        )),
                    ));
                }
                out.push(MaterialUpdate {
                    kirchhoff_stress: res.kirchhoff_stress(l).to_mat3(),
                    elastic_left_cauchy_green: res.elastic_left_cauchy_green(l).to_mat3(),
                    plastic_multiplier: res.plastic_multiplier(l),
                    branch: res.branch(l),
                });
            }
        }
        Ok(out)
    }

    /// The elastic left Cauchy–Green tensor whose Hencky stress is `tau` (inverse of
    /// Eq. 30): used to start from a prescribed (for example geostatic) stress.
    pub fn elastic_state_from_stress(&self, tau: &Mat3, plane_strain: bool) -> Result<Mat3> {
        if !tau.iter().all(|x| x.is_finite()) {
            return Err(SphError::InvalidInput(
                "the stress `tau` has a non-finite entry".into(),
            ));
        }
        let asymmetry = (tau - tau.transpose()).norm();
        if asymmetry > 1e-10 * tau.norm() {
            return Err(SphError::InvalidInput(format!(
                "the stress `tau` must be symmetric, got a skew part of norm {asymmetry:e} Pa \
                 (the stress's own norm is {:e} Pa)",
                tau.norm()
            )));
        }
        if plane_strain && has_out_of_plane_coupling(tau) {
            return Err(SphError::InvalidInput(
                "in plane strain the stress must have tau_13 = tau_23 = 0 (the third axis \
                 is principal)"
                    .into(),
            ));
        }
        let sym = 0.5 * (tau + tau.transpose());
        let spec = spectral(&sym, plane_strain);
        let v = spec.values;
        let strain = hencky::principal_strain(
            self.bulk_modulus(),
            self.shear_modulus(),
            [v[0], v[1], v[2]],
        );
        let stretch = strain.map(|e| (2.0 * e).exp());
        // A stress many times the elastic moduli asks for a logarithmic strain whose
        // exponential overflows (or underflows to a singular `be`).
        if !stretch
            .iter()
            .all(|&l| l.is_finite() && l >= Real::MIN_POSITIVE)
        {
            return Err(SphError::InvalidInput(format!(
                "the initial stress (principal values {:e}, {:e}, {:e} Pa) is out of the \
                 material's elastic range: its elastic stretch overflows (bulk modulus {:e} Pa)",
                v[0],
                v[1],
                v[2],
                self.bulk_modulus()
            )));
        }
        Ok(spec.compose(stretch))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::drucker_prager::tests::sand as material;
    use crate::material::DruckerPragerMatch;
    use proptest::prelude::*;

    /// Stress magnitude against which round-off is judged: the state's own stress plus the
    /// stress of a strain of 1e-6 (round-off in `be` near the identity is ~1e-16 in strain).
    fn stress_scale(tau: &Mat3, mat: &DruckerPrager) -> f64 {
        tau.norm() + mat.kappa() + 1e-6 * mat.params().youngs_modulus
    }

    fn rel(a: &Mat3, b: &Mat3) -> f64 {
        (a - b).norm() / (a.norm().max(b.norm()).max(1e-300))
    }

    fn matrix(entries: [f64; 9], amplitude: f64) -> Mat3 {
        Mat3::identity() + Mat3::from_row_slice(&entries) * amplitude
    }

    fn rotation(angles: [f64; 3]) -> Mat3 {
        *nalgebra::Rotation3::from_euler_angles(angles[0], angles[1], angles[2]).matrix()
    }

    /// Random deformation gradients near the identity (amplitude 1e-3) and large (0.4).
    fn deformation() -> impl Strategy<Value = Mat3> {
        (
            prop::array::uniform9(-1.0f64..1.0),
            prop_oneof![Just(1e-3), Just(3e-2), Just(0.4)],
        )
            .prop_map(|(e, a)| matrix(e, a))
            .prop_filter("det f > 0.05", |f| f.determinant() > 0.05)
    }

    fn materials() -> impl Strategy<Value = DruckerPrager> {
        (
            prop::sample::select(DruckerPragerMatch::ALL.to_vec()),
            5.0f64..60.0,
            0.0f64..1.0,
            prop_oneof![Just(0.0), Just(5e3)],
        )
            .prop_map(|(m, phi, psi_frac, c)| material(m, phi, psi_frac * phi, c))
    }

    /// A prior state reached from the reference state by one random update.
    fn prior(mat: &DruckerPrager, f0: &Mat3) -> Mat3 {
        mat.update(f0, &Mat3::identity(), false)
            .unwrap()
            .elastic_left_cauchy_green
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        #[test]
        fn returned_state_is_admissible_and_be_spd(mat in materials(), f0 in deformation(), f in deformation()) {
            let be_n = prior(&mat, &f0);
            let u = mat.update(&f, &be_n, false).unwrap();
            let tau = u.kirchhoff_stress;
            prop_assert!(mat.yield_function(&tau) <= 1e-9 * stress_scale(&tau, &mat));
            let be = u.elastic_left_cauchy_green;
            prop_assert!((be - be.transpose()).norm() <= 1e-14 * be.norm());
            prop_assert!(eigen::general(&be).values.min() > 0.0);
        }

        #[test]
        fn update_is_objective(mat in materials(), f0 in deformation(), f in deformation(),
                               angles in prop::array::uniform3(-3.0f64..3.0)) {
            let be_n = prior(&mat, &f0);
            let r = rotation(angles);
            let u = mat.update(&f, &be_n, false).unwrap();
            let ur = mat.update(&(r * f), &be_n, false).unwrap();
            let scale = stress_scale(&u.kirchhoff_stress, &mat);
            prop_assert!((ur.kirchhoff_stress - r * u.kirchhoff_stress * r.transpose()).norm() <= 1e-9 * scale);
            prop_assert!(rel(&ur.elastic_left_cauchy_green, &(r * u.elastic_left_cauchy_green * r.transpose())) <= 1e-10);
            prop_assert_eq!(ur.branch, u.branch);
        }

        #[test]
        fn second_return_changes_nothing(mat in materials(), f0 in deformation(), f in deformation()) {
            let be_n = prior(&mat, &f0);
            let u = mat.update(&f, &be_n, false).unwrap();
            let again = mat.update(&Mat3::identity(), &u.elastic_left_cauchy_green, false).unwrap();
            let scale = stress_scale(&u.kirchhoff_stress, &mat);
            prop_assert!((again.kirchhoff_stress - u.kirchhoff_stress).norm() <= 1e-9 * scale);
            prop_assert!(rel(&again.elastic_left_cauchy_green, &u.elastic_left_cauchy_green) <= 1e-10);
        }

        #[test]
        fn zero_dilation_cone_return_is_isochoric(phi in 5.0f64..60.0, f0 in deformation(), f in deformation(),
                                                  m in prop::sample::select(DruckerPragerMatch::ALL.to_vec())) {
            let mat = material(m, phi, 0.0, 0.0);
            let be_n = prior(&mat, &f0);
            let u = mat.update(&f, &be_n, false).unwrap();
            if u.branch == ReturnBranch::Cone {
                let trial = f * be_n * f.transpose();
                let ratio = u.elastic_left_cauchy_green.determinant() / trial.determinant();
                prop_assert!((ratio - 1.0).abs() < 1e-10, "det ratio {}", ratio);
            }
        }

        #[test]
        fn elastic_trial_state_is_returned_unchanged(mat in materials(), e in prop::array::uniform9(-1.0f64..1.0)) {
            // A small compressive strain from a confined state stays inside the cone.
            let confined = mat.elastic_state_from_stress(&(Mat3::identity() * -1e5), false).unwrap();
            let f = matrix(e, 1e-6) * (1.0 - 1e-4);
            let trial = f * confined * f.transpose();
            let u = mat.update(&f, &confined, false).unwrap();
            prop_assert_eq!(u.branch, ReturnBranch::Elastic);
            prop_assert!(rel(&u.elastic_left_cauchy_green, &(0.5 * (trial + trial.transpose()))) < 1e-15);
        }

        #[test]
        fn plane_strain_path_equals_general_path(mat in materials(), e0 in prop::array::uniform4(-1.0f64..1.0),
                                                 e in prop::array::uniform4(-1.0f64..1.0), a in prop_oneof![Just(1e-3), Just(0.3)]) {
            let planar = |e: [f64; 4], a: f64| Mat3::new(1.0 + a * e[0], a * e[1], 0.0, a * e[2], 1.0 + a * e[3], 0.0, 0.0, 0.0, 1.0);
            let (f0, f) = (planar(e0, a), planar(e, a));
            prop_assume!(f0.determinant() > 0.05 && f.determinant() > 0.05);
            let be_n = mat.update(&f0, &Mat3::identity(), true).unwrap().elastic_left_cauchy_green;
            let ps = mat.update(&f, &be_n, true).unwrap();
            let gen = mat.update(&f, &be_n, false).unwrap();
            let scale = stress_scale(&gen.kirchhoff_stress, &mat);
            prop_assert!((ps.kirchhoff_stress - gen.kirchhoff_stress).norm() <= 1e-9 * scale);
            prop_assert!(rel(&ps.elastic_left_cauchy_green, &gen.elastic_left_cauchy_green) <= 1e-10);
        }
    }

    #[test]
    fn small_strain_matches_linear_elasticity() {
        let mat = material(DruckerPragerMatch::CompressionCone, 60.0, 0.0, 1e9);
        let eps = Mat3::new(1.0, 0.3, -0.2, 0.3, -0.5, 0.1, -0.2, 0.1, 0.4) * 1e-7;
        let u = mat
            .update(&(Mat3::identity() + eps), &Mat3::identity(), false)
            .unwrap();
        let (k, mu) = (mat.bulk_modulus(), mat.shear_modulus());
        let lambda = k - 2.0 * mu / 3.0;
        let linear = Mat3::identity() * lambda * eps.trace() + eps * 2.0 * mu;
        assert!(
            rel(&u.kirchhoff_stress, &linear) < 1e-6,
            "{} vs {}",
            u.kirchhoff_stress,
            linear
        );
    }

    #[test]
    fn pure_dilation_takes_the_apex_to_zero_stress() {
        let mat = material(DruckerPragerMatch::PlaneStrain, 33.0, 0.0, 0.0);
        let u = mat
            .update(&(Mat3::identity() * 1.01), &Mat3::identity(), false)
            .unwrap();
        assert_eq!(u.branch, ReturnBranch::Apex);
        assert_eq!(u.kirchhoff_stress, Mat3::zeros());
        assert!((u.elastic_left_cauchy_green - Mat3::identity()).norm() < 1e-15);
    }

    #[test]
    fn geostatic_stress_round_trips() {
        let mat = material(DruckerPragerMatch::PlaneStrain, 37.0, 0.0, 0.0);
        let tau = Mat3::from_diagonal(&crate::math::Vec3::new(-4e3 * 0.4286, -4e3, -4e3 * 0.4286));
        let be = mat.elastic_state_from_stress(&tau, true).unwrap();
        let u = mat.update(&Mat3::identity(), &be, true).unwrap();
        assert!(rel(&u.kirchhoff_stress, &tau) < 1e-12);
    }

    #[test]
    fn stresses_out_of_the_elastic_range_or_asymmetric_are_refused() {
        let mat = material(DruckerPragerMatch::PlaneStrain, 37.0, 0.0, 0.0);
        for scale in [1e12, -1e11] {
            let err = mat
                .elastic_state_from_stress(&(Mat3::identity() * scale), true)
                .unwrap_err()
                .to_string();
            assert!(err.contains("elastic range"), "{err}");
        }
        let mut tau = Mat3::identity() * -1e4;
        tau[(0, 1)] = 500.0;
        let err = mat.elastic_state_from_stress(&tau, true).unwrap_err();
        assert!(err.to_string().contains("symmetric"), "{err}");
        // Round-off asymmetry is taken (and symmetrised), as before.
        tau[(1, 0)] = 500.0 * (1.0 + 1e-14);
        assert!(mat.elastic_state_from_stress(&tau, true).is_ok());
    }

    #[test]
    fn bad_deformations_are_errors() {
        let mat = material(DruckerPragerMatch::PlaneStrain, 37.0, 0.0, 0.0);
        let id = Mat3::identity();
        let mut reflect = id;
        reflect[(0, 0)] = -1.0;
        let mut nan = id;
        nan[(1, 2)] = f64::NAN;
        let mut coupled = id;
        coupled[(0, 2)] = 0.1;
        assert!(mat.update(&reflect, &id, false).is_err());
        assert!(mat.update(&Mat3::zeros(), &id, false).is_err());
        assert!(mat.update(&nan, &id, false).is_err());
        assert!(mat.update(&id, &nan, false).is_err());
        assert!(mat.update(&id, &-id, false).is_err());
        assert!(mat.update(&coupled, &id, true).is_err());
        assert!(mat.update(&coupled, &id, false).is_ok());
    }

    #[test]
    fn a_batch_equals_one_update_at_a_time_and_names_the_failing_entry() {
        // 19 entries: two full groups of lanes and a partial one, every branch among
        // them; the cones through the lanes, the Mohr–Coulomb surface through the
        // general path.
        let mut state = 99u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        };
        for plane_strain in [true, false] {
            for dp_match in [
                DruckerPragerMatch::PlaneStrain,
                DruckerPragerMatch::MohrCoulomb,
            ] {
                let mat = material(dp_match, 35.0, 5.0, 500.0);
                let tau0 = Mat3::from_diagonal(&crate::math::Vec3::new(-6e3, -1e4, -6e3));
                let be0 = mat.elastic_state_from_stress(&tau0, plane_strain).unwrap();
                let (mut fs, mut bes) = (Vec::new(), Vec::new());
                for n in 0..19 {
                    let amp = [1e-5, 1e-3, 3e-2][n % 3];
                    let mut f = Mat3::identity() + Mat3::from_fn(|_, _| amp * next());
                    if plane_strain {
                        for (r, c) in [(0, 2), (1, 2), (2, 0), (2, 1)] {
                            f[(r, c)] = 0.0;
                        }
                    }
                    fs.push(f);
                    bes.push(be0);
                }
                let batch = mat.update_batch(&fs, &bes, plane_strain).unwrap();
                let mut branches = std::collections::HashSet::new();
                for (n, u) in batch.iter().enumerate() {
                    assert_eq!(*u, mat.update(&fs[n], &bes[n], plane_strain).unwrap());
                    branches.insert(u.branch);
                }
                assert_eq!(branches.len(), 3, "{branches:?}");
                let mut bad = fs.clone();
                bad[13][(0, 0)] = -1.0;
                let err = mat.update_batch(&bad, &bes, plane_strain).unwrap_err();
                assert!(err.to_string().contains("entry 13:"), "{err}");
                assert!(mat.update_batch(&fs[..3], &bes, plane_strain).is_err());
            }
        }
    }
}
