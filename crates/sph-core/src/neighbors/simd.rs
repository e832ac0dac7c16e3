//! Vector paths chosen at run time, and the level that selects them ([`simd_level`]).
//!
//! - The kernel-gradient factors of a particle's in-support pairs for the 3D passes
//!   (which do not store them), eight pairs at a time with AVX-512: positions read with
//!   one masked 24-byte load a neighbour and transposed by permutes (the processor's
//!   gather instructions made a first version slower than the scalar loop).
//! - [`factors_from_squared_distances`]: the same factors from squared distances in a
//!   branch-free loop the compiler vectorises, in an AVX2 copy and the baseline one
//!   (the 2D partition's stored factors, and the 3D passes without AVX-512).
//! - The plane-strain material update (`material::planar`) has its own AVX-512 and AVX2
//!   copies, selected by the same level.
//!
//! Same results bit for bit at every level: the distances and the factors are the same
//! IEEE operations in the same order (no fused multiply-adds). The wheel is built for
//! baseline x86-64; the vector copies are compiled separately and taken only where the
//! processor has the instructions. `GRANUSPH_SIMD=0` turns them off, `GRANUSPH_SIMD=avx2`
//! caps them at AVX2 (for comparisons; results do not change).

use crate::kernel::{Kernel, WendlandC6};
use crate::math::{Real, VecD};
use std::sync::atomic::{AtomicU8, Ordering};

/// The widest vector instructions that the run-time dispatched paths use. Every level
/// gives the same results bit for bit: the copies compiled for each perform the same
/// IEEE operations in the same order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Baseline x86-64 (SSE2) or another architecture's baseline.
    Baseline = 0,
    /// AVX2: the kernel-gradient factor loop and the plane-strain material update, four
    /// lanes an instruction.
    Avx2 = 1,
    /// AVX-512F: the 3D kernel-gradient factors and the plane-strain material update,
    /// eight lanes an instruction.
    Avx512 = 2,
}

/// The level the paths use: the processor's, capped by `GRANUSPH_SIMD` (`0`: baseline,
/// `avx2`: at most AVX2, any other value: no cap; read once per process) and by
/// [`set_simd_cap`].
pub fn simd_level() -> SimdLevel {
    use std::sync::OnceLock;
    static DETECTED: OnceLock<SimdLevel> = OnceLock::new();
    let detected = *DETECTED.get_or_init(|| {
        let cap = match std::env::var("GRANUSPH_SIMD") {
            Ok(v) if v.trim() == "0" => SimdLevel::Baseline,
            Ok(v) if v.trim().eq_ignore_ascii_case("avx2") => SimdLevel::Avx2,
            _ => SimdLevel::Avx512,
        };
        detected().min(cap)
    });
    let cap = match CAP.load(Ordering::Relaxed) {
        0 => SimdLevel::Baseline,
        1 => SimdLevel::Avx2,
        _ => SimdLevel::Avx512,
    };
    detected.min(cap)
}

/// Whether the AVX-512 paths are taken ([`simd_level`] is [`SimdLevel::Avx512`]).
#[inline]
pub(crate) fn available() -> bool {
    simd_level() == SimdLevel::Avx512
}

static CAP: AtomicU8 = AtomicU8::new(SimdLevel::Avx512 as u8);

/// Caps the level of the run-time dispatched paths for the whole process (the default
/// cap is [`SimdLevel::Avx512`], that is none); results are the same at every level.
/// For benchmarks that compare the levels within one run.
pub fn set_simd_cap(cap: SimdLevel) {
    CAP.store(cap as u8, Ordering::Relaxed);
}

/// Turns the vector paths on (the default: the processor's widest, see [`simd_level`])
/// or off, for the whole process; results are the same either way.
pub fn set_simd_enabled(enabled: bool) {
    set_simd_cap(if enabled {
        SimdLevel::Avx512
    } else {
        SimdLevel::Baseline
    });
}

#[cfg(target_arch = "x86_64")]
fn detected() -> SimdLevel {
    // Each level includes the ones below it (the AVX-512 level runs the AVX2 factor
    // loop too).
    let avx2 = std::arch::is_x86_feature_detected!("avx2");
    if avx2 && std::arch::is_x86_feature_detected!("avx512f") {
        SimdLevel::Avx512
    } else if avx2 {
        SimdLevel::Avx2
    } else {
        SimdLevel::Baseline
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detected() -> SimdLevel {
    SimdLevel::Baseline
}

/// Replaces each in-support squared distance `r²` of `values` by the kernel-gradient
/// factor `F(sqrt(r²))` ([`WendlandC6::gradient_factor_inside`]): a loop without
/// branches that the compiler vectorises, in an AVX2 copy where the processor has AVX2
/// (four pairs an instruction) and the baseline copy otherwise (two). Lane-wise IEEE
/// operations: the same values bit for bit as one pair at a time, and as the AVX-512
/// paths.
#[inline]
pub(crate) fn factors_from_squared_distances(values: &mut [Real], kernel: &WendlandC6) {
    #[cfg(target_arch = "x86_64")]
    if simd_level() >= SimdLevel::Avx2 {
        // SAFETY: `simd_level` checked that the processor has AVX2.
        unsafe { factors_avx2(values, kernel) };
        return;
    }
    factors_lanes(values, kernel);
}

#[inline(always)]
pub(crate) fn factors_lanes(values: &mut [Real], kernel: &WendlandC6) {
    for v in values.iter_mut() {
        *v = kernel.gradient_factor_inside(v.sqrt());
    }
}

/// [`factors_lanes`] compiled for AVX2 (not FMA, which would round differently).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn factors_avx2(values: &mut [Real], kernel: &WendlandC6) {
    factors_lanes(values, kernel);
}

/// The kernel's constants for the pair geometry.
#[derive(Clone, Copy)]
pub(crate) struct Support {
    /// `H^2` (m²): pairs strictly closer are inside.
    pub h2: Real,
    /// `1 / H`.
    pub inv_support: Real,
    /// The Wendland C6 gradient scale (see `WendlandC6`).
    pub gradient_scale: Real,
}

impl Support {
    /// The constants of `kernel`.
    pub(crate) fn of(kernel: &WendlandC6) -> Self {
        let h = kernel.support_radius();
        Self {
            h2: h * h,
            inv_support: kernel.inv_support(),
            gradient_scale: kernel.gradient_scale(),
        }
    }
}

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// `x_i - x_j` for eight neighbours `j` (indices into the positions at `base`), one
/// vector per axis.
///
/// # Safety
/// AVX-512F must be available; every `j` must index a position of the slice at `base`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn separations<const D: usize>(
    centre: &[__m512d; D],
    base: *const f64,
    j: [u32; 8],
) -> [__m512d; D] {
    if D == 2 {
        // SAFETY: each load reads the two coordinates of one position (the caller).
        let p = |l: usize| unsafe { _mm_loadu_pd(base.add(2 * j[l] as usize)) };
        let pair = |a: usize| _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(p(a)), p(a + 1));
        let lo = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(pair(0)), pair(2));
        let hi = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(pair(4)), pair(6));
        let even = _mm512_set_epi64(14, 12, 10, 8, 6, 4, 2, 0);
        let odd = _mm512_set_epi64(15, 13, 11, 9, 7, 5, 3, 1);
        let axis = [
            _mm512_permutex2var_pd(lo, even, hi),
            _mm512_permutex2var_pd(lo, odd, hi),
        ];
        std::array::from_fn(|d| _mm512_sub_pd(centre[d], axis[d]))
    } else {
        // SAFETY: each masked load reads the three coordinates of one position only.
        let p = |l: usize| unsafe {
            _mm512_castpd512_pd256(_mm512_maskz_loadu_pd(0b111, base.add(3 * j[l] as usize)))
        };
        // Two positions a vector: [x y z 0 | x y z 0].
        let two = |a: usize| _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(p(a)), p(a + 1));
        let (a01, a23, a45, a67) = (two(0), two(2), two(4), two(6));
        // [x0 x1 x2 x3 y0 y1 y2 y3] and [z0 z1 z2 z3 . . . .] from four positions.
        let xy = _mm512_set_epi64(13, 9, 5, 1, 12, 8, 4, 0);
        let zz = _mm512_set_epi64(14, 10, 6, 2, 14, 10, 6, 2);
        let (xy_lo, xy_hi) = (
            _mm512_permutex2var_pd(a01, xy, a23),
            _mm512_permutex2var_pd(a45, xy, a67),
        );
        let (z_lo, z_hi) = (
            _mm512_permutex2var_pd(a01, zz, a23),
            _mm512_permutex2var_pd(a45, zz, a67),
        );
        // Low 256 bits of each (0b01_00_01_00) or the high ones (0b11_10_11_10).
        let axis = [
            _mm512_shuffle_f64x2::<0b01_00_01_00>(xy_lo, xy_hi),
            _mm512_shuffle_f64x2::<0b11_10_11_10>(xy_lo, xy_hi),
            _mm512_shuffle_f64x2::<0b01_00_01_00>(z_lo, z_hi),
        ];
        std::array::from_fn(|d| _mm512_sub_pd(centre[d], axis[d]))
    }
}

/// `|x_ij|²`, the sum of squares in axis order (as nalgebra's `norm_squared`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn squared_norm<const D: usize>(dx: &[__m512d; D]) -> __m512d {
    let mut r2 = _mm512_mul_pd(dx[0], dx[0]);
    for d in dx.iter().skip(1) {
        r2 = _mm512_add_pd(r2, _mm512_mul_pd(*d, *d));
    }
    r2
}

/// The Wendland C6 gradient factor `F(r) = s u^4 u^2 u (1 + q (7 + 16 q))`, `u = 1 - q`,
/// `q = sqrt(r2) / H`: the scalar expression's operations in its order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn gradient_factor(r2: __m512d, support: Support) -> __m512d {
    let one = _mm512_set1_pd(1.0);
    let q = _mm512_mul_pd(_mm512_sqrt_pd(r2), _mm512_set1_pd(support.inv_support));
    let u = _mm512_sub_pd(one, q);
    let u2 = _mm512_mul_pd(u, u);
    let u4 = _mm512_mul_pd(u2, u2);
    let scale = _mm512_set1_pd(support.gradient_scale);
    let front = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(scale, u4), u2), u);
    let poly = _mm512_add_pd(
        one,
        _mm512_mul_pd(
            q,
            _mm512_add_pd(_mm512_set1_pd(7.0), _mm512_mul_pd(_mm512_set1_pd(16.0), q)),
        ),
    );
    _mm512_mul_pd(front, poly)
}

/// The lanes `c..c + m` of `slots` (the last, partial chunk repeats slot c past m).
#[inline]
fn lanes(slots: &[u32], c: usize, m: usize) -> [u32; 8] {
    std::array::from_fn(|l| slots[if l < m { c + l } else { c }])
}

/// `(1 << m) - 1` for m <= 8.
#[inline]
fn first(m: usize) -> u8 {
    if m >= 8 {
        0xff
    } else {
        (1u8 << m) - 1
    }
}

/// The kernel-gradient factors `F(|x_i - x_j|)` of the neighbours `index` (all inside
/// the support) of the particle at `xi`, into `out[..index.len()]`.
///
/// # Safety
/// AVX-512F must be available ([`available`]); D is 2 or 3; every index must be below
/// `to.len()`; `out` must point to at least `index.len()` writable elements (which
/// may be uninitialised).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn gradient_factors<const D: usize>(
    index: &[u32],
    xi: &VecD<D>,
    to: &[VecD<D>],
    support: Support,
    out: *mut Real,
) {
    const { assert!(std::mem::size_of::<VecD<D>>() == D * std::mem::size_of::<Real>()) };
    const { assert!(D == 2 || D == 3) };
    let n = index.len();
    let base = to.as_ptr() as *const f64;
    let centre: [__m512d; D] = std::array::from_fn(|d| _mm512_set1_pd(xi[d]));
    let mut c = 0;
    while c < n {
        let m = (n - c).min(8);
        // SAFETY: the neighbours' positions lie inside `to`; the store writes out[c..c+m].
        unsafe {
            let dx = separations::<D>(&centre, base, lanes(index, c, m));
            let f = gradient_factor(squared_norm(&dx), support);
            _mm512_mask_storeu_pd(out.add(c), first(m), f);
        }
        c += 8;
    }
}
