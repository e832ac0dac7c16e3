//! The pairs of a Verlet list that lie inside the kernel support at the current
//! positions, moved to the front of each particle's list once per step.
//!
//! A Verlet list holds every pair closer than `H + skin` at its build, so about a third
//! of its pairs (in 2D, skin 0.1 H) lie outside the support at any given step. Testing
//! each pair in every pass costs a branch that the processor cannot predict; instead the
//! start of each step partitions every particle's list in place, in-support neighbours
//! first, and optionally stores their kernel-gradient factors `F(r_ij)` alongside (8 bytes
//! a pair; the passes form `grad_i W_ij = F(r_ij) x_ij` from the positions, which stay
//! in cache, instead of reading a stored 16-byte vector). The passes then run
//! branch-free over exactly the pairs that contribute. The partition is stable, and a
//! function of the particle's own list and positions only, so the order of every sum is
//! the same for any thread count.
//!
//! The lists of a scene hold their core first: the pairs closer than `H - skin` at the
//! build ([`NeighborList::core`]), which stay inside the support until the next build,
//! since a build comes before any particle has moved more than half the skin. The
//! partition leaves them in place untested (where it stores factors it still forms their
//! squared distances, or in 3D with AVX2 the factors of all in-support pairs once the
//! rest is partitioned) and partitions only the rest: with a skin of 0.1 H, about two
//! thirds of a 2D list and half of a 3D one are core.

use super::NeighborList;
use crate::kernel::{Kernel, WendlandC6};
use crate::math::{Real, VecD};
use rayon::prelude::*;

/// A raw pointer that threads may share to write disjoint elements of one buffer.
#[derive(Clone, Copy)]
pub(crate) struct DisjointWriter<T>(*mut T);

// SAFETY: the writer is only used to write elements that no other thread touches (each
// particle writes only its own slots of a list), and the buffer outlives the parallel
// region that uses it.
unsafe impl<T: Send> Send for DisjointWriter<T> {}
unsafe impl<T: Send> Sync for DisjointWriter<T> {}

impl<T> DisjointWriter<T> {
    pub(crate) fn new(buffer: &mut [T]) -> Self {
        Self(buffer.as_mut_ptr())
    }
    /// Writes `value` at `k`.
    ///
    /// # Safety
    /// `k` must lie inside the buffer, and no other thread may read or write element `k`
    /// while the writer is in use.
    #[inline]
    pub(crate) unsafe fn write(&self, k: usize, value: T) {
        // SAFETY: guaranteed by the caller.
        unsafe { self.0.add(k).write(value) }
    }
    /// Elements `range` as an exclusive slice.
    ///
    /// # Safety
    /// `range` must lie inside the buffer, and no other thread may read or write its
    /// elements while the slice lives.
    #[inline]
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn slice(&self, range: std::ops::Range<usize>) -> &mut [T] {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(range.start), range.len()) }
    }
}

/// Most outside-support neighbours a particle sets aside on the stack during the
/// partition; a particle with more uses a heap buffer.
const STASH: usize = 128;

/// The in-support pairs of one [`NeighborList`] at the positions of the last
/// [`ActivePairs::update`], which partitioned the list in place.
#[derive(Debug, Clone, Default)]
pub struct ActivePairs<const D: usize> {
    /// One past the last in-support pair of each particle (pair index into the list).
    end: Vec<u32>,
    /// The kernel-gradient factor `F(r_ij)` (`grad_i W_ij = F(r_ij) (x_i - x_j)`) of each
    /// in-support pair in the list's slots, when cached (empty otherwise).
    factor: Vec<Real>,
}

impl<const D: usize> ActivePairs<D> {
    /// Moves the pairs of `list` (query `i` at `from(i)`, neighbours `to`) strictly
    /// inside the support of `kernel` to the front of each particle's list, keeping
    /// their order, and with `cache_gradients` stores their kernel-gradient factors.
    ///
    /// The list's core ([`NeighborList::core`]) is taken as inside without a test
    /// (checked in debug builds): a list built with a core radius of `H - skin` must be
    /// updated only at positions within half the skin of those of its build, which is
    /// what [`super::SceneNeighbors::needs_rebuild`] enforces.
    pub fn update(
        &mut self,
        list: &mut NeighborList,
        from: impl Fn(usize) -> VecD<D> + Sync,
        to: &[VecD<D>],
        kernel: &WendlandC6,
        cache_gradients: bool,
    ) {
        let h = kernel.support_radius();
        let h2 = h * h;
        self.reserve(list, cache_gradients);
        assert!(
            to.len() >= list.targets(),
            "`to` has {} points, the list indexes {}",
            to.len(),
            list.targets()
        );
        let (offsets, cores, indices) = list.parts_mut();
        let index = DisjointWriter::new(indices);
        let factor = DisjointWriter::new(&mut self.factor);
        let kernel = *kernel;
        let wide = D == 3 && super::simd::simd_level() >= super::simd::SimdLevel::Avx2;
        self.end
            .par_iter_mut()
            .enumerate()
            .with_min_len(crate::parallel::HEAVY)
            .for_each(|(i, end)| {
                let range = offsets[i]..offsets[i + 1];
                if range.is_empty() {
                    // Nothing to partition (most particles of an image's list).
                    *end = range.start as u32;
                    return;
                }
                // The core pairs (the first of the range) lie inside the support until the
                // next build; only the rest is tested.
                let core = super::core_count(cores, i);
                // SAFETY: particle i's own range of the list (and of the factors, when cached),
                // which no other particle reads or writes while the update runs. As local
                // exclusive slices they let the compiler keep the loop's state in registers.
                let slots = unsafe { index.slice(range.clone()) };
                let factors = if cache_gradients {
                    unsafe { factor.slice(range.clone()) }
                } else {
                    &mut []
                };
                // Outside-support neighbours wait here until the in-support ones are in place.
                // Left uninitialised: zeroing it costs about a seventh of the partition.
                let mut stash = [std::mem::MaybeUninit::<u32>::uninit(); STASH];
                let mut spill = Vec::new();
                let (k, outside) = partition(
                    wide,
                    slots,
                    core,
                    factors,
                    &from(i),
                    to,
                    h2,
                    &kernel,
                    &mut stash,
                    &mut spill,
                );
                *end = (range.start + k) as u32;
                // SAFETY: the first `outside` stash slots were written by the partition.
                let stashed = stash[..outside].iter().map(|j| unsafe { j.assume_init() });
                // The set-aside neighbours fill the rest of the range, in order.
                for (dst, j) in slots[k..]
                    .iter_mut()
                    .zip(stashed.chain(spill.iter().copied()))
                {
                    *dst = j;
                }
            });
    }

    /// Sizes the buffers for `list` (a no-op when they fit already). [`Self::update`]
    /// does it too; calling it first on the thread that owns the buffers keeps their
    /// growth out of a parallel region, where the allocator may serve it from another
    /// thread's arena and keep the old buffer resident beside the new one (measured:
    /// 28 MiB more peak memory for a 2D scene of 1e5 particles on two threads).
    pub fn reserve(&mut self, list: &NeighborList, cache_gradients: bool) {
        let pairs = list.pair_count();
        assert!(pairs <= u32::MAX as usize, "too many neighbour pairs");
        self.end.resize(list.len(), 0);
        if cache_gradients {
            self.factor.resize(pairs, 0.0);
        } else {
            self.factor = Vec::new();
        }
    }

    /// Neighbours of particle `i` inside the support (`list` is the list of the update).
    #[inline]
    pub fn of<'a>(&self, list: &'a NeighborList, i: usize) -> &'a [u32] {
        &list.indices()[list.range(i).start..self.end[i] as usize]
    }

    /// Neighbours of particle `i` inside the support and their cached kernel-gradient
    /// factors `F(r_ij)`; only where the update cached them (it panics otherwise, unless
    /// the particle has no neighbours).
    #[inline]
    pub fn with_factors<'a>(&'a self, list: &'a NeighborList, i: usize) -> (&'a [u32], &'a [Real]) {
        let r = list.range(i).start..self.end[i] as usize;
        (&list.indices()[r.clone()], &self.factor[r])
    }

    /// Number of in-support pairs.
    pub fn count(&self, list: &NeighborList) -> usize {
        (0..list.len())
            .map(|i| self.end[i] as usize - list.range(i).start)
            .sum()
    }
}

/// The partition of one particle's list: the in-support neighbours to the front of
/// `slots` in order, their factors into `factors` when it is not empty (their squared
/// distances first, then the factors in one vectorised loop,
/// [`super::simd::factors_from_squared_distances`]), the outside ones into `stash`
/// and, past its capacity, `spill`. The first `core` slots are in support and stay
/// where they are (only their squared distances are formed, for the factors); the rest
/// is tested. Returns (in-support count, stashed count). With `wide` (3D, a processor
/// with AVX2) the tested part's groups of four go through [`avx2::groups_3d`] first,
/// and the factors, if stored, are computed from the positions after the partition
/// ([`avx2::factors_3d`]); the partition and the factors are the same either way.
#[allow(clippy::too_many_arguments)]
#[inline]
fn partition<const D: usize>(
    wide: bool,
    slots: &mut [u32],
    core: usize,
    factors: &mut [Real],
    xi: &VecD<D>,
    to: &[VecD<D>],
    h2: Real,
    kernel: &WendlandC6,
    stash: &mut [std::mem::MaybeUninit<u32>; STASH],
    spill: &mut Vec<u32>,
) -> (usize, usize) {
    let cache = !factors.is_empty();
    let xi = *xi;
    assert!(
        core <= slots.len(),
        "core of {core} in a list of {}",
        slots.len()
    );
    // 3D with AVX2: the factors from the positions after the partition, four at a time.
    let wide_factors = cfg!(target_arch = "x86_64") && wide && D == 3 && cache;
    let squares = cache && !wide_factors;
    if squares {
        for (f, &j) in factors[..core].iter_mut().zip(&slots[..core]) {
            // SAFETY: j < to.len() (the caller's assertion on the list's targets).
            let r2 = (xi - unsafe { *to.get_unchecked(j as usize) }).norm_squared();
            debug_assert!(r2 < h2, "a core pair outside the support");
            *f = r2;
        }
    } else if cfg!(debug_assertions) {
        for &j in &slots[..core] {
            let r2 = (xi - to[j as usize]).norm_squared();
            assert!(r2 < h2, "a core pair outside the support");
        }
    }
    let (k, outside) = partition_tested(
        wide,
        &mut slots[core..],
        if squares {
            &mut factors[core..]
        } else {
            &mut []
        },
        &xi,
        to,
        h2,
        stash,
        spill,
    );
    if squares {
        super::simd::factors_from_squared_distances(&mut factors[..core + k], kernel);
    }
    #[cfg(target_arch = "x86_64")]
    if wide_factors {
        let xi: [Real; 3] = std::array::from_fn(|a| xi[a]);
        // SAFETY: `wide` only where the processor has AVX2; every index of the list is
        // below to.len() (the caller's assertion), `to` holds three numbers a point
        // (D == 3), and `factors` one a slot.
        unsafe {
            avx2::factors_3d(
                &slots[..core + k],
                &xi,
                crate::math::flat(to),
                &mut factors[..core + k],
                kernel,
            )
        };
    }
    (core + k, outside)
}

/// The tested part of [`partition`]: the in-support neighbours of `slots` to its front
/// with their squared distances in `factors` (when not empty), the others into `stash`
/// and `spill`. Returns (in-support count, stashed count).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn partition_tested<const D: usize>(
    wide: bool,
    slots: &mut [u32],
    factors: &mut [Real],
    xi: &VecD<D>,
    to: &[VecD<D>],
    h2: Real,
    stash: &mut [std::mem::MaybeUninit<u32>; STASH],
    spill: &mut Vec<u32>,
) -> (usize, usize) {
    let cache = !factors.is_empty();
    let xi = *xi;
    let (mut k, mut outside) = (0, 0);
    if D == 2 && slots.len() <= STASH {
        // Branch-free in 2D: every neighbour is written both to the front (slot k) and
        // to the stash, and only the counts depend on the test (measured: the 2D
        // partition 1.08x faster than with the branch). In 3D the scalar loop keeps the
        // branch (the branch-free one measured 0.79x there: its longer lists, built
        // from a 5 x 5 x 5 block of cells, put the outside pairs in runs the processor
        // predicts), and with AVX2 takes only the tail after the groups of four. An
        // AVX2 copy of the 2D loop with the same groups was 1.04x on this pass, within
        // the noise on the step, and was not kept. The stash holds the whole list, so
        // its writes need no bound.
        for slot in 0..slots.len() {
            // SAFETY: slot < slots.len(); j < to.len() (the caller's assertion on the
            // list's targets); k <= slot and outside <= slot < slots.len() <= STASH; when
            // cached, factors.len() == slots.len(). Slot k has been read already.
            unsafe {
                let j = *slots.get_unchecked(slot);
                let r2 = (xi - *to.get_unchecked(j as usize)).norm_squared();
                let inside = r2 < h2;
                *slots.get_unchecked_mut(k) = j;
                if cache {
                    // The in-support r² wait in the factors' slots; the factors
                    // follow in one vectorised loop.
                    *factors.get_unchecked_mut(k) = r2;
                }
                stash.get_unchecked_mut(outside).write(j);
                k += inside as usize;
                outside += !inside as usize;
            }
        }
        return (k, outside);
    }
    let mut first = 0;
    #[cfg(target_arch = "x86_64")]
    if wide && D == 3 && !cache {
        let xi: [Real; 3] = std::array::from_fn(|a| xi[a]);
        // SAFETY: `wide` only where the processor has AVX2; every index of the list is
        // below to.len() (the caller's assertion), and `to` holds three numbers a point
        // (D == 3).
        (first, k, outside) =
            unsafe { avx2::groups_3d(slots, &xi, crate::math::flat(to), h2, stash) };
    }
    let _ = wide;
    for slot in first..slots.len() {
        let j = slots[slot];
        let xij = xi - to[j as usize];
        let r2 = xij.norm_squared();
        if r2 < h2 {
            // SAFETY: k <= slot < slots.len() (k counts a subset of the slots read), and
            // when cached, factors.len() == slots.len(); slot k has been read.
            unsafe {
                *slots.get_unchecked_mut(k) = j;
                if cache {
                    // The in-support r² wait in the factors' slots; the factors
                    // follow in one vectorised loop.
                    *factors.get_unchecked_mut(k) = r2;
                }
            }
            k += 1;
        } else if outside < STASH {
            stash[outside].write(j);
            outside += 1;
        } else {
            spill.push(j);
        }
    }
    (k, outside)
}

/// The 3D partition four neighbours at a time in AVX2.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::super::simd::FRONT;
    use super::STASH;
    use crate::kernel::WendlandC6;
    use crate::math::Real;
    use crate::pair_sums::avx2::{gradient_factors, separations};
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    /// The kernel-gradient factors of the neighbours `slots` (all inside the support)
    /// of the particle at `xi` into `factors`, one a slot: [`WendlandC6::gradient_factor_inside`]
    /// of `sqrt(r²)`, `r²` formed as the scalar loop forms it, four at a time, the rest
    /// one by one; the same bits as the squared distances followed by
    /// [`super::super::simd::factors_from_squared_distances`].
    ///
    /// # Safety
    /// The processor must have AVX2; every index of `slots` must be below `to.len() /
    /// 3`, and `factors` as long as `slots`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn factors_3d(
        slots: &[u32],
        xi: &[Real; 3],
        to: &[Real],
        factors: &mut [Real],
        kernel: &WendlandC6,
    ) {
        debug_assert_eq!(slots.len(), factors.len());
        let xv = xi.map(|c| _mm256_set1_pd(c));
        let mut groups = slots.chunks_exact(4);
        let mut at = 0;
        for group in &mut groups {
            let j = [0, 1, 2, 3].map(|l| group[l] as usize);
            // SAFETY: the indices are below to.len() / 3, and at + 4 <= factors.len()
            // (the caller's promises).
            unsafe {
                let (_, r2) = separations(&xv, to.as_ptr(), j);
                _mm256_storeu_pd(factors.as_mut_ptr().add(at), gradient_factors(kernel, r2));
            }
            at += 4;
        }
        for (f, &j) in factors[at..].iter_mut().zip(groups.remainder()) {
            let x = &to[3 * j as usize..3 * j as usize + 3];
            let d = [xi[0] - x[0], xi[1] - x[1], xi[2] - x[2]];
            *f = kernel.gradient_factor_inside(((d[0] * d[0] + d[1] * d[1]) + d[2] * d[2]).sqrt());
        }
    }

    /// The partition of the groups of four at the front of a 3D list `slots` (of the
    /// particle at `xi`; `to` three numbers a point): each neighbour's `r²` as the
    /// scalar loop forms it, `(d_x^2 + d_y^2) + d_z^2`, tested against `h2` lane by
    /// lane, the in-support neighbours stored at the front of `slots` and the others in
    /// `stash`, each in order. Stops at the last full group or where the stash could
    /// overflow; returns (first slot not partitioned, in-support count, stashed count),
    /// from which the scalar loop goes on.
    ///
    /// # Safety
    /// The processor must have AVX2, and every index of `slots` must be below
    /// `to.len() / 3`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn groups_3d(
        slots: &mut [u32],
        xi: &[Real; 3],
        to: &[Real],
        h2: Real,
        stash: &mut [MaybeUninit<u32>; STASH],
    ) -> (usize, usize, usize) {
        let xv = xi.map(|c| _mm256_set1_pd(c));
        let h2 = _mm256_set1_pd(h2);
        let (s, out) = (slots.as_mut_ptr(), stash.as_mut_ptr());
        let (mut slot, mut k, mut outside) = (0, 0, 0);
        while slot + 4 <= slots.len() && outside + 4 <= STASH {
            // SAFETY: slot + 4 <= slots.len(); the indices are below to.len() / 3 (the
            // caller's promise). The writes: k <= slot, so slots k..k + 4 lie inside the
            // list and at or before this group, which has been read; stash outside..
            // outside + 4 lies inside the stash (the loop's condition).
            unsafe {
                let group = _mm_castsi128_ps(_mm_loadu_si128(s.add(slot) as *const __m128i));
                let j = [0, 1, 2, 3].map(|l| *s.add(slot + l) as usize);
                let (_, r2) = separations(&xv, to.as_ptr(), j);
                let inside = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(r2, h2)) as usize;
                let front = _mm_loadu_si128(FRONT[inside].as_ptr() as *const __m128i);
                let back = _mm_loadu_si128(FRONT[inside ^ 15].as_ptr() as *const __m128i);
                _mm_storeu_ps(s.add(k) as *mut f32, _mm_permutevar_ps(group, front));
                _mm_storeu_ps(out.add(outside) as *mut f32, _mm_permutevar_ps(group, back));
                let n = inside.count_ones() as usize;
                k += n;
                outside += 4 - n;
            }
            slot += 4;
        }
        (slot, k, outside)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Kernel;
    use crate::neighbors::{CellGrid, NeighborList};

    /// A xorshift generator of numbers in [0, 1) from `seed`.
    fn uniform(mut state: u64) -> impl FnMut() -> f64 {
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn in_support_pairs_come_first_in_list_order() {
        let pts: Vec<VecD<2>> = (0..400)
            .map(|k| {
                let (a, b) = ((k % 20) as f64, (k / 20) as f64);
                VecD::<2>::new(0.01 * a + 0.001 * (b * 7.0).sin(), 0.01 * b)
            })
            .collect();
        let kernel = WendlandC6::new(2, 0.015).unwrap();
        let radius = 1.2 * kernel.support_radius();
        let domain = (VecD::<2>::repeat(0.0), VecD::<2>::repeat(0.2));
        let grid = CellGrid::new(&pts, radius, domain);
        let mut list = NeighborList::build(&pts, &grid, radius, true);
        let before = list.clone();
        let mut active = ActivePairs::<2>::default();
        active.update(&mut list, |i| pts[i], &pts, &kernel, true);
        let h2: Real = kernel.support_radius().powi(2);
        let mut skipped = 0;
        for i in 0..pts.len() {
            let inside = |j: &u32| (pts[i] - pts[*j as usize]).norm_squared() < h2;
            let expected: Vec<u32> = before.of(i).iter().copied().filter(inside).collect();
            skipped += before.of(i).len() - expected.len();
            let (got, factors) = active.with_factors(&list, i);
            assert_eq!(got, &expected[..], "particle {i}");
            assert_eq!(factors.len(), got.len());
            for (&j, f) in got.iter().zip(factors) {
                let xij = pts[i] - pts[j as usize];
                assert_eq!(*f, kernel.gradient_factor(xij.norm()));
            }
            // The list still holds every neighbour: the outside ones follow, in order.
            let rest: Vec<u32> = before
                .of(i)
                .iter()
                .copied()
                .filter(|j| !inside(j))
                .collect();
            assert_eq!(&list.of(i)[got.len()..], &rest[..], "particle {i}");
        }
        assert!(skipped > 0, "the skin must hold pairs outside the support");
        assert_eq!(active.count(&list) + skipped, list.pair_count());
        // A second update at the same positions changes nothing.
        let partitioned = list.clone();
        active.update(&mut list, |i| pts[i], &pts, &kernel, false);
        assert_eq!(list, partitioned);
    }

    /// A scene's lists (cores of `H - skin`) partitioned at positions moved by up to
    /// half the skin from the build's, in random directions and, for one pair, straight
    /// apart from a distance just inside the core: the in-support pairs are those of
    /// brute force at the moved positions, in list order, with the core pairs among them.
    fn core_pairs_stay_inside<const D: usize>() {
        use crate::neighbors::SceneNeighbors;
        let dx = 0.01;
        let kernel = WendlandC6::new(D, 1.5 * dx).unwrap();
        let h = kernel.support_radius();
        let skin = 0.1 * h;
        let mut next = uniform(0x5DEE_CE66_D1CE_4E5B);
        let side: usize = if D == 2 { 24 } else { 9 };
        let mut pts: Vec<VecD<D>> = (0..side.pow(D as u32))
            .map(|k| {
                VecD::<D>::from_fn(|a, _| {
                    let cell = (k / side.pow(a as u32)) % side;
                    dx * (cell as f64 + 0.3 * (next() - 0.5))
                })
            })
            .collect();
        // The worst case: a pair at just inside the core radius, moved straight apart.
        let core_radius = (h - skin) - 1e-9 * h;
        let (a, b) = (pts.len() / 2, pts.len() / 2 + 1);
        pts[b] = pts[a];
        pts[b][0] += core_radius * (1.0 - 1e-15);
        let domain = (VecD::<D>::repeat(-0.1), VecD::<D>::repeat(0.4));
        let mut nb = SceneNeighbors::<D>::default();
        nb.build(&pts, &[], h, skin, domain);
        let limit = nb.rebuild_distance();
        let mut moved: Vec<VecD<D>> = pts
            .iter()
            .map(|x| {
                let dir = VecD::<D>::from_fn(|_, _| next() - 0.5);
                x + dir * (limit * (1.0 - 1e-12) / dir.norm())
            })
            .collect();
        moved[a] = pts[a];
        moved[b] = pts[b];
        moved[a][0] -= limit * (1.0 - 1e-12);
        moved[b][0] += limit * (1.0 - 1e-12);
        assert!(!nb.needs_rebuild(&moved, &[]));
        let list = &mut nb.sediment_sediment;
        let before = list.clone();
        assert!(before.of(a)[..before.core(a)].contains(&(b as u32)));
        let mut active = ActivePairs::<D>::default();
        active.update(list, |i| moved[i], &moved, &kernel, D == 2);
        let mut cores = 0;
        for (i, xi) in moved.iter().enumerate() {
            let inside = |j: &u32| (xi - moved[*j as usize]).norm_squared() < h * h;
            let expected: Vec<u32> = before.of(i).iter().copied().filter(inside).collect();
            assert_eq!(active.of(list, i), &expected[..], "particle {i}");
            assert!(
                before.of(i)[..before.core(i)].iter().all(inside),
                "particle {i}"
            );
            cores += before.core(i);
        }
        assert!(cores > active.count(list) / 3, "{cores} core pairs");
        // The pair ended within a billionth or two of H of the support's edge.
        assert!((moved[a] - moved[b]).norm() > h - 2e-9 * h);
    }

    #[test]
    fn core_pairs_stay_inside_the_support_until_a_rebuild() {
        core_pairs_stay_inside::<2>();
        core_pairs_stay_inside::<3>();
    }

    /// The 3D partition with its groups of four in AVX2 and the scalar one: the same
    /// in-support neighbours in the same order, and the same set-aside ones (stash and
    /// spill), for every short length, lists whose outside neighbours overflow the
    /// stash, and a point at exactly the support radius (outside).
    #[test]
    fn the_3d_partition_is_the_same_four_at_a_time() {
        if !crate::neighbors::simd::processor_has_avx2() {
            // No AVX2 on this processor: no vector copy to compare.
            return;
        }
        let kernel = WendlandC6::new(3, 0.015).unwrap();
        let h = kernel.support_radius();
        let mut next = uniform(0x9E37_79B9_7F4A_7C15);
        let xi = VecD::<3>::new(0.05, 0.04, 0.06);
        let mut to: Vec<VecD<3>> = (0..300)
            .map(|_| VecD::<3>::from_fn(|_, _| 0.05 + 0.08 * (next() - 0.5)))
            .collect();
        let mut on_edge = xi;
        on_edge[2] -= h;
        to.push(on_edge);
        let edge = (to.len() - 1) as u32;
        for len in (0..=70usize).chain([STASH - 3, STASH + 5, 3 * STASH + 2, 5 * STASH]) {
            let mut list: Vec<u32> = (0..len)
                .map(|_| (next() * to.len() as f64) as u32 % to.len() as u32)
                .collect();
            if len > 5 {
                list[5] = edge;
            }
            let run = |wide: bool| {
                let mut slots = list.clone();
                let mut stash = [std::mem::MaybeUninit::<u32>::uninit(); STASH];
                let mut spill = Vec::new();
                let (k, outside) = partition(
                    wide,
                    &mut slots,
                    0,
                    &mut [],
                    &xi,
                    &to,
                    h * h,
                    &kernel,
                    &mut stash,
                    &mut spill,
                );
                // SAFETY: the partition wrote the first `outside` stash slots.
                let set_aside: Vec<u32> = stash[..outside]
                    .iter()
                    .map(|j| unsafe { j.assume_init() })
                    .chain(spill)
                    .collect();
                (slots[..k].to_vec(), set_aside)
            };
            let (front, set_aside) = run(true);
            assert_eq!(
                (&front, &set_aside),
                (&run(false).0, &run(false).1),
                "len {len}"
            );
            let inside = |j: &u32| (xi - to[*j as usize]).norm_squared() < h * h;
            assert_eq!(
                front,
                list.iter().copied().filter(inside).collect::<Vec<_>>()
            );
            assert_eq!(front.len() + set_aside.len(), len);
            if len > 5 {
                assert!(!front.contains(&edge), "the support's edge lies outside");
            }
        }
    }

    #[test]
    fn every_factor_path_gives_the_same_bits() {
        factor_paths_agree::<2>();
        factor_paths_agree::<3>();
    }

    /// The partition's stored factors, the baseline and AVX2 copies of the factor loop
    /// and the kernel's own function, bit for bit, in D.
    fn factor_paths_agree<const D: usize>() {
        use crate::neighbors::simd;
        let kernel = WendlandC6::new(D, 0.015).unwrap();
        let h = kernel.support_radius();
        let h2 = h * h;
        // Points scattered over a box of a few supports; lists of every length from 0
        // to 60 (full chunks of eight, partial ones, none), in a scrambled order, with
        // points at exactly the support radius and at the particle itself.
        let mut next = uniform(0x2545_F491_4F6C_DD1D);
        let xi = VecD::<D>::repeat(0.05);
        let mut to: Vec<VecD<D>> = (0..200)
            .map(|_| VecD::<D>::from_fn(|_, _| 0.05 + 0.08 * (next() - 0.5)))
            .collect();
        let mut on_edge = xi;
        on_edge[0] += h;
        to.push(on_edge);
        to.push(xi);
        // Every short length (the branch-free partition), and lists longer than the
        // stash (the partition that spills).
        for len in (0..=60usize).chain([STASH, STASH + 1, 3 * STASH]) {
            let mut list: Vec<u32> = (0..len)
                .map(|_| (next() * to.len() as f64) as u32 % to.len() as u32)
                .collect();
            if len > 3 {
                list[1] = 200;
                list[2] = 201;
            }
            let inside = |j: &u32| (xi - to[*j as usize]).norm_squared() < h2;
            // Half of the in-support neighbours moved to the front as the list's core
            // (on odd lengths; none on even ones).
            let core = if len % 2 == 1 {
                list.iter().filter(|j| inside(j)).count() / 2
            } else {
                0
            };
            let front: Vec<u32> = list.iter().copied().filter(inside).take(core).collect();
            let mut later = list.clone();
            for j in &front {
                let at = later.iter().position(|x| x == j).unwrap();
                later.remove(at);
            }
            let list: Vec<u32> = front.into_iter().chain(later).collect();
            let mut a = list.clone();
            let mut fa = vec![0.0; len];
            let mut stash = [std::mem::MaybeUninit::<u32>::uninit(); STASH];
            let mut spill = Vec::new();
            let (k, outside) = partition(
                false, &mut a, core, &mut fa, &xi, &to, h2, &kernel, &mut stash, &mut spill,
            );
            let expected: Vec<u32> = list.iter().copied().filter(inside).collect();
            assert_eq!(a[..k], expected[..], "len {len}");
            let stashed: Vec<u32> = stash[..outside]
                .iter()
                .map(|j| unsafe { j.assume_init() })
                .chain(spill.iter().copied())
                .collect();
            let rest: Vec<u32> = list.iter().copied().filter(|j| !inside(j)).collect();
            assert_eq!(stashed, rest, "len {len}");
            assert_eq!(spill.is_empty(), rest.len() <= STASH, "len {len}");
            let want: Vec<u64> = a[..k]
                .iter()
                .map(|&j| {
                    let r = (xi - to[j as usize]).norm();
                    kernel.gradient_factor_inside(r).to_bits()
                })
                .collect();
            let bits = |f: &[Real]| f.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
            assert_eq!(bits(&fa[..k]), want, "partition, len {len}");
            // Both copies of the factor loop, on the squared distances.
            let r2: Vec<Real> = a[..k]
                .iter()
                .map(|&j| (xi - to[j as usize]).norm_squared())
                .collect();
            let mut lanes = r2.clone();
            simd::factors_lanes(&mut lanes, &kernel);
            assert_eq!(bits(&lanes), want, "baseline loop, len {len}");
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                let mut wide = r2.clone();
                // SAFETY: the processor has AVX2 (checked above).
                unsafe { simd::factors_avx2(&mut wide, &kernel) };
                assert_eq!(bits(&wide), want, "AVX2 loop, len {len}");
            }
        }
    }
}
