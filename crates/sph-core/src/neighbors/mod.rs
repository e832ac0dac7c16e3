//! Neighbour search: a uniform cell grid and Verlet lists with a skin.
//!
//! The lists hold every pair closer than `H + skin` at the time of the build and stay
//! valid until some particle has moved more than half the skin; kernel values and
//! gradients are still evaluated at each step's own positions. Each particle's list is
//! built by the same sequential scan of its neighbour cells, so the lists (and every sum
//! over them) are identical for any thread count.

mod active;
pub(crate) mod simd;
pub use simd::{set_simd_cap, set_simd_enabled, simd_level, SimdLevel};
mod grid;
mod search;

pub use active::ActivePairs;
pub(crate) use active::DisjointWriter;
pub use grid::CellGrid;

use crate::math::{Real, VecD};
use rayon::prelude::*;

/// Compressed neighbour lists: the neighbours of `i` are `indices[offsets[i]..offsets[i+1]]`.
///
/// A list built with a core radius ([`Self::rebuild_with_core`]) holds first, in each
/// particle's range, the neighbours closer than that radius at the build (its core),
/// then the others, each part in the order of the search.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NeighborList {
    offsets: Vec<usize>,
    indices: Vec<u32>,
    /// Number of core neighbours at the front of each particle's range (empty: none).
    core: Vec<u32>,
    /// Number of points the neighbours index into (those of the grid of the build).
    targets: usize,
    /// The pairs the last build counted where they passed its limit (which it then left
    /// the list empty for); 0 otherwise.
    overflow: usize,
}

/// Most pairs one list holds: its indices are `u32` (the partitions' pair indices too).
pub const MAX_PAIRS: usize = u32::MAX as usize;

/// Queries per parallel task of a build: large enough to amortise the scheduling, small
/// enough to balance two or more threads.
const BUILD_CHUNK: usize = 256;

/// The width, in cells along x and y, of the columns in which 3D sediment is stored
/// ([`SceneNeighbors::cell_order`]). A pass over particles stored row-major through a
/// whole 3D block keeps five layers of cells of the whole cross-section in use (the
/// neighbours' reach), 1.7 MB of a momentum pass's data at 1e5 particles, beyond a
/// core's second-level cache; in columns of 16 cells it is five layers of a 20 x 20
/// cell patch, about 0.9 MB. Measured on the Zen 5 machine (docs/performance-log.md):
/// the 3D step 1.15x faster at 1e5 particles and 1.20x at 5e5, within 2% on the
/// quarter cylinders of 1e3 to 5e4; 16 cells against 8 1.01x to 1.05x in one process,
/// 1.05x and 0.82x (two threads, one) in fresh processes. 2D stays row-major: its five
/// rows fit the cache, and columns of 8 cells made it slower (0.90x at 1e6).
pub const STORAGE_COLUMN_CELLS: usize = 16;

/// Cells of half the search radius: 5^D cells are searched, covering 2.5^D radius^D
/// instead of 3^D (in 3D, 43% fewer candidates than cells of the full radius).
const GRID_REACH: usize = 2;

impl NeighborList {
    /// The neighbours of particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i]..self.offsets[i + 1]]
    }
    /// Number of particles the lists are for.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
    /// Whether the lists are for no particle.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Total number of stored pairs.
    pub fn pair_count(&self) -> usize {
        self.indices.len()
    }
    /// Range of pair indices of particle `i` (into [`Self::indices`] and per-pair data).
    #[inline]
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i]..self.offsets[i + 1]
    }
    /// Number of points the neighbours index into: every index is below it.
    pub fn targets(&self) -> usize {
        self.targets
    }
    /// Number of core neighbours of particle `i` (the first of its range; see the type).
    #[inline]
    pub fn core(&self, i: usize) -> usize {
        core_count(&self.core, i)
    }
    /// The neighbour of every pair, in pair order.
    pub fn indices(&self) -> &[u32] {
        &self.indices
    }
    /// The offsets, the core counts (empty: none) and the neighbours, the latter to
    /// reorder within each particle's range.
    pub(crate) fn parts_mut(&mut self) -> (&[usize], &[u32], &mut [u32]) {
        (&self.offsets, &self.core, &mut self.indices)
    }

    /// For each query point, the points binned in `grid` within `radius` (strictly closer),
    /// excluding the point itself when `same_set` (then query `i` is grid point `i`).
    pub fn build<const D: usize>(
        queries: &[VecD<D>],
        grid: &CellGrid<D>,
        radius: Real,
        same_set: bool,
    ) -> Self {
        let mut list = Self::default();
        list.rebuild(queries, grid, radius, same_set);
        list
    }

    /// [`Self::build`] into the existing buffers: a counting pass, a prefix sum, and a
    /// filling pass that writes each query's neighbours straight into its slots, so that
    /// a rebuild allocates nothing once the buffers are large enough and never holds the
    /// lists twice.
    pub fn rebuild<const D: usize>(
        &mut self,
        queries: &[VecD<D>],
        grid: &CellGrid<D>,
        radius: Real,
        same_set: bool,
    ) {
        self.rebuild_with_core(queries, grid, radius, same_set, 0.0);
    }

    /// [`Self::rebuild`] with the neighbours closer than `core_radius` (below `radius`)
    /// moved to the front of each particle's range, in order, and counted
    /// ([`Self::core`]); the rest follow, in order. With a core radius of `H - skin`
    /// (and some room for round-off), a core pair stays inside the kernel support `H`
    /// until the lists are rebuilt, since each particle moves at most half the skin,
    /// so a step need not test it ([`ActivePairs::update`]).
    ///
    /// A build whose count passes [`MAX_PAIRS`] leaves the list empty, allocates none
    /// of its pairs, and says so through [`Self::overflow`].
    pub fn rebuild_with_core<const D: usize>(
        &mut self,
        queries: &[VecD<D>],
        grid: &CellGrid<D>,
        radius: Real,
        same_set: bool,
        core_radius: Real,
    ) {
        self.rebuild_limited(queries, grid, radius, same_set, core_radius, MAX_PAIRS);
    }

    /// The pairs the last build counted, where they passed [`MAX_PAIRS`] (the list is
    /// then empty); `None` after a build that fits.
    pub fn overflow(&self) -> Option<usize> {
        (self.overflow > 0).then_some(self.overflow)
    }

    /// [`Self::rebuild_with_core`] with a limit of `max_pairs` in place of
    /// [`MAX_PAIRS`] (for the tests of the limit).
    pub(crate) fn rebuild_limited<const D: usize>(
        &mut self,
        queries: &[VecD<D>],
        grid: &CellGrid<D>,
        radius: Real,
        same_set: bool,
        core_radius: Real,
        max_pairs: usize,
    ) {
        let r2 = radius * radius;
        let core2 = core_radius.max(0.0).powi(2);
        assert!(
            queries.len() <= u32::MAX as usize,
            "too many queries for one list"
        );
        self.targets = grid.len();
        let query = |i: usize| search::Query {
            point: queries[i],
            // No grid point has the index u32::MAX (a grid holds fewer points).
            skip: if same_set { i as u32 } else { u32::MAX },
            r2,
            core2,
        };
        // The candidates four at a time where the processor has AVX2 (the same lists).
        let wide = search::wide();
        // Counts go into offsets[i + 1] (and the core counts into core[i]), then a prefix
        // sum turns them into offsets.
        self.offsets.resize(queries.len() + 1, 0);
        self.offsets[0] = 0;
        let with_core = core2 > 0.0;
        self.core.clear();
        self.core
            .resize(if with_core { queries.len() } else { 0 }, 0);
        let core = active::DisjointWriter::new(&mut self.core);
        self.offsets[1..]
            .par_chunks_mut(BUILD_CHUNK)
            .enumerate()
            .for_each(|(c, counts)| {
                for (k, n) in counts.iter_mut().enumerate() {
                    let i = c * BUILD_CHUNK + k;
                    let (count, inner) = search::count(wide, grid, &query(i));
                    *n = count as usize;
                    if with_core {
                        // SAFETY: i < queries.len() == core.len(), and only this query
                        // writes its count.
                        unsafe { core.write(i, inner) };
                    }
                }
            });
        for i in 0..queries.len() {
            self.offsets[i + 1] += self.offsets[i];
        }
        let total = self.offsets[queries.len()];
        self.indices.clear();
        self.overflow = 0;
        if total > max_pairs {
            // Left empty, not filled: the caller reports it (`Simulation` as an error).
            self.overflow = total;
            self.offsets.iter_mut().for_each(|o| *o = 0);
            self.core.iter_mut().for_each(|c| *c = 0);
            return;
        }
        if total > self.indices.capacity() {
            // Free the old buffer before taking the new one (a rebuild never holds two),
            // with 5% room so that a slowly growing list is not reallocated every time.
            self.indices = Vec::with_capacity(total + total / 20);
        }
        self.indices.resize(total, 0);
        let out = active::DisjointWriter::new(&mut self.indices);
        let (offsets, core) = (&self.offsets, &self.core);
        (0..queries.len())
            .into_par_iter()
            .with_min_len(BUILD_CHUNK)
            .for_each(|i| {
                // SAFETY: query i's own slots, which no other query reads or writes.
                let slots = unsafe { out.slice(offsets[i]..offsets[i + 1]) };
                // The fill finds what the count found (it panics otherwise).
                search::fill(wide, grid, &query(i), slots, core_count(core, i));
            });
    }
}

/// Particle `i`'s count in a list's core counts (empty: a list without a core).
#[inline]
pub(crate) fn core_count(core: &[u32], i: usize) -> usize {
    core.get(i).map_or(0, |&c| c as usize)
}

/// The core radius of lists for support radius `support` and skin `skin`:
/// `H - skin`, less a billionth of `H` for round-off (none where the skin is as wide as
/// the support). A pair closer than it at the build stays inside the support until the
/// next build, which comes before any particle has moved more than half the skin.
fn core_radius(support: Real, skin: Real) -> Real {
    ((support - skin) - 1e-9 * support).max(0.0)
}

/// The box that the points occupy, within `domain`: the grid needs cells only there
/// (points outside the domain are clamped into its border cells).
fn occupied_box<const D: usize>(
    sediment: &[VecD<D>],
    walls: &[VecD<D>],
    domain: (VecD<D>, VecD<D>),
) -> (VecD<D>, VecD<D>) {
    let empty = || {
        (
            VecD::<D>::repeat(Real::INFINITY),
            VecD::<D>::repeat(Real::NEG_INFINITY),
        )
    };
    let (lo, hi) = sediment
        .par_iter()
        .chain(walls.par_iter())
        .fold(empty, |(lo, hi), x| (lo.inf(x), hi.sup(x)))
        .reduce(empty, |a, b| (a.0.inf(&b.0), a.1.sup(&b.1)));
    let (lo, hi) = (lo.sup(&domain.0), hi.inf(&domain.1));
    if (0..D).all(|d| lo[d] < hi[d]) {
        (lo, hi)
    } else {
        domain
    }
}

/// The neighbour lists of a scene of sediment and wall particles.
#[derive(Debug, Clone, Default)]
pub struct SceneNeighbors<const D: usize> {
    /// Sediment neighbours of each sediment particle (self excluded).
    pub sediment_sediment: NeighborList,
    /// Wall neighbours of each sediment particle.
    pub sediment_wall: NeighborList,
    /// Sediment neighbours of each wall particle.
    pub wall_sediment: NeighborList,
    /// Image-sediment neighbours of each sediment particle, one list per image (the
    /// neighbour index is the sediment particle whose image it is).
    pub sediment_image: Vec<NeighborList>,
    /// Image-sediment neighbours of each wall particle, one list per image.
    pub wall_image: Vec<NeighborList>,
    /// Sediment positions at the last build.
    sediment_at_build: Vec<VecD<D>>,
    /// Wall positions at the last build.
    wall_at_build: Vec<VecD<D>>,
    /// Search radius `H + skin` of the last build (m).
    radius: Real,
    /// Skin (m).
    skin: Real,
    /// Number of builds so far.
    pub builds: u64,
    /// The grids of the last build, kept so that a rebuild reuses their buffers: the
    /// sediment's, the walls', and one for the cell order and the images' subsets.
    sediment_grid: CellGrid<D>,
    wall_grid: CellGrid<D>,
    scratch_grid: CellGrid<D>,
    /// [`Self::cell_order`]'s buffer.
    column_order: Vec<u32>,
    /// The image points of one image's candidates (scratch of [`Self::add_image`]).
    subset: Vec<VecD<D>>,
    /// Number of images whose lists the last build filled ([`Self::add_image`]).
    images: usize,
}

impl<const D: usize> SceneNeighbors<D> {
    /// Builds all lists for support radius `support` plus `skin`; `domain` bounds the grid
    /// (points outside it are clamped into its border cells, which keeps the search exact).
    pub fn build(
        &mut self,
        sediment: &[VecD<D>],
        walls: &[VecD<D>],
        support: Real,
        skin: Real,
        domain: (VecD<D>, VecD<D>),
    ) {
        let radius = support + skin;
        let core = core_radius(support, skin);
        let domain = occupied_box(sediment, walls, domain);
        self.sediment_grid
            .rebuild(sediment, radius, GRID_REACH, domain);
        self.wall_grid.rebuild(walls, radius, GRID_REACH, domain);
        self.sediment_sediment
            .rebuild_with_core(sediment, &self.sediment_grid, radius, true, core);
        self.sediment_wall
            .rebuild_with_core(sediment, &self.wall_grid, radius, false, core);
        self.wall_sediment
            .rebuild(walls, &self.sediment_grid, radius, false);
        self.images = 0;
        self.sediment_at_build.clear();
        self.sediment_at_build.extend_from_slice(sediment);
        self.wall_at_build.clear();
        self.wall_at_build.extend_from_slice(walls);
        self.radius = radius;
        self.skin = skin;
        self.builds += 1;
    }

    /// Adds the lists of one image: `image_point(x_j)` is the image of sediment particle
    /// `j`; only the particles in `sediment_candidates` are searched for sediment
    /// queries and those in `wall_candidates` for wall queries (the particles near the
    /// planes, the latter reaching further since walls extend across a plane).
    /// The lists of the images are rebuilt in place: the first call after a
    /// [`Self::build`] fills the first image's lists, the next the second's.
    pub fn add_image(
        &mut self,
        sediment: &[VecD<D>],
        walls: &[VecD<D>],
        image_point: impl Fn(&VecD<D>) -> VecD<D>,
        sediment_candidates: &[u32],
        wall_candidates: &[u32],
        domain: (VecD<D>, VecD<D>),
    ) {
        let k = self.images;
        self.images += 1;
        for lists in [&mut self.sediment_image, &mut self.wall_image] {
            if lists.len() < self.images {
                lists.resize_with(self.images, NeighborList::default);
            }
        }
        let (grid, subset, radius) = (&mut self.scratch_grid, &mut self.subset, self.radius);
        let core = core_radius(radius - self.skin, self.skin);
        let mut fill =
            |list: &mut NeighborList, queries: &[VecD<D>], candidates: &[u32], core: Real| {
                subset.clear();
                subset.extend(
                    candidates
                        .iter()
                        .map(|&j| image_point(&sediment[j as usize])),
                );
                grid.rebuild(subset, radius, GRID_REACH, domain);
                list.rebuild_with_core(queries, grid, radius, false, core);
                for j in list.indices.iter_mut() {
                    *j = candidates[*j as usize];
                }
                // The list indexes the sediment (through the candidates), not the subset.
                list.targets = sediment.len();
            };
        // The sediment's image lists are partitioned at each step (their core is
        // skipped); the walls' are not.
        fill(
            &mut self.sediment_image[k],
            sediment,
            sediment_candidates,
            core,
        );
        fill(&mut self.wall_image[k], walls, wall_candidates, 0.0);
    }

    /// The most pairs a list of the last build counted past [`MAX_PAIRS`] (that list
    /// left empty); `None` where every list fits.
    pub fn overflow(&self) -> Option<usize> {
        let (sediment_image, wall_image) = self.image_lists();
        [
            &self.sediment_sediment,
            &self.sediment_wall,
            &self.wall_sediment,
        ]
        .into_iter()
        .chain(sediment_image)
        .chain(wall_image)
        .filter_map(NeighborList::overflow)
        .max()
    }

    /// The image lists of the last build: one per [`Self::add_image`] since it.
    pub fn image_lists(&self) -> (&[NeighborList], &[NeighborList]) {
        (
            &self.sediment_image[..self.images],
            &self.wall_image[..self.images],
        )
    }

    /// The indices of `points` in the cell order of the grid a search within `radius`
    /// uses, ascending index within a cell: the order that keeps neighbours close in
    /// memory. In 2D the cells are in row-major order; in 3D in columns of
    /// [`STORAGE_COLUMN_CELLS`] cells across x and y, each column with z slowest
    /// ([`CellGrid::order_in_columns`]). The grid is this object's scratch grid.
    pub fn cell_order(
        &mut self,
        points: &[VecD<D>],
        radius: Real,
        domain: (VecD<D>, VecD<D>),
    ) -> &[u32] {
        let area = occupied_box(points, &[], domain);
        self.scratch_grid
            .rebuild_order(points, radius, GRID_REACH, area);
        if D != 3 {
            return self.scratch_grid.order();
        }
        self.scratch_grid
            .order_in_columns(STORAGE_COLUMN_CELLS, &mut self.column_order);
        &self.column_order
    }

    /// Search radius `H + skin` of the last build (m).
    pub fn radius(&self) -> Real {
        self.radius
    }

    /// Distance a particle may move from its position at the last build before the lists
    /// must be rebuilt: half the skin (m).
    pub fn rebuild_distance(&self) -> Real {
        0.5 * self.skin
    }

    /// Sediment positions at the last build, if there was one for `count` particles.
    pub fn sediment_at_build(&self, count: usize) -> Option<&[VecD<D>]> {
        (self.builds > 0 && self.sediment_at_build.len() == count)
            .then_some(&self.sediment_at_build[..])
    }

    /// Whether a wall particle moved more than [`Self::rebuild_distance`] since the last
    /// build (or the wall count changed).
    pub fn walls_moved(&self, walls: &[VecD<D>]) -> bool {
        let limit2 = self.rebuild_distance().powi(2);
        walls.len() != self.wall_at_build.len()
            || walls
                .par_iter()
                .zip(self.wall_at_build.par_iter())
                .any(|(a, b)| (a - b).norm_squared() > limit2)
    }

    /// Whether the lists must be rebuilt: a particle moved more than half the skin since
    /// the last build, or the particle counts changed.
    pub fn needs_rebuild(&self, sediment: &[VecD<D>], walls: &[VecD<D>]) -> bool {
        if self.builds == 0
            || sediment.len() != self.sediment_at_build.len()
            || walls.len() != self.wall_at_build.len()
        {
            return true;
        }
        let limit2 = self.rebuild_distance().powi(2);
        self.walls_moved(walls)
            || sediment
                .par_iter()
                .zip(self.sediment_at_build.par_iter())
                .any(|(a, b)| (a - b).norm_squared() > limit2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` points in the unit box, by a small deterministic generator from `seed`.
    pub(super) fn random_points<const D: usize>(n: usize, seed: u64) -> Vec<VecD<D>> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                VecD::<D>::from_fn(|_, _| {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (s >> 11) as f64 / (1u64 << 53) as f64
                })
            })
            .collect()
    }

    fn brute<const D: usize>(q: &[VecD<D>], p: &[VecD<D>], r: f64, same: bool) -> Vec<Vec<u32>> {
        q.iter()
            .enumerate()
            .map(|(i, xi)| {
                (0..p.len())
                    .filter(|&j| !(same && i == j) && (p[j] - xi).norm() < r)
                    .map(|j| j as u32)
                    .collect()
            })
            .collect()
    }

    #[test]
    fn a_build_past_its_pair_limit_leaves_the_list_empty_and_says_so() {
        let pts = random_points::<2>(400, 7);
        let domain = (VecD::<2>::zeros(), VecD::<2>::from_element(1.0));
        let grid = CellGrid::new(&pts, 0.1, domain);
        let mut list = NeighborList::default();
        list.rebuild_with_core(&pts, &grid, 0.1, true, 0.05);
        let total = list.pair_count();
        assert!(total > 100 && list.overflow().is_none());
        // One pair under the count: refused, nothing listed for any particle.
        list.rebuild_limited(&pts, &grid, 0.1, true, 0.05, total - 1);
        assert_eq!(list.overflow(), Some(total));
        assert_eq!(list.pair_count(), 0);
        assert!((0..pts.len()).all(|i| list.of(i).is_empty() && list.core(i) == 0));
        // At the count: filled as before, and the flag cleared.
        let mut fits = NeighborList::default();
        fits.rebuild_with_core(&pts, &grid, 0.1, true, 0.05);
        list.rebuild_limited(&pts, &grid, 0.1, true, 0.05, total);
        assert!(list.overflow().is_none());
        assert_eq!(list, fits);
    }

    /// The mirror image of `x` across the plane x = 0.
    fn mirrored<const D: usize>(x: &VecD<D>) -> VecD<D> {
        let mut y = *x;
        y[0] = -y[0];
        y
    }

    /// The points of `pts` near the plane x = 0 (the images' candidates).
    fn near_plane<const D: usize>(pts: &[VecD<D>]) -> Vec<u32> {
        (0..pts.len() as u32)
            .filter(|&j| pts[j as usize][0] < 0.2)
            .collect()
    }

    fn check_against_brute_force<const D: usize>() {
        let sed = random_points::<D>(700, 1);
        // Some points outside the domain box: clamped into border cells, still exact.
        let mut walls = random_points::<D>(300, 2);
        for w in walls.iter_mut().take(20) {
            *w *= 1.6;
        }
        let domain = (VecD::<D>::repeat(0.0), VecD::<D>::repeat(1.0));
        let mut nb = SceneNeighbors::<D>::default();
        // A first build on other points over a wider box: the rebuild below reuses its
        // grids' and lists' buffers, and must give what a fresh build gives.
        let others: Vec<VecD<D>> = random_points::<D>(1500, 9)
            .iter()
            .map(|x| x * 2.0)
            .collect();
        let wide = (VecD::<D>::repeat(0.0), VecD::<D>::repeat(2.0));
        nb.build(&others, &sed, 0.05, 0.01, wide);
        nb.add_image(&others, &sed, mirrored, &near_plane(&others), &[], wide);
        nb.build(&sed, &walls, 0.09, 0.01, domain);
        let mut fresh = SceneNeighbors::<D>::default();
        fresh.build(&sed, &walls, 0.09, 0.01, domain);
        let near = near_plane(&sed);
        for n in [&mut nb, &mut fresh] {
            n.add_image(&sed, &walls, mirrored, &near, &near, domain);
        }
        assert_eq!(nb.sediment_sediment, fresh.sediment_sediment);
        assert_eq!(nb.sediment_wall, fresh.sediment_wall);
        assert_eq!(nb.wall_sediment, fresh.wall_sediment);
        assert_eq!(nb.image_lists(), fresh.image_lists());
        // The image lists against brute force over the near particles' images.
        let (sed_image, wall_image) = nb.image_lists();
        for (list, q) in [(&sed_image[0], &sed), (&wall_image[0], &walls)] {
            for (i, xi) in q.iter().enumerate() {
                let mut got = list.of(i).to_vec();
                got.sort_unstable();
                let expected: Vec<u32> = near
                    .iter()
                    .copied()
                    .filter(|&j| (mirrored(&sed[j as usize]) - xi).norm() < 0.1)
                    .collect();
                assert_eq!(got, expected, "image neighbours of {i}");
            }
        }
        for (list, q, p, same) in [
            (&nb.sediment_sediment, &sed, &sed, true),
            (&nb.sediment_wall, &sed, &walls, false),
            (&nb.wall_sediment, &walls, &sed, false),
        ] {
            let expected = brute(q, p, 0.1, same);
            assert_eq!(list.len(), q.len());
            for (i, e) in expected.iter().enumerate() {
                let mut got = list.of(i).to_vec();
                got.sort_unstable();
                assert_eq!(&got, e, "particle {i}");
            }
        }
    }

    #[test]
    fn lists_equal_brute_force_2d() {
        check_against_brute_force::<2>();
    }

    #[test]
    fn lists_equal_brute_force_3d() {
        check_against_brute_force::<3>();
    }

    #[test]
    fn a_grid_over_a_wide_box_stores_and_searches_the_occupied_block() {
        // Points in one corner of a box ten times their extent; queries everywhere.
        let pts: Vec<VecD<3>> = random_points::<3>(400, 5)
            .iter()
            .map(|x| x * 0.1 + VecD::<3>::repeat(0.3))
            .collect();
        let queries: Vec<VecD<3>> = random_points::<3>(300, 6)
            .iter()
            .map(|x| x * 0.2 + VecD::<3>::repeat(0.25))
            .collect();
        let domain = (VecD::<3>::repeat(0.0), VecD::<3>::repeat(1.0));
        let grid = CellGrid::with_reach(&pts, 0.03, GRID_REACH, domain);
        let list = NeighborList::build(&queries, &grid, 0.03, false);
        for (i, e) in brute(&queries, &pts, 0.03, false).iter().enumerate() {
            let mut got = list.of(i).to_vec();
            got.sort_unstable();
            assert_eq!(&got, e, "query {i}");
        }
        assert!(list.pair_count() > 0 && (0..queries.len()).any(|i| list.of(i).is_empty()));
    }

    /// A list with a core holds the plain list's neighbours, those closer than the core
    /// radius first, each part in the plain list's order; and a scene's sediment,
    /// sediment-wall and sediment-image lists have the core `H - skin` (less the
    /// round-off room), the others none.
    fn check_core_order<const D: usize>() {
        let (support, skin) = (0.09, 0.012);
        let sed = random_points::<D>(600, 11);
        let walls = random_points::<D>(200, 12);
        let domain = (VecD::<D>::repeat(0.0), VecD::<D>::repeat(1.0));
        let near = near_plane(&sed);
        let mut nb = SceneNeighbors::<D>::default();
        nb.build(&sed, &walls, support, skin, domain);
        nb.add_image(&sed, &walls, mirrored, &near, &near, domain);
        let core = core_radius(support, skin);
        assert!(core < support - skin && core > (support - skin) * (1.0 - 1e-8));
        let radius = support + skin;
        // The grids of the build: over the box the scene occupies, and the domain for
        // the images.
        let scene = occupied_box(&sed, &walls, domain);
        let grid = |p: &[VecD<D>], image: bool| {
            CellGrid::with_reach(p, radius, GRID_REACH, if image { domain } else { scene })
        };
        let images: Vec<VecD<D>> = near.iter().map(|&j| mirrored(&sed[j as usize])).collect();
        let (sed_image, wall_image) = nb.image_lists();
        let mut cores = 0;
        for (list, q, p, same, core, map) in [
            (&nb.sediment_sediment, &sed, &sed, true, core, None),
            (&nb.sediment_wall, &sed, &walls, false, core, None),
            (&nb.wall_sediment, &walls, &sed, false, 0.0, None),
            (&sed_image[0], &sed, &images, false, core, Some(&near)),
            (&wall_image[0], &walls, &images, false, 0.0, Some(&near)),
        ] {
            let plain = NeighborList::build(q, &grid(p, map.is_some()), radius, same);
            let to_target = |j: u32| map.map_or(j, |m| m[j as usize]);
            for (i, xi) in q.iter().enumerate() {
                let close = |j: &u32| (p[*j as usize] - xi).norm_squared() < core * core;
                let (inner, outer): (Vec<u32>, Vec<u32>) =
                    plain.of(i).iter().copied().partition(close);
                let expected: Vec<u32> =
                    inner.iter().chain(&outer).map(|&j| to_target(j)).collect();
                assert_eq!(list.of(i), &expected[..], "query {i}");
                assert_eq!(list.core(i), inner.len(), "query {i}");
                cores += inner.len();
            }
        }
        assert!(cores > 500, "{cores} core pairs");
    }

    #[test]
    fn core_neighbours_come_first_in_search_order_2d() {
        check_core_order::<2>();
    }

    #[test]
    fn core_neighbours_come_first_in_search_order_3d() {
        check_core_order::<3>();
    }

    #[test]
    fn rebuild_only_after_half_the_skin() {
        let sed = random_points::<2>(50, 3);
        let domain = (VecD::<2>::repeat(0.0), VecD::<2>::repeat(1.0));
        let mut nb = SceneNeighbors::<2>::default();
        assert!(nb.needs_rebuild(&sed, &[]));
        nb.build(&sed, &[], 0.1, 0.02, domain);
        let mut moved = sed.clone();
        moved[7].x += 0.0099;
        assert!(!nb.needs_rebuild(&moved, &[]));
        moved[7].x += 0.0002;
        assert!(nb.needs_rebuild(&moved, &[]));
    }
}
