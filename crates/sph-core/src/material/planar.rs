//! The plane-strain material update for [`LANES`] particles at once.
//!
//! The same steps as [`DruckerPrager::update`] in plane strain (physics.md, "Material"):
//! the elastic predictor `be_tr = f be_n f^T` on the in-plane block and the `zz` value,
//! its closed-form 2x2 spectral decomposition, the trial principal logarithmic strains,
//! the closed-form Drucker–Prager return, and the recomposed `tau` and `be_{n+1}`; for
//! the step also the first Piola stress `P = (rho_n / rho_0) tau f^-T` (in-plane block)
//! and `det f`.
//!
//! Written as straight-line loops over lanes, with selects instead of branches and with
//! its own logarithm and exponential ([`ln_positive`], [`exp_bounded`]: basic IEEE
//! operations and bit manipulation only, no fused multiply-adds), so that the compiler
//! turns each loop into vector instructions where the processor has them: the AVX-512
//! version (chosen at run time, see `neighbors::simd`) and the baseline one compute the
//! same operations in the same order and give the same results bit for bit.

use super::drucker_prager::ReturnBranch;
use super::DruckerPrager;
use crate::math::{Mat3, Real, SymTensor};

/// Particles per call.
pub const LANES: usize = 8;

type Lanes = [Real; LANES];

/// The inputs of one call, one particle per lane.
#[derive(Debug, Clone, Copy)]
pub struct PlanarInput {
    /// Relative deformation gradient: `f11, f12, f21, f22, f33`.
    pub f: [Lanes; 5],
    /// Elastic left Cauchy–Green tensor `be_n`: `b11, b12, b22, b33` (symmetric, the
    /// third axis principal).
    pub be: [Lanes; 4],
    /// `rho_n / rho_0`, the factor of `P` (1 where only the material state is wanted).
    pub density_ratio: Lanes,
    /// The material constants.
    pub material: MaterialLanes,
}

/// The Drucker–Prager constants of [`LANES`] particles, one particle per lane.
#[derive(Debug, Clone, Copy)]
pub struct MaterialLanes {
    /// Bulk modulus `K` (Pa).
    pub bulk: Lanes,
    /// Shear modulus `mu` (Pa).
    pub shear: Lanes,
    /// `alpha_phi`.
    pub alpha_phi: Lanes,
    /// `alpha_psi`.
    pub alpha_psi: Lanes,
    /// `kappa` (Pa).
    pub kappa: Lanes,
}

impl Default for MaterialLanes {
    /// An elastic material of unit moduli in every lane.
    fn default() -> Self {
        Self {
            bulk: [1.0; LANES],
            shear: [1.0; LANES],
            alpha_phi: [0.0; LANES],
            alpha_psi: [0.0; LANES],
            kappa: [1.0; LANES],
        }
    }
}

impl MaterialLanes {
    /// Sets the constants of `lane`.
    #[inline]
    pub fn set(&mut self, lane: usize, m: &DruckerPrager) {
        self.bulk[lane] = m.bulk_modulus();
        self.shear[lane] = m.shear_modulus();
        self.alpha_phi[lane] = m.alpha_phi();
        self.alpha_psi[lane] = m.alpha_psi();
        self.kappa[lane] = m.kappa();
    }
}

impl Default for PlanarInput {
    /// The undeformed, stress-free state of an elastic material in every lane.
    fn default() -> Self {
        let one = [1.0; LANES];
        let zero = [0.0; LANES];
        Self {
            f: [one, zero, zero, one, one],
            be: [one, zero, one, one],
            density_ratio: one,
            material: MaterialLanes::default(),
        }
    }
}

impl PlanarInput {
    /// Sets the state of `lane`: the deformation gradient `f` and `be_n` (symmetrised),
    /// both with the third axis decoupled (only their in-plane blocks and `zz` entries
    /// are read).
    #[inline]
    pub fn set_state(&mut self, lane: usize, f: &Mat3, be: &Mat3) {
        let b12 = 0.5 * (be[(0, 1)] + be[(1, 0)]);
        let be = SymTensor::planar(be[(0, 0)], b12, be[(1, 1)], be[(2, 2)]);
        self.set_state_symmetric(lane, f, &be);
    }

    /// Sets the state of `lane` as [`Self::set_state`] does, `be_n` given by its
    /// symmetric entries (the particles' storage).
    #[inline]
    pub fn set_state_symmetric(&mut self, lane: usize, f: &Mat3, be: &SymTensor) {
        let f = [f[(0, 0)], f[(0, 1)], f[(1, 0)], f[(1, 1)], f[(2, 2)]];
        let [b11, b22, b33, _, _, b12] = be.0;
        for (k, x) in f.into_iter().enumerate() {
            self.f[k][lane] = x;
        }
        for (k, x) in [b11, b12, b22, b33].into_iter().enumerate() {
            self.be[k][lane] = x;
        }
    }

    /// Sets the material constants of `lane`.
    #[inline]
    pub fn set_material(&mut self, lane: usize, m: &DruckerPrager) {
        self.material.set(lane, m);
    }
}

/// The results of one call of a lane update: `T` stored entries of each symmetric
/// tensor and `P` of the Piola stress ([`PlanarOutput`], [`super::spatial::SpatialOutput`]).
#[derive(Debug, Clone, Copy)]
pub struct LaneResults<const T: usize, const P: usize> {
    /// Kirchhoff stress `tau_{n+1}` (Pa).
    pub tau: [Lanes; T],
    /// `be_{n+1}`.
    pub be: [Lanes; T],
    /// First Piola stress (Pa), row by row.
    pub piola: [Lanes; P],
    /// `det f`.
    pub det: Lanes,
    /// Plastic multiplier increment (0 on the elastic branch).
    pub plastic_multiplier: Lanes,
    /// The smallest eigenvalue of `be_tr`.
    pub min_eigenvalue: Lanes,
    /// The return branch: 0 elastic, 1 cone, 2 apex.
    pub branch: [u8; LANES],
    /// Whether the lane's input was valid: finite, `det f > 0` and `be_tr` positive
    /// definite (its eigenvalues normal positive numbers). Other outputs of an invalid
    /// lane are meaningless.
    pub valid: [bool; LANES],
}

impl<const T: usize, const P: usize> Default for LaneResults<T, P> {
    fn default() -> Self {
        let zero = [0.0; LANES];
        Self {
            tau: [zero; T],
            be: [zero; T],
            piola: [zero; P],
            det: zero,
            plastic_multiplier: zero,
            min_eigenvalue: zero,
            branch: [0; LANES],
            valid: [false; LANES],
        }
    }
}

impl<const T: usize, const P: usize> LaneResults<T, P> {
    /// The branch of `lane` as a [`ReturnBranch`].
    #[inline]
    pub fn return_branch(&self, lane: usize) -> ReturnBranch {
        match self.branch[lane] {
            0 => ReturnBranch::Elastic,
            1 => ReturnBranch::Cone,
            _ => ReturnBranch::Apex,
        }
    }
}

/// The results of one plane-strain call: `tau` and `be` as `x11, x12, x22, x33`, the
/// Piola stress's in-plane block as `P11, P12, P21, P22`.
pub type PlanarOutput = LaneResults<4, 4>;

/// The symmetric tensor with in-plane block `[[x11, x12], [x12, x22]]` and `zz` entry
/// `x33` from the `lane` of four lane arrays.
#[inline]
fn planar_symmetric(x: &[Lanes; 4], lane: usize) -> SymTensor {
    let [x11, x12, x22, x33] = [x[0][lane], x[1][lane], x[2][lane], x[3][lane]];
    SymTensor::planar(x11, x12, x22, x33)
}

/// [`planar_symmetric`] as a 3x3 matrix.
#[inline]
fn planar_tensor(x: &[Lanes; 4], lane: usize) -> Mat3 {
    planar_symmetric(x, lane).to_mat3()
}

impl PlanarOutput {
    /// The Kirchhoff stress `tau_{n+1}` of `lane` (Pa).
    #[inline]
    pub fn kirchhoff_stress(&self, lane: usize) -> Mat3 {
        planar_tensor(&self.tau, lane)
    }

    /// `be_{n+1}` of `lane`.
    #[inline]
    pub fn elastic_left_cauchy_green(&self, lane: usize) -> Mat3 {
        planar_tensor(&self.be, lane)
    }

    /// The Kirchhoff stress `tau_{n+1}` of `lane` (Pa), by its symmetric entries.
    #[inline]
    pub fn kirchhoff_stress_symmetric(&self, lane: usize) -> SymTensor {
        planar_symmetric(&self.tau, lane)
    }

    /// `be_{n+1}` of `lane`, by its symmetric entries.
    #[inline]
    pub fn elastic_left_cauchy_green_symmetric(&self, lane: usize) -> SymTensor {
        planar_symmetric(&self.be, lane)
    }
}

/// Relative tolerance under which a trial state counts as on the yield surface (the
/// same as the scalar return map's).
const YIELD_TOLERANCE: Real = 1e-12;

lane_copies!(
    /// The plane-strain update of every lane of `input` into `out`.
    PlanarInput,
    PlanarOutput
);

/// `ln 2` split for exact products with small integers (fdlibm's `ln2_hi`, `ln2_lo`).
const LN2_HI: Real = Real::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: Real = Real::from_bits(0x3dea_39ef_3579_3c76);
/// Adding it rounds a float below 2^51 in magnitude to an integer, held in the low bits.
const ROUNDING_SHIFT: Real = 6_755_399_441_055_744.0;

/// Natural logarithm of a positive normal number, to about one unit in the last place.
///
/// `x = 2^e m` with `m` in `[sqrt(1/2), sqrt(2))`, `ln m = 2 atanh(s)`,
/// `s = (m - 1)/(m + 1)` (|s| <= 0.172), summed to `s^21`. Zero, negative, subnormal and
/// non-finite inputs give meaningless values (the caller rejects them).
#[inline(always)]
pub fn ln_positive(x: Real) -> Real {
    let bits = x.to_bits();
    let mantissa = Real::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = mantissa > std::f64::consts::SQRT_2;
    let m = if big { 0.5 * mantissa } else { mantissa };
    // The exponent as a float without an integer conversion: 2^52 + field, less the bias.
    let field = Real::from_bits(0x4330_0000_0000_0000 | ((bits >> 52) & 0x7ff));
    let e = field - (4_503_599_627_370_496.0 + 1023.0);
    let e = if big { e + 1.0 } else { e };
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    let mut p = 1.0 / 21.0;
    p = 1.0 / 19.0 + z * p;
    p = 1.0 / 17.0 + z * p;
    p = 1.0 / 15.0 + z * p;
    p = 1.0 / 13.0 + z * p;
    p = 1.0 / 11.0 + z * p;
    p = 1.0 / 9.0 + z * p;
    p = 1.0 / 7.0 + z * p;
    p = 1.0 / 5.0 + z * p;
    p = 1.0 / 3.0 + z * p;
    let two_s = 2.0 * s;
    let ln_m = two_s + two_s * z * p;
    e * LN2_HI + (ln_m + e * LN2_LO)
}

/// `exp(x)` for `x` in `[-708, 709]` (clamped to it), to about one unit in the last
/// place: `x = k ln 2 + r`, `|r| <= ln 2 / 2`, the Taylor series of `exp(r)` to `r^13`,
/// scaled by `2^k` built in the exponent bits.
#[inline(always)]
pub fn exp_bounded(x: Real) -> Real {
    let x = x.clamp(-708.0, 709.0);
    let shifted = x * std::f64::consts::LOG2_E + ROUNDING_SHIFT;
    let k = shifted - ROUNDING_SHIFT;
    let k_bits = shifted.to_bits().wrapping_sub(ROUNDING_SHIFT.to_bits());
    let r = (x - k * LN2_HI) - k * LN2_LO;
    const INV_FACT: [Real; 14] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let mut p = INV_FACT[13];
    let mut n = 13;
    while n > 0 {
        n -= 1;
        p = INV_FACT[n] + r * p;
    }
    let scale = Real::from_bits(k_bits.wrapping_add(1023) << 52);
    p * scale
}

/// The closed-form Drucker–Prager return ([`DruckerPrager::return_map`]) of lane `l`:
/// from the trial principal logarithmic strains to the returned principal Kirchhoff
/// stresses (Pa), the branch (0 elastic, 1 cone, 2 apex) and the plastic multiplier
/// increment. Selects, no branches: inlined into a loop over lanes, it vectorises.
#[inline(always)]
pub(super) fn return_lane(e: [Real; 3], m: &MaterialLanes, l: usize) -> ([Real; 3], u8, Real) {
    let (k, mu) = (m.bulk[l], m.shear[l]);
    let (a_phi, a_psi, kappa) = (m.alpha_phi[l], m.alpha_psi[l], m.kappa[l]);
    let [e1, e2, e3] = e;
    let ev = e1 + e2 + e3;
    let hydro = k * ev - 2.0 * mu * ev / 3.0;
    let tr1 = hydro + 2.0 * mu * e1;
    let tr2 = hydro + 2.0 * mu * e2;
    let tr3 = hydro + 2.0 * mu * e3;
    let p_tr = (tr1 + tr2 + tr3) / 3.0;
    let (d1, d2, d3) = (tr1 - p_tr, tr2 - p_tr, tr3 - p_tr);
    let q_tr = (1.5 * (d1 * d1 + d2 * d2 + d3 * d3)).sqrt();
    let f_tr = q_tr + a_phi * p_tr - kappa;
    let scale = q_tr.max(p_tr.abs()).max(kappa).max(Real::MIN_POSITIVE);
    let elastic = f_tr <= YIELD_TOLERANCE * scale;
    let dgamma = f_tr / (3.0 * mu + k * a_phi * a_psi);
    let q = q_tr - 3.0 * mu * dgamma;
    let apex = !elastic & (q <= 0.0);
    let p_apex = if a_phi > 0.0 { kappa / a_phi } else { p_tr };
    let p_cone = p_tr - k * a_psi * dgamma;
    let ratio = q / q_tr;
    let ret = |t: Real| {
        if elastic {
            t
        } else if apex {
            p_apex
        } else {
            p_cone + (t - p_tr) * ratio
        }
    };
    let branch = if elastic {
        0
    } else if apex {
        2
    } else {
        1
    };
    (
        [ret(tr1), ret(tr2), ret(tr3)],
        branch,
        if elastic { 0.0 } else { dgamma },
    )
}

/// The principal values `exp(2 eps^e_A)` of `be_{n+1}` of lane `l` from its returned
/// principal Kirchhoff stresses `s` (the inverse of the Hencky law).
#[inline(always)]
pub(super) fn elastic_stretches(s: [Real; 3], m: &MaterialLanes, l: usize) -> [Real; 3] {
    let (k, mu) = (m.bulk[l], m.shear[l]);
    let p = (s[0] + s[1] + s[2]) / 3.0;
    let vol = p / (3.0 * k);
    [
        exp_bounded(2.0 * ((s[0] - p) / (2.0 * mu) + vol)),
        exp_bounded(2.0 * ((s[1] - p) / (2.0 * mu) + vol)),
        exp_bounded(2.0 * ((s[2] - p) / (2.0 * mu) + vol)),
    ]
}

/// The body of [`update`], for either instruction set.
#[inline(always)]
fn update_lanes(input: &PlanarInput, out: &mut PlanarOutput) {
    let [f11, f12, f21, f22, f33] = input.f;
    let [b11, b12, b22, b33] = input.be;

    // Elastic predictor be_tr = f be_n f^T (in-plane block, symmetrised, and zz).
    let mut t11 = [0.0; LANES];
    let mut t12 = [0.0; LANES];
    let mut t22 = [0.0; LANES];
    let mut t33 = [0.0; LANES];
    let mut det = [0.0; LANES];
    let mut finite = [false; LANES];
    for l in 0..LANES {
        let (g11, g12) = (
            f11[l] * b11[l] + f12[l] * b12[l],
            f11[l] * b12[l] + f12[l] * b22[l],
        );
        let (g21, g22) = (
            f21[l] * b11[l] + f22[l] * b12[l],
            f21[l] * b12[l] + f22[l] * b22[l],
        );
        t11[l] = g11 * f11[l] + g12 * f12[l];
        t22[l] = g21 * f21[l] + g22 * f22[l];
        t12[l] = 0.5 * ((g11 * f21[l] + g12 * f22[l]) + (g21 * f11[l] + g22 * f12[l]));
        t33[l] = f33[l] * b33[l] * f33[l];
        det[l] = (f11[l] * f22[l] - f12[l] * f21[l]) * f33[l];
        finite[l] = f11[l].is_finite()
            & f12[l].is_finite()
            & f21[l].is_finite()
            & f22[l].is_finite()
            & f33[l].is_finite()
            & b11[l].is_finite()
            & b12[l].is_finite()
            & b22[l].is_finite()
            & b33[l].is_finite();
    }

    // Closed-form spectral decomposition of the in-plane block: eigenvalues (larger
    // first) and the rotation (c, s) of their eigenvectors, from half-angle formulas on
    // whichever of cos, sin of the double angle is far from zero.
    let mut lam1 = [0.0; LANES];
    let mut lam2 = [0.0; LANES];
    let mut cos = [0.0; LANES];
    let mut sin = [0.0; LANES];
    for l in 0..LANES {
        let mean = 0.5 * (t11[l] + t22[l]);
        let half_diff = 0.5 * (t11[l] - t22[l]);
        let radius = (half_diff * half_diff + t12[l] * t12[l]).sqrt();
        let (c2, s2) = (half_diff / radius, t12[l] / radius);
        let c_a = (0.5 * (1.0 + c2)).sqrt();
        let s_a = s2 / (2.0 * c_a);
        let s_b = (0.5 * (1.0 - c2)).sqrt().copysign(s2);
        let s_b = if s2 == 0.0 { 1.0 } else { s_b };
        let c_b = s2 / (2.0 * s_b);
        let zero = radius == 0.0;
        let first = c2 >= 0.0;
        cos[l] = if zero {
            1.0
        } else if first {
            c_a
        } else {
            c_b
        };
        sin[l] = if zero {
            0.0
        } else if first {
            s_a
        } else {
            s_b
        };
        lam1[l] = mean + radius;
        lam2[l] = mean - radius;
    }

    // Validity, and the trial principal logarithmic strains.
    let mut valid = [false; LANES];
    let mut e1 = [0.0; LANES];
    let mut e2 = [0.0; LANES];
    let mut e3 = [0.0; LANES];
    for l in 0..LANES {
        // lam2 <= lam1; each test is false for NaN (an overflow in be_tr).
        out.min_eigenvalue[l] = lam2[l].min(t33[l]);
        let ok = finite[l]
            & (det[l] > 0.0)
            & (lam2[l] >= Real::MIN_POSITIVE)
            & (t33[l] >= Real::MIN_POSITIVE)
            & (lam1[l] < Real::INFINITY)
            & (t33[l] < Real::INFINITY);
        valid[l] = ok;
        e1[l] = 0.5 * ln_positive(if ok { lam1[l] } else { 1.0 });
        e2[l] = 0.5 * ln_positive(if ok { lam2[l] } else { 1.0 });
        e3[l] = 0.5 * ln_positive(if ok { t33[l] } else { 1.0 });
    }

    // The closed-form Drucker–Prager return (DruckerPrager::return_map).
    let mut s1 = [0.0; LANES];
    let mut s2 = [0.0; LANES];
    let mut s3 = [0.0; LANES];
    let mut branch = [0u8; LANES];
    for l in 0..LANES {
        let ([t1, t2, t3], b, dgamma) = return_lane([e1[l], e2[l], e3[l]], &input.material, l);
        (s1[l], s2[l], s3[l]) = (t1, t2, t3);
        branch[l] = b;
        out.plastic_multiplier[l] = dgamma;
    }

    // tau and be_{n+1} recomposed on the trial eigenvectors (the apex state, isotropic,
    // without them; the elastic be_{n+1} is the trial state itself).
    for l in 0..LANES {
        let (c, s) = (cos[l], sin[l]);
        let (cc, ss, cs) = (c * c, s * s, c * s);
        let [x1, x2, x3] = elastic_stretches([s1[l], s2[l], s3[l]], &input.material, l);
        let (elastic, apex) = (branch[l] == 0, branch[l] == 2);
        out.tau[0][l] = if apex { s1[l] } else { cc * s1[l] + ss * s2[l] };
        out.tau[1][l] = if apex { 0.0 } else { cs * (s1[l] - s2[l]) };
        out.tau[2][l] = if apex { s1[l] } else { ss * s1[l] + cc * s2[l] };
        out.tau[3][l] = s3[l];
        let pick = |on_elastic: Real, on_apex: Real, on_cone: Real| {
            if elastic {
                on_elastic
            } else if apex {
                on_apex
            } else {
                on_cone
            }
        };
        out.be[0][l] = pick(t11[l], x1, cc * x1 + ss * x2);
        out.be[1][l] = pick(t12[l], 0.0, cs * (x1 - x2));
        out.be[2][l] = pick(t22[l], x1, ss * x1 + cc * x2);
        out.be[3][l] = pick(t33[l], x1, x3);
    }

    // P = (rho_n / rho_0) tau f^-T on the in-plane block, and det f.
    for l in 0..LANES {
        let det2 = f11[l] * f22[l] - f12[l] * f21[l];
        let (i11, i12, i21, i22) = (f22[l] / det2, -f21[l] / det2, -f12[l] / det2, f11[l] / det2);
        let (a, b, d) = (out.tau[0][l], out.tau[1][l], out.tau[2][l]);
        let scale = input.density_ratio[l];
        out.piola[0][l] = (a * i11 + b * i21) * scale;
        out.piola[1][l] = (a * i12 + b * i22) * scale;
        out.piola[2][l] = (b * i11 + d * i21) * scale;
        out.piola[3][l] = (b * i12 + d * i22) * scale;
        out.det[l] = det[l];
    }
    out.branch = branch;
    out.valid = valid;
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::material::{DruckerPragerMatch, MaterialParams};

    fn ulps(a: Real, b: Real) -> Real {
        (a - b).abs() / (b.abs() * Real::EPSILON)
    }

    #[test]
    fn logarithm_is_within_two_units_in_the_last_place() {
        let mut worst: Real = 0.0;
        let mut x: Real = 1e-300;
        while x < 1e300 {
            let r2 = std::f64::consts::SQRT_2;
            for y in [
                x,
                x * (1.0 + 1e-9),
                x * 1.3,
                x * r2 * (1.0 - 1e-15),
                x * r2,
                x * 1.5,
            ] {
                let want = y.ln();
                if want != 0.0 {
                    worst = worst.max(ulps(ln_positive(y), want));
                }
            }
            x *= 1.7;
        }
        // Near 1, where the strains live: the absolute error matters, relative to |ln x|.
        for k in 1..20_000 {
            let y = 1.0 + (k as Real - 10_000.0) * 1.3e-6;
            let want = y.ln();
            if want != 0.0 {
                worst = worst.max(ulps(ln_positive(y), want));
            }
        }
        assert!(worst <= 2.0, "ln: {worst} ulps");
        assert_eq!(ln_positive(1.0), 0.0);
    }

    /// Lanes of random states: small and large deformations of prior elastic states of
    /// several materials, with every branch, and three invalid lanes.
    fn random_input(seed: u64) -> (PlanarInput, Vec<DruckerPrager>) {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as Real) / ((1u64 << 53) as Real) * 2.0 - 1.0
        };
        let mut input = PlanarInput::default();
        let mut materials = Vec::new();
        for l in 0..LANES {
            let amp = [1e-5, 1e-3, 0.05, 0.3][l % 4];
            input.f[0][l] = 1.0 + amp * next();
            input.f[1][l] = amp * next();
            input.f[2][l] = amp * next();
            input.f[3][l] = 1.0 + amp * next();
            let (e, g) = (1e-3 * next(), 1e-3 * next());
            input.be[0][l] = 1.0 + e;
            input.be[1][l] = g;
            input.be[2][l] = 1.0 - e;
            input.be[3][l] = 1.0 + 1e-3 * next();
            input.density_ratio[l] = 1.0 + 0.1 * next();
            let m = random_material(l, &mut next);
            input.set_material(l, &m);
            materials.push(m);
        }
        input.f[0][5] = -1.0; // det f < 0
        input.be[2][6] = Real::NAN;
        input.f[0][7] = 1e200; // be_tr overflows
        (input, materials)
    }

    /// A cone of random friction and dilation for lane `l`, every match in turn, with
    /// cohesion in every third lane.
    pub(crate) fn random_material(l: usize, next: &mut impl FnMut() -> Real) -> DruckerPrager {
        DruckerPrager::new(MaterialParams {
            density: 2016.0,
            youngs_modulus: 20.16e6,
            poisson_ratio: 0.3,
            friction_angle: 30.0 + 10.0 * next(),
            dilation_angle: 5.0 * (1.0 + next()),
            cohesion: if l.is_multiple_of(3) { 2e3 } else { 0.0 },
            dp_match: DruckerPragerMatch::ALL[l % 4],
        })
        .unwrap()
    }

    /// Every output bit of `lane`.
    fn bits<const T: usize, const P: usize>(o: &LaneResults<T, P>, lane: usize) -> Vec<u64> {
        let mut v: Vec<u64> = Vec::new();
        for x in o.tau.iter().chain(&o.be).chain(&o.piola) {
            v.push(x[lane].to_bits());
        }
        v.extend([o.det[lane], o.plastic_multiplier[lane]].map(Real::to_bits));
        v
    }

    /// A lane update's copy compiled for an instruction set.
    pub(crate) type Copy<I, const T: usize, const P: usize> = unsafe fn(&I, &mut LaneResults<T, P>);

    /// Asserts that the AVX-512 and AVX2 copies, where the processor has their
    /// instructions, give the results of the baseline `lanes` bit for bit on the inputs
    /// of 500 seeds (whose lanes 5, 6 and 7 are invalid), every branch taken more than
    /// 50 times.
    #[cfg(target_arch = "x86_64")]
    pub(crate) fn assert_copies_agree<I, const T: usize, const P: usize>(
        lanes: fn(&I, &mut LaneResults<T, P>),
        avx512: Copy<I, T, P>,
        avx2: Copy<I, T, P>,
        input: impl Fn(u64) -> I,
    ) {
        let copies = [
            (
                "avx512f",
                std::arch::is_x86_feature_detected!("avx512f"),
                avx512,
            ),
            ("avx2", std::arch::is_x86_feature_detected!("avx2"), avx2),
        ];
        for (name, feature, copy) in copies {
            if !feature {
                continue;
            }
            let mut branches = [0usize; 3];
            for seed in 0..500 {
                let input = input(seed);
                let (mut a, mut b) = (LaneResults::default(), LaneResults::default());
                lanes(&input, &mut a);
                // SAFETY: the caller's `feature` says the processor has the copy's
                // instructions.
                unsafe { copy(&input, &mut b) };
                assert_eq!(a.valid, b.valid);
                assert_eq!(a.branch, b.branch);
                for l in (0..LANES).filter(|&l| a.valid[l]) {
                    branches[a.branch[l] as usize] += 1;
                    assert_eq!(bits(&a, l), bits(&b, l), "{name}: seed {seed}, lane {l}");
                }
                assert!(!a.valid[5] && !a.valid[6] && !a.valid[7]);
            }
            assert!(
                branches.iter().all(|&n| n > 50),
                "branches taken: {branches:?}"
            );
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn vector_and_scalar_paths_agree_bit_for_bit() {
        assert_copies_agree(update_lanes, update_avx512, update_avx2, |seed| {
            random_input(seed).0
        });
    }

    #[test]
    fn lanes_equal_the_general_update() {
        // Each valid lane against `DruckerPrager::update_general` in plane strain, which
        // shares no code with the lanes: nalgebra's products, the scalar closed-form
        // decomposition and return, the standard library's ln and exp. Every output is
        // compared: tau, be, the Piola stress `P = (rho_n/rho_0) tau f^-T` (in-plane
        // block, row by row), det f and the plastic multiplier.
        let mut branches = [0usize; 3];
        for seed in 0..200 {
            let (input, materials) = random_input(seed);
            let mut out = PlanarOutput::default();
            update(&input, &mut out);
            for l in (0..LANES).filter(|&l| out.valid[l]) {
                let [f11, f12, f21, f22, f33] = input.f.map(|x| x[l]);
                let f = Mat3::new(f11, f12, 0.0, f21, f22, 0.0, 0.0, 0.0, f33);
                let be = planar_tensor(&input.be, l);
                let mat = &materials[l];
                let general = mat.update_general(&f, &be, true).unwrap();
                let tau = general.kirchhoff_stress;
                let scale = tau.norm() + mat.kappa() + 1e-6 * 20e6;
                let close = |what: &str, got: &[Real], want: &[Real], scale: Real| {
                    for (g, w) in got.iter().zip(want) {
                        assert!(
                            (g - w).abs() <= 1e-9 * scale,
                            "seed {seed}, lane {l}, {what}: {got:?} vs {want:?}"
                        );
                    }
                };
                let entries = |m: &Mat3| [m[(0, 0)], m[(0, 1)], m[(1, 1)], m[(2, 2)]];
                close("tau", &out.tau.map(|x| x[l]), &entries(&tau), scale);
                let be_next = general.elastic_left_cauchy_green;
                close(
                    "be",
                    &out.be.map(|x| x[l]),
                    &entries(&be_next),
                    be_next.norm(),
                );
                let piola = tau * f.try_inverse().unwrap().transpose() * input.density_ratio[l];
                let rows = [piola[(0, 0)], piola[(0, 1)], piola[(1, 0)], piola[(1, 1)]];
                close("P", &out.piola.map(|x| x[l]), &rows, piola.norm() + scale);
                close("det f", &[out.det[l]], &[f.determinant()], 1.0);
                let dgamma = general.plastic_multiplier;
                close(
                    "plastic multiplier",
                    &[out.plastic_multiplier[l]],
                    &[dgamma],
                    1.0,
                );
                assert_eq!(out.return_branch(l), general.branch);
                branches[out.branch[l] as usize] += 1;
            }
        }
        assert!(
            branches.iter().all(|&n| n > 50),
            "branches taken: {branches:?}"
        );
    }

    #[test]
    fn exponential_is_within_two_units_in_the_last_place() {
        let mut worst: Real = 0.0;
        for k in -70_000..=70_000 {
            let x = k as Real * 1.0e-2 + 1e-7 * (k % 7) as Real;
            worst = worst.max(ulps(exp_bounded(x), x.exp()));
        }
        for k in -10_000..=10_000 {
            let x = k as Real * 1.7e-7;
            worst = worst.max(ulps(exp_bounded(x), x.exp()));
        }
        assert!(worst <= 2.0, "exp: {worst} ulps");
        assert_eq!(exp_bounded(0.0), 1.0);
    }
}
