//! The wall sums over a wall particle's listed sediment neighbours, eight pairs at a
//! time, with the kernel values computed in the same loop (physics.md, "Walls"):
//! - the Shepard sums of [`shepard`]: `sum_s V_s W_ws` and `sum_s V_s W_ws du_s`;
//! - the stress sums of [`stress`]: `sum_s V_s W_ws P_s` and
//!   `sum_s rho_s (b . (x_s - x_w)) V_s W_ws`.
//!
//! A wall's lists are the neighbour build's, within the search radius: a pair beyond the
//! kernel's support weighs exactly zero (`u = max(1 - q, 0)` below), so that with finite
//! data it adds nothing, as a test of `W > 0` would have left it out. (A non-finite
//! neighbour beyond the support now makes the wall's sums non-finite, where the test
//! skipped it; that happens only in a run that has gone unstable.) An image list is summed at the wall's preimage
//! `y_w`, since `|image(x_s) - x_w| = |x_s - y_w|`; its vector and tensor sums are then
//! reflected by the caller (`S sum`, `S sum S`), and its body force taken as `S b`.
//!
//! Pair `k` of a list goes to lane `k mod 8`; each lane accumulates its pairs in order,
//! and the lanes are added as `((l0 + l4) + (l1 + l5)) + ((l2 + l6) + (l3 + l7))`. A
//! partial last group is padded with its first pair at a zero weight. The sums are
//! written once over [`Group`], eight lanes and their operations, for three kinds of
//! group: one AVX-512 register, two AVX2 registers, and eight numbers (the baseline).
//! Each performs the same IEEE operations lane by lane (no FMA), so that the three give
//! the same results bit for bit. In 2D and 3D alike: `D` numbers a position or
//! displacement and `D * D` a stress (column-major), the sums' arrays of three and nine
//! holding them in their first entries.

use crate::kernel::WendlandC6;
use crate::math::Real;
use crate::neighbors::SimdLevel;

// The lanes of a group, and their sum: those of the 3D pair sums.
use crate::pair_sums::{reduce, LANES};

/// Eight lanes and the lane-wise operations of the sums, with the loads of eight
/// particles' data into lanes.
///
/// # Safety
/// The methods run the group's instructions (AVX-512F, AVX2), which the calling function
/// must enable. A load reads the `n` numbers at `data + n j` for each of the eight `j`
/// and nothing else.
trait Group: Copy {
    unsafe fn splat(x: Real) -> Self;
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
    unsafe fn sqrt(self) -> Self;
    /// `self` where `self > b`, else `b`, lane by lane (as `maxpd`).
    unsafe fn max(self, b: Self) -> Self;
    unsafe fn from_lanes(l: [Real; LANES]) -> Self;
    unsafe fn lanes(self) -> [Real; LANES];
    /// The number at `data + j` for each `j`.
    unsafe fn one(data: *const Real, j: &[usize; LANES]) -> Self;
    /// The `n` numbers (2 to `N`) at `data + n j` for each `j`, as `n` groups, into the
    /// first `n` entries (the rest zeros).
    unsafe fn load<const N: usize>(data: *const Real, j: &[usize; LANES], n: usize) -> [Self; N];
}

/// The baseline group: eight numbers, each operation lane by lane.
#[derive(Clone, Copy)]
struct Scalar([Real; LANES]);

impl Scalar {
    #[inline(always)]
    fn zip(self, b: Self, f: impl Fn(Real, Real) -> Real) -> Self {
        Self(std::array::from_fn(|l| f(self.0[l], b.0[l])))
    }
}

impl Group for Scalar {
    #[inline(always)]
    unsafe fn splat(x: Real) -> Self {
        Self([x; LANES])
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        self.zip(b, |x, y| x + y)
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        self.zip(b, |x, y| x - y)
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        self.zip(b, |x, y| x * y)
    }
    #[inline(always)]
    unsafe fn sqrt(self) -> Self {
        Self(self.0.map(Real::sqrt))
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        self.zip(b, |x, y| if x > y { x } else { y })
    }
    #[inline(always)]
    unsafe fn from_lanes(l: [Real; LANES]) -> Self {
        Self(l)
    }
    #[inline(always)]
    unsafe fn lanes(self) -> [Real; LANES] {
        self.0
    }
    #[inline(always)]
    unsafe fn one(data: *const Real, j: &[usize; LANES]) -> Self {
        Self(j.map(|j| *data.add(j)))
    }
    #[inline(always)]
    unsafe fn load<const N: usize>(data: *const Real, j: &[usize; LANES], n: usize) -> [Self; N] {
        std::array::from_fn(|c| {
            if c < n {
                Self(j.map(|j| *data.add(n * j + c)))
            } else {
                Self([0.0; LANES])
            }
        })
    }
}

/// The x86 groups. No closure here calls an intrinsic: a closure is compiled without
/// its caller's target features, and its intrinsics would not be inlined.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Group, LANES};
    use crate::math::Real;
    use crate::pair_sums::avx2::halves;
    use std::arch::x86_64::*;

    /// The AVX2 group: lanes 0 to 3 in the first register, 4 to 7 in the second.
    #[derive(Clone, Copy)]
    pub(super) struct Avx2([__m256d; 2]);

    /// Numbers `k` and `k + 1` (`a` and `b`) of the four particles at `p`, as two
    /// registers `[a0 a1 a2 a3]` and `[b0 b1 b2 b3]`: the 16-byte pieces `[a0 b0 | a2
    /// b2]` and `[a1 b1 | a3 b3]` interleaved.
    #[inline(always)]
    unsafe fn pair4(p: &[*const Real; 4], k: usize) -> (__m256d, __m256d) {
        let even = halves(p[0].add(k), p[2].add(k));
        let odd = halves(p[1].add(k), p[3].add(k));
        (_mm256_unpacklo_pd(even, odd), _mm256_unpackhi_pd(even, odd))
    }

    /// The `n` numbers (2 or more) of the four particles at `p`, as `n` lanes, from
    /// 16-byte loads: pairs `(k, k + 1)`, and for an odd `n` the last from `(n - 2, n -
    /// 1)`. Nothing past a particle is read.
    #[inline(always)]
    unsafe fn load4<const N: usize>(p: &[*const Real; 4], n: usize) -> [__m256d; N] {
        debug_assert!((2..=N).contains(&n));
        let mut out = [_mm256_setzero_pd(); N];
        let mut k = 0;
        while k + 1 < n {
            let (a, b) = pair4(p, k);
            out[k] = a;
            out[k + 1] = b;
            k += 2;
        }
        if k < n {
            out[k] = pair4(p, k - 1).1;
        }
        out
    }

    /// A two-operand intrinsic applied to both registers of two AVX2 groups (a macro,
    /// not a closure: see the module above).
    macro_rules! both {
        ($op:ident, $a:expr, $b:expr) => {
            Avx2([$op($a.0[0], $b.0[0]), $op($a.0[1], $b.0[1])])
        };
    }

    impl Group for Avx2 {
        #[inline(always)]
        unsafe fn splat(x: Real) -> Self {
            Self([_mm256_set1_pd(x); 2])
        }
        #[inline(always)]
        unsafe fn add(self, b: Self) -> Self {
            both!(_mm256_add_pd, self, b)
        }
        #[inline(always)]
        unsafe fn sub(self, b: Self) -> Self {
            both!(_mm256_sub_pd, self, b)
        }
        #[inline(always)]
        unsafe fn mul(self, b: Self) -> Self {
            both!(_mm256_mul_pd, self, b)
        }
        #[inline(always)]
        unsafe fn sqrt(self) -> Self {
            Self([_mm256_sqrt_pd(self.0[0]), _mm256_sqrt_pd(self.0[1])])
        }
        #[inline(always)]
        unsafe fn max(self, b: Self) -> Self {
            both!(_mm256_max_pd, self, b)
        }
        #[inline(always)]
        unsafe fn from_lanes(l: [Real; LANES]) -> Self {
            Self([
                _mm256_loadu_pd(l.as_ptr()),
                _mm256_loadu_pd(l.as_ptr().add(4)),
            ])
        }
        #[inline(always)]
        unsafe fn lanes(self) -> [Real; LANES] {
            let mut l = [0.0; LANES];
            _mm256_storeu_pd(l.as_mut_ptr(), self.0[0]);
            _mm256_storeu_pd(l.as_mut_ptr().add(4), self.0[1]);
            l
        }
        #[inline(always)]
        unsafe fn one(data: *const Real, j: &[usize; LANES]) -> Self {
            let at = |l: usize| *data.add(j[l]);
            Self([
                _mm256_set_pd(at(3), at(2), at(1), at(0)),
                _mm256_set_pd(at(7), at(6), at(5), at(4)),
            ])
        }
        #[inline(always)]
        unsafe fn load<const N: usize>(
            data: *const Real,
            j: &[usize; LANES],
            n: usize,
        ) -> [Self; N] {
            let low = [0, 1, 2, 3].map(|l| data.add(n * j[l]));
            let high = [4, 5, 6, 7].map(|l| data.add(n * j[l]));
            let (a, b) = (load4::<N>(&low, n), load4::<N>(&high, n));
            let mut out = [Self([a[0], b[0]]); N];
            for c in 1..N {
                out[c] = Self([a[c], b[c]]);
            }
            out
        }
    }

    /// The AVX-512 group: one register.
    #[derive(Clone, Copy)]
    pub(super) struct Avx512(__m512d);

    /// Numbers `k` and `k + 1` (`a` and `b`) of the eight particles at `p`, as two
    /// registers `[a0 .. a7]` and `[b0 .. b7]`: the 16-byte pieces of the even particles
    /// `[a0 b0 | a2 b2 | a4 b4 | a6 b6]` and of the odd ones interleaved.
    #[inline(always)]
    unsafe fn pair8(p: &[*const Real; LANES], k: usize) -> (__m512d, __m512d) {
        let even = _mm512_insertf64x4(
            _mm512_castpd256_pd512(halves(p[0].add(k), p[2].add(k))),
            halves(p[4].add(k), p[6].add(k)),
            1,
        );
        let odd = _mm512_insertf64x4(
            _mm512_castpd256_pd512(halves(p[1].add(k), p[3].add(k))),
            halves(p[5].add(k), p[7].add(k)),
            1,
        );
        (_mm512_unpacklo_pd(even, odd), _mm512_unpackhi_pd(even, odd))
    }

    impl Group for Avx512 {
        #[inline(always)]
        unsafe fn splat(x: Real) -> Self {
            Self(_mm512_set1_pd(x))
        }
        #[inline(always)]
        unsafe fn add(self, b: Self) -> Self {
            Self(_mm512_add_pd(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn sub(self, b: Self) -> Self {
            Self(_mm512_sub_pd(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn mul(self, b: Self) -> Self {
            Self(_mm512_mul_pd(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn sqrt(self) -> Self {
            Self(_mm512_sqrt_pd(self.0))
        }
        #[inline(always)]
        unsafe fn max(self, b: Self) -> Self {
            Self(_mm512_max_pd(self.0, b.0))
        }
        #[inline(always)]
        unsafe fn from_lanes(l: [Real; LANES]) -> Self {
            Self(_mm512_loadu_pd(l.as_ptr()))
        }
        #[inline(always)]
        unsafe fn lanes(self) -> [Real; LANES] {
            let mut l = [0.0; LANES];
            _mm512_storeu_pd(l.as_mut_ptr(), self.0);
            l
        }
        #[inline(always)]
        unsafe fn one(data: *const Real, j: &[usize; LANES]) -> Self {
            let v = j.map(|j| *data.add(j));
            Self(_mm512_loadu_pd(v.as_ptr()))
        }
        #[inline(always)]
        unsafe fn load<const N: usize>(
            data: *const Real,
            j: &[usize; LANES],
            n: usize,
        ) -> [Self; N] {
            debug_assert!((2..=N).contains(&n));
            let p = j.map(|j| data.add(n * j));
            let mut out = [Self(_mm512_setzero_pd()); N];
            let mut k = 0;
            while k + 1 < n {
                let (a, b) = pair8(&p, k);
                out[k] = Self(a);
                out[k + 1] = Self(b);
                k += 2;
            }
            if k < n {
                out[k] = Self(pair8(&p, k - 1).1);
            }
            out
        }
    }
}

/// What both sums read: the kernel, and by sediment index the positions (`D` numbers a
/// particle) and volumes.
#[derive(Clone, Copy)]
pub(crate) struct WallGeometry<'a, const D: usize> {
    pub kernel: &'a WendlandC6,
    pub position: &'a [Real],
    pub volume: &'a [Real],
}

/// The groups of eight neighbours of `index` (see the module), each with its number of
/// pairs: eight, or fewer for a partial last group padded with its first neighbour.
#[inline(always)]
fn groups(index: &[u32]) -> impl Iterator<Item = ([usize; LANES], usize)> + '_ {
    let chunks = index.chunks_exact(LANES);
    let rest = chunks.remainder();
    let last = (!rest.is_empty()).then(|| {
        let j = std::array::from_fn(|l| *rest.get(l).unwrap_or(&rest[0]) as usize);
        (j, rest.len())
    });
    chunks
        .map(|c| (std::array::from_fn(|l| c[l] as usize), LANES))
        .chain(last)
}

/// For the group `j` of `pairs` pairs and the wall (or its preimage) at `x` (each
/// coordinate broadcast, the first `D`): `r = x_s - x_w` and the weight `V_s W(|r|)`,
/// zero beyond the support and in a partial group's padding lanes, with `|r|^2 =
/// (r_x^2 + r_y^2) + r_z^2`.
///
/// # Safety
/// The group's instructions enabled; every index below the lengths of `geometry`'s
/// arrays (a `D`-th of the positions').
#[inline(always)]
unsafe fn weights<G: Group, const D: usize>(
    geometry: &WallGeometry<'_, D>,
    x: &[G; 3],
    j: &[usize; LANES],
    pairs: usize,
) -> ([G; 3], G) {
    let k = geometry.kernel;
    let one = G::splat(1.0);
    let p = G::load::<3>(geometry.position.as_ptr(), j, D);
    let mut r = p;
    let mut r2 = G::splat(0.0);
    for a in 0..D {
        r[a] = p[a].sub(x[a]);
        r2 = if a == 0 {
            r[0].mul(r[0])
        } else {
            r2.add(r[a].mul(r[a]))
        };
    }
    let q = r2.sqrt().mul(G::splat(k.inv_support()));
    let u = one.sub(q).max(G::splat(0.0));
    let u2 = u.mul(u);
    let u4 = u2.mul(u2);
    let cubic = G::splat(25.0).add(G::splat(32.0).mul(q));
    let poly = one.add(q.mul(G::splat(8.0).add(q.mul(cubic))));
    let w = G::splat(k.value_scale()).mul(u4).mul(u4).mul(poly);
    let mut vw = G::one(geometry.volume.as_ptr(), j).mul(w);
    if pairs < LANES {
        vw = vw.mul(G::from_lanes(std::array::from_fn(|l| {
            if l < pairs {
                1.0
            } else {
                0.0
            }
        })));
    }
    (r, vw)
}

/// The Shepard sums: `sum V_s W` and `sum V_s W du_s` (the first `D` entries).
pub(crate) type ShepardSums = (Real, [Real; 3]);

/// The stress sums: `sum V_s W P_s` (column-major, the first `D * D` entries) and
/// `sum rho_s (b . r) V_s W`.
pub(crate) type StressSums = ([Real; 9], Real);

/// [`shepard`] over the group `G`.
#[inline(always)]
unsafe fn shepard_in<G: Group, const D: usize>(
    geometry: &WallGeometry<'_, D>,
    xw: [Real; 3],
    index: &[u32],
    du: &[Real],
) -> ShepardSums {
    let x = [G::splat(xw[0]), G::splat(xw[1]), G::splat(xw[2])];
    let mut w = G::splat(0.0);
    let mut d = [w; 3];
    for (j, pairs) in groups(index) {
        let (_, vw) = weights::<G, D>(geometry, &x, &j, pairs);
        let u = G::load::<3>(du.as_ptr(), &j, D);
        w = w.add(vw);
        for a in 0..D {
            d[a] = d[a].add(u[a].mul(vw));
        }
    }
    let mut sums = [0.0; 3];
    for a in 0..D {
        sums[a] = reduce(d[a].lanes());
    }
    (reduce(w.lanes()), sums)
}

/// [`stress`] over the group `G`.
#[inline(always)]
unsafe fn stress_in<G: Group, const D: usize>(
    geometry: &WallGeometry<'_, D>,
    (xw, body): ([Real; 3], [Real; 3]),
    index: &[u32],
    (piola, density): (&[Real], &[Real]),
) -> StressSums {
    let x = [G::splat(xw[0]), G::splat(xw[1]), G::splat(xw[2])];
    let b = [G::splat(body[0]), G::splat(body[1]), G::splat(body[2])];
    let mut h = G::splat(0.0);
    let mut p = [h; 9];
    for (j, pairs) in groups(index) {
        let (r, vw) = weights::<G, D>(geometry, &x, &j, pairs);
        let ps = G::load::<9>(piola.as_ptr(), &j, D * D);
        for c in 0..D * D {
            p[c] = p[c].add(ps[c].mul(vw));
        }
        let mut along = b[0].mul(r[0]);
        for a in 1..D {
            along = along.add(b[a].mul(r[a]));
        }
        h = h.add(G::one(density.as_ptr(), &j).mul(along).mul(vw));
    }
    let mut sums = [0.0; 9];
    for c in 0..D * D {
        sums[c] = reduce(p[c].lanes());
    }
    (sums, reduce(h.lanes()))
}

/// The copies of [`shepard_in`] and [`stress_in`] for each group, the x86 ones compiled
/// for their instructions.
macro_rules! copies {
    ($shepard:ident, $stress:ident, $group:ty $(, $feature:literal)?) => {
        $(#[target_feature(enable = $feature)])?
        #[inline(never)]
        unsafe fn $shepard<const D: usize>(
            g: &WallGeometry<'_, D>,
            xw: [Real; 3],
            index: &[u32],
            du: &[Real],
        ) -> ShepardSums {
            shepard_in::<$group, D>(g, xw, index, du)
        }

        $(#[target_feature(enable = $feature)])?
        #[inline(never)]
        unsafe fn $stress<const D: usize>(
            g: &WallGeometry<'_, D>,
            at: ([Real; 3], [Real; 3]),
            index: &[u32],
            data: (&[Real], &[Real]),
        ) -> StressSums {
            stress_in::<$group, D>(g, at, index, data)
        }
    };
}

#[cfg(target_arch = "x86_64")]
copies!(shepard_avx512, stress_avx512, x86::Avx512, "avx512f");
#[cfg(target_arch = "x86_64")]
copies!(shepard_avx2, stress_avx2, x86::Avx2, "avx2");
copies!(shepard_baseline, stress_baseline, Scalar);

/// The Shepard sums `(sum_s V_s W_ws, sum_s V_s W_ws du_s)` over the sediment neighbours
/// `index` of the wall (or its preimage) at `xw` (its first `D` coordinates), the
/// neighbours' displacements in `du` (`D` numbers a particle); zeros for no neighbour.
///
/// # Safety
/// With `n` the largest index plus one, `geometry.position` and `du` must hold at least
/// `D n` numbers and `geometry.volume` `n`; `level` at most the processor's
/// ([`crate::neighbors::simd_level`]).
pub(crate) unsafe fn shepard<const D: usize>(
    level: SimdLevel,
    geometry: &WallGeometry<'_, D>,
    xw: [Real; 3],
    index: &[u32],
    du: &[Real],
) -> ShepardSums {
    debug_assert!(D == 2 || D == 3);
    if index.is_empty() {
        return (0.0, [0.0; 3]);
    }
    #[cfg(target_arch = "x86_64")]
    match level {
        SimdLevel::Avx512 => return shepard_avx512(geometry, xw, index, du),
        SimdLevel::Avx2 => return shepard_avx2(geometry, xw, index, du),
        SimdLevel::Baseline => {}
    }
    let _ = level;
    shepard_baseline(geometry, xw, index, du)
}

/// The stress sums `(sum_s V_s W_ws P_s, sum_s rho_s (b . (x_s - x_w)) V_s W_ws)` over
/// the sediment neighbours `index` of the wall (or its preimage) at `xw` with the body
/// force per unit mass `body` (the first `D` entries of each), the neighbours' stresses
/// in `piola` (`D * D` numbers a particle, column-major) and densities in `density`;
/// zeros for no neighbour.
///
/// # Safety
/// As [`shepard`], with `piola` holding at least `D * D n` numbers and `density` `n`.
pub(crate) unsafe fn stress<const D: usize>(
    level: SimdLevel,
    geometry: &WallGeometry<'_, D>,
    (xw, body): ([Real; 3], [Real; 3]),
    index: &[u32],
    (piola, density): (&[Real], &[Real]),
) -> StressSums {
    debug_assert!(D == 2 || D == 3);
    if index.is_empty() {
        return ([0.0; 9], 0.0);
    }
    #[cfg(target_arch = "x86_64")]
    match level {
        SimdLevel::Avx512 => return stress_avx512(geometry, (xw, body), index, (piola, density)),
        SimdLevel::Avx2 => return stress_avx2(geometry, (xw, body), index, (piola, density)),
        SimdLevel::Baseline => {}
    }
    let _ = level;
    stress_baseline(geometry, (xw, body), index, (piola, density))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Kernel;
    use crate::pair_sums::tests::values;

    /// The three groups' sums (those the processor runs) in `D` dimensions on every list
    /// length from 0 to 39, with neighbours inside and beyond the support: the same
    /// bits, and the plain pair-by-pair sums, which leave out the pairs beyond it, to
    /// round-off.
    fn groups_agree<const D: usize>() {
        let n = 64;
        // Points within 0.08 m of the origin along each axis, about a wall at `xw`,
        // against the kernel's support of 0.06 m: many of them beyond it.
        let position: Vec<Real> = values(D * n, 11).iter().map(|v| 0.08 * v).collect();
        let piola = values(D * D * n, 12);
        let du = values(D * n, 13);
        let volume: Vec<Real> = values(n, 14).iter().map(|v| 1.0 + v.abs()).collect();
        let density: Vec<Real> = values(n, 15).iter().map(|v| 1500.0 + 100.0 * v).collect();
        let kernel = WendlandC6::new(D, 0.03).unwrap();
        let geometry = WallGeometry::<D> {
            kernel: &kernel,
            position: &position,
            volume: &volume,
        };
        let first =
            |v: [Real; 3]| std::array::from_fn::<Real, 3, _>(|a| if a < D { v[a] } else { 0.0 });
        let xw = first([0.002, -0.001, 0.003]);
        let body = first([0.3, -9.81, -9.81]);
        let levels: Vec<SimdLevel> = [SimdLevel::Avx2, SimdLevel::Avx512]
            .into_iter()
            .filter(|&l| l <= crate::neighbors::simd::processor_level())
            .collect();
        let bits = |v: &[Real]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let mut beyond = 0;
        for len in 0..40 {
            let index: Vec<u32> = (0..len).map(|k| ((k * 7 + 3) % n) as u32).collect();
            let data = (&piola[..], &density[..]);
            // SAFETY: every index is below n (taken modulo n); only the processor's levels.
            let base = SimdLevel::Baseline;
            let (w, d) = unsafe { shepard(base, &geometry, xw, &index, &du) };
            let (p, h) = unsafe { stress(base, &geometry, (xw, body), &index, data) };
            for &level in &levels {
                let (wl, dl) = unsafe { shepard(level, &geometry, xw, &index, &du) };
                let (pl, hl) = unsafe { stress(level, &geometry, (xw, body), &index, data) };
                let what = format!("{D}D, {len} pairs, {level:?}");
                assert_eq!(bits(&[w]), bits(&[wl]), "{what}");
                assert_eq!(bits(&d), bits(&dl), "{what}");
                assert_eq!(bits(&p), bits(&pl), "{what}");
                assert_eq!(bits(&[h]), bits(&[hl]), "{what}");
            }
            // One pair at a time, the pairs beyond the support left out.
            let (mut pw, mut pd, mut pp, mut ph) = (0.0, [0.0; 3], [0.0; 9], 0.0);
            let mut scale: Real = 0.0;
            for &j in &index {
                let j = j as usize;
                let r: Vec<Real> = (0..D).map(|a| position[D * j + a] - xw[a]).collect();
                let wk = kernel.value(r.iter().map(|c| c * c).sum::<Real>().sqrt());
                if wk == 0.0 {
                    beyond += 1;
                    continue;
                }
                let vw = volume[j] * wk;
                pw += vw;
                for a in 0..D {
                    pd[a] += du[D * j + a] * vw;
                }
                for c in 0..D * D {
                    pp[c] += piola[D * D * j + c] * vw;
                }
                let along: Real = (0..D).map(|a| body[a] * r[a]).sum();
                ph += density[j] * along * vw;
                scale = scale.max(vw).max((density[j] * along * vw).abs());
            }
            let tol = 1e-13 * (len as Real).max(1.0) * scale;
            let what = format!("{D}D, {len} pairs");
            assert!((w - pw).abs() <= tol, "Shepard sum, {what}");
            for a in 0..3 {
                assert!((d[a] - pd[a]).abs() <= tol, "displacement sum, {what}");
            }
            for c in 0..9 {
                assert!((p[c] - pp[c]).abs() <= tol, "stress sum, {what}");
            }
            assert!((h - ph).abs() <= tol, "hydrostatic sum, {what}");
        }
        assert!(
            beyond > 100,
            "the lists must reach beyond the support: {beyond} pairs"
        );
    }

    #[test]
    fn the_three_groups_agree_bit_for_bit_and_with_the_plain_sums_in_3d() {
        groups_agree::<3>();
    }

    #[test]
    fn the_three_groups_agree_bit_for_bit_and_with_the_plain_sums_in_2d() {
        groups_agree::<2>();
    }
}
