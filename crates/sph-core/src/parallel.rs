//! The smallest pieces the step's parallel loops are split into.
//!
//! Rayon splits a loop adaptively, down to single items where the other thread steals
//! often, and each piece costs a task of its own: on two threads a loop of 1,000 trivial
//! items took 4.4 µs split so, against 1.7 µs in pieces of at least 250, a quarter of it
//! (1.5 µs on one thread). A step runs about seven such loops, so on small scenes that overhead was a
//! tenth of the step (docs/performance.md). The pieces change only how the work is
//! shared, never a result: every loop writes each particle's own output, and its
//! reductions are integer counts, minima and logical ors.

/// Loops of a few nanoseconds a particle (the kinematic update, the move): pieces of at
/// least this many particles.
pub(crate) const LIGHT: usize = 4096;

/// Loops of tens to hundreds of nanoseconds a particle (the partition, the stress pass,
/// the wall sums, the accelerations): pieces of at least this many particles.
pub(crate) const HEAVY: usize = 64;
