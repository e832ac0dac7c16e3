//! Vector paths chosen at run time, and the level that selects them ([`simd_level`]).
//!
//! - [`factors_from_squared_distances`]: the kernel-gradient factors of a particle's
//!   in-support pairs from their squared distances, in a branch-free loop that the
//!   compiler vectorises: an AVX2 copy and the baseline one (the 2D partition's stored
//!   factors and the factors of the 3D passes).
//! - The plane-strain and 3D material updates (`material::planar`, `material::spatial`)
//!   have their own AVX-512 and AVX2 copies, selected by the same level.
//! - The 3D start-of-step partition of the neighbour lists (`active`) tests four
//!   neighbours at a time in AVX2, the scalar loop taking the rest.
//! - A list build (`search`, in 2D and 3D) tests the candidates of each stencil row
//!   four at a time in AVX2, from the grid's coordinates stored one array an axis.
//! - The per-particle pair sums of the deformation-gradient and momentum passes
//!   (`Simulation`'s `deformation_gradient_of` and `acceleration_of`, their pair loops
//!   inlined) have AVX2 copies, taken at the AVX2 and AVX-512 levels; in 3D their
//!   sediment, wall and image pairs go through `pair_sums`, eight pairs at a time,
//!   whose AVX-512 and AVX2 copies are written with intrinsics and its baseline copy in
//!   the same lane order.
//! - The walls' Shepard and stress sums (`wall_sums`, 2D and 3D) run eight pairs at a
//!   time, written once over a group of eight lanes: one AVX-512 register, two AVX2
//!   registers, or eight numbers (the baseline).
//!
//! Each copy is the same source compiled for other instructions, without fused
//! multiply-adds, so every level gives the same results bit for bit. Hand-written
//! AVX-512 versions of the 2D partition and of the 3D factors were no faster than these
//! and were removed (`docs/performance.md`). The wheel is built for baseline x86-64;
//! the vector copies are taken only where the processor has the instructions.
//! `GRANUSPH_SIMD=0` turns them off, `GRANUSPH_SIMD=avx2` caps them at AVX2 (for
//! comparisons; results do not change).

use crate::kernel::WendlandC6;
use crate::math::Real;
use std::sync::atomic::{AtomicU8, Ordering};

/// The widest vector instructions that the run-time dispatched paths use. Every level
/// gives the same results bit for bit: the copies compiled for each perform the same
/// IEEE operations in the same order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Baseline x86-64 (SSE2) or another architecture's baseline.
    Baseline = 0,
    /// AVX2: the kernel-gradient factor loop and the plane-strain material update, four
    /// lanes an instruction; the deformation-gradient and momentum pair sums compiled
    /// for AVX2.
    Avx2 = 1,
    /// AVX-512F: the plane-strain and 3D material updates and the 3D pair sums eight
    /// lanes an instruction. The other paths (the factor loop, the 3D partition, the
    /// list search, the 2D pair sums and the rest of the per-particle loops) stay at
    /// their AVX2 copies, whose AVX-512 versions were slower or no faster.
    Avx512 = 2,
}

/// The level the paths use: the processor's, capped by `GRANUSPH_SIMD` (read once per
/// process; `environment_cap`) and by [`set_simd_cap`].
pub fn simd_level() -> SimdLevel {
    use std::sync::OnceLock;
    static DETECTED: OnceLock<SimdLevel> = OnceLock::new();
    let detected = *DETECTED.get_or_init(|| {
        // A refused value caps nothing here: `check_environment` reports it.
        detected().min(environment_cap().unwrap_or(SimdLevel::Avx512))
    });
    let cap = match CAP.load(Ordering::Relaxed) {
        0 => SimdLevel::Baseline,
        1 => SimdLevel::Avx2,
        _ => SimdLevel::Avx512,
    };
    detected.min(cap)
}

/// The cap `GRANUSPH_SIMD` sets: `0` the baseline, `avx2` at most AVX2; unset, empty,
/// `1` or `avx512` none. Any other value is an error naming the variable, so that a
/// misspelt cap is not silently ignored.
fn environment_cap() -> Result<SimdLevel, String> {
    let Ok(v) = std::env::var("GRANUSPH_SIMD") else {
        return Ok(SimdLevel::Avx512);
    };
    match v.trim() {
        "0" => Ok(SimdLevel::Baseline),
        t if t.eq_ignore_ascii_case("avx2") => Ok(SimdLevel::Avx2),
        t if t.is_empty() || t == "1" || t.eq_ignore_ascii_case("avx512") => Ok(SimdLevel::Avx512),
        _ => Err(format!(
            "the environment variable GRANUSPH_SIMD = {v:?} must be 0 (no vector paths), \
             avx2 (at most AVX2), or 1, avx512 or unset (no cap)"
        )),
    }
}

/// Checks the value of `GRANUSPH_SIMD` ([`environment_cap`]).
pub fn check_environment() -> Result<(), String> {
    environment_cap().map(|_| ())
}

static CAP: AtomicU8 = AtomicU8::new(SimdLevel::Avx512 as u8);

/// Caps the level of the run-time dispatched paths for the whole process (the default
/// cap is [`SimdLevel::Avx512`], that is none); results are the same at every level.
/// For benchmarks that compare the levels within one run.
pub fn set_simd_cap(cap: SimdLevel) {
    CAP.store(cap as u8, Ordering::Relaxed);
}

/// Turns the vector paths on (the default: the processor's widest, see [`simd_level`])
/// or off, for the whole process; results are the same either way.
pub fn set_simd_enabled(enabled: bool) {
    set_simd_cap(if enabled {
        SimdLevel::Avx512
    } else {
        SimdLevel::Baseline
    });
}

/// Held by the unit tests that set the process-wide cap ([`set_simd_cap`]): cargo runs
/// tests on several threads, and a cap set by one would otherwise change the paths the
/// other compares. On drop it lifts the cap again. (Tests that call a vector copy
/// directly ask [`processor_has_avx2`] or [`processor_level`], which no cap changes.)
#[cfg(test)]
pub(crate) struct CapGuard(#[allow(dead_code)] std::sync::MutexGuard<'static, ()>);

#[cfg(test)]
impl Drop for CapGuard {
    fn drop(&mut self) {
        set_simd_cap(SimdLevel::Avx512);
    }
}

/// Waits for the other tests that hold the cap ([`CapGuard`]) and holds it.
#[cfg(test)]
pub(crate) fn hold_cap() -> CapGuard {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A test that failed while holding it leaves the lock poisoned, not the cap wrong.
    CapGuard(LOCK.lock().unwrap_or_else(|e| e.into_inner()))
}

/// Whether the processor runs the AVX2 copies, whatever the cap: for the tests that
/// compare those copies with the baseline ones by calling both.
#[cfg(test)]
pub(crate) fn processor_has_avx2() -> bool {
    detected() >= SimdLevel::Avx2
}

/// The processor's level, whatever the cap: the most a caller may pass to the copies
/// that take a level, and what the tests that compare the copies of every level by
/// calling them may run.
pub(crate) fn processor_level() -> SimdLevel {
    detected()
}

#[cfg(target_arch = "x86_64")]
fn detected() -> SimdLevel {
    // Each level includes the ones below it.
    let avx2 = std::arch::is_x86_feature_detected!("avx2");
    if avx2 && std::arch::is_x86_feature_detected!("avx512f") {
        SimdLevel::Avx512
    } else if avx2 {
        SimdLevel::Avx2
    } else {
        SimdLevel::Baseline
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detected() -> SimdLevel {
    SimdLevel::Baseline
}

#[cfg(target_arch = "x86_64")]
/// For each mask of four lanes, the lanes whose bit is set, in order, then the
/// others: the permutation that moves a group's chosen lanes to its front, in order
/// (the 3D partition's in-support neighbours, a list build's found points).
pub(crate) const FRONT: [[i32; 4]; 16] = {
    let mut table = [[0; 4]; 16];
    let mut mask = 0;
    while mask < 16 {
        let mut k = 0;
        let mut set: i32 = 1;
        while set >= 0 {
            let mut lane = 0;
            while lane < 4 {
                if ((mask >> lane) & 1) as i32 == set {
                    table[mask][k] = lane;
                    k += 1;
                }
                lane += 1;
            }
            set -= 1;
        }
        mask += 1;
    }
    table
};

/// Replaces each in-support squared distance `r²` of `values` by the kernel-gradient
/// factor `F(sqrt(r²))` ([`WendlandC6::gradient_factor_inside`]): a loop without
/// branches that the compiler vectorises, in an AVX2 copy where the processor has AVX2
/// (four pairs an instruction) and the baseline copy otherwise (two). Lane-wise IEEE
/// operations: the same values bit for bit as one pair at a time.
#[inline]
pub(crate) fn factors_from_squared_distances(values: &mut [Real], kernel: &WendlandC6) {
    #[cfg(target_arch = "x86_64")]
    if simd_level() >= SimdLevel::Avx2 {
        // The AVX2 copy at the AVX-512 level too: an AVX-512 copy of the loop was
        // slower (0.94x on the 3D step, one thread; 0.97x on two).
        // SAFETY: `simd_level` checked that the processor has AVX2.
        unsafe { factors_avx2(values, kernel) };
        return;
    }
    factors_lanes(values, kernel);
}

#[inline(always)]
pub(crate) fn factors_lanes(values: &mut [Real], kernel: &WendlandC6) {
    for v in values.iter_mut() {
        *v = kernel.gradient_factor_inside(v.sqrt());
    }
}

/// [`factors_lanes`] compiled for AVX2 (not FMA, which would round differently).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn factors_avx2(values: &mut [Real], kernel: &WendlandC6) {
    factors_lanes(values, kernel);
}
