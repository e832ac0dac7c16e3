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
//! separation is loaded once as `[d_0, d_1, d_0, d_1]` and turned into `[g_0, g_0, g_1,
//! g_1]` by a shuffle inside each 128-bit half, so that a pair costs a handful of
//! instructions and no horizontal additions but the momentum's last one. Each lane
//! performs the same IEEE operations in the same order as the baseline (no FMA), so the
//! two copies give the same results bit for bit.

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
    /// `g_ij` of pair `k` (neighbour `j`) in the baseline's operations.
    ///
    /// # Safety
    /// `k < index.len()`, `j = index[k]` inside `position` and `volume`.
    #[inline(always)]
    unsafe fn weight(&self, xi: &[Real; 2], k: usize, j: usize) -> [Real; 2] {
        // SAFETY: as the caller promised.
        unsafe {
            let f = *self.factor.get_unchecked(k);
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
/// A factor a pair; every index `j` below the number of particles in `position` (2 a
/// particle), `volume` and `displacement`; `wide` only where the processor has AVX2.
#[inline(always)]
pub(crate) unsafe fn deformation(
    wide: bool,
    xi: [Real; 2],
    dui: [Real; 2],
    pairs: Planar<'_>,
    displacement: &[Real],
) -> [Real; 4] {
    debug_assert_eq!(pairs.index.len(), pairs.factor.len(), "one factor a pair");
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: as the caller promised.
        return unsafe { avx2::deformation(xi, dui, pairs, displacement) };
    }
    let _ = wide;
    let mut acc = [0.0; 4];
    for (k, &j) in pairs.index.iter().enumerate() {
        let j = j as usize;
        // SAFETY: as the caller promised.
        let (g, du) = unsafe {
            let du = displacement.as_ptr().add(2 * j);
            (pairs.weight(&xi, k, j), [*du - dui[0], *du.add(1) - dui[1]])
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
    debug_assert_eq!(pairs.index.len(), pairs.factor.len(), "one factor a pair");
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: as the caller promised.
        return unsafe { avx2::momentum(xi, pi, pairs, piola) };
    }
    let _ = wide;
    let mut sum = [0.0; 2];
    for (k, &j) in pairs.index.iter().enumerate() {
        let j = j as usize;
        // SAFETY: as the caller promised.
        let (g, p) = unsafe { (pairs.weight(&xi, k, j), piola.as_ptr().add(4 * j)) };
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

    /// `[d_0, d_1, d_0, d_1]` → `[g_0, g_0, g_1, g_1]` for pair `k` (neighbour `j`):
    /// `(d F) V` lane by lane, as [`Planar::weight`].
    ///
    /// # Safety
    /// AVX2; as [`Planar::weight`].
    #[inline(always)]
    unsafe fn weight(pairs: &Planar<'_>, xi: __m256d, k: usize, j: usize) -> __m256d {
        // SAFETY: as the caller promised.
        unsafe {
            let xj = _mm256_broadcast_pd(&*(pairs.position.as_ptr().add(2 * j) as *const __m128d));
            let d = _mm256_permute_pd::<0b1100>(_mm256_sub_pd(xi, xj));
            let f = _mm256_broadcast_sd(pairs.factor.get_unchecked(k));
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
        for (k, &j) in pairs.index.iter().enumerate() {
            let j = j as usize;
            // SAFETY: as the caller promised.
            unsafe {
                let g = weight(&pairs, x, k, j);
                let du_j =
                    _mm256_broadcast_pd(&*(displacement.as_ptr().add(2 * j) as *const __m128d));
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
        for (k, &j) in pairs.index.iter().enumerate() {
            let j = j as usize;
            // SAFETY: as the caller promised.
            unsafe {
                let g = weight(&pairs, x, k, j);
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

    #[test]
    fn the_avx2_copies_give_the_baseline_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let n = 64;
        let position = numbers(1, 2 * n);
        let volume: Vec<Real> = numbers(2, n).iter().map(|v| 1.0 + v.abs()).collect();
        let displacement = numbers(3, 2 * n);
        let piola = numbers(4, 4 * n);
        for len in 0..60 {
            let index: Vec<u32> = (0..len).map(|k| ((7 * k + 3) % n) as u32).collect();
            let factor = numbers(5 + len as u64, len);
            let pairs = Planar {
                index: &index,
                factor: &factor,
                position: &position,
                volume: &volume,
            };
            let (xi, dui, pi) = ([0.3, -0.2], [0.01, 0.02], [1.0, -0.5, 0.25, 2.0]);
            // SAFETY: every index below n; AVX2 checked above.
            let narrow = unsafe { deformation(false, xi, dui, pairs, &displacement) };
            let wide = unsafe { deformation(true, xi, dui, pairs, &displacement) };
            assert_eq!(
                narrow.map(Real::to_bits),
                wide.map(Real::to_bits),
                "{len} pairs"
            );
            // SAFETY: as above.
            let narrow = unsafe { momentum(false, xi, pi, pairs, &piola) };
            let wide = unsafe { momentum(true, xi, pi, pairs, &piola) };
            assert_eq!(
                narrow.map(Real::to_bits),
                wide.map(Real::to_bits),
                "{len} pairs"
            );
        }
    }

    #[test]
    fn the_sums_are_the_pair_formulas() {
        // Two neighbours, written out.
        let position = [0.0, 0.0, 1.0, 0.5, -0.5, 2.0];
        let volume = [1.0, 2.0, 0.5];
        let displacement = [0.1, 0.2, 0.3, -0.1, 0.0, 0.4];
        let piola = [1.0, 2.0, 3.0, 4.0, 0.5, 0.0, 0.0, 0.5, -1.0, 1.0, 2.0, -2.0];
        let index = [1u32, 2];
        let factor = [-2.0, -3.0];
        let pairs = Planar {
            index: &index,
            factor: &factor,
            position: &position,
            volume: &volume,
        };
        let (xi, dui, pi) = ([0.0, 0.0], [0.1, 0.2], [1.0, 2.0, 3.0, 4.0]);
        // g_1 = (d F) V = ((-1, -0.5) -2) 2 = (4, 2); g_2 = ((0.5, -2) -3) 0.5 = (-0.75, 3).
        let g = [[4.0, 2.0], [-0.75, 3.0]];
        let du = [[0.2, -0.3], [-0.1, 0.2]];
        let p = [[0.5, 0.0, 0.0, 0.5], [-1.0, 1.0, 2.0, -2.0]];
        for wide in [false, std::arch::is_x86_feature_detected!("avx2")] {
            // SAFETY: every index below 3; `wide` only with AVX2.
            let (f, m) = unsafe {
                (
                    deformation(wide, xi, dui, pairs, &displacement),
                    momentum(wide, xi, pi, pairs, &piola),
                )
            };
            for b in 0..2 {
                for a in 0..2 {
                    let expected = du[0][a] * g[0][b] + du[1][a] * g[1][b];
                    assert!((f[a + 2 * b] - expected).abs() < 1e-14);
                }
            }
            for a in 0..2 {
                let expected: Real = (0..2)
                    .map(|n| (pi[a] + p[n][a]) * g[n][0] + (pi[a + 2] + p[n][a + 2]) * g[n][1])
                    .sum();
                assert!((m[a] - expected).abs() < 1e-14, "{a}: {} {expected}", m[a]);
            }
        }
    }
}
