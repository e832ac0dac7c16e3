//! The 2D sediment-pair sums of the deformation-gradient and momentum passes, with the
//! kernel-gradient factors the start-of-step partition stored (2D always stores them).
//!
//! Each pair's weighted gradient is `g_ij = (d F_ij) V_j`, `d = x_i - x_j`. The sums:
//! - deformation: `sum_j (du_j - du_i) (x) g_ij` (column-major 2x2);
//! - momentum: `sum_j (P_i + P_j) g_ij`, each pair's term `t_a = (P_i + P_j)_a0 g_0 +
//!   (P_i + P_j)_a1 g_1` added to the sum in the list's order.
//!
//! The baseline copies run the pairs one after another in scalar operations. The AVX2
//! copies hold one pair's four tensor entries in the four lanes of a register: the pair's
//! separation `d` is formed once and spread as `[d_0, d_0, d_1, d_1]` (the compiler
//! subtracts in 128 bits and spreads with one `vpermpd`), so that `g` comes out as `[g_0,
//! g_0, g_1, g_1]`; the deformation term is one product of `[du_0, du_1, du_0, du_1]`
//! (`du = du_j - du_i`) by it, and the momentum term one product of the column-major
//! `P_i + P_j` by it followed by one addition of the register's two halves, once a pair.
//! Each lane performs the same IEEE operations in the same order as the baseline (no
//! FMA), so the two copies give the same results bit for bit, and the same as the
//! pair-by-pair nalgebra expressions they replaced in `Simulation` (a test below
//! compares them).

use crate::math::Real;

/// The data the 2D pair sums gather by neighbour index: positions (2 numbers a
/// particle, flat), volumes, and the pairs' neighbours with their stored factors.
#[derive(Clone, Copy)]
pub(crate) struct Planar<'a> {
    pub index: &'a [u32],
    pub factor: &'a [Real],
    pub position: &'a [Real],
    pub volume: &'a [Real],
}

impl Planar<'_> {
    /// `g_ij` of neighbour `j` with factor `f`, in the baseline's operations.
    ///
    /// # Safety
    /// `j` inside `position` and `volume`.
    #[inline(always)]
    unsafe fn weight(&self, xi: &[Real; 2], f: Real, j: usize) -> [Real; 2] {
        // SAFETY: as the caller promised.
        unsafe {
            let v = *self.volume.get_unchecked(j);
            let x = self.position.as_ptr().add(2 * j);
            [((xi[0] - *x) * f) * v, ((xi[1] - *x.add(1)) * f) * v]
        }
    }
}

/// `sum_j (du_j - du_i) (x) g_ij`, column-major, over `pairs` of the particle at `xi`
/// with displacement `dui`, the neighbours' displacements in `displacement` (2 numbers a
/// particle).
///
/// # Safety
/// Every index `j` below the number of particles in `position` (2 numbers a particle),
/// `volume` and `displacement`; `wide` only where the processor has AVX2.
#[inline(always)]
pub(crate) unsafe fn deformation(
    wide: bool,
    xi: [Real; 2],
    dui: [Real; 2],
    pairs: Planar<'_>,
    displacement: &[Real],
) -> [Real; 4] {
    assert_eq!(pairs.index.len(), pairs.factor.len(), "one factor a pair");
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: as the caller promised.
        return unsafe { avx2::deformation(xi, dui, pairs, displacement) };
    }
    let _ = wide;
    let mut acc = [0.0; 4];
    for (&j, &f) in pairs.index.iter().zip(pairs.factor) {
        let j = j as usize;
        // SAFETY: as the caller promised.
        let (g, du) = unsafe {
            let du = displacement.as_ptr().add(2 * j);
            (pairs.weight(&xi, f, j), [*du - dui[0], *du.add(1) - dui[1]])
        };
        for b in 0..2 {
            for a in 0..2 {
                acc[a + 2 * b] += du[a] * g[b];
            }
        }
    }
    acc
}

/// `sum_j (P_i + P_j) g_ij` over `pairs` of the particle at `xi` with stress `pi`
/// (column-major), the neighbours' stresses in `piola` (4 numbers a particle,
/// column-major).
///
/// # Safety
/// As [`deformation`], with `piola` (4 numbers a particle) in place of `displacement`.
#[inline(always)]
pub(crate) unsafe fn momentum(
    wide: bool,
    xi: [Real; 2],
    pi: [Real; 4],
    pairs: Planar<'_>,
    piola: &[Real],
) -> [Real; 2] {
    assert_eq!(pairs.index.len(), pairs.factor.len(), "one factor a pair");
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: as the caller promised.
        return unsafe { avx2::momentum(xi, pi, pairs, piola) };
    }
    let _ = wide;
    let mut sum = [0.0; 2];
    for (&j, &f) in pairs.index.iter().zip(pairs.factor) {
        let j = j as usize;
        // SAFETY: as the caller promised.
        let (g, p) = unsafe { (pairs.weight(&xi, f, j), piola.as_ptr().add(4 * j)) };
        for (a, s) in sum.iter_mut().enumerate() {
            // SAFETY: as above.
            let (p0, p1) = unsafe { (*p.add(a), *p.add(a + 2)) };
            *s += (pi[a] + p0) * g[0] + (pi[a + 2] + p1) * g[1];
        }
    }
    sum
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Planar, Real};
    use std::arch::x86_64::*;

    /// The two numbers at `p` in both halves of a register (`p` need not be aligned).
    ///
    /// # Safety
    /// AVX2; two numbers readable at `p`.
    #[inline(always)]
    unsafe fn both_halves(p: *const Real) -> __m256d {
        // SAFETY: as the caller promised.
        unsafe {
            let v = _mm_loadu_pd(p);
            _mm256_set_m128d(v, v)
        }
    }

    /// `[g_0, g_0, g_1, g_1]` of neighbour `j` with factor `f`: `(d F) V` lane by lane,
    /// as [`Planar::weight`], from `d = [d_0, d_1, d_0, d_1]` spread to `[d_0, d_0, d_1,
    /// d_1]`.
    ///
    /// # Safety
    /// AVX2; as [`Planar::weight`].
    #[inline(always)]
    unsafe fn weight(pairs: &Planar<'_>, xi: __m256d, f: &Real, j: usize) -> __m256d {
        // SAFETY: as the caller promised.
        unsafe {
            let xj = both_halves(pairs.position.as_ptr().add(2 * j));
            let d = _mm256_permute_pd::<0b1100>(_mm256_sub_pd(xi, xj));
            let f = _mm256_broadcast_sd(f);
            let v = _mm256_broadcast_sd(pairs.volume.get_unchecked(j));
            _mm256_mul_pd(_mm256_mul_pd(d, f), v)
        }
    }

    /// [`super::deformation`]'s AVX2 copy.
    ///
    /// # Safety
    /// AVX2; as [`super::deformation`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn deformation(
        xi: [Real; 2],
        dui: [Real; 2],
        pairs: Planar<'_>,
        displacement: &[Real],
    ) -> [Real; 4] {
        let x = _mm256_setr_pd(xi[0], xi[1], xi[0], xi[1]);
        let du_i = _mm256_setr_pd(dui[0], dui[1], dui[0], dui[1]);
        let mut acc = _mm256_setzero_pd();
        for (&j, f) in pairs.index.iter().zip(pairs.factor) {
            let j = j as usize;
            // SAFETY: as the caller promised.
            unsafe {
                let g = weight(&pairs, x, f, j);
                let du_j = both_halves(displacement.as_ptr().add(2 * j));
                acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_sub_pd(du_j, du_i), g));
            }
        }
        let mut out = [0.0; 4];
        // SAFETY: four numbers.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), acc) };
        out
    }

    /// [`super::momentum`]'s AVX2 copy.
    ///
    /// # Safety
    /// AVX2; as [`super::deformation`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn momentum(
        xi: [Real; 2],
        pi: [Real; 4],
        pairs: Planar<'_>,
        piola: &[Real],
    ) -> [Real; 2] {
        let x = _mm256_setr_pd(xi[0], xi[1], xi[0], xi[1]);
        // SAFETY: four numbers.
        let p_i = unsafe { _mm256_loadu_pd(pi.as_ptr()) };
        let mut sum = _mm_setzero_pd();
        for (&j, f) in pairs.index.iter().zip(pairs.factor) {
            let j = j as usize;
            // SAFETY: as the caller promised.
            unsafe {
                let g = weight(&pairs, x, f, j);
                let p_j = _mm256_loadu_pd(piola.as_ptr().add(4 * j));
                let t = _mm256_mul_pd(_mm256_add_pd(p_i, p_j), g);
                let term = _mm_add_pd(_mm256_castpd256_pd128(t), _mm256_extractf128_pd::<1>(t));
                sum = _mm_add_pd(sum, term);
            }
        }
        let mut out = [0.0; 2];
        // SAFETY: two numbers.
        unsafe { _mm_storeu_pd(out.as_mut_ptr(), sum) };
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{MatD, VecD};

    /// A small deterministic generator (xorshift), numbers in [-1, 1).
    fn numbers(seed: u64, n: usize) -> Vec<Real> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as Real / (1u64 << 52) as Real - 1.0
            })
            .collect()
    }

    fn wide() -> bool {
        crate::neighbors::simd::processor_has_avx2()
    }

    /// The sums as `Simulation` formed them pair by pair before this module, in nalgebra:
    /// `sum += (P_i + P_j) ((d F) V_j)` and `grad += (du_j - du_i) ((d F) V_j)^T`.
    fn nalgebra_sums(
        xi: [Real; 2],
        dui: [Real; 2],
        pi: [Real; 4],
        pairs: Planar<'_>,
        displacement: &[Real],
        piola: &[Real],
    ) -> ([Real; 4], [Real; 2]) {
        let vec = |v: &[Real], j: usize| VecD::<2>::new(v[2 * j], v[2 * j + 1]);
        let (x, du_i) = (VecD::<2>::new(xi[0], xi[1]), VecD::<2>::new(dui[0], dui[1]));
        let p_i = MatD::<2>::from_column_slice(&pi);
        let (mut grad, mut sum) = (MatD::<2>::zeros(), VecD::<2>::zeros());
        for (&j, &f) in pairs.index.iter().zip(pairs.factor) {
            let j = j as usize;
            let gw = (x - vec(pairs.position, j)) * f * pairs.volume[j];
            grad += (vec(displacement, j) - du_i) * gw.transpose();
            sum += (p_i + MatD::<2>::from_column_slice(&piola[4 * j..4 * j + 4])) * gw;
        }
        (
            std::array::from_fn(|c| grad.as_slice()[c]),
            [sum[0], sum[1]],
        )
    }

    /// Both copies against each other and against the nalgebra expressions, bit for bit,
    /// on lists of every length from 0 to 59, with neighbours on the particle's axes
    /// (zero separations), zero factors and repeated neighbours among them.
    #[test]
    fn both_copies_give_the_nalgebra_sums_bit_for_bit() {
        let n = 64;
        let mut position = numbers(1, 2 * n);
        // Neighbours 0 to 3 share a coordinate with the particle at `xi`.
        let xi = [0.3, -0.2];
        for j in 0..4 {
            position[2 * j + j % 2] = xi[j % 2];
        }
        let volume: Vec<Real> = numbers(2, n).iter().map(|v| 1.0 + v.abs()).collect();
        let displacement = numbers(3, 2 * n);
        let piola = numbers(4, 4 * n);
        let (dui, pi) = ([0.01, 0.02], [1.0, -0.5, 0.25, 2.0]);
        let bits = |v: &[Real]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for len in 0..60 {
            let index: Vec<u32> = (0..len).map(|k| ((7 * k + 3) % n) as u32).collect();
            let mut factor = numbers(5 + len as u64, len);
            if len > 5 {
                factor[5] = 0.0;
            }
            let pairs = Planar {
                index: &index,
                factor: &factor,
                position: &position,
                volume: &volume,
            };
            let (grad, sum) = nalgebra_sums(xi, dui, pi, pairs, &displacement, &piola);
            for copy in [false, wide()] {
                // SAFETY: every index below n; `wide` only with AVX2; a factor a pair.
                let (f, m) = unsafe {
                    (
                        deformation(copy, xi, dui, pairs, &displacement),
                        momentum(copy, xi, pi, pairs, &piola),
                    )
                };
                assert_eq!(
                    bits(&f),
                    bits(&grad),
                    "deformation, {len} pairs, wide {copy}"
                );
                assert_eq!(bits(&m), bits(&sum), "momentum, {len} pairs, wide {copy}");
            }
        }
    }
}
