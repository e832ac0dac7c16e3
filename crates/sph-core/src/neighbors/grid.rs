//! A uniform cell grid (cell list) over a box, built by a counting sort.

use crate::math::{Real, VecD};

/// Points binned into cubic cells of a side at least `radius / reach`, so that every
/// point within `radius` of a query lies within `reach` cells of the query's cell along
/// every axis.
///
/// Smaller cells (a larger reach) test fewer candidates: the stencil covers
/// `(2 reach + 1)^D` cells of side `radius / reach`, `(2 + 1/reach)^D radius^D` in all,
/// against `3^D radius^D` for `reach = 1` (in 3D, 15.6 against 27).
#[derive(Debug, Clone)]
pub struct CellGrid<const D: usize> {
    origin: VecD<D>,
    inv_cell: Real,
    reach: usize,
    dims: [usize; D],
    /// The block of cells that holds points (first cell and extent along each axis):
    /// only its cells are stored, so that points over a small part of a large box
    /// (the images' candidates near a plane, sediment over a wide floor) cost only
    /// their block. The rest of the box is empty.
    block_lo: [usize; D],
    block_dims: [usize; D],
    /// `cell_start[c]..cell_start[c+1]` indexes `sorted` for cell `c` of the block
    /// (row-major in the block, which keeps the box's row-major order of its cells).
    cell_start: Vec<u32>,
    /// Point indices in cell order (ascending index within a cell), then [`PAD`] zeros.
    sorted: Vec<u32>,
    /// Number of points.
    count: usize,
    /// The points in cell order, one array a coordinate (each followed by [`PAD`] NaNs),
    /// so that a search streams contiguous memory and reads four candidates' coordinates
    /// with one load; empty after [`Self::rebuild_order`].
    coords: [Vec<Real>; D],
}

/// Entries past the last point in the grid's index and coordinate arrays, so that a
/// search may read a group of four candidates that starts at any point.
pub(crate) const PAD: usize = 3;

impl<const D: usize> Default for CellGrid<D> {
    /// An empty grid (no points; one cell).
    fn default() -> Self {
        Self {
            origin: VecD::<D>::zeros(),
            inv_cell: 1.0,
            reach: 1,
            dims: [1; D],
            block_lo: [0; D],
            block_dims: [1; D],
            cell_start: Vec::new(),
            sorted: vec![0; PAD],
            count: 0,
            coords: std::array::from_fn(|_| Vec::new()),
        }
    }
}

/// Most cells along one axis, and in all; a larger domain gets larger cells (still
/// exact, only slower), so that a vast domain box cannot exhaust memory.
const MAX_CELLS_PER_AXIS: usize = 1 << 14;
const MAX_CELLS: usize = 1 << 24;

impl<const D: usize> CellGrid<D> {
    /// Bins `points` for searches within `radius` over `domain = (lo, hi)`, with cells of
    /// side `>= radius` (a reach of one cell).
    pub fn new(points: &[VecD<D>], radius: Real, domain: (VecD<D>, VecD<D>)) -> Self {
        Self::with_reach(points, radius, 1, domain)
    }

    /// Bins `points` into cells of side `>= radius / reach` over `domain = (lo, hi)`.
    /// Points outside the domain go into its border cells (clamping is monotone and moves
    /// no two cells further apart, so the search stays exact).
    pub fn with_reach(
        points: &[VecD<D>],
        radius: Real,
        reach: usize,
        domain: (VecD<D>, VecD<D>),
    ) -> Self {
        let mut grid = Self::default();
        grid.rebuild(points, radius, reach, domain);
        grid
    }

    /// [`Self::with_reach`] into this grid's buffers, which it keeps: a grid rebuilt at
    /// every neighbour rebuild allocates nothing once they are large enough. (Buffers of
    /// a few MiB allocated and freed at each rebuild came back from the kernel as fresh
    /// pages every time: a 3D scene of 25,000 particles over a wide floor took thousands
    /// of page faults a step.)
    pub fn rebuild(
        &mut self,
        points: &[VecD<D>],
        radius: Real,
        reach: usize,
        domain: (VecD<D>, VecD<D>),
    ) {
        // rebuild_order leaves the coordinates empty.
        self.rebuild_order(points, radius, reach, domain);
        let order = &self.sorted[..self.count];
        for (a, coords) in self.coords.iter_mut().enumerate() {
            coords.extend(order.iter().map(|&i| points[i as usize][a]));
            coords.extend([Real::NAN; PAD]);
        }
    }

    /// [`Self::rebuild`] without the copy of the points in cell order: enough for
    /// [`Self::order`], not for a search (which finds nothing until a full rebuild).
    pub fn rebuild_order(
        &mut self,
        points: &[VecD<D>],
        radius: Real,
        reach: usize,
        domain: (VecD<D>, VecD<D>),
    ) {
        for coords in &mut self.coords {
            coords.clear();
        }
        assert!(
            points.len() < u32::MAX as usize,
            "a grid holds fewer than 2^32 - 1 points"
        );
        let reach = reach.max(1);
        let (lo, hi) = domain;
        let mut cell = radius / reach as Real;
        let extent = hi - lo;
        let longest = extent.max();
        if longest / cell > MAX_CELLS_PER_AXIS as Real {
            cell = longest / MAX_CELLS_PER_AXIS as Real;
        }
        let dims_for = |cell: Real| {
            let mut dims = [1usize; D];
            for d in 0..D {
                dims[d] = ((extent[d] / cell).floor() as usize).max(1);
            }
            dims
        };
        let mut dims = dims_for(cell);
        while dims.iter().product::<usize>() > MAX_CELLS {
            cell *= 2.0;
            dims = dims_for(cell);
        }
        self.origin = lo;
        self.inv_cell = 1.0 / cell;
        self.reach = reach;
        self.dims = dims;
        let (mut first, mut last) = ([usize::MAX; D], [0usize; D]);
        for p in points {
            let c = self.cell_coords(p);
            for d in 0..D {
                first[d] = first[d].min(c[d]);
                last[d] = last[d].max(c[d]);
            }
        }
        if points.is_empty() {
            (first, last) = ([0; D], [0; D]);
        }
        self.block_lo = first;
        for d in 0..D {
            self.block_dims[d] = last[d] - first[d] + 1;
        }
        // A counting sort: the counts of cell c into start[c + 1], their prefix sums,
        // then each point placed at its cell's running start, which leaves start[c]
        // at the first slot of cell c + 1; shifting the array back by one restores it.
        let n_cells: usize = self.block_dims.iter().product();
        self.cell_start.clear();
        self.cell_start.resize(n_cells + 1, 0);
        for p in points {
            let c = self.cell_of(p);
            self.cell_start[c + 1] += 1;
        }
        for c in 0..n_cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.sorted.clear();
        self.sorted.resize(points.len() + PAD, 0);
        self.count = points.len();
        for (i, p) in points.iter().enumerate() {
            let c = self.cell_of(p);
            let slot = &mut self.cell_start[c];
            self.sorted[*slot as usize] = i as u32;
            *slot += 1;
        }
        self.cell_start.copy_within(0..n_cells, 1);
        self.cell_start[0] = 0;
    }

    /// Number of points in the grid.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the grid holds no points.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Point indices in cell order (cells in row-major order, ascending index within a
    /// cell).
    pub fn order(&self) -> &[u32] {
        &self.sorted[..self.count]
    }

    /// The point indices with the cells taken column by column: the block cut into
    /// columns of `tile` cells along every axis but the last (x and y in 3D, x in 2D),
    /// the columns in row-major order, and each column's cells in row-major order
    /// (the last axis slowest), so that a pass over the points in this order keeps
    /// the last few layers of one column in cache rather than the last few layers of
    /// the whole block. Within a cell, ascending index, as in [`Self::order`]; `tile`
    /// 0 gives [`Self::order`]. Written into `out`.
    pub fn order_in_columns(&self, tile: usize, out: &mut Vec<u32>) {
        out.clear();
        let dims = self.block_dims;
        if tile == 0 || dims[..D - 1].iter().all(|&n| n <= tile) {
            out.extend_from_slice(self.order());
            return;
        }
        let columns: [usize; D] =
            std::array::from_fn(|d| if d + 1 < D { dims[d].div_ceil(tile) } else { 1 });
        let total: usize = columns.iter().product();
        for column in 0..total {
            // The column's first cell and extent along each axis but the last.
            let mut k = column;
            let mut lo = [0usize; D];
            let mut hi = dims;
            for d in 0..D - 1 {
                lo[d] = (k % columns[d]) * tile;
                hi[d] = (lo[d] + tile).min(dims[d]);
                k /= columns[d];
            }
            // Its rows of cells along x, the other axes in row-major order.
            let rows: usize = (1..D).map(|d| hi[d] - lo[d]).product();
            for r in 0..rows {
                let mut k = r;
                let mut row = 0;
                let mut stride = dims[0];
                for d in 1..D {
                    let c = lo[d] + k % (hi[d] - lo[d]);
                    k /= hi[d] - lo[d];
                    row += c * stride;
                    stride *= dims[d];
                }
                let (a, b) = (self.cell_start[row + lo[0]], self.cell_start[row + hi[0]]);
                out.extend_from_slice(&self.sorted[a as usize..b as usize]);
            }
        }
    }

    /// The point indices in cell order and the points' coordinates in that order, one
    /// array a coordinate, each followed by [`PAD`] entries (zeros and NaNs) that
    /// belong to no point; the coordinates are empty unless the grid was built by
    /// [`Self::rebuild`].
    pub(crate) fn cell_ordered(&self) -> (&[u32], &[Vec<Real>; D]) {
        (&self.sorted, &self.coords)
    }

    #[inline]
    fn cell_coords(&self, p: &VecD<D>) -> [usize; D] {
        std::array::from_fn(|d| self.axis_cell(d, p[d]))
    }

    /// The cell coordinate along axis `d` of a point at `x` there: monotone in `x`
    /// (clamped into the box's border cells).
    #[inline]
    fn axis_cell(&self, d: usize, x: Real) -> usize {
        // The cast truncates toward zero, which is the floor for the non-negative
        // values it keeps, and saturates: negative values and NaN give 0.
        (((x - self.origin[d]) * self.inv_cell) as usize).min(self.dims[d] - 1)
    }

    /// Index in `cell_start` of the cell at box coordinates `c`, which must lie in the
    /// block.
    #[inline]
    fn linear(&self, c: &[usize; D]) -> usize {
        let mut idx = 0;
        for d in (0..D).rev() {
            idx = idx * self.block_dims[d] + (c[d] - self.block_lo[d]);
        }
        idx
    }

    #[inline]
    fn cell_of(&self, p: &VecD<D>) -> usize {
        self.linear(&self.cell_coords(p))
    }

    /// Calls `visit(j, x_j)` for every point `j` in the cells around `p` (candidates, not
    /// yet filtered by distance), in a fixed order.
    #[inline]
    pub fn for_each_candidate(&self, p: &VecD<D>, mut visit: impl FnMut(usize, &VecD<D>)) {
        self.for_each_row(p, |rows| {
            for k in rows {
                let x = VecD::<D>::from_fn(|a, _| self.coords[a][k]);
                visit(self.sorted[k] as usize, &x);
            }
        });
    }

    /// Calls `visit(range)` for each run of candidates around `p`, as positions in
    /// [`Self::cell_ordered`]'s arrays: the rows of cells of the stencil, in the order
    /// of [`Self::for_each_candidate`]. Nothing where the grid holds no coordinates.
    #[inline]
    pub(crate) fn for_each_row(&self, p: &VecD<D>, mut visit: impl FnMut(std::ops::Range<usize>)) {
        if self.coords[0].is_empty() {
            return;
        }
        let c = self.cell_coords(p);
        let mut lo = [0usize; D];
        let mut hi = [0usize; D];
        // The stencil around the query's cell, within the block (the cells outside it
        // are empty): the same cells in the same order as over the whole box.
        for d in 0..D {
            let block_hi = self.block_lo[d] + self.block_dims[d] - 1;
            lo[d] = c[d].saturating_sub(self.reach).max(self.block_lo[d]);
            hi[d] = (c[d] + self.reach).min(block_hi);
            if lo[d] > hi[d] {
                return;
            }
        }
        let mut cur = lo;
        loop {
            // The innermost axis (0) is contiguous in the linear index: one range per row.
            let first = self.linear(&cur);
            let last = first + (hi[0] - lo[0]);
            let (s, e) = (
                self.cell_start[first] as usize,
                self.cell_start[last + 1] as usize,
            );
            if s < e {
                visit(s..e);
            }
            // Advance the outer axes.
            let mut d = 1;
            loop {
                if d >= D {
                    return;
                }
                if cur[d] < hi[d] {
                    cur[d] += 1;
                    break;
                }
                cur[d] = lo[d];
                d += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points scattered over a box of `n` cells of side 1 along each axis.
    fn scattered<const D: usize>(count: usize, n: [usize; D]) -> Vec<VecD<D>> {
        crate::neighbors::tests::random_points::<D>(count, 0x9e37_79b9_7f4a_7c15)
            .into_iter()
            .map(|x| VecD::<D>::from_fn(|d, _| x[d] * n[d] as Real))
            .collect()
    }

    fn grid<const D: usize>(points: &[VecD<D>], n: [usize; D]) -> CellGrid<D> {
        let hi = VecD::<D>::from_fn(|d, _| n[d] as Real);
        let mut g = CellGrid::default();
        g.rebuild_order(points, 2.0, 2, (VecD::<D>::zeros(), hi));
        g
    }

    /// The column order holds every point once, each cell's points together and in
    /// ascending index, the columns of `tile` cells in row-major order, and in each
    /// column the cells in row-major order (the last axis slowest).
    fn check_columns<const D: usize>(n: [usize; D], tile: usize) {
        let points = scattered::<D>(40 * n.iter().product::<usize>() / 10, n);
        let g = grid(&points, n);
        assert_eq!(g.block_dims, n, "the points fill the box");
        let mut out = Vec::new();
        g.order_in_columns(tile, &mut out);
        let mut seen = out.clone();
        seen.sort_unstable();
        assert!(
            seen.iter().copied().eq(0..points.len() as u32),
            "not a permutation"
        );
        // The sort key the order must follow: column (row-major), then the cell's
        // coordinates with the last axis slowest, then the index.
        let key = |i: u32| {
            let c = g.cell_coords(&points[i as usize]);
            let mut column = 0;
            for d in (0..D - 1).rev() {
                column = column * n[d].div_ceil(tile) + c[d] / tile;
            }
            let mut cell = 0;
            for d in (0..D).rev() {
                cell = cell * n[d] + c[d];
            }
            (column, c[D - 1], cell, i)
        };
        for w in out.windows(2) {
            assert!(
                key(w[0]) < key(w[1]),
                "{:?} before {:?}",
                key(w[0]),
                key(w[1])
            );
        }
        // With no columns, or a single one, the order is the grid's.
        g.order_in_columns(0, &mut out);
        assert_eq!(out, g.order());
        g.order_in_columns(*n.iter().max().unwrap(), &mut out);
        assert_eq!(out, g.order());
    }

    #[test]
    fn column_order_takes_the_cells_column_by_column_3d() {
        // 13 x 9 cells across cut into columns of 4: partial columns along both axes.
        check_columns::<3>([13, 9, 6], 4);
        check_columns::<3>([5, 16, 3], 4);
    }

    #[test]
    fn column_order_takes_the_cells_column_by_column_2d() {
        check_columns::<2>([23, 7], 5);
    }
}
