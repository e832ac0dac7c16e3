//! The 3D pair sums of the deformation-gradient and momentum passes over sediment, wall
//! and image neighbours (the last at the particle's preimage, see `Simulation`'s
//! `deformation_sums`), four pairs at a time, with the pairs' kernel gradients computed
//! in the same loop.
//!
//! Each pair's weighted gradient is `g_ij = d F_ij V_j`, `d = x_i - x_j`, with `F_ij`
//! [`WendlandC6::gradient_factor_inside`] of `sqrt((d_x^2 + d_y^2) + d_z^2)`: computed
//! here, or read from the factors the start-of-step partition stored
//! (`Config::store_kernel_gradients`), which it computes in the same operations, so
//! that the sums are the same bit for bit either way. The sums:
//! - deformation: `sum_j (du_j - du_i) (x) g_ij`;
//! - momentum: `sum_j (P_i + P_j) g_ij`, taken as `S + P_i G` with `G = sum_j g_ij` and
//!   `S = sum_j P_j g_ij`.
//!
//! Pair `k` of a particle's in-support pairs goes to lane `k mod 4`; each lane
//! accumulates its pairs in order, and the lanes are added as `(l0 + l1) + (l2 + l3)`.
//! The AVX2 copies load four neighbours' data in 16-byte pieces, interleave it into
//! lanes (faster than the masked 32-byte loads and 4x4 transposes used before; see
//! docs/performance.md) and perform the same IEEE operations lane by lane as the
//! baseline copies, which run the lanes one after another, so the two give the same
//! results bit for bit (no FMA). A partial last group is padded with its first
//! neighbour at a zero weight (`g = 0`).

use crate::kernel::WendlandC6;
use crate::math::Real;

/// What every pair sum reads: the kernel, and by neighbour index the neighbours'
/// positions (3 numbers a particle) and volumes.
#[derive(Clone, Copy)]
pub(crate) struct PairGeometry<'a> {
    pub kernel: &'a WendlandC6,
    pub position: &'a [Real],
    pub volume: Volumes<'a>,
}

/// The neighbours' volumes: one each (sediment) or one for all (walls).
#[derive(Clone, Copy)]
pub(crate) enum Volumes<'a> {
    Each(&'a [Real]),
    All(Real),
}

impl PairGeometry<'_> {
    /// `g_ij` (see the module) of the particle at `xi` and neighbour `j`, with the
    /// stored factor `F_ij` if given; zeros (`d` times a zero weight) for a padding lane.
    #[inline(always)]
    fn weight(&self, xi: &[Real; 3], j: usize, factor: Option<Real>, padding: bool) -> [Real; 3] {
        let x = &self.position[3 * j..3 * j + 3];
        let d = [xi[0] - x[0], xi[1] - x[1], xi[2] - x[2]];
        let volume = match self.volume {
            Volumes::Each(v) => v[j],
            Volumes::All(v) => v,
        };
        let factor = factor.unwrap_or_else(|| {
            let r2 = (d[0] * d[0] + d[1] * d[1]) + d[2] * d[2];
            self.kernel.gradient_factor_inside(r2.sqrt())
        });
        let mut w = factor * volume;
        if padding {
            w *= 0.0;
        }
        [d[0] * w, d[1] * w, d[2] * w]
    }

    /// Calls `visit(lane, j, g_ij)` for the pairs of `index` in their lanes, the last
    /// group padded (see the module) with its first pair.
    #[inline(always)]
    fn for_each_lane(
        &self,
        xi: &[Real; 3],
        pairs: Pairs<'_>,
        mut visit: impl FnMut(usize, usize, [Real; 3]),
    ) {
        for (k, chunk) in pairs.index.chunks(4).enumerate() {
            for l in 0..4 {
                let (at, padding) = if l < chunk.len() {
                    (4 * k + l, false)
                } else {
                    (4 * k, true)
                };
                let j = pairs.index[at] as usize;
                let factor = pairs.factor.map(|f| f[at]);
                visit(l, j, self.weight(xi, j, factor, padding));
            }
        }
    }
}

/// A particle's in-support neighbours, and their kernel-gradient factors `F_ij` where
/// the partition stored them (one a neighbour).
#[derive(Clone, Copy)]
pub(crate) struct Pairs<'a> {
    pub index: &'a [u32],
    pub factor: Option<&'a [Real]>,
}

impl<'a> Pairs<'a> {
    /// The neighbours `index` with their stored factors `factor`, one a neighbour.
    #[inline(always)]
    pub fn stored(index: &'a [u32], factor: &'a [Real]) -> Self {
        debug_assert_eq!(index.len(), factor.len(), "one factor a neighbour");
        Self {
            index,
            factor: Some(factor),
        }
    }

    /// The neighbours `index`, their factors to be computed.
    #[inline(always)]
    pub fn computed(index: &'a [u32]) -> Self {
        Self {
            index,
            factor: None,
        }
    }
}

/// `(l0 + l1) + (l2 + l3)`.
#[inline(always)]
fn reduce(l: [Real; 4]) -> Real {
    (l[0] + l[1]) + (l[2] + l[3])
}

/// `sum_j (du_j - du_i) (x) g_ij` (column-major 3x3) over the in-support neighbours
/// `pairs` of the sediment particle at `xi` with displacement `dui`, the neighbours'
/// displacements in `displacement` (3 numbers a neighbour).
///
/// # Safety
/// With `n` the largest index plus one, `geometry.position` and `displacement` must hold
/// at least `3 n` numbers, and `geometry.volume`, if one each, `n`; every neighbour must
/// lie inside the kernel's support; stored factors, if any, must be one a neighbour and
/// the neighbours' own; `wide` only where the processor has AVX2.
#[inline(always)]
pub(crate) unsafe fn deformation(
    wide: bool,
    xi: [Real; 3],
    dui: [Real; 3],
    pairs: Pairs<'_>,
    geometry: PairGeometry<'_>,
    displacement: &[Real],
) -> [Real; 9] {
    if pairs.index.is_empty() {
        return [0.0; 9];
    }
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: as the caller promised.
        return unsafe {
            match pairs.factor {
                Some(f) => {
                    avx2::deformation::<true>(xi, dui, pairs.index, f, geometry, displacement)
                }
                None => {
                    avx2::deformation::<false>(xi, dui, pairs.index, &[], geometry, displacement)
                }
            }
        };
    }
    let _ = wide;
    baseline_deformation(xi, dui, pairs, geometry, displacement)
}

/// The baseline copy of [`deformation`], the four lanes one after another; out of line,
/// so that the callers of the AVX2 copy stay small.
#[inline(never)]
fn baseline_deformation(
    xi: [Real; 3],
    dui: [Real; 3],
    pairs: Pairs<'_>,
    geometry: PairGeometry<'_>,
    displacement: &[Real],
) -> [Real; 9] {
    let mut acc = [[0.0; 4]; 9];
    geometry.for_each_lane(&xi, pairs, |l, j, g| {
        let du = &displacement[3 * j..3 * j + 3];
        for b in 0..3 {
            for a in 0..3 {
                acc[a + 3 * b][l] += (du[a] - dui[a]) * g[b];
            }
        }
    });
    acc.map(reduce)
}

/// `sum_j (P_i + P_j) g_ij` over the in-support neighbours `pairs` of the sediment
/// particle at `xi` with stress `pi` (column-major), the neighbours' stresses in `piola`
/// (9 numbers a neighbour).
///
/// # Safety
/// As [`deformation`], with `piola` holding at least `9 n` numbers.
#[inline(always)]
pub(crate) unsafe fn momentum(
    wide: bool,
    xi: [Real; 3],
    pi: [Real; 9],
    pairs: Pairs<'_>,
    geometry: PairGeometry<'_>,
    piola: &[Real],
) -> [Real; 3] {
    if pairs.index.is_empty() {
        return [0.0; 3];
    }
    // SAFETY: as the caller promised.
    let (g, s) = unsafe { momentum_sums(wide, xi, pairs, geometry, piola) };
    std::array::from_fn(|a| s[a] + ((pi[a] * g[0] + pi[3 + a] * g[1]) + pi[6 + a] * g[2]))
}

/// The momentum sums `G` and `S` (see the module), reduced.
type MomentumSums = ([Real; 3], [Real; 3]);

/// The momentum sums: the AVX2 copy when `wide`, otherwise the baseline copy, which runs
/// the four lanes one after another.
///
/// # Safety
/// As [`momentum`].
#[inline(always)]
unsafe fn momentum_sums(
    wide: bool,
    xi: [Real; 3],
    pairs: Pairs<'_>,
    geometry: PairGeometry<'_>,
    piola: &[Real],
) -> MomentumSums {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: as the caller promised.
        return unsafe {
            match pairs.factor {
                Some(f) => avx2::momentum::<true>(xi, pairs.index, f, geometry, piola),
                None => avx2::momentum::<false>(xi, pairs.index, &[], geometry, piola),
            }
        };
    }
    let _ = wide;
    baseline_momentum(xi, pairs, geometry, piola)
}

/// The baseline copy of [`momentum_sums`], out of line as [`baseline_deformation`].
#[inline(never)]
fn baseline_momentum(
    xi: [Real; 3],
    pairs: Pairs<'_>,
    geometry: PairGeometry<'_>,
    piola: &[Real],
) -> MomentumSums {
    let mut g = [[0.0; 4]; 3];
    let mut s = [[0.0; 4]; 3];
    geometry.for_each_lane(&xi, pairs, |l, j, gv| {
        let p = &piola[9 * j..9 * j + 9];
        for a in 0..3 {
            g[a][l] += gv[a];
            s[a][l] += (p[a] * gv[0] + p[3 + a] * gv[1]) + p[6 + a] * gv[2];
        }
    });
    (g.map(reduce), s.map(reduce))
}

/// The AVX2 copies (no FMA): four neighbours a group, their data transposed into lanes.
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use super::{MomentumSums, PairGeometry, Volumes};
    use crate::kernel::WendlandC6;
    use crate::math::Real;
    use std::arch::x86_64::*;

    /// The two numbers at `a` in the low half of a register and the two at `b` in the
    /// high half.
    #[inline(always)]
    unsafe fn halves(a: *const Real, b: *const Real) -> __m256d {
        _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(a)), _mm_loadu_pd(b), 1)
    }

    /// Three numbers a particle from `data` for the four particles `j`, as three lanes.
    /// Built from 16-byte loads, each inserted into a half of a 256-bit register:
    /// `[x0 y0 | x2 y2]` and `[x1 y1 | x3 y3]` interleave into the first two lanes,
    /// `[y0 z0 | y2 z2]` and `[y1 z1 | y3 z3]` into the third. Nothing past a particle
    /// is read.
    ///
    /// # Safety
    /// AVX2 (the caller's target feature); `data` must hold `3 j + 3` numbers for each `j`.
    #[inline(always)]
    pub(crate) unsafe fn three(data: *const Real, j: [usize; 4]) -> [__m256d; 3] {
        let p = j.map(|j| data.add(3 * j));
        let xy02 = halves(p[0], p[2]);
        let xy13 = halves(p[1], p[3]);
        let yz02 = halves(p[0].add(1), p[2].add(1));
        let yz13 = halves(p[1].add(1), p[3].add(1));
        [
            _mm256_unpacklo_pd(xy02, xy13),
            _mm256_unpackhi_pd(xy02, xy13),
            _mm256_unpackhi_pd(yz02, yz13),
        ]
    }

    /// Nine numbers a particle from `data` for the four particles `j`, as nine lanes,
    /// from 16-byte loads as in [`three`]: the pairs of numbers `(k, k + 1)` for `k =
    /// 0, 2, 4, 6`, and `(7, 8)` for the last. Nothing past a particle is read.
    ///
    /// # Safety
    /// AVX2 (the caller's target feature); `data` must hold `9 j + 9` numbers for each `j`.
    #[inline(always)]
    unsafe fn nine(data: *const Real, j: [usize; 4]) -> [__m256d; 9] {
        let p = j.map(|j| data.add(9 * j));
        let at = |k: usize| {
            (
                halves(p[0].add(k), p[2].add(k)),
                halves(p[1].add(k), p[3].add(k)),
            )
        };
        let mut c = [_mm256_setzero_pd(); 9];
        for k in [0, 2, 4, 6] {
            let (e, o) = at(k);
            c[k] = _mm256_unpacklo_pd(e, o);
            c[k + 1] = _mm256_unpackhi_pd(e, o);
        }
        let (e, o) = at(7);
        c[8] = _mm256_unpackhi_pd(e, o);
        c
    }

    /// The numbers at offsets `j` of `data`, as lanes.
    #[inline(always)]
    unsafe fn one(data: *const Real, j: [usize; 4]) -> __m256d {
        _mm256_set_pd(
            *data.add(j[3]),
            *data.add(j[2]),
            *data.add(j[1]),
            *data.add(j[0]),
        )
    }

    /// `d = x_i - x_j` for the four points `j` of `position` (three numbers a point) and
    /// the particle at `xi` (each coordinate broadcast), and `r² = (d_x^2 + d_y^2) +
    /// d_z^2`, as the scalar loops form them.
    ///
    /// # Safety
    /// AVX2 (the caller's target feature); `position` must hold `3 j + 3` numbers for
    /// each `j`.
    #[inline(always)]
    pub(crate) unsafe fn separations(
        xi: &[__m256d; 3],
        position: *const Real,
        j: [usize; 4],
    ) -> ([__m256d; 3], __m256d) {
        let x = three(position, j);
        let d = [0, 1, 2].map(|a| _mm256_sub_pd(xi[a], x[a]));
        let r2 = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(d[0], d[0]), _mm256_mul_pd(d[1], d[1])),
            _mm256_mul_pd(d[2], d[2]),
        );
        (d, r2)
    }

    /// [`WendlandC6::gradient_factor_inside`] of `sqrt(r2)`, lane by lane, operation by
    /// operation.
    ///
    /// # Safety
    /// AVX2 (the caller's target feature).
    #[inline(always)]
    pub(crate) unsafe fn gradient_factors(k: &WendlandC6, r2: __m256d) -> __m256d {
        let q = _mm256_mul_pd(_mm256_sqrt_pd(r2), _mm256_set1_pd(k.inv_support()));
        let one_ = _mm256_set1_pd(1.0);
        let u = _mm256_sub_pd(one_, q);
        let u2 = _mm256_mul_pd(u, u);
        let u4 = _mm256_mul_pd(u2, u2);
        let poly = _mm256_add_pd(
            one_,
            _mm256_mul_pd(
                q,
                _mm256_add_pd(_mm256_set1_pd(7.0), _mm256_mul_pd(_mm256_set1_pd(16.0), q)),
            ),
        );
        let scale = _mm256_set1_pd(k.gradient_scale());
        _mm256_mul_pd(
            _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(scale, u), u2), u4),
            poly,
        )
    }

    /// [`PairGeometry::weight`] for the four neighbours `j` of the particle at `xi`
    /// (each coordinate broadcast), operation by operation, with `STORED` the factors
    /// `factor[at..at + 4]`; `mask` (1 or 0 a lane) zeroes the padding of a partial
    /// group, whose padding lanes take the factor at `at`.
    #[inline(always)]
    unsafe fn weights<const STORED: bool>(
        geometry: &PairGeometry<'_>,
        xi: &[__m256d; 3],
        j: [usize; 4],
        (factor, at): (&[Real], usize),
        mask: Option<__m256d>,
    ) -> [__m256d; 3] {
        let (d, r2) = separations(xi, geometry.position.as_ptr(), j);
        let f = if !STORED {
            gradient_factors(geometry.kernel, r2)
        } else if mask.is_none() {
            debug_assert!(at + 4 <= factor.len());
            _mm256_loadu_pd(factor.as_ptr().add(at))
        } else {
            let lane = |l: usize| *factor.get(at + l).unwrap_or(&factor[at]);
            _mm256_set_pd(lane(3), lane(2), lane(1), lane(0))
        };
        let volume = match geometry.volume {
            Volumes::Each(v) => one(v.as_ptr(), j),
            Volumes::All(v) => _mm256_set1_pd(v),
        };
        let mut w = _mm256_mul_pd(f, volume);
        if let Some(mask) = mask {
            w = _mm256_mul_pd(w, mask);
        }
        d.map(|d| _mm256_mul_pd(d, w))
    }

    /// Calls `visit(j, g)` for each group of four pairs of `index`, the last padded; with
    /// `STORED` the factors read from `factor` (one a pair), otherwise computed.
    ///
    /// # Safety
    /// As [`super::deformation`].
    #[inline(always)]
    unsafe fn for_each_group<const STORED: bool>(
        geometry: &PairGeometry<'_>,
        xi: [Real; 3],
        index: &[u32],
        factor: &[Real],
        mut visit: impl FnMut([usize; 4], [__m256d; 3]),
    ) {
        let xv = xi.map(|c| _mm256_set1_pd(c));
        let mut chunks = index.chunks_exact(4);
        let mut at = 0;
        for c in &mut chunks {
            let j = [0, 1, 2, 3].map(|l| c[l] as usize);
            visit(j, weights::<STORED>(geometry, &xv, j, (factor, at), None));
            at += 4;
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let j = [0, 1, 2, 3].map(|l| *rest.get(l).unwrap_or(&rest[0]) as usize);
            let mask = [0, 1, 2, 3].map(|l| if l < rest.len() { 1.0 } else { 0.0 });
            let mask = _mm256_loadu_pd(mask.as_ptr());
            visit(
                j,
                weights::<STORED>(geometry, &xv, j, (factor, at), Some(mask)),
            );
        }
    }

    #[inline(always)]
    unsafe fn reduce(a: __m256d) -> Real {
        let mut l = [0.0; 4];
        _mm256_storeu_pd(l.as_mut_ptr(), a);
        super::reduce(l)
    }

    /// [`super::deformation`] in AVX2.
    ///
    /// # Safety
    /// The processor must have AVX2; the data as [`super::deformation`] requires.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn deformation<const STORED: bool>(
        xi: [Real; 3],
        dui: [Real; 3],
        index: &[u32],
        factor: &[Real],
        geometry: PairGeometry<'_>,
        displacement: &[Real],
    ) -> [Real; 9] {
        let dui = dui.map(|c| _mm256_set1_pd(c));
        let mut acc = [_mm256_setzero_pd(); 9];
        for_each_group::<STORED>(&geometry, xi, index, factor, |j, g| {
            let duj = three(displacement.as_ptr(), j);
            let dd = [0, 1, 2].map(|a| _mm256_sub_pd(duj[a], dui[a]));
            for b in 0..3 {
                for a in 0..3 {
                    acc[a + 3 * b] = _mm256_add_pd(acc[a + 3 * b], _mm256_mul_pd(dd[a], g[b]));
                }
            }
        });
        acc.map(|a| reduce(a))
    }

    /// The momentum sums of [`super::momentum`] in AVX2.
    ///
    /// # Safety
    /// The processor must have AVX2; the data as [`super::momentum`] requires.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn momentum<const STORED: bool>(
        xi: [Real; 3],
        index: &[u32],
        factor: &[Real],
        geometry: PairGeometry<'_>,
        piola: &[Real],
    ) -> MomentumSums {
        let p = piola.as_ptr();
        let mut g = [_mm256_setzero_pd(); 3];
        let mut s = [_mm256_setzero_pd(); 3];
        for_each_group::<STORED>(&geometry, xi, index, factor, |j, gv| {
            let c = nine(p, j);
            for a in 0..3 {
                g[a] = _mm256_add_pd(g[a], gv[a]);
                let t01 = _mm256_add_pd(_mm256_mul_pd(c[a], gv[0]), _mm256_mul_pd(c[3 + a], gv[1]));
                let t = _mm256_add_pd(t01, _mm256_mul_pd(c[6 + a], gv[2]));
                s[a] = _mm256_add_pd(s[a], t);
            }
        });
        (g.map(|a| reduce(a)), s.map(|a| reduce(a)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Kernel;

    /// A small deterministic generator of test values in [-1, 1).
    fn values(n: usize, seed: u64) -> Vec<Real> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
            })
            .collect()
    }

    /// The two copies of both sums, with the factors computed and stored, on every list
    /// length from 0 to 39, with volumes one each and one for all: the same bits, and
    /// the plain pair-by-pair sums to round-off.
    #[test]
    fn both_copies_agree_bit_for_bit_and_with_the_plain_sums() {
        let n = 64;
        // Points within 0.01 m of the origin, all inside a 0.06 m support.
        let position: Vec<Real> = values(3 * n, 1).iter().map(|v| 0.01 * v).collect();
        let piola = values(9 * n, 2);
        let displacement = values(3 * n, 4);
        let volume: Vec<Real> = values(n, 3).iter().map(|v| 1.0 + v.abs()).collect();
        let kernel = WendlandC6::new(3, 0.03).unwrap();
        let each = PairGeometry {
            kernel: &kernel,
            position: &position,
            volume: Volumes::Each(&volume),
        };
        let all = PairGeometry {
            volume: Volumes::All(1.25),
            ..each
        };
        let wide = crate::neighbors::simd::processor_has_avx2();
        let xi = [0.002, -0.001, 0.003];
        let dui = [0.1, -0.2, 0.3];
        let pi: [Real; 9] = std::array::from_fn(|c| 0.5 - 0.1 * c as Real);
        for (geometry, volume_of) in [(each, None), (all, Some(1.25))] {
            for len in 0..40 {
                let index: Vec<u32> = (0..len).map(|k| ((k * 7 + 3) % n) as u32).collect();
                // The factors as the partition stores them: squared distances, then the
                // factor loop.
                let mut factor: Vec<Real> = index
                    .iter()
                    .map(|&j| {
                        let d: [Real; 3] =
                            std::array::from_fn(|b| xi[b] - position[3 * j as usize + b]);
                        (d[0] * d[0] + d[1] * d[1]) + d[2] * d[2]
                    })
                    .collect();
                crate::neighbors::simd::factors_from_squared_distances(&mut factor, &kernel);
                let computed = Pairs::computed(&index);
                let stored = Pairs::stored(&index, &factor);
                let bits = |v: &[Real]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                // SAFETY: every index is below n (taken modulo n), every point in the
                // support; `wide` only with AVX2; one factor a pair.
                let (m, f) = unsafe {
                    (
                        momentum(false, xi, pi, computed, geometry, &piola),
                        deformation(false, xi, dui, computed, geometry, &displacement),
                    )
                };
                for (copy, pairs) in [(false, stored), (wide, computed), (wide, stored)] {
                    let (mw, fw) = unsafe {
                        (
                            momentum(copy, xi, pi, pairs, geometry, &piola),
                            deformation(copy, xi, dui, pairs, geometry, &displacement),
                        )
                    };
                    let what = format!(
                        "{len} pairs, wide {copy}, stored {}",
                        pairs.factor.is_some()
                    );
                    assert_eq!(bits(&m), bits(&mw), "momentum, {what}");
                    assert_eq!(bits(&f), bits(&fw), "deformation, {what}");
                }
                // The sums one pair at a time (another order: round-off apart).
                let (mut pm, mut pf) = ([0.0; 3], [0.0; 9]);
                let (mut mscale, mut fscale): (Real, Real) = (0.0, 0.0);
                for &j in &index {
                    let j = j as usize;
                    let d: [Real; 3] = std::array::from_fn(|b| xi[b] - position[3 * j + b]);
                    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    let w = kernel.gradient_factor(r) * volume_of.unwrap_or(volume[j]);
                    for a in 0..3 {
                        for b in 0..3 {
                            let mt = (pi[a + 3 * b] + piola[9 * j + a + 3 * b]) * d[b] * w;
                            let ft = (displacement[3 * j + a] - dui[a]) * d[b] * w;
                            pm[a] += mt;
                            pf[a + 3 * b] += ft;
                            mscale = mscale.max(mt.abs());
                            fscale = fscale.max(ft.abs());
                        }
                    }
                }
                let round_off = 1e-13 * len as Real;
                for a in 0..3 {
                    assert!(
                        (m[a] - pm[a]).abs() <= round_off * mscale,
                        "momentum, {len}"
                    );
                }
                for c in 0..9 {
                    assert!(
                        (f[c] - pf[c]).abs() <= round_off * fscale,
                        "deformation, {len}"
                    );
                }
            }
        }
    }
}
