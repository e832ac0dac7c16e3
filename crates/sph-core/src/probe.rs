//! A compute probe for benchmarks: how much parallel arithmetic the machine gives at the
//! moment.
//!
//! On a shared or virtual machine two threads need not get two cores' worth of
//! arithmetic: the host may run both virtual processors on the two hardware threads of
//! one core, or preempt one of them, and that changes from minute to minute. The probe
//! times the same arithmetic-bound work (no memory traffic, no synchronisation) on one
//! thread and on several at once; a benchmark that brackets its own one- and
//! several-thread timings with it can tell the code's scaling from the machine's
//! (`granusph.benchmark`'s scaling table).

use crate::error::{Result, SphError};
use std::hint::black_box;
use std::sync::Barrier;
use std::time::Instant;

/// Independent multiply-add chains a thread runs: enough to keep a core's
/// floating-point units busy whatever their latency (16 chains, eight registers of two
/// doubles on the baseline x86-64 instruction set).
const CHAINS: usize = 16;

/// One thread's share of the probe: `iterations` rounds of `a = a m + c` on every chain.
/// Returns a number that depends on every chain, so that none can be left out.
#[inline(never)]
fn spin(iterations: u64) -> f64 {
    let m = black_box(0.999_999_9);
    let c = black_box(1e-9);
    let mut a: [f64; CHAINS] = std::array::from_fn(|k| 1.0 + k as f64 * 1e-9);
    for _ in 0..iterations {
        for x in a.iter_mut() {
            *x = *x * m + c;
        }
    }
    a.iter().sum()
}

/// Runs the probe's arithmetic, `iterations` rounds of [`CHAINS`] multiply-adds, on each
/// of `threads` threads at once (the calling thread and `threads - 1` others, released
/// together), and returns the wall time in seconds from their release to the last one's
/// end. On a machine that gives every thread a core of its own, the time is that of one
/// thread alone; `threads * t(1) / t(threads)` is the parallel ceiling of the moment.
///
/// # Errors
/// [`SphError::InvalidParameter`] for `threads` outside 1 to 1024 or `iterations` outside
/// 1 to 1e12.
pub fn compute_probe(threads: usize, iterations: u64) -> Result<f64> {
    check_threads(threads)?;
    if !(1..=1_000_000_000_000).contains(&iterations) {
        return Err(SphError::InvalidParameter {
            name: "iterations",
            value: iterations as f64,
            allowed: "1 to 1e12",
        });
    }
    let start = Barrier::new(threads);
    let elapsed = std::thread::scope(|scope| {
        let others: Vec<_> = (1..threads)
            .map(|_| {
                scope.spawn(|| {
                    start.wait();
                    black_box(spin(iterations));
                })
            })
            .collect();
        start.wait();
        let t0 = Instant::now();
        black_box(spin(iterations));
        for other in others {
            // A probe thread cannot panic (pure arithmetic); join only waits for it.
            let _ = other.join();
        }
        t0.elapsed().as_secs_f64()
    });
    Ok(elapsed)
}

/// Runs a streaming update `y += s x` over two arrays of `megabytes` MB together (far
/// larger than the caches for the default of the benchmark) `passes` times, on each of
/// `threads` threads at once, each with arrays of its own (allocated and touched
/// before the threads are released), and returns the wall time in seconds from their
/// release to the last one's end. Each pass moves `3 * megabytes / 2` MB a thread (two
/// reads and a write of every element). `threads * t(1) / t(threads)` is the
/// bandwidth ceiling of the moment: how much of its memory traffic the machine lets
/// the threads add up.
///
/// # Errors
/// [`SphError::InvalidParameter`] for `threads` outside 1 to 1024, `megabytes` outside
/// 1 to 4096 or `passes` outside 1 to 1e6.
pub fn memory_probe(threads: usize, megabytes: usize, passes: usize) -> Result<f64> {
    check_threads(threads)?;
    if !(1..=4096).contains(&megabytes) {
        return Err(SphError::InvalidParameter {
            name: "megabytes",
            value: megabytes as f64,
            allowed: "1 to 4096",
        });
    }
    if !(1..=1_000_000).contains(&passes) {
        return Err(SphError::InvalidParameter {
            name: "passes",
            value: passes as f64,
            allowed: "1 to 1e6",
        });
    }
    let len = megabytes * 1_000_000 / 16;
    let start = Barrier::new(threads);
    let stream = |x: &[f64], y: &mut [f64]| {
        let s = black_box(1.000_000_1);
        for _ in 0..passes {
            for (y, x) in y.iter_mut().zip(x) {
                *y += s * *x;
            }
            black_box(&mut *y);
        }
    };
    // Both filled with non-zero values, so that their pages are mapped before the
    // release (a zeroed vector may come from fresh pages that fault on first write).
    let arrays = || (vec![1.0_f64; len], vec![0.5_f64; len]);
    let elapsed = std::thread::scope(|scope| {
        let others: Vec<_> = (1..threads)
            .map(|_| {
                scope.spawn(|| {
                    let (x, mut y) = arrays();
                    start.wait();
                    stream(&x, &mut y);
                })
            })
            .collect();
        let (x, mut y) = arrays();
        start.wait();
        let t0 = Instant::now();
        stream(&x, &mut y);
        for other in others {
            // A probe thread cannot panic (a loop over its own arrays); join only waits.
            let _ = other.join();
        }
        t0.elapsed().as_secs_f64()
    });
    Ok(elapsed)
}

fn check_threads(threads: usize) -> Result<()> {
    if (1..=1024).contains(&threads) {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name: "threads",
            value: threads as f64,
            allowed: "1 to 1024",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_refuses_counts_outside_their_range() {
        for (threads, iterations, name) in [
            (0, 10, "threads"),
            (1025, 10, "threads"),
            (1, 0, "iterations"),
        ] {
            match compute_probe(threads, iterations) {
                Err(SphError::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
                other => panic!("threads {threads}, iterations {iterations}: {other:?}"),
            }
        }
    }

    #[test]
    fn the_memory_probe_refuses_sizes_outside_their_range() {
        for (threads, megabytes, passes, name) in [
            (0, 1, 1, "threads"),
            (1, 0, 1, "megabytes"),
            (1, 4097, 1, "megabytes"),
            (1, 1, 0, "passes"),
        ] {
            match memory_probe(threads, megabytes, passes) {
                Err(SphError::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{threads} {megabytes} {passes}: {other:?}"),
            }
        }
    }

    #[test]
    fn the_probes_run_every_thread_and_return_a_time() {
        for threads in [1, 2, 3] {
            let t = compute_probe(threads, 1_000).unwrap();
            assert!(t.is_finite() && t > 0.0, "{threads} threads: {t} s");
            let t = memory_probe(threads, 1, 2).unwrap();
            assert!(t.is_finite() && t > 0.0, "{threads} threads: {t} s");
        }
    }

    #[test]
    fn the_chains_compute_what_they_say() {
        // a_{n+1} = a_n m + c from a_0: the closed form a_n = m^n a_0 + c (1 - m^n) / (1 - m).
        let (m, c, n) = (0.999_999_9_f64, 1e-9_f64, 1000_u64);
        let mn = m.powi(n as i32);
        let expected: f64 = (0..CHAINS)
            .map(|k| mn * (1.0 + k as f64 * 1e-9) + c * (1.0 - mn) / (1.0 - m))
            .sum();
        let got = spin(n);
        assert!(
            (got - expected).abs() < 1e-9 * expected,
            "{got} against {expected}"
        );
    }
}
