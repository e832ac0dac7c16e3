//! The pairs of a Verlet list that lie inside the kernel support at the current
//! positions, moved to the front of each particle's list once per step.
//!
//! A Verlet list holds every pair closer than `H + skin` at its build, so about a third
//! of its pairs (in 2D, skin 0.1 H) lie outside the support at any given step. Testing
//! each pair in every pass costs a branch that the processor cannot predict; instead the
//! start of each step partitions every particle's list in place, in-support neighbours
//! first, and optionally stores their kernel gradients alongside. The passes then run
//! branch-free over exactly the pairs that contribute. The partition is stable, and a
//! function of the particle's own list and positions only, so the order of every sum is
//! the same for any thread count.

use super::NeighborList;
use crate::kernel::{Kernel, WendlandC6};
use crate::math::VecD;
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
    /// Reads element `k`.
    ///
    /// # Safety
    /// As for [`Self::write`].
    #[inline]
    pub(crate) unsafe fn read(&self, k: usize) -> T
    where
        T: Copy,
    {
        // SAFETY: guaranteed by the caller.
        unsafe { self.0.add(k).read() }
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
    /// `grad_i W_ij` of each in-support pair in the list's slots, when gradients are
    /// cached (empty otherwise).
    gradient: Vec<VecD<D>>,
}

impl<const D: usize> ActivePairs<D> {
    /// Moves the pairs of `list` (queries `from`, neighbours `to`) strictly inside the
    /// support of `kernel` to the front of each particle's list, keeping their order,
    /// and with `cache_gradients` stores their kernel gradients.
    pub fn update(
        &mut self,
        list: &mut NeighborList,
        from: &[VecD<D>],
        to: &[VecD<D>],
        kernel: &WendlandC6,
        cache_gradients: bool,
    ) {
        let support = kernel.support_radius();
        let h2 = support * support;
        let pairs = list.pair_count();
        assert!(pairs <= u32::MAX as usize, "too many neighbour pairs");
        self.end.resize(list.len(), 0);
        if cache_gradients {
            self.gradient.resize(pairs, VecD::<D>::zeros());
        } else {
            self.gradient = Vec::new();
        }
        let (offsets, indices) = list.parts_mut();
        let index = DisjointWriter::new(indices);
        let gradient = DisjointWriter::new(&mut self.gradient);
        self.end.par_iter_mut().enumerate().for_each(|(i, end)| {
            let range = offsets[i]..offsets[i + 1];
            let xi = from[i];
            let mut stash = [0u32; STASH];
            let mut spill = Vec::new();
            let mut outside = 0;
            let mut k = range.start;
            for slot in range.clone() {
                // SAFETY: slots of particle i's own range (k never passes `slot`), which no
                // other particle reads or writes; each slot is read before it is written.
                let j = unsafe { index.read(slot) };
                let xij = xi - to[j as usize];
                let r2 = xij.norm_squared();
                if r2 < h2 {
                    unsafe {
                        index.write(k, j);
                        if cache_gradients {
                            gradient.write(k, xij * kernel.gradient_factor(r2.sqrt()));
                        }
                    }
                    k += 1;
                } else if outside < STASH {
                    stash[outside] = j;
                    outside += 1;
                } else {
                    spill.push(j);
                }
            }
            *end = k as u32;
            for j in stash[..outside].iter().chain(&spill) {
                // SAFETY: as above; the set-aside neighbours fill the rest of the range.
                unsafe { index.write(k, *j) };
                k += 1;
            }
            debug_assert_eq!(k, range.end);
        });
    }

    /// Neighbours of particle `i` inside the support (`list` is the list of the update).
    #[inline]
    pub fn of<'a>(&self, list: &'a NeighborList, i: usize) -> &'a [u32] {
        &list.indices()[list.range(i).start..self.end[i] as usize]
    }

    /// Neighbours of particle `i` inside the support and their cached kernel gradients
    /// (empty gradients unless the update cached them).
    #[inline]
    pub fn with_gradients<'a>(
        &'a self,
        list: &'a NeighborList,
        i: usize,
    ) -> (&'a [u32], &'a [VecD<D>]) {
        let r = list.range(i).start..self.end[i] as usize;
        (&list.indices()[r.clone()], &self.gradient[r])
    }

    /// Number of in-support pairs.
    pub fn count(&self, list: &NeighborList) -> usize {
        (0..list.len())
            .map(|i| self.end[i] as usize - list.range(i).start)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Real;
    use crate::neighbors::{CellGrid, NeighborList};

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
        active.update(&mut list, &pts, &pts, &kernel, true);
        let h2: Real = kernel.support_radius().powi(2);
        let mut skipped = 0;
        for i in 0..pts.len() {
            let inside = |j: &u32| (pts[i] - pts[*j as usize]).norm_squared() < h2;
            let expected: Vec<u32> = before.of(i).iter().copied().filter(inside).collect();
            skipped += before.of(i).len() - expected.len();
            let (got, grads) = active.with_gradients(&list, i);
            assert_eq!(got, &expected[..], "particle {i}");
            for (&j, g) in got.iter().zip(grads) {
                let xij = pts[i] - pts[j as usize];
                assert_eq!(*g, xij * kernel.gradient_factor(xij.norm()));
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
        active.update(&mut list, &pts, &pts, &kernel, false);
        assert_eq!(list, partitioned);
    }
}
