//! The distance test of a list build ([`super::NeighborList::rebuild_with_core`]): the
//! candidates of a query's stencil rows tested one at a time, or four at a time in AVX2
//! where the processor has it. Both copies form each squared distance as
//! `(xj - xi).norm_squared()` does (`(d_0^2 + d_1^2) + d_2^2`), test it the same way and
//! keep the candidates' order, so that they build the same lists.

use super::grid::CellGrid;
use crate::math::{Real, VecD};

/// One query of a build: its position, the grid point it must not find (itself, when
/// the queries are the grid's points; `u32::MAX`, which indexes no point, otherwise),
/// the squared search radius and the squared core radius.
pub(super) struct Query<const D: usize> {
    pub point: VecD<D>,
    pub skip: u32,
    pub r2: Real,
    pub core2: Real,
}

/// Whether the AVX2 copies may run: [`super::simd::simd_level`] at least AVX2, and
/// the processor counts bits in one instruction (POPCNT, which every processor with
/// AVX2 has).
pub(super) fn wide() -> bool {
    super::simd::simd_level() >= super::simd::SimdLevel::Avx2 && can_run_wide()
}

/// Whether the processor has what the AVX2 copies use (AVX2 and POPCNT), whatever
/// the level's cap.
fn can_run_wide() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("popcnt");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// The number of grid points strictly within the search radius of `q` (less the one it
/// skips), and how many of them lie strictly within the core radius. `wide`: the AVX2
/// copy, which the caller may ask for only where [`wide`] says so.
#[inline]
pub(super) fn count<const D: usize>(wide: bool, grid: &CellGrid<D>, q: &Query<D>) -> (u32, u32) {
    debug_assert!(
        !wide || can_run_wide(),
        "the AVX2 copy on a processor without it"
    );
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` only where the processor has AVX2 and POPCNT.
        return unsafe { avx2::count(grid, q) };
    }
    let _ = wide;
    let (mut n, mut close) = (0, 0);
    scan(grid, q, |_, is_core| {
        n += 1;
        close += is_core as u32;
    });
    (n, close)
}

/// The points [`count`] counts, in search order: those within the core radius into
/// `out[..core]` and the others into `out[core..]`, which must be as long as the
/// counts say (it panics otherwise).
#[inline]
pub(super) fn fill<const D: usize>(
    wide: bool,
    grid: &CellGrid<D>,
    q: &Query<D>,
    out: &mut [u32],
    core: usize,
) {
    debug_assert!(
        !wide || can_run_wide(),
        "the AVX2 copy on a processor without it"
    );
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` only where the processor has AVX2 and POPCNT.
        unsafe { avx2::fill(grid, q, out, core) };
        return;
    }
    let _ = wide;
    let len = out.len();
    assert!(core <= len, "a core of {core} in a list of {len}");
    let (mut k_core, mut k) = (0, core);
    scan(grid, q, |j, is_core| {
        let (slot, end) = if is_core {
            (&mut k_core, core)
        } else {
            (&mut k, len)
        };
        assert!(*slot < end, "the fill found other points");
        out[*slot] = j;
        *slot += 1;
    });
    assert_eq!(
        (k_core, k),
        (core, out.len()),
        "the fill found other points"
    );
}

/// Calls `found(j, is_core)` for every grid point `j` within the search radius of `q`,
/// in search order.
#[inline(always)]
fn scan<const D: usize>(grid: &CellGrid<D>, q: &Query<D>, mut found: impl FnMut(u32, bool)) {
    let (sorted, coords) = grid.cell_ordered();
    grid.for_each_row(&q.point, |rows| {
        for k in rows {
            let j = sorted[k];
            let mut d2 = 0.0;
            for (a, axis) in coords.iter().enumerate() {
                let d = axis[k] - q.point[a];
                d2 = if a == 0 { d * d } else { d2 + d * d };
            }
            if j != q.skip && d2 < q.r2 {
                found(j, d2 < q.core2);
            }
        }
    });
}

/// The AVX2 copies of [`count`] and [`fill`].
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::super::grid::{CellGrid, PAD};
    use super::super::simd::FRONT;
    use super::Query;
    use crate::math::Real;
    use std::arch::x86_64::*;

    /// A query's numbers, each in four lanes.
    struct Lanes<const D: usize> {
        x: [__m256d; D],
        skip: __m128i,
        r2: __m256d,
        core2: __m256d,
    }

    /// # Safety
    /// AVX2 (the caller's target feature).
    #[inline(always)]
    unsafe fn lanes<const D: usize>(q: &Query<D>) -> Lanes<D> {
        Lanes {
            x: std::array::from_fn(|a| _mm256_set1_pd(q.point[a])),
            skip: _mm_set1_epi32(q.skip as i32),
            r2: _mm256_set1_pd(q.r2),
            core2: _mm256_set1_pd(q.core2),
        }
    }

    /// The four candidates from position `k` of the grid's arrays, of which those
    /// before `end` are the row's: their indices, and the masks (bit `l` for lane `l`)
    /// of those within the search radius (not the skipped point) and of those among
    /// them within the core radius.
    ///
    /// # Safety
    /// AVX2 (the caller's target feature); `k < end <= grid.len()`, so that the four
    /// lanes lie inside the arrays and their padding ([`PAD`] >= 3).
    #[inline(always)]
    unsafe fn group<const D: usize>(
        sorted: &[u32],
        coords: &[Vec<Real>; D],
        k: usize,
        end: usize,
        q: &Lanes<D>,
    ) -> (__m128i, usize, usize) {
        const { assert!(PAD >= 3) };
        debug_assert!(k < end && end + PAD <= sorted.len());
        // SAFETY: k + 4 <= end + PAD, within every array (the caller's promise).
        unsafe {
            let idx = _mm_loadu_si128(sorted.as_ptr().add(k) as *const __m128i);
            let mut r2 = _mm256_setzero_pd();
            for (a, axis) in coords.iter().enumerate() {
                let d = _mm256_sub_pd(_mm256_loadu_pd(axis.as_ptr().add(k)), q.x[a]);
                let s = _mm256_mul_pd(d, d);
                r2 = if a == 0 { s } else { _mm256_add_pd(r2, s) };
            }
            let valid = (1usize << (end - k).min(4)) - 1;
            let own = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(idx, q.skip))) as usize;
            let inside =
                _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(r2, q.r2)) as usize & valid & !own;
            let close =
                _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(r2, q.core2)) as usize & inside;
            (idx, inside, close)
        }
    }

    /// [`super::count`], four candidates at a time.
    ///
    /// # Safety
    /// The processor must have AVX2 and POPCNT.
    #[target_feature(enable = "avx2,popcnt")]
    pub(super) unsafe fn count<const D: usize>(grid: &CellGrid<D>, q: &Query<D>) -> (u32, u32) {
        let (sorted, coords) = grid.cell_ordered();
        // SAFETY: the processor has AVX2 (the caller's promise).
        let lanes = unsafe { lanes(q) };
        let (mut n, mut close) = (0, 0);
        grid.for_each_row(&q.point, |rows| {
            for k in rows.clone().step_by(4) {
                // SAFETY: AVX2; k < rows.end <= grid.len().
                let (_, inside, near) = unsafe { group(sorted, coords, k, rows.end, &lanes) };
                n += inside.count_ones();
                close += near.count_ones();
            }
        });
        (n, close)
    }

    /// [`super::fill`], four candidates at a time: each group's points of one part
    /// moved to the front of four lanes ([`FRONT`]) and stored at once where the part
    /// has room for all four, one by one at its end.
    ///
    /// # Safety
    /// The processor must have AVX2 and POPCNT.
    #[target_feature(enable = "avx2,popcnt")]
    pub(super) unsafe fn fill<const D: usize>(
        grid: &CellGrid<D>,
        q: &Query<D>,
        out: &mut [u32],
        core: usize,
    ) {
        let (sorted, coords) = grid.cell_ordered();
        // SAFETY: the processor has AVX2 (the caller's promise).
        let lanes = unsafe { lanes(q) };
        let len = out.len();
        assert!(core <= len, "a core of {core} in a list of {len}");
        let o = out.as_mut_ptr();
        // Appends the lanes of `mask` of `idx` at `*k`, below `end`.
        let put = |k: &mut usize, end: usize, idx: __m128i, mask: usize| {
            let n = mask.count_ones() as usize;
            assert!(*k + n <= end, "the fill found other points");
            // SAFETY: AVX2; FRONT has 16 rows of four lanes; the stores write o[*k..
            // *k + 4] where that ends at or before `end` <= len, else o[*k..*k + n],
            // inside `out` by the assertion.
            unsafe {
                let front = _mm_loadu_si128(FRONT[mask].as_ptr() as *const __m128i);
                let v = _mm_castps_si128(_mm_permutevar_ps(_mm_castsi128_ps(idx), front));
                if *k + 4 <= end {
                    _mm_storeu_si128(o.add(*k) as *mut __m128i, v);
                } else {
                    let mut lane = [0u32; 4];
                    _mm_storeu_si128(lane.as_mut_ptr() as *mut __m128i, v);
                    std::ptr::copy_nonoverlapping(lane.as_ptr(), o.add(*k), n);
                }
            }
            *k += n;
        };
        let (mut k_core, mut k) = (0, core);
        grid.for_each_row(&q.point, |rows| {
            for at in rows.clone().step_by(4) {
                // SAFETY: AVX2; at < rows.end <= grid.len().
                let (idx, inside, near) = unsafe { group(sorted, coords, at, rows.end, &lanes) };
                put(&mut k_core, core, idx, near);
                put(&mut k, len, idx, inside & !near);
            }
        });
        assert_eq!((k_core, k), (core, len), "the fill found other points");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points in the unit box from a seeded generator, with some repeated exactly (a
    /// query must skip itself by index, not by distance), a lattice of spacing `r / 2`
    /// (candidates exactly at the search radius, which the strict test leaves out) and
    /// some just outside the box.
    fn points<const D: usize>(n: usize, r: Real, seed: u64) -> Vec<VecD<D>> {
        let mut s = seed;
        let mut next = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as Real / (1u64 << 53) as Real
        };
        let mut p: Vec<VecD<D>> = (0..n).map(|_| VecD::<D>::from_fn(|_, _| next())).collect();
        for k in 0..n / 10 {
            p.push(p[3 * k]);
        }
        for k in 0..n / 4 {
            p.push(VecD::<D>::from_fn(|a, _| {
                0.5 + 0.5 * r * ((k / 5usize.pow(a as u32)) % 5) as Real
            }));
        }
        // Points outside the box, which the grid clamps into its border cells.
        for k in 0..n / 20 {
            let mut x = p[k];
            x[k % D] = if k % 2 == 0 {
                -0.3 * r * next()
            } else {
                1.0 + 0.3 * r * next()
            };
            p.push(x);
        }
        p
    }

    /// The lists of the build as the scalar candidate loop found them before this
    /// module: `(x_j - x_i).norm_squared()` against the radii, in candidate order.
    fn reference<const D: usize>(grid: &CellGrid<D>, q: &Query<D>) -> (Vec<u32>, Vec<u32>) {
        let (mut close, mut rest) = (Vec::new(), Vec::new());
        grid.for_each_candidate(&q.point, |j, x| {
            let d2 = (x - q.point).norm_squared();
            if j as u32 != q.skip && d2 < q.r2 {
                if d2 < q.core2 {
                    close.push(j as u32);
                } else {
                    rest.push(j as u32);
                }
            }
        });
        (close, rest)
    }

    fn check<const D: usize>(reach: usize) {
        // About 20 neighbours a point in 2D and 13 in 3D, besides the lattice's.
        let r = if D == 2 { 0.08 } else { 0.15 };
        let pts = points::<D>(700, r, 3 + D as u64);
        let domain = (VecD::<D>::repeat(0.0), VecD::<D>::repeat(1.0));
        let grid = CellGrid::with_reach(&pts, r, reach, domain);
        let others = points::<D>(200, r, 40 + D as u64);
        let mut found = 0;
        let mut copies = vec![false];
        if avx2() {
            copies.push(true);
        }
        for (same, queries) in [(true, &pts), (false, &others)] {
            for (i, &point) in queries.iter().enumerate() {
                let q = Query {
                    point,
                    skip: if same { i as u32 } else { u32::MAX },
                    r2: r * r,
                    core2: (0.7 * r) * (0.7 * r),
                };
                let (close, rest) = reference(&grid, &q);
                for &wide in &copies {
                    let (n, c) = count(wide, &grid, &q);
                    assert_eq!(
                        (n as usize, c as usize),
                        (close.len() + rest.len(), close.len()),
                        "query {i} (wide {wide}): counts"
                    );
                    let mut out = vec![u32::MAX; n as usize];
                    fill(wide, &grid, &q, &mut out, c as usize);
                    assert_eq!(
                        out[..c as usize],
                        close[..],
                        "query {i} (wide {wide}): core"
                    );
                    assert_eq!(out[c as usize..], rest[..], "query {i} (wide {wide}): rest");
                }
                found += close.len() + rest.len();
            }
        }
        assert!(found > 10 * pts.len(), "{found} pairs found");
    }

    #[test]
    fn both_copies_find_the_scalar_loops_lists_in_its_order_2d() {
        check::<2>(1);
        check::<2>(2);
    }

    #[test]
    fn both_copies_find_the_scalar_loops_lists_in_its_order_3d() {
        check::<3>(1);
        check::<3>(2);
    }

    /// Whether the AVX2 copies can run here (whatever the level's cap).
    fn avx2() -> bool {
        can_run_wide()
    }

    /// A fill into a list of another length than the count's stops with a panic in
    /// either copy (too short: before it writes past the list; too long: at its end).
    #[test]
    fn a_fill_into_the_wrong_length_panics() {
        let pts = points::<2>(100, 0.1, 1);
        let grid = CellGrid::new(&pts, 0.1, (VecD::<2>::zeros(), VecD::<2>::repeat(1.0)));
        let q = Query {
            point: pts[0],
            skip: 0,
            r2: 0.01,
            core2: 0.0,
        };
        let mut copies = vec![false];
        if avx2() {
            copies.push(true);
        }
        for wide in copies {
            let (n, _) = count(wide, &grid, &q);
            assert!(n > 1);
            for len in [n as usize - 1, n as usize + 1] {
                let fault = std::panic::catch_unwind(|| {
                    fill(wide, &grid, &q, &mut vec![0; len], 0);
                })
                .expect_err("a fill into the wrong length");
                let message = fault
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| fault.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                assert!(
                    message.contains("the fill found other points"),
                    "wide {wide}, {len} slots for {n}: {message}"
                );
            }
        }
    }
}
