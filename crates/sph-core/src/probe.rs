//! Probes for benchmarks: how much parallel arithmetic and memory bandwidth the machine
//! gives at the moment.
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
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};
use std::time::Instant;

/// Independent multiply-add chains a thread runs: twelve registers of two doubles on the
/// baseline x86-64 instruction set, so that a multiply and an add of each chain (a
/// latency of 6 to 8 cycles) leave no floating-point pipe idle, whether a core has two
/// (as recent Intel cores do for these operations) or four (AMD Zen).
const CHAINS: usize = 24;

/// The largest memory the memory probe may take, all threads together (MB).
const MEMORY_PROBE_LIMIT_MB: usize = 16_384;

/// One thread's share of the compute probe: `iterations` rounds of `a = a m + c` on
/// every chain. Returns a number that depends on every chain, so that none can be left
/// out.
#[inline(never)]
fn spin(iterations: u64) -> f64 {
    let (m, c) = (black_box(0.999_999_9), black_box(1e-9));
    let start = |k: usize| 1.0 + k as f64 * 1e-9;
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86-64 baseline. Twelve vectors of two chains each,
        // which the compiler keeps in registers (a loop over 24 numbers it kept in
        // memory).
        unsafe {
            let (mv, cv) = (_mm_set1_pd(m), _mm_set1_pd(c));
            let mut a: [__m128d; CHAINS / 2] =
                std::array::from_fn(|k| _mm_set_pd(start(2 * k + 1), start(2 * k)));
            for _ in 0..iterations {
                for v in a.iter_mut() {
                    *v = _mm_add_pd(_mm_mul_pd(*v, mv), cv);
                }
            }
            let mut lanes = [0.0; CHAINS];
            for (k, v) in a.iter().enumerate() {
                _mm_storeu_pd(lanes[2 * k..].as_mut_ptr(), *v);
            }
            lanes.iter().sum()
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut a: [f64; CHAINS] = std::array::from_fn(start);
        for _ in 0..iterations {
            for x in a.iter_mut() {
                *x = *x * m + c;
            }
        }
        a.iter().sum()
    }
}

/// Runs `work(prepared)` on `threads` threads at once (the calling thread and `threads -
/// 1` others), each after its own `prepare()`, and returns the wall time in seconds from
/// the moment all are prepared and released to the last one's end. What `prepare` built
/// is dropped after the time is taken. A thread that cannot be started, or a `prepare`
/// that fails, stops the probe with an error before any timing (no thread is left
/// waiting).
fn timed_on_threads<T: Send>(
    threads: usize,
    prepare: impl Fn() -> Option<T> + Sync,
    work: impl Fn(&mut T) + Sync,
) -> Result<f64> {
    const WAIT: u8 = 0;
    const GO: u8 = 1;
    const ABORT: u8 = 2;
    let state = AtomicU8::new(WAIT);
    let ready = AtomicUsize::new(0);
    let failed = AtomicUsize::new(0);
    let wait_for_release = || loop {
        match state.load(Ordering::Acquire) {
            WAIT => std::thread::yield_now(),
            s => return s == GO,
        }
    };
    std::thread::scope(|scope| {
        let mut others = Vec::with_capacity(threads - 1);
        for _ in 1..threads {
            let spawned = std::thread::Builder::new().spawn_scoped(scope, || {
                let mut mine = prepare();
                if mine.is_none() {
                    failed.fetch_add(1, Ordering::AcqRel);
                }
                ready.fetch_add(1, Ordering::AcqRel);
                if wait_for_release() {
                    if let Some(m) = mine.as_mut() {
                        work(m);
                    }
                }
                // Freed by the caller, after the time is taken.
                mine
            });
            match spawned {
                Ok(handle) => others.push(handle),
                Err(e) => {
                    state.store(ABORT, Ordering::Release);
                    return Err(SphError::InvalidInput(format!(
                        "the probe could not start thread {} of {threads}: {e}",
                        others.len() + 2
                    )));
                }
            }
        }
        let mut mine = prepare();
        while ready.load(Ordering::Acquire) < threads - 1 {
            std::thread::yield_now();
        }
        let Some(m) = mine
            .as_mut()
            .filter(|_| failed.load(Ordering::Acquire) == 0)
        else {
            state.store(ABORT, Ordering::Release);
            return Err(SphError::InvalidInput(format!(
                "the probe could not allocate its buffers on {threads} threads"
            )));
        };
        state.store(GO, Ordering::Release);
        let t0 = Instant::now();
        work(m);
        // A probe thread cannot panic (arithmetic over its own data); join only waits,
        // and keeps what the thread prepared alive until the time is read.
        let kept: Vec<_> = others.into_iter().map(|h| h.join()).collect();
        let elapsed = t0.elapsed().as_secs_f64();
        drop(kept);
        Ok(elapsed)
    })
}

/// Runs the probe's arithmetic, `iterations` rounds of `CHAINS` multiply-adds, on each
/// of `threads` threads at once (the calling thread and `threads - 1` others, released
/// together), and returns the wall time in seconds from their release to the last one's
/// end. On a machine that gives every thread a core of its own, the time is that of one
/// thread alone; `threads * t(1) / t(threads)` is the parallel ceiling of the moment.
///
/// # Errors
/// [`SphError::InvalidParameter`] for `threads` outside 1 to 1024 or `iterations` outside
/// 1 to 1e12; [`SphError::InvalidInput`] where a thread cannot be started.
pub fn compute_probe(threads: usize, iterations: u64) -> Result<f64> {
    check_threads(threads)?;
    check("iterations", iterations, 1_000_000_000_000, "1 to 1e12")?;
    timed_on_threads(
        threads,
        || Some(()),
        |_| {
            black_box(spin(iterations));
        },
    )
}

/// Runs a streaming update `y += s x` over two arrays of `megabytes` MB together `passes`
/// times, on each of `threads` threads at once, each with arrays of its own (allocated
/// and filled before the threads are released, freed after the time is taken), and
/// returns the wall time in seconds from their release to the last one's end. Each pass
/// moves `3 * megabytes / 2` MB a thread (two reads and a write of every element).
/// `threads * t(1) / t(threads)` is the bandwidth ceiling of the moment: how much of
/// their memory traffic the machine lets the threads add up.
///
/// # Errors
/// [`SphError::InvalidParameter`] for `threads` outside 1 to 1024, `megabytes` outside 1
/// to 4096, `threads * megabytes` above 16,384 or `passes` outside 1 to 1e6;
/// [`SphError::InvalidInput`] where the arrays cannot be allocated or a thread cannot be
/// started.
pub fn memory_probe(threads: usize, megabytes: usize, passes: usize) -> Result<f64> {
    check_threads(threads)?;
    check("megabytes", megabytes as u64, 4096, "1 to 4096")?;
    if threads * megabytes > MEMORY_PROBE_LIMIT_MB {
        return Err(SphError::InvalidParameter {
            name: "megabytes",
            value: megabytes as f64,
            allowed: "at most 16384 MB for all threads together (threads * megabytes)",
        });
    }
    check("passes", passes as u64, 1_000_000, "1 to 1e6")?;
    let len = megabytes * 1_000_000 / 16;
    // Both filled with non-zero values, so that their pages are mapped before the
    // release (a zeroed vector may come from fresh pages that fault on first write).
    let filled = |value: f64| {
        let mut v = Vec::new();
        v.try_reserve_exact(len).ok()?;
        v.resize(len, value);
        Some(v)
    };
    timed_on_threads(
        threads,
        || Some((filled(1.0)?, filled(0.5)?)),
        |(x, y)| {
            let s = black_box(1.000_000_1);
            for _ in 0..passes {
                for (y, x) in y.iter_mut().zip(x.iter()) {
                    *y += s * *x;
                }
                black_box(&mut *y);
            }
        },
    )
}

fn check_threads(threads: usize) -> Result<()> {
    check("threads", threads as u64, 1024, "1 to 1024")
}

/// `value` of the parameter `name` in 1 to `most`, or the error that names it and
/// `allowed` (the range in words).
fn check(name: &'static str, value: u64, most: u64, allowed: &'static str) -> Result<()> {
    if (1..=most).contains(&value) {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name,
            value: value as f64,
            allowed,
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
            (8, 4096, 1, "megabytes"),
            (1, 1, 0, "passes"),
        ] {
            match memory_probe(threads, megabytes, passes) {
                Err(SphError::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{threads} {megabytes} {passes}: {other:?}"),
            }
        }
    }

    #[test]
    fn the_probes_take_one_to_three_threads_and_return_a_time() {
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
