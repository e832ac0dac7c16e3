//! The 3D material update for [`LANES`] particles at once.
//!
//! The same steps as [`DruckerPrager::update`] in 3D (physics.md, "Material"): the
//! elastic predictor `be_tr = f be_n f^T`, its spectral decomposition, the trial
//! principal logarithmic strains, the closed-form Drucker–Prager return, and the
//! recomposed `tau` and `be_{n+1}`; for the step also the first Piola stress
//! `P = (rho_n / rho_0) tau f^-T` and `det f`.
//!
//! The decomposition is that of [`super::eigen::closed_form`] without its trigonometric
//! functions. With `be_tr = mean 1 + p B` (`|B|^2 = 6`), the eigenvalues of `B` are the
//! roots of `x^3 - 3 x - det B = 0`, all in `[-2, 2]`. The most separated one (the
//! largest for `det B >= 0`, else the smallest; at least `sqrt(3)` from the others) is
//! `sign(det B) g(|det B| / 2)`, where `g(h)` in `[sqrt(3), 2]` is the largest root of
//! `x^3 - 3 x = 2 h`: a linear first guess and four Newton steps (the error falls from
//! below 0.014 to below 1e-16 by the third; the slope `3 x^2 - 3` is at least 6 there, so
//! the iteration is well conditioned and needs no branch). Its eigenvector is the
//! largest cross product of two rows of `B - x 1`, its eigenvalue the Rayleigh quotient,
//! and the other two come from the closed-form 2x2 problem in the orthogonal plane.
//!
//! Written, like [`super::planar`], as straight-line loops over lanes with selects
//! instead of branches and with the module's own logarithm and exponential, so that the
//! AVX-512, AVX2 and baseline copies compute the same operations in the same order and
//! give the same results bit for bit.

use super::planar::{elastic_stretches, ln_positive, return_lane, LaneResults, MaterialLanes};
use super::DruckerPrager;
use crate::math::{Mat3, Real, SymTensor};

pub use super::planar::LANES;

type Lanes = [Real; LANES];

/// The inputs of one call, one particle per lane.
#[derive(Debug, Clone, Copy)]
pub struct SpatialInput {
    /// Relative deformation gradient `f`, row by row: `f11, f12, f13, f21, ..., f33`.
    pub f: [Lanes; 9],
    /// Elastic left Cauchy–Green tensor `be_n`, by its symmetric entries in the order of
    /// [`SymTensor`]: `b11, b22, b33, b23, b13, b12`.
    pub be: [Lanes; 6],
    /// `rho_n / rho_0`, the factor of `P` (1 where only the material state is wanted).
    pub density_ratio: Lanes,
    /// The material constants.
    pub material: MaterialLanes,
}

impl Default for SpatialInput {
    /// The undeformed, stress-free state of an elastic material in every lane.
    fn default() -> Self {
        let (one, zero) = ([1.0; LANES], [0.0; LANES]);
        Self {
            f: [one, zero, zero, zero, one, zero, zero, zero, one],
            be: [one, one, one, zero, zero, zero],
            density_ratio: one,
            material: MaterialLanes::default(),
        }
    }
}

impl SpatialInput {
    /// Sets the state of `lane`: the deformation gradient `f` and `be_n` (its upper
    /// triangle; `be_n` is symmetric).
    #[inline]
    pub fn set_state(&mut self, lane: usize, f: &Mat3, be: &Mat3) {
        self.set_state_symmetric(lane, f, &SymTensor::from_upper(be));
    }

    /// Sets the state of `lane`, `be_n` given by its symmetric entries (the particles'
    /// storage).
    #[inline]
    pub fn set_state_symmetric(&mut self, lane: usize, f: &Mat3, be: &SymTensor) {
        for r in 0..3 {
            for c in 0..3 {
                self.f[3 * r + c][lane] = f[(r, c)];
            }
        }
        for (k, x) in be.0.into_iter().enumerate() {
            self.be[k][lane] = x;
        }
    }

    /// Sets the material constants of `lane`.
    #[inline]
    pub fn set_material(&mut self, lane: usize, m: &DruckerPrager) {
        self.material.set(lane, m);
    }
}

/// The results of one call: `tau` and `be` in the order of [`SymTensor`], the Piola
/// stress row by row.
pub type SpatialOutput = LaneResults<6, 9>;

/// The symmetric tensor of `lane` of six lane arrays in the order of [`SymTensor`].
#[inline]
fn symmetric(x: &[Lanes; 6], lane: usize) -> SymTensor {
    // Element by element: `map` with a closure is not always inlined here.
    SymTensor([
        x[0][lane], x[1][lane], x[2][lane], x[3][lane], x[4][lane], x[5][lane],
    ])
}

impl SpatialOutput {
    /// The Kirchhoff stress `tau_{n+1}` of `lane` (Pa), by its symmetric entries.
    #[inline]
    pub fn kirchhoff_stress_symmetric(&self, lane: usize) -> SymTensor {
        symmetric(&self.tau, lane)
    }

    /// `be_{n+1}` of `lane`, by its symmetric entries.
    #[inline]
    pub fn elastic_left_cauchy_green_symmetric(&self, lane: usize) -> SymTensor {
        symmetric(&self.be, lane)
    }

    /// The first Piola stress of `lane` (Pa).
    #[inline]
    pub fn piola_stress(&self, lane: usize) -> Mat3 {
        Mat3::from_fn(|r, c| self.piola[3 * r + c][lane])
    }
}

lane_copies!(
    /// The 3D update of every lane of `input` into `out`.
    SpatialInput,
    SpatialOutput
);

/// `sqrt(3)`, the root `g(0)`.
const SQRT_3: Real = 1.732_050_807_568_877_2;

/// The largest root `g(h)` of `x^3 - 3 x = 2 h` for `h` in `[0, 1]` (in `[sqrt(3), 2]`,
/// `2 cos(acos(h) / 3)`): the line through its end values, then four Newton steps.
#[inline(always)]
pub fn largest_cubic_root(h: Real) -> Real {
    let mut x = SQRT_3 + (2.0 - SQRT_3) * h;
    for _ in 0..4 {
        let x2 = x * x;
        x -= (x2 * x - 3.0 * x - 2.0 * h) / (3.0 * x2 - 3.0);
    }
    x
}

/// A 3-vector of one lane.
type V3 = [Real; 3];

#[inline(always)]
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline(always)]
fn dot(a: V3, b: V3) -> Real {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn scaled(a: V3, s: Real) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline(always)]
fn select(pick: bool, a: V3, b: V3) -> V3 {
    [
        if pick { a[0] } else { b[0] },
        if pick { a[1] } else { b[1] },
        if pick { a[2] } else { b[2] },
    ]
}

/// `m v` for the symmetric `m = [m11, m22, m33, m23, m13, m12]`.
#[inline(always)]
fn apply(m: &[Real; 6], v: V3) -> V3 {
    let [m11, m22, m33, m23, m13, m12] = *m;
    [
        m11 * v[0] + m12 * v[1] + m13 * v[2],
        m12 * v[0] + m22 * v[1] + m23 * v[2],
        m13 * v[0] + m23 * v[1] + m33 * v[2],
    ]
}

/// `sum_A g_A n_A (x) n_A` in the order of [`SymTensor`], the `n_A` the columns of `n`
/// (given as three vectors).
#[inline(always)]
fn compose(n: &[V3; 3], g: V3) -> [Real; 6] {
    let entry = |r: usize, c: usize| {
        n[0][r] * g[0] * n[0][c] + n[1][r] * g[1] * n[1][c] + n[2][r] * g[2] * n[2][c]
    };
    [
        entry(0, 0),
        entry(1, 1),
        entry(2, 2),
        entry(1, 2),
        entry(0, 2),
        entry(0, 1),
    ]
}

/// The closed-form spectral decomposition of one lane's symmetric `m` (in the order of
/// [`SymTensor`]; see the module's documentation): eigenvalues and unit eigenvectors,
/// the most separated pair first. Meaningless for non-finite input (the caller rejects
/// it).
#[inline(always)]
fn spectral(m: &[Real; 6]) -> (V3, [V3; 3]) {
    let [m11, m22, m33, m23, m13, m12] = *m;
    let mean = (m11 + m22 + m33) / 3.0;
    let a = [m11 - mean, m22 - mean, m33 - mean, m23, m13, m12];
    let norm2 =
        (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) + 2.0 * (m23 * m23 + m13 * m13 + m12 * m12);
    let p = (norm2 / 6.0).sqrt();
    let isotropic = p == 0.0;
    let inv = 1.0 / if isotropic { 1.0 } else { p };
    let (b11, b22, b33) = (a[0] * inv, a[1] * inv, a[2] * inv);
    let (b23, b13, b12) = (m23 * inv, m13 * inv, m12 * inv);
    let det = b11 * (b22 * b33 - b23 * b23) - b12 * (b12 * b33 - b23 * b13)
        + b13 * (b12 * b23 - b22 * b13);
    let h = (0.5 * det).clamp(-1.0, 1.0);
    let g = largest_cubic_root(h.abs());
    let root = if h >= 0.0 { g } else { -g };
    let rows = [
        [b11 - root, b12, b13],
        [b12, b22 - root, b23],
        [b13, b23, b33 - root],
    ];
    // The largest of the three cross products (the last of equals, as `max_by`).
    let c01 = cross(rows[0], rows[1]);
    let c02 = cross(rows[0], rows[2]);
    let c12 = cross(rows[1], rows[2]);
    let (n01, n02, n12) = (dot(c01, c01), dot(c02, c02), dot(c12, c12));
    let second = n02 >= n01;
    let (best, nbest) = (select(second, c02, c01), if second { n02 } else { n01 });
    let third = n12 >= nbest;
    let (v, nv) = (select(third, c12, best), if third { n12 } else { nbest });
    let v = scaled(v, 1.0 / nv.sqrt());
    // An orthonormal basis (u, w) of the plane orthogonal to v: v x e_k, k the axis of
    // v's smallest component in magnitude (the first of equals).
    let (x, y, z) = (v[0].abs(), v[1].abs(), v[2].abs());
    let k0 = (x <= y) & (x <= z);
    let k1 = !k0 & (y <= z);
    let u = if k0 {
        [0.0, v[2], -v[1]]
    } else if k1 {
        [-v[2], 0.0, v[0]]
    } else {
        [v[1], -v[0], 0.0]
    };
    let u = scaled(u, 1.0 / dot(u, u).sqrt());
    let w = cross(v, u);
    let (au, aw) = (apply(&a, u), apply(&a, w));
    // The 2x2 problem [[uau, uaw], [uaw, waw]] in closed form (eigen::symmetric_2x2).
    let (d11, d12, d22) = (dot(u, au), 0.5 * (dot(u, aw) + dot(w, au)), dot(w, aw));
    let mid = 0.5 * (d11 + d22);
    let half_diff = 0.5 * (d11 - d22);
    let radius = (half_diff * half_diff + d12 * d12).sqrt();
    let safe = if radius == 0.0 { 1.0 } else { radius };
    let (c2, s2) = (half_diff / safe, d12 / safe);
    let c_a = (0.5 * (1.0 + c2)).sqrt();
    let s_a = s2 / (2.0 * c_a);
    let s_b = (0.5 * (1.0 - c2)).sqrt().copysign(s2);
    let s_b = if s2 == 0.0 { 1.0 } else { s_b };
    let c_b = s2 / (2.0 * s_b);
    let first = c2 >= 0.0;
    let (c, s) = if radius == 0.0 {
        (1.0, 0.0)
    } else if first {
        (c_a, s_a)
    } else {
        (c_b, s_b)
    };
    let e2 = [
        u[0] * c + w[0] * s,
        u[1] * c + w[1] * s,
        u[2] * c + w[2] * s,
    ];
    let e3 = [
        w[0] * c - u[0] * s,
        w[1] * c - u[1] * s,
        w[2] * c - u[2] * s,
    ];
    let values = [
        mean + dot(v, apply(&a, v)),
        mean + (mid + radius),
        mean + (mid - radius),
    ];
    let pick = |on_isotropic: Real, x: Real| if isotropic { on_isotropic } else { x };
    (
        [
            pick(mean, values[0]),
            pick(mean, values[1]),
            pick(mean, values[2]),
        ],
        [
            [pick(1.0, v[0]), pick(0.0, v[1]), pick(0.0, v[2])],
            [pick(0.0, e2[0]), pick(1.0, e2[1]), pick(0.0, e2[2])],
            [pick(0.0, e3[0]), pick(0.0, e3[1]), pick(1.0, e3[2])],
        ],
    )
}

/// The body of [`update`], for either instruction set.
#[inline(always)]
fn update_lanes(input: &SpatialInput, out: &mut SpatialOutput) {
    let f = &input.f;
    let bn = &input.be;

    // Elastic predictor be_tr = f be_n f^T (symmetric by construction: the upper
    // triangle), the cofactors of f and det f.
    let mut trial = [[0.0; LANES]; 6];
    let mut cof = [[0.0; LANES]; 9];
    let mut det = [0.0; LANES];
    let mut finite = [false; LANES];
    for l in 0..LANES {
        let b = [bn[0][l], bn[1][l], bn[2][l], bn[3][l], bn[4][l], bn[5][l]];
        let rows = [
            [f[0][l], f[1][l], f[2][l]],
            [f[3][l], f[4][l], f[5][l]],
            [f[6][l], f[7][l], f[8][l]],
        ];
        // g = f be_n (row r of g is be_n applied to row r of f, be_n being symmetric).
        let g = [apply(&b, rows[0]), apply(&b, rows[1]), apply(&b, rows[2])];
        let t = [
            dot(g[0], rows[0]),
            dot(g[1], rows[1]),
            dot(g[2], rows[2]),
            dot(g[1], rows[2]),
            dot(g[0], rows[2]),
            dot(g[0], rows[1]),
        ];
        for k in 0..6 {
            trial[k][l] = t[k];
        }
        // cof(f): row r is the cross product of the other two rows.
        let c = [
            cross(rows[1], rows[2]),
            cross(rows[2], rows[0]),
            cross(rows[0], rows[1]),
        ];
        for r in 0..3 {
            for k in 0..3 {
                cof[3 * r + k][l] = c[r][k];
            }
        }
        det[l] = dot(rows[0], c[0]);
        let mut ok = true;
        for x in f {
            ok &= x[l].is_finite();
        }
        for x in bn {
            ok &= x[l].is_finite();
        }
        finite[l] = ok;
    }

    // Spectral decomposition, validity, the trial principal logarithmic strains and
    // the return.
    let mut vectors = [[[0.0; LANES]; 3]; 3];
    let mut valid = [false; LANES];
    let mut stress = [[0.0; LANES]; 3];
    let mut branch = [0u8; LANES];
    for l in 0..LANES {
        let t = [
            trial[0][l],
            trial[1][l],
            trial[2][l],
            trial[3][l],
            trial[4][l],
            trial[5][l],
        ];
        // A non-finite lane is decomposed as the identity, so that its garbage stays
        // out of the selects; it is marked invalid.
        let t = if finite[l] {
            t
        } else {
            [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
        };
        let (lam, n) = spectral(&t);
        let min = lam[0].min(lam[1]).min(lam[2]);
        let max = lam[0].max(lam[1]).max(lam[2]);
        out.min_eigenvalue[l] = min;
        // Each test is false for NaN (an overflow in be_tr).
        let ok = finite[l] & (det[l] > 0.0) & (min >= Real::MIN_POSITIVE) & (max < Real::INFINITY);
        valid[l] = ok;
        let e = [
            0.5 * ln_positive(if ok { lam[0] } else { 1.0 }),
            0.5 * ln_positive(if ok { lam[1] } else { 1.0 }),
            0.5 * ln_positive(if ok { lam[2] } else { 1.0 }),
        ];
        let (s, b, dgamma) = return_lane(e, &input.material, l);
        for a in 0..3 {
            stress[a][l] = s[a];
            for k in 0..3 {
                vectors[a][k][l] = n[a][k];
            }
        }
        branch[l] = b;
        out.plastic_multiplier[l] = dgamma;
    }

    // tau and be_{n+1} recomposed on the trial eigenvectors (the apex state, isotropic,
    // without them; the elastic be_{n+1} is the trial state itself), and
    // P = (rho_n / rho_0) tau cof(f) / det f.
    for l in 0..LANES {
        let column = |a: usize| [vectors[a][0][l], vectors[a][1][l], vectors[a][2][l]];
        let n = [column(0), column(1), column(2)];
        let s = [stress[0][l], stress[1][l], stress[2][l]];
        let x = elastic_stretches(s, &input.material, l);
        let (elastic, apex) = (branch[l] == 0, branch[l] == 2);
        let tau_cone = compose(&n, s);
        let be_cone = compose(&n, x);
        let iso = |d: Real| [d, d, d, 0.0, 0.0, 0.0];
        let tau = if apex { iso(s[0]) } else { tau_cone };
        for k in 0..6 {
            out.tau[k][l] = tau[k];
            out.be[k][l] = if elastic {
                trial[k][l]
            } else if apex {
                iso(x[0])[k]
            } else {
                be_cone[k]
            };
        }
        let scale = input.density_ratio[l] / det[l];
        let [t11, t22, t33, t23, t13, t12] = tau;
        let rows = [[t11, t12, t13], [t12, t22, t23], [t13, t23, t33]];
        for (r, row) in rows.into_iter().enumerate() {
            for c in 0..3 {
                let col = [cof[c][l], cof[3 + c][l], cof[6 + c][l]];
                out.piola[3 * r + c][l] = dot(row, col) * scale;
            }
        }
        out.det[l] = det[l];
    }
    out.branch = branch;
    out.valid = valid;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::eigen;
    #[cfg(target_arch = "x86_64")]
    use crate::material::planar::tests::assert_copies_agree;
    use crate::material::planar::tests::random_material;

    /// A fixed sequence of pseudo-random numbers in [-1, 1).
    fn generator(seed: u64) -> impl FnMut() -> Real {
        let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as Real) / ((1u64 << 53) as Real) * 2.0 - 1.0
        }
    }

    #[test]
    fn the_cubic_root_is_that_of_the_trigonometric_form() {
        let mut worst: Real = 0.0;
        for k in 0..=100_000 {
            let h = k as Real / 100_000.0;
            let want = 2.0 * (h.acos() / 3.0).cos();
            let got = largest_cubic_root(h);
            worst = worst.max((got - want).abs() / want);
            // The root itself: the cubic's residual at round-off.
            assert!(
                (got * got * got - 3.0 * got - 2.0 * h).abs() <= 1e-14,
                "h = {h}"
            );
        }
        assert!(worst <= 4.0 * Real::EPSILON, "relative error {worst:e}");
        assert_eq!(largest_cubic_root(1.0), 2.0);
    }

    /// Symmetric matrices that stress the decomposition: random ones, ones with a
    /// repeated pair (exactly and to within 1e-9), the identity scaled, diagonal ones
    /// with and without repeats, and rotations of near-identity states.
    fn hard_matrices() -> Vec<Mat3> {
        let mut next = generator(7);
        let mut out = Vec::new();
        for _ in 0..2000 {
            let m = Mat3::from_fn(|_, _| next());
            out.push(Mat3::identity() * 2.0 + (m + m.transpose()) * 0.5);
        }
        for k in 0..500 {
            let rot = *nalgebra::Rotation3::from_euler_angles(next() * 3.0, next() * 3.0, next())
                .matrix();
            let split = [0.0, 1e-12, 1e-9, 1e-4][k % 4];
            let (a, b) = (1.0 + 0.3 * next(), 1.0 + 0.3 * next());
            let d = Mat3::from_diagonal(&crate::math::Vec3::new(a, b, b + split));
            out.push(rot * d * rot.transpose());
            let d = Mat3::from_diagonal(&crate::math::Vec3::new(1.0, 1.0 + 1e-6 * next(), 1.0));
            out.push(rot * d * rot.transpose());
        }
        out.push(Mat3::identity());
        out.push(Mat3::identity() * 3.5);
        out.push(Mat3::from_diagonal(&crate::math::Vec3::new(1.0, 2.0, 3.0)));
        out.push(Mat3::from_diagonal(&crate::math::Vec3::new(2.0, 1.0, 1.0)));
        out.push(Mat3::from_diagonal(&crate::math::Vec3::new(1.0, 1.0, 2.0)));
        out.push(Mat3::new(1.0, 1e-300, 0.0, 1e-300, 1.0, 0.0, 0.0, 0.0, 1.0));
        out
    }

    #[test]
    fn the_decomposition_reassembles_the_matrix_with_orthonormal_vectors() {
        for m in hard_matrices() {
            let s = SymTensor::from_upper(&m).0;
            let (values, n) = spectral(&s);
            let back = compose(&n, values);
            let scale = m.norm();
            for k in 0..6 {
                assert!(
                    (back[k] - s[k]).abs() <= 8.0 * Real::EPSILON * scale,
                    "{m}: entry {k}: {} vs {}",
                    back[k],
                    s[k]
                );
            }
            for a in 0..3 {
                for b in 0..3 {
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((dot(n[a], n[b]) - want).abs() <= 8.0 * Real::EPSILON, "{m}");
                }
            }
            // The eigenvalues are nalgebra's, to round-off relative to the matrix.
            let mut got = values;
            got.sort_by(Real::total_cmp);
            let mut want: Vec<Real> = eigen::jacobi(&m).values.iter().copied().collect();
            want.sort_by(Real::total_cmp);
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).abs() <= 8.0 * Real::EPSILON * scale,
                    "{m}: {got:?} vs {want:?}"
                );
            }
        }
    }

    /// Lanes of random 3D states: small and large deformations of prior elastic states
    /// of several materials, with every branch, and three invalid lanes.
    fn random_input(seed: u64) -> (SpatialInput, Vec<DruckerPrager>) {
        let mut next = generator(seed);
        let mut input = SpatialInput::default();
        let mut materials = Vec::new();
        for l in 0..LANES {
            let amp = [1e-5, 1e-3, 0.05, 0.3][l % 4];
            let f = Mat3::identity() + Mat3::from_fn(|_, _| amp * next());
            let g = Mat3::from_fn(|_, _| 1e-3 * next());
            let be = Mat3::identity() + (g + g.transpose()) * 0.5;
            input.set_state(l, &f, &be);
            input.density_ratio[l] = 1.0 + 0.1 * next();
            let m = random_material(l, &mut next);
            input.set_material(l, &m);
            materials.push(m);
        }
        input.f[0][5] = -1.0; // det f < 0
        input.be[3][6] = Real::NAN;
        input.f[4][7] = 1e200; // be_tr overflows
        (input, materials)
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn vector_and_scalar_copies_agree_bit_for_bit() {
        assert_copies_agree(update_lanes, update_avx512, update_avx2, |seed| {
            random_input(seed).0
        });
    }

    #[test]
    fn lanes_equal_the_general_update() {
        // Each valid lane against the general path (the trigonometric closed form, the
        // standard library's ln and exp, nalgebra's products and inverse).
        for seed in 0..300 {
            let (input, materials) = random_input(seed);
            let mut out = SpatialOutput::default();
            update(&input, &mut out);
            for l in (0..LANES).filter(|&l| out.valid[l]) {
                let f = Mat3::from_fn(|r, c| input.f[3 * r + c][l]);
                let be = symmetric(&input.be, l).to_mat3();
                let mat = &materials[l];
                let general = mat.update_general(&f, &be, false).unwrap();
                let tau = general.kirchhoff_stress;
                let scale = tau.norm() + mat.kappa() + 1e-6 * 20e6;
                let got = out.kirchhoff_stress_symmetric(l).to_mat3();
                assert!(
                    (got - tau).norm() <= 1e-9 * scale,
                    "seed {seed}, lane {l}: {got} vs {tau}"
                );
                let be_new = out.elastic_left_cauchy_green_symmetric(l).to_mat3();
                assert!((be_new - general.elastic_left_cauchy_green).norm() <= 1e-12);
                let piola = tau * f.try_inverse().unwrap().transpose() * input.density_ratio[l];
                assert!((out.piola_stress(l) - piola).norm() <= 1e-9 * scale);
                assert!((out.det[l] - f.determinant()).abs() <= 1e-14);
                assert_eq!(out.return_branch(l), general.branch);
                assert!((out.plastic_multiplier[l] - general.plastic_multiplier).abs() <= 1e-12);
            }
            assert!(!out.valid[5] && !out.valid[6] && !out.valid[7]);
        }
    }
}
