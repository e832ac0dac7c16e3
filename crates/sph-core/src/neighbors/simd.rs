//! The in-support partition of one particle's neighbour list (see [`super::active`]),
//! eight pairs at a time with AVX-512, chosen at run time.
//!
//! Same results bit for bit as the scalar loop: the distances, the comparison with the
//! support and the kernel-gradient factor are the same IEEE operations in the same
//! order (no fused multiply-adds), and the compress instructions keep the order of the
//! pairs on both sides of the partition. The wheel is built for baseline x86-64; this
//! path is compiled for AVX-512 separately and taken only where the processor has it.
//! `GRANUSPH_SIMD=0` turns it off (for comparisons; results do not change).

use crate::math::{Real, VecD};
use std::sync::atomic::{AtomicBool, Ordering};

/// Whether the AVX-512 partition is used: the processor supports it, `GRANUSPH_SIMD`
/// is not `0` and [`set_simd_enabled`] has not turned it off.
pub(crate) fn available() -> bool {
    use std::sync::OnceLock;
    static DETECTED: OnceLock<bool> = OnceLock::new();
    let detected = *DETECTED.get_or_init(|| {
        let wanted = std::env::var("GRANUSPH_SIMD").map_or(true, |v| v.trim() != "0");
        wanted && detected()
    });
    detected && ENABLED.load(Ordering::Relaxed)
}

static ENABLED: AtomicBool = AtomicBool::new(true);

/// Turns the AVX-512 paths on (the default, where the processor has AVX-512F) or off,
/// for the whole process; results are the same either way. For benchmarks that compare
/// the two within one run.
pub fn set_simd_enabled(enabled: bool) {
    ENABLED.store(enabled, Ordering::Relaxed);
}

#[cfg(target_arch = "x86_64")]
fn detected() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
}

#[cfg(not(target_arch = "x86_64"))]
fn detected() -> bool {
    false
}

/// The constants of the partition of one particle's list.
#[derive(Clone, Copy)]
pub(crate) struct Support {
    /// `H^2` (m²): pairs strictly closer are inside.
    pub h2: Real,
    /// `1 / H`.
    pub inv_support: Real,
    /// The Wendland C6 gradient scale (see `WendlandC6`).
    pub gradient_scale: Real,
}

/// Partitions `slots` (neighbour indices into `to`) of the particle at `xi`, in 2D:
/// the in-support neighbours move to the front in order, and with a non-empty
/// `factors` (as long as `slots`) their kernel-gradient factors are written alongside;
/// the outside ones go to `stash` in order. Returns (in-support count, outside count).
///
/// Positions are read with one 16-byte load a neighbour and transposed by two
/// permutes; the processor's gather instructions were slower than the scalar loop.
///
/// # Safety
/// AVX-512F must be available ([`available`]); every index in `slots` must be below
/// `to.len()`; `stash` must hold at least `slots.len() + 8` elements; `factors` must
/// be empty or as long as `slots`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn partition_2d(
    slots: &mut [u32],
    factors: &mut [Real],
    xi: &VecD<2>,
    to: &[VecD<2>],
    support: Support,
    stash: *mut u32,
) -> (usize, usize) {
    use std::arch::x86_64::*;
    const { assert!(std::mem::size_of::<VecD<2>>() == 2 * std::mem::size_of::<Real>()) };
    let n = slots.len();
    let cache = !factors.is_empty();
    let base = to.as_ptr() as *const f64;
    let h2 = _mm512_set1_pd(support.h2);
    let inv = _mm512_set1_pd(support.inv_support);
    let scale = _mm512_set1_pd(support.gradient_scale);
    let one = _mm512_set1_pd(1.0);
    let seven = _mm512_set1_pd(7.0);
    let sixteen = _mm512_set1_pd(16.0);
    let (cx, cy) = (_mm512_set1_pd(xi[0]), _mm512_set1_pd(xi[1]));
    let even = _mm512_set_epi64(14, 12, 10, 8, 6, 4, 2, 0);
    let odd = _mm512_set_epi64(15, 13, 11, 9, 7, 5, 3, 1);
    let (mut k, mut outside) = (0usize, 0usize);
    let mut c = 0;
    while c < n {
        let m = (n - c).min(8);
        let full = m == 8;
        let valid: __mmask8 = if full { 0xff } else { (1u8 << m) - 1 };
        // SAFETY (all below): AVX-512F is available (the caller); loads read the slots
        // c..c + m and their neighbours' positions, inside `to` (lanes past the end of
        // a partial chunk repeat the first neighbour and are masked off); stores stay
        // inside the slices (see each).
        let index = unsafe {
            _mm512_castsi512_si256(_mm512_maskz_loadu_epi32(
                valid as __mmask16,
                slots.as_ptr().add(c) as *const i32,
            ))
        };
        let p = |l: usize| unsafe {
            let j = *slots.get_unchecked(if l < m { c + l } else { c });
            _mm_loadu_pd(base.add(2 * j as usize))
        };
        let pair = |a: usize| _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(p(a)), p(a + 1));
        let lo = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(pair(0)), pair(2));
        let hi = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(pair(4)), pair(6));
        // x_ij = x_i - x_j, r² = dx² + dy², as the scalar loop.
        let dx = _mm512_sub_pd(cx, _mm512_permutex2var_pd(lo, even, hi));
        let dy = _mm512_sub_pd(cy, _mm512_permutex2var_pd(lo, odd, hi));
        let r2 = _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy));
        let inside: __mmask8 = _mm512_mask_cmp_pd_mask::<_CMP_LT_OQ>(valid, r2, h2);
        let out: __mmask8 = valid & !inside;
        let wide = _mm512_castsi256_si512(index);
        let (n_in, n_out) = (inside.count_ones() as usize, out.count_ones() as usize);
        // The in-support indices go to slots k.., k <= c: only slots already read. A
        // full chunk is compressed in a register and stored whole (the lanes past the
        // in-support ones land on slots [k + n_in, k + 8) within the chunk, rewritten
        // later); the last, partial chunk is stored under its mask.
        unsafe {
            if full {
                let packed =
                    _mm512_castsi512_si256(_mm512_maskz_compress_epi32(inside as __mmask16, wide));
                _mm256_storeu_si256(slots.as_mut_ptr().add(k) as *mut __m256i, packed);
                let rest =
                    _mm512_castsi512_si256(_mm512_maskz_compress_epi32(out as __mmask16, wide));
                _mm256_storeu_si256(stash.add(outside) as *mut __m256i, rest);
            } else {
                _mm512_mask_compressstoreu_epi32(
                    slots.as_mut_ptr().add(k) as *mut i32,
                    inside as __mmask16,
                    wide,
                );
                _mm512_mask_compressstoreu_epi32(
                    stash.add(outside) as *mut i32,
                    out as __mmask16,
                    wide,
                );
            }
        }
        if cache {
            // The in-support r² wait in the factors' slots k..; the factors are computed
            // below over exactly the in-support pairs (a third fewer square roots).
            unsafe {
                if full {
                    let packed = _mm512_maskz_compress_pd(inside, r2);
                    _mm512_storeu_pd(factors.as_mut_ptr().add(k), packed);
                } else {
                    _mm512_mask_compressstoreu_pd(factors.as_mut_ptr().add(k), inside, r2)
                }
            };
        }
        k += n_in;
        outside += n_out;
        c += 8;
    }
    if cache {
        let mut c = 0;
        while c < k {
            let m = (k - c).min(8);
            let valid: __mmask8 = if m == 8 { 0xff } else { (1u8 << m) - 1 };
            // SAFETY: the slots c..c + m of `factors`, c + m <= k <= factors.len().
            let r2 = unsafe { _mm512_maskz_loadu_pd(valid, factors.as_ptr().add(c)) };
            // F(r) = s u^4 u^2 u (1 + q (7 + 16 q)), u = 1 - q, q = r / H: the scalar
            // expression's operations in its order.
            let q = _mm512_mul_pd(_mm512_sqrt_pd(r2), inv);
            let u = _mm512_sub_pd(one, q);
            let u2 = _mm512_mul_pd(u, u);
            let u4 = _mm512_mul_pd(u2, u2);
            let front = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(scale, u4), u2), u);
            let poly = _mm512_add_pd(
                one,
                _mm512_mul_pd(q, _mm512_add_pd(seven, _mm512_mul_pd(sixteen, q))),
            );
            let f = _mm512_mul_pd(front, poly);
            unsafe { _mm512_mask_storeu_pd(factors.as_mut_ptr().add(c), valid, f) };
            c += 8;
        }
    }
    (k, outside)
}
