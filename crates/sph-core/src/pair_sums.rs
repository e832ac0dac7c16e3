//! The 3D pair sums of the deformation-gradient and momentum passes over sediment, wall
//! and image neighbours (the last at the particle's preimage, see `Simulation`'s
//! `deformation_sums`), eight pairs at a time, with the pairs' kernel gradients computed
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
//! Pair `k` of a particle's in-support pairs goes to lane `k mod 8`; each lane
//! accumulates its pairs in order, and the lanes are added as
//! `((l0 + l4) + (l1 + l5)) + ((l2 + l6) + (l3 + l7))`: one vector addition of the two
//! halves, then the four lanes. A partial last group is padded with its first neighbour
//! at a zero weight (`g = 0`). Three copies perform the same IEEE operations lane by
//! lane (no FMA), so they give the same results bit for bit:
//! - AVX-512: a group of eight pairs a register. The neighbours' data is loaded in
//!   16-byte pieces and interleaved into lanes, as in the AVX2 copy (where that was
//!   faster than masked loads and transposes; see docs/performance.md).
//! - AVX2: the same lanes four at a time, in two sweeps over the list: lanes 0 to 3
//!   (pairs `8k` to `8k + 3`), then lanes 4 to 7. A sweep has the registers for its
//!   accumulators; one loop over both halves would not, and was slower (0.92x on the
//!   3D step against 0.95x for the sweeps, each against the four-lane sums before).
//! - Baseline: the eight lanes one after another.
//!
//! An accumulator starts at +0 and, in the default floating-point mode (round to
//! nearest, no flush to zero), can never become -0, so adding a padding lane's zeros
//! leaves it unchanged: the AVX2 copy skips a sweep's last group where it holds only
//! padding. (Where the padding neighbour's data is not finite, its padding lanes are
//! not zeros; the group's first lane holds the same neighbour, so every copy's sum is
//! then not finite, though an infinity in one copy may be a NaN in another.)

use crate::kernel::WendlandC6;
use crate::math::Real;
use crate::neighbors::SimdLevel;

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
        for (k, chunk) in pairs.index.chunks(LANES).enumerate() {
            for l in 0..LANES {
                let (at, padding) = if l < chunk.len() {
                    (LANES * k + l, false)
                } else {
                    (LANES * k, true)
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

/// The lanes of the sums (see the module).
pub(crate) const LANES: usize = 8;

/// `(l0 + l1) + (l2 + l3)`: the sum of four lanes.
#[inline(always)]
fn reduce4(l: [Real; 4]) -> Real {
    (l[0] + l[1]) + (l[2] + l[3])
}

/// The sum of the eight lanes, `((l0 + l4) + (l1 + l5)) + ((l2 + l6) + (l3 + l7))`.
#[inline(always)]
pub(crate) fn reduce(l: [Real; LANES]) -> Real {
    reduce4(std::array::from_fn(|k| l[k] + l[k + 4]))
}

/// `sum_j (du_j - du_i) (x) g_ij` (column-major 3x3) over the in-support neighbours
/// `pairs` of the sediment particle at `xi` with displacement `dui`, the neighbours'
/// displacements in `displacement` (3 numbers a neighbour).
///
/// # Safety
/// With `n` the largest index plus one, `geometry.position` and `displacement` must hold
/// at least `3 n` numbers, and `geometry.volume`, if one each, `n`; every neighbour must
/// lie inside the kernel's support; stored factors, if any, must be one a neighbour and
/// the neighbours' own; `level` at most the processor's ([`crate::neighbors::simd_level`]).
#[inline(always)]
pub(crate) unsafe fn deformation(
    level: SimdLevel,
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
    {
        let (index, f) = (pairs.index, pairs.factor.unwrap_or(&[]));
        let stored = pairs.factor.is_some();
        // SAFETY: as the caller promised.
        unsafe {
            match (level, stored) {
                (SimdLevel::Avx512, true) => {
                    return avx512::deformation::<true>(xi, dui, index, f, geometry, displacement)
                }
                (SimdLevel::Avx512, false) => {
                    return avx512::deformation::<false>(xi, dui, index, f, geometry, displacement)
                }
                (SimdLevel::Avx2, true) => {
                    return avx2::deformation::<true>(xi, dui, index, f, geometry, displacement)
                }
                (SimdLevel::Avx2, false) => {
                    return avx2::deformation::<false>(xi, dui, index, f, geometry, displacement)
                }
                (SimdLevel::Baseline, _) => {}
            }
        }
    }
    let _ = level;
    baseline_deformation(xi, dui, pairs, geometry, displacement)
}

/// The baseline copy of [`deformation`], the eight lanes one after another; out of line,
/// so that the callers of the AVX2 copy stay small.
#[inline(never)]
fn baseline_deformation(
    xi: [Real; 3],
    dui: [Real; 3],
    pairs: Pairs<'_>,
    geometry: PairGeometry<'_>,
    displacement: &[Real],
) -> [Real; 9] {
    let mut acc = [[0.0; LANES]; 9];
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
    level: SimdLevel,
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
    let (g, s) = unsafe { momentum_sums(level, xi, pairs, geometry, piola) };
    std::array::from_fn(|a| s[a] + ((pi[a] * g[0] + pi[3 + a] * g[1]) + pi[6 + a] * g[2]))
}

/// The momentum sums `G` and `S` (see the module), reduced.
type MomentumSums = ([Real; 3], [Real; 3]);

/// The momentum sums: the copy of `level` (the baseline one runs the eight lanes one
/// after another).
///
/// # Safety
/// As [`momentum`].
#[inline(always)]
unsafe fn momentum_sums(
    level: SimdLevel,
    xi: [Real; 3],
    pairs: Pairs<'_>,
    geometry: PairGeometry<'_>,
    piola: &[Real],
) -> MomentumSums {
    #[cfg(target_arch = "x86_64")]
    {
        let (index, f) = (pairs.index, pairs.factor.unwrap_or(&[]));
        let stored = pairs.factor.is_some();
        // SAFETY: as the caller promised.
        unsafe {
            match (level, stored) {
                (SimdLevel::Avx512, true) => {
                    return avx512::momentum::<true>(xi, index, f, geometry, piola)
                }
                (SimdLevel::Avx512, false) => {
                    return avx512::momentum::<false>(xi, index, f, geometry, piola)
                }
                (SimdLevel::Avx2, true) => {
                    return avx2::momentum::<true>(xi, index, f, geometry, piola)
                }
                (SimdLevel::Avx2, false) => {
                    return avx2::momentum::<false>(xi, index, f, geometry, piola)
                }
                (SimdLevel::Baseline, _) => {}
            }
        }
    }
    let _ = level;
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
    let mut g = [[0.0; LANES]; 3];
    let mut s = [[0.0; LANES]; 3];
    geometry.for_each_lane(&xi, pairs, |l, j, gv| {
        let p = &piola[9 * j..9 * j + 9];
        for a in 0..3 {
            g[a][l] += gv[a];
            s[a][l] += (p[a] * gv[0] + p[3 + a] * gv[1]) + p[6 + a] * gv[2];
        }
    });
    (g.map(reduce), s.map(reduce))
}

/// The lane arithmetic the AVX2 and AVX-512 copies share, written once over `Lanes`:
/// the same IEEE operations in the same order whatever the register's width.
#[cfg(target_arch = "x86_64")]
mod lanes {
    use crate::kernel::WendlandC6;
    use crate::math::Real;
    use std::arch::x86_64::*;

    /// A register of lanes and the lane-wise operations of the pair sums (no FMA).
    ///
    /// # Safety
    /// The methods run the register's instructions: AVX for `__m256d`, AVX-512F for
    /// `__m512d`, which the calling function must enable.
    pub(super) trait Lanes: Copy {
        unsafe fn splat(x: Real) -> Self;
        unsafe fn add(self, b: Self) -> Self;
        unsafe fn sub(self, b: Self) -> Self;
        unsafe fn mul(self, b: Self) -> Self;
        unsafe fn sqrt(self) -> Self;
    }

    /// [`Lanes`] for a register type, from its intrinsics.
    macro_rules! lanes {
        ($t:ty, $splat:ident, $add:ident, $sub:ident, $mul:ident, $sqrt:ident) => {
            impl Lanes for $t {
                #[inline(always)]
                unsafe fn splat(x: Real) -> Self {
                    $splat(x)
                }
                #[inline(always)]
                unsafe fn add(self, b: Self) -> Self {
                    $add(self, b)
                }
                #[inline(always)]
                unsafe fn sub(self, b: Self) -> Self {
                    $sub(self, b)
                }
                #[inline(always)]
                unsafe fn mul(self, b: Self) -> Self {
                    $mul(self, b)
                }
                #[inline(always)]
                unsafe fn sqrt(self) -> Self {
                    $sqrt(self)
                }
            }
        };
    }
    lanes!(
        __m256d,
        _mm256_set1_pd,
        _mm256_add_pd,
        _mm256_sub_pd,
        _mm256_mul_pd,
        _mm256_sqrt_pd
    );
    lanes!(
        __m512d,
        _mm512_set1_pd,
        _mm512_add_pd,
        _mm512_sub_pd,
        _mm512_mul_pd,
        _mm512_sqrt_pd
    );

    /// `d = x_i - x_j` from the particle at `xi` (each coordinate broadcast) and the
    /// neighbours' coordinates `x` in lanes, and `r² = (d_x^2 + d_y^2) + d_z^2`, as the
    /// scalar loops form them.
    #[inline(always)]
    pub(super) unsafe fn separations<V: Lanes>(xi: &[V; 3], x: [V; 3]) -> ([V; 3], V) {
        let d = [0, 1, 2].map(|a| xi[a].sub(x[a]));
        let r2 = d[0].mul(d[0]).add(d[1].mul(d[1])).add(d[2].mul(d[2]));
        (d, r2)
    }

    /// [`WendlandC6::gradient_factor_inside`] of `sqrt(r2)`, lane by lane, operation by
    /// operation.
    #[inline(always)]
    pub(super) unsafe fn gradient_factors<V: Lanes>(k: &WendlandC6, r2: V) -> V {
        let q = r2.sqrt().mul(V::splat(k.inv_support()));
        let one = V::splat(1.0);
        let u = one.sub(q);
        let u2 = u.mul(u);
        let u4 = u2.mul(u2);
        let poly = one.add(q.mul(V::splat(7.0).add(V::splat(16.0).mul(q))));
        V::splat(k.gradient_scale())
            .mul(u)
            .mul(u2)
            .mul(u4)
            .mul(poly)
    }

    /// `g = d (F V)`, the padding lanes zeroed by `mask` (1 or 0 a lane) where given.
    #[inline(always)]
    pub(super) unsafe fn weighted<V: Lanes>(d: [V; 3], f: V, volume: V, mask: Option<V>) -> [V; 3] {
        let mut w = f.mul(volume);
        if let Some(mask) = mask {
            w = w.mul(mask);
        }
        d.map(|d| d.mul(w))
    }

    /// Adds the deformation terms `(du_j - du_i) (x) g` of a group to `acc` (column-major
    /// 3x3).
    #[inline(always)]
    pub(super) unsafe fn add_deformation<V: Lanes>(
        acc: &mut [V; 9],
        duj: [V; 3],
        dui: &[V; 3],
        g: [V; 3],
    ) {
        let dd = [0, 1, 2].map(|a| duj[a].sub(dui[a]));
        for b in 0..3 {
            for a in 0..3 {
                acc[a + 3 * b] = acc[a + 3 * b].add(dd[a].mul(g[b]));
            }
        }
    }

    /// Adds a group's `g` to `sum_g` and its `P_j g` (`p` the nine entries of `P_j`,
    /// column-major) to `sum_s`.
    #[inline(always)]
    pub(super) unsafe fn add_momentum<V: Lanes>(
        sum_g: &mut [V; 3],
        sum_s: &mut [V; 3],
        p: &[V; 9],
        g: [V; 3],
    ) {
        for a in 0..3 {
            sum_g[a] = sum_g[a].add(g[a]);
            let t = p[a]
                .mul(g[0])
                .add(p[3 + a].mul(g[1]))
                .add(p[6 + a].mul(g[2]));
            sum_s[a] = sum_s[a].add(t);
        }
    }
}

/// The AVX2 copies (no FMA): four lanes of a group of eight a register, in two sweeps
/// (see the module), the neighbours' data interleaved into lanes.
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use super::lanes::{add_deformation, add_momentum};
    use super::{MomentumSums, PairGeometry, Volumes};
    use crate::kernel::WendlandC6;
    use crate::math::Real;
    use std::arch::x86_64::*;

    /// The two numbers at `a` in the low half of a register and the two at `b` in the
    /// high half.
    #[inline(always)]
    pub(crate) unsafe fn halves(a: *const Real, b: *const Real) -> __m256d {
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
        super::lanes::separations(xi, three(position, j))
    }

    /// [`WendlandC6::gradient_factor_inside`] of `sqrt(r2)`, lane by lane, operation by
    /// operation.
    ///
    /// # Safety
    /// AVX2 (the caller's target feature).
    #[inline(always)]
    pub(crate) unsafe fn gradient_factors(k: &WendlandC6, r2: __m256d) -> __m256d {
        super::lanes::gradient_factors(k, r2)
    }

    /// [`PairGeometry::weight`] for the four neighbours `j` of the particle at `xi`
    /// (each coordinate broadcast), operation by operation, with `STORED` the factors
    /// `factor[at..at + 4]`; `mask` (1 or 0 a lane) zeroes the padding of a partial
    /// group, whose padding lanes take the factor at `first` (the group's first pair).
    #[inline(always)]
    unsafe fn weights<const STORED: bool>(
        geometry: &PairGeometry<'_>,
        xi: &[__m256d; 3],
        j: [usize; 4],
        (factor, at, first): (&[Real], usize, usize),
        mask: Option<__m256d>,
    ) -> [__m256d; 3] {
        let (d, r2) = separations(xi, geometry.position.as_ptr(), j);
        let f = if !STORED {
            gradient_factors(geometry.kernel, r2)
        } else if mask.is_none() {
            debug_assert!(at + 4 <= factor.len());
            _mm256_loadu_pd(factor.as_ptr().add(at))
        } else {
            let lane = |l: usize| *factor.get(at + l).unwrap_or(&factor[first]);
            _mm256_set_pd(lane(3), lane(2), lane(1), lane(0))
        };
        let volume = match geometry.volume {
            Volumes::Each(v) => one(v.as_ptr(), j),
            Volumes::All(v) => _mm256_set1_pd(v),
        };
        super::lanes::weighted(d, f, volume, mask)
    }

    /// Calls `visit(j, g)` for lanes `half` to `half + 3` (`half` 0 or 4) of each group
    /// of eight pairs of `index` (see the module), the last group padded with its first
    /// pair and skipped where it has no pair in these lanes; with `STORED` the factors
    /// read from `factor` (one a pair), otherwise computed.
    ///
    /// # Safety
    /// As [`super::deformation`].
    #[inline(always)]
    unsafe fn for_each_group<const STORED: bool>(
        geometry: &PairGeometry<'_>,
        xi: [Real; 3],
        (index, factor): (&[u32], &[Real]),
        half: usize,
        mut visit: impl FnMut([usize; 4], [__m256d; 3]),
    ) {
        let xv = xi.map(|c| _mm256_set1_pd(c));
        let mut chunks = index.chunks_exact(8);
        let mut first = 0;
        for c in &mut chunks {
            let j = [0, 1, 2, 3].map(|l| c[half + l] as usize);
            let at = first + half;
            visit(
                j,
                weights::<STORED>(geometry, &xv, j, (factor, at, first), None),
            );
            first += 8;
        }
        let rest = chunks.remainder();
        if rest.len() > half {
            let j = [0, 1, 2, 3].map(|l| *rest.get(half + l).unwrap_or(&rest[0]) as usize);
            let mask = [0, 1, 2, 3].map(|l| if half + l < rest.len() { 1.0 } else { 0.0 });
            let mask = _mm256_loadu_pd(mask.as_ptr());
            let at = first + half;
            visit(
                j,
                weights::<STORED>(geometry, &xv, j, (factor, at, first), Some(mask)),
            );
        }
    }

    /// The sum of the eight lanes of [`super::reduce`], lanes 0 to 3 in `low` and 4 to 7
    /// in `high`.
    #[inline(always)]
    unsafe fn reduce(low: __m256d, high: __m256d) -> Real {
        let mut l = [0.0; 4];
        _mm256_storeu_pd(l.as_mut_ptr(), _mm256_add_pd(low, high));
        super::reduce4(l)
    }

    /// [`super::deformation`] in AVX2, in two sweeps (see the module).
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
        let sweep = |half| {
            let mut acc = [_mm256_setzero_pd(); 9];
            for_each_group::<STORED>(&geometry, xi, (index, factor), half, |j, g| {
                add_deformation(&mut acc, three(displacement.as_ptr(), j), &dui, g);
            });
            acc
        };
        let (low, high) = (sweep(0), sweep(4));
        std::array::from_fn(|c| reduce(low[c], high[c]))
    }

    /// The momentum sums of [`super::momentum`] in AVX2, in two sweeps (see the module).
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
        let sweep = |half| {
            let mut g = [_mm256_setzero_pd(); 3];
            let mut s = [_mm256_setzero_pd(); 3];
            for_each_group::<STORED>(&geometry, xi, (index, factor), half, |j, gv| {
                add_momentum(&mut g, &mut s, &nine(p, j), gv);
            });
            (g, s)
        };
        let ((g_low, s_low), (g_high, s_high)) = (sweep(0), sweep(4));
        (
            std::array::from_fn(|a| reduce(g_low[a], g_high[a])),
            std::array::from_fn(|a| reduce(s_low[a], s_high[a])),
        )
    }
}

/// The AVX-512 copies (AVX-512F, no FMA): a group of eight pairs a register, the
/// neighbours' data loaded in 16-byte pieces and interleaved into lanes as in the AVX2
/// copies.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::lanes::{add_deformation, add_momentum, gradient_factors, separations, weighted};
    use super::{MomentumSums, PairGeometry, Volumes, LANES};
    use crate::math::Real;
    use std::arch::x86_64::*;

    /// The two numbers at each of `p[0]` to `p[3]`, in the four 128-bit parts of a
    /// register, in that order.
    #[inline(always)]
    unsafe fn quarters(p: [*const Real; 4]) -> __m512d {
        let half = |a: *const Real, b: *const Real| {
            _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(a)), _mm_loadu_pd(b), 1)
        };
        _mm512_insertf64x4(
            _mm512_castpd256_pd512(half(p[0], p[1])),
            half(p[2], p[3]),
            1,
        )
    }

    /// The pairs of numbers at offset `k` of the even and of the odd particles of `p`,
    /// as [`quarters`]: `[a0 b0 | a2 b2 | a4 b4 | a6 b6]` and the same for 1, 3, 5, 7,
    /// which `unpacklo` and `unpackhi` interleave into lanes 0 to 7.
    #[inline(always)]
    unsafe fn pieces(p: &[*const Real; 8], k: usize) -> (__m512d, __m512d) {
        (
            quarters([p[0].add(k), p[2].add(k), p[4].add(k), p[6].add(k)]),
            quarters([p[1].add(k), p[3].add(k), p[5].add(k), p[7].add(k)]),
        )
    }

    /// Three numbers a particle from `data` for the eight particles `j`, as three lanes
    /// (see the AVX2 copy's `three`). Nothing past a particle is read.
    ///
    /// # Safety
    /// AVX-512F (the caller's target feature); `data` must hold `3 j + 3` numbers for
    /// each `j`.
    #[inline(always)]
    unsafe fn three(data: *const Real, j: [usize; LANES]) -> [__m512d; 3] {
        let p = j.map(|j| data.add(3 * j));
        let (xy_even, xy_odd) = pieces(&p, 0);
        let (yz_even, yz_odd) = pieces(&p, 1);
        [
            _mm512_unpacklo_pd(xy_even, xy_odd),
            _mm512_unpackhi_pd(xy_even, xy_odd),
            _mm512_unpackhi_pd(yz_even, yz_odd),
        ]
    }

    /// Nine numbers a particle from `data` for the eight particles `j`, as nine lanes
    /// (see the AVX2 copy's `nine`). Nothing past a particle is read.
    ///
    /// # Safety
    /// AVX-512F (the caller's target feature); `data` must hold `9 j + 9` numbers for
    /// each `j`.
    #[inline(always)]
    unsafe fn nine(data: *const Real, j: [usize; LANES]) -> [__m512d; 9] {
        let p = j.map(|j| data.add(9 * j));
        let mut c = [_mm512_setzero_pd(); 9];
        for k in [0, 2, 4, 6] {
            let (even, odd) = pieces(&p, k);
            c[k] = _mm512_unpacklo_pd(even, odd);
            c[k + 1] = _mm512_unpackhi_pd(even, odd);
        }
        let (even, odd) = pieces(&p, 7);
        c[8] = _mm512_unpackhi_pd(even, odd);
        c
    }

    /// The numbers at offsets `j` of `data`, as lanes.
    #[inline(always)]
    unsafe fn one(data: *const Real, j: [usize; LANES]) -> __m512d {
        let v = j.map(|j| *data.add(j));
        _mm512_loadu_pd(v.as_ptr())
    }

    /// [`PairGeometry::weight`] for the eight neighbours `j` of the particle at `xi`
    /// (each coordinate broadcast), operation by operation, with `STORED` the factors
    /// `factor[at..at + 8]`; `mask` (1 or 0 a lane) zeroes the padding of a partial
    /// group, whose padding lanes take the factor at `at`.
    #[inline(always)]
    unsafe fn weights<const STORED: bool>(
        geometry: &PairGeometry<'_>,
        xi: &[__m512d; 3],
        j: [usize; LANES],
        (factor, at): (&[Real], usize),
        mask: Option<__m512d>,
    ) -> [__m512d; 3] {
        let (d, r2) = separations(xi, three(geometry.position.as_ptr(), j));
        let f = if !STORED {
            gradient_factors(geometry.kernel, r2)
        } else if mask.is_none() {
            debug_assert!(at + LANES <= factor.len());
            _mm512_loadu_pd(factor.as_ptr().add(at))
        } else {
            let lanes: [Real; LANES] =
                std::array::from_fn(|l| *factor.get(at + l).unwrap_or(&factor[at]));
            _mm512_loadu_pd(lanes.as_ptr())
        };
        let volume = match geometry.volume {
            Volumes::Each(v) => one(v.as_ptr(), j),
            Volumes::All(v) => _mm512_set1_pd(v),
        };
        weighted(d, f, volume, mask)
    }

    /// Calls `visit(j, g)` for each group of eight pairs of `index`, the last padded;
    /// with `STORED` the factors read from `factor` (one a pair), otherwise computed.
    ///
    /// # Safety
    /// As [`super::deformation`].
    #[inline(always)]
    unsafe fn for_each_group<const STORED: bool>(
        geometry: &PairGeometry<'_>,
        xi: [Real; 3],
        (index, factor): (&[u32], &[Real]),
        mut visit: impl FnMut([usize; LANES], [__m512d; 3]),
    ) {
        let xv = xi.map(|c| _mm512_set1_pd(c));
        let mut chunks = index.chunks_exact(LANES);
        let mut at = 0;
        for c in &mut chunks {
            let j = std::array::from_fn(|l| c[l] as usize);
            visit(j, weights::<STORED>(geometry, &xv, j, (factor, at), None));
            at += LANES;
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let j = std::array::from_fn(|l| *rest.get(l).unwrap_or(&rest[0]) as usize);
            let mask: [Real; LANES] =
                std::array::from_fn(|l| if l < rest.len() { 1.0 } else { 0.0 });
            let mask = _mm512_loadu_pd(mask.as_ptr());
            visit(
                j,
                weights::<STORED>(geometry, &xv, j, (factor, at), Some(mask)),
            );
        }
    }

    /// The sum of the eight lanes of [`super::reduce`]: the two halves added, then the
    /// four lanes.
    #[inline(always)]
    unsafe fn reduce(a: __m512d) -> Real {
        let halves = _mm256_add_pd(_mm512_castpd512_pd256(a), _mm512_extractf64x4_pd::<1>(a));
        let mut l = [0.0; 4];
        _mm256_storeu_pd(l.as_mut_ptr(), halves);
        super::reduce4(l)
    }

    /// [`super::deformation`] in AVX-512.
    ///
    /// # Safety
    /// The processor must have AVX-512F; the data as [`super::deformation`] requires.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn deformation<const STORED: bool>(
        xi: [Real; 3],
        dui: [Real; 3],
        index: &[u32],
        factor: &[Real],
        geometry: PairGeometry<'_>,
        displacement: &[Real],
    ) -> [Real; 9] {
        let dui = dui.map(|c| _mm512_set1_pd(c));
        let mut acc = [_mm512_setzero_pd(); 9];
        for_each_group::<STORED>(&geometry, xi, (index, factor), |j, g| {
            add_deformation(&mut acc, three(displacement.as_ptr(), j), &dui, g);
        });
        acc.map(|a| reduce(a))
    }

    /// The momentum sums of [`super::momentum`] in AVX-512.
    ///
    /// # Safety
    /// The processor must have AVX-512F; the data as [`super::momentum`] requires.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn momentum<const STORED: bool>(
        xi: [Real; 3],
        index: &[u32],
        factor: &[Real],
        geometry: PairGeometry<'_>,
        piola: &[Real],
    ) -> MomentumSums {
        let p = piola.as_ptr();
        let mut g = [_mm512_setzero_pd(); 3];
        let mut s = [_mm512_setzero_pd(); 3];
        for_each_group::<STORED>(&geometry, xi, (index, factor), |j, gv| {
            add_momentum(&mut g, &mut s, &nine(p, j), gv);
        });
        (g.map(|a| reduce(a)), s.map(|a| reduce(a)))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::kernel::Kernel;

    /// A small deterministic generator of test values in [-1, 1).
    pub(crate) fn values(n: usize, seed: u64) -> Vec<Real> {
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

    /// The three copies of both sums (those the processor runs), with the factors
    /// computed and stored, on every list length from 0 to 39, with volumes one each and
    /// one for all: the same bits, and the plain pair-by-pair sums to round-off.
    #[test]
    fn the_three_copies_agree_bit_for_bit_and_with_the_plain_sums() {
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
        let levels: Vec<SimdLevel> = [SimdLevel::Avx2, SimdLevel::Avx512]
            .into_iter()
            .filter(|&l| l <= crate::neighbors::simd::processor_level())
            .collect();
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
                // support; only the processor's levels; one factor a pair.
                let base = SimdLevel::Baseline;
                let (m, f) = unsafe {
                    (
                        momentum(base, xi, pi, computed, geometry, &piola),
                        deformation(base, xi, dui, computed, geometry, &displacement),
                    )
                };
                let copies = levels
                    .iter()
                    .flat_map(|&l| [(l, computed), (l, stored)])
                    .chain([(base, stored)]);
                for (copy, pairs) in copies {
                    let (mw, fw) = unsafe {
                        (
                            momentum(copy, xi, pi, pairs, geometry, &piola),
                            deformation(copy, xi, dui, pairs, geometry, &displacement),
                        )
                    };
                    let what = format!("{len} pairs, {copy:?}, stored {}", pairs.factor.is_some());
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
