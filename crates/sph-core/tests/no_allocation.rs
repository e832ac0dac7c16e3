//! A time step allocates nothing once its buffers are sized (issue: "no allocation
//! inside the step"): every allocation of this test binary is counted by its global
//! allocator, step by step, over collapsing 2D and 3D scenes on one and two threads.

#[path = "../benches/support/mod.rs"]
mod support;

use sph_core::simulation::Simulation;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The system allocator, counting allocations and reallocations.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded to the system allocator with its own arguments.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract, forwarded.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract, forwarded.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract, forwarded.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The allocations of one call of `steps` steps of `sim` after a call of `warm`, and
/// the neighbour rebuilds among those steps. Each simulation has its own thread pool,
/// whose queue allocates a block once in 63 calls from outside it (the calls, not the
/// steps): two calls stay inside its first block.
fn allocations_over<const D: usize>(
    sim: &mut Simulation<D>,
    warm: u64,
    steps: u64,
) -> (usize, u64) {
    sim.step(warm).unwrap();
    let builds = sim.diagnostics().neighbor_builds;
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    sim.step(steps).unwrap();
    let count = ALLOCATIONS.load(Ordering::SeqCst) - before;
    (count, sim.diagnostics().neighbor_builds - builds)
}

// One test in this binary, so that no other test allocates while it counts.
#[test]
fn steps_allocate_nothing_once_sized() {
    for threads in [1, 2] {
        // Near rest (the first steps of a 2D column on its floor): not one allocation.
        let symmetric = support::SceneFlags {
            symmetric: true,
            ..Default::default()
        };
        let mut sim = support::collapse::<2>(800, Some(threads), symmetric);
        let (count, _) = allocations_over(&mut sim, 10, 300);
        assert_eq!(
            count, 0,
            "2D at rest, {threads} threads: {count} allocations in 300 steps"
        );
        // Flowing: a 2D column against a mirror plane and a 3D quarter cylinder between
        // two, with its kernel-gradient factors computed and stored, through neighbour
        // rebuilds.
        let stored = support::SceneFlags {
            store_kernel_gradients: true,
            ..symmetric
        };
        let mut two = support::collapse::<2>(800, Some(threads), symmetric);
        let mut three = support::collapse::<3>(800, Some(threads), symmetric);
        let mut three_stored = support::collapse::<3>(800, Some(threads), stored);
        let runs = [
            ("2D", allocations_over(&mut two, 1500, 1500)),
            ("3D", allocations_over(&mut three, 2000, 2000)),
            (
                "3D, stored factors",
                allocations_over(&mut three_stored, 2000, 2000),
            ),
        ];
        for (dim, (count, rebuilds)) in runs {
            assert!(rebuilds >= 10, "{dim}: only {rebuilds} neighbour rebuilds");
            // A rebuild reuses the buffers of the last; it allocates only where a list or
            // a grid outgrows every earlier one as the flow spreads (the lists with 5%
            // room, to keep the memory per particle low): at most once in two rebuilds
            // (measured: 2 allocations in 17 rebuilds in 2D, 7 in 22 in 3D, the same at
            // one and two threads). Before the step kept its buffers it allocated twice
            // a step and three times a rebuild.
            assert!(
                2 * count <= rebuilds as usize,
                "{dim}, {threads} threads: {count} allocations in {rebuilds} rebuilds"
            );
            eprintln!("{dim}, {threads} threads: {count} allocations in {rebuilds} rebuilds");
        }
    }
}
