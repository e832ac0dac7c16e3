//! The pairs of a Verlet list that lie inside the kernel support at the current
//! positions, compacted once per step.
//!
//! A Verlet list holds every pair closer than `H + skin` at its build, so about a third
//! of its pairs (in 2D, skin 0.1 H) lie outside the support at any given step. Testing
//! each pair in every pass costs a branch that the processor cannot predict; instead the
//! start of each step writes, into the list's own slots, the in-support neighbours of
//! every particle first (in list order, so every sum keeps its order), and optionally
//! their kernel gradients. The passes then run branch-free over exactly the pairs that
//! contribute.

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
}

/// The in-support pairs of one [`NeighborList`] at the positions of the last
/// [`ActivePairs::update`].
#[derive(Debug, Clone, Default)]
pub struct ActivePairs<const D: usize> {
    /// Neighbour of each active pair; particle `i`'s are `index[start_i..end[i]]`, where
    /// `start_i` is the start of its range in the list.
    index: Vec<u32>,
    /// One past the last active pair of each particle.
    end: Vec<usize>,
    /// `grad_i W_ij` of each active pair, when gradients are cached (empty otherwise).
    gradient: Vec<VecD<D>>,
}

impl<const D: usize> ActivePairs<D> {
    /// Finds the pairs of `list` (queries `from`, neighbours `to`) strictly inside the
    /// support of `kernel`, and with `cache_gradients` stores their kernel gradients.
    pub fn update(
        &mut self,
        list: &NeighborList,
        from: &[VecD<D>],
        to: &[VecD<D>],
        kernel: &WendlandC6,
        cache_gradients: bool,
    ) {
        let support = kernel.support_radius();
        let h2 = support * support;
        let pairs = list.pair_count();
        self.index.resize(pairs, 0);
        self.end.resize(list.len(), 0);
        if cache_gradients {
            self.gradient.resize(pairs, VecD::<D>::zeros());
        } else {
            self.gradient = Vec::new();
        }
        let index = DisjointWriter::new(&mut self.index);
        let gradient = DisjointWriter::new(&mut self.gradient);
        self.end.par_iter_mut().enumerate().for_each(|(i, end)| {
            let range = list.range(i);
            let xi = from[i];
            let mut k = range.start;
            for &j in &list.indices()[range] {
                let xij = xi - to[j as usize];
                let r2 = xij.norm_squared();
                // Branch-free compaction: always write slot k, keep it only when inside.
                // SAFETY: k stays inside particle i's own range of the list (it never
                // passes the current pair's slot), which no other particle writes.
                unsafe {
                    index.write(k, j);
                    if cache_gradients {
                        gradient.write(k, xij * kernel.gradient_factor(r2.sqrt()));
                    }
                }
                k += usize::from(r2 < h2);
            }
            *end = k;
        });
    }

    /// Neighbours of particle `i` inside the support (`list` is the list of the update).
    #[inline]
    pub fn of<'a>(&'a self, list: &NeighborList, i: usize) -> &'a [u32] {
        &self.index[list.range(i).start..self.end[i]]
    }

    /// Neighbours of particle `i` inside the support and their cached kernel gradients
    /// (empty gradients unless the update cached them).
    #[inline]
    pub fn with_gradients<'a>(
        &'a self,
        list: &NeighborList,
        i: usize,
    ) -> (&'a [u32], &'a [VecD<D>]) {
        let r = list.range(i).start..self.end[i];
        (&self.index[r.clone()], &self.gradient[r])
    }

    /// Number of active pairs.
    pub fn count(&self, list: &NeighborList) -> usize {
        (0..list.len())
            .map(|i| self.end[i] - list.range(i).start)
            .sum()
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.index.capacity() * 4
            + self.end.capacity() * std::mem::size_of::<usize>()
            + self.gradient.capacity() * std::mem::size_of::<VecD<D>>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Real;
    use crate::neighbors::{CellGrid, NeighborList};

    #[test]
    fn active_pairs_are_the_in_support_pairs_in_list_order() {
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
        let list = NeighborList::build(&pts, &grid, radius, true);
        let mut active = ActivePairs::<2>::default();
        active.update(&list, &pts, &pts, &kernel, true);
        let h2: Real = kernel.support_radius().powi(2);
        let mut skipped = 0;
        for i in 0..pts.len() {
            let expected: Vec<u32> = list
                .of(i)
                .iter()
                .copied()
                .filter(|&j| (pts[i] - pts[j as usize]).norm_squared() < h2)
                .collect();
            skipped += list.of(i).len() - expected.len();
            let (got, grads) = active.with_gradients(&list, i);
            assert_eq!(got, &expected[..], "particle {i}");
            for (&j, g) in got.iter().zip(grads) {
                let xij = pts[i] - pts[j as usize];
                assert_eq!(*g, xij * kernel.gradient_factor(xij.norm()));
            }
        }
        assert!(skipped > 0, "the skin must hold pairs outside the support");
        assert_eq!(active.count(&list) + skipped, list.pair_count());
    }
}
