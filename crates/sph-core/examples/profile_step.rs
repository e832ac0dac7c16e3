//! Runs a collapsing column for a fixed number of steps and prints the throughput; a
//! target for `perf record` when looking for where a step spends its time.
//!
//! `cargo run --release --example profile_step -- 2 20000 200 [threads] [flags]`
//! (dimension, approximate particle count, steps, threads; flags, comma-separated:
//! `shuffled` adds the particles in a random order instead of the lattice's,
//! `unordered` turns off the cell-order storage, `warm=N` runs N steps of the collapse
//! before the timing instead of 10, so that the sand is flowing: the elastic states
//! are then no longer aligned with the lattice axes, as they are at rest).

#[path = "../benches/support/mod.rs"]
mod support;

use sph_core::boundary::WallMotion;
use sph_core::material::DruckerPragerMatch;
use sph_core::math::VecD;
use sph_core::simulation::{Config, InitialStress, Simulation};
use std::time::Instant;
use support::{lattice, sand};

fn run<const D: usize>(
    n: usize,
    steps: u64,
    threads: Option<usize>,
    shuffle: bool,
    reorder: bool,
    warm: u64,
) {
    let dx = 0.01;
    let mut config = Config::new(dx);
    config.reorder = reorder;
    let mut sim = Simulation::<D>::new(config, threads).unwrap();
    let (pts, dp_match) = if D == 2 {
        // Aspect-2 column: width w, height 2w.
        let w = ((n as f64 / 2.0).sqrt()).round() as usize;
        let mut lo = [0.0; D];
        lo[0] = -(w as f64) * dx;
        let mut cells = [w; D];
        cells[1] = 2 * w;
        let mut floor_lo = [0.0; D];
        floor_lo[0] = -((6 * w) as f64) * dx;
        floor_lo[1] = -3.0 * dx;
        let mut floor_n = [12 * w; D];
        floor_n[1] = 3;
        sim.add_wall(&lattice(floor_lo, floor_n, dx), WallMotion::fixed())
            .unwrap();
        (lattice(lo, cells, dx), DruckerPragerMatch::PlaneStrain)
    } else {
        // Aspect-1 cylinder of radius r: pi r^2 * r / dx^3 = n.
        let r = ((n as f64 / std::f64::consts::PI).cbrt()).round() as usize;
        let rr = r as f64 * dx;
        let mut lo = [-rr; D];
        lo[D - 1] = 0.0;
        let mut cells = [2 * r; D];
        cells[D - 1] = r;
        let mut floor_lo = [-3.0 * rr; D];
        floor_lo[D - 1] = -3.0 * dx;
        let mut floor_n = [6 * r; D];
        floor_n[D - 1] = 3;
        sim.add_wall(&lattice(floor_lo, floor_n, dx), WallMotion::fixed())
            .unwrap();
        let pts = lattice(lo, cells, dx)
            .into_iter()
            .filter(|x| x[0] * x[0] + x[1] * x[1] < rr * rr)
            .collect();
        (pts, DruckerPragerMatch::CompressionCone)
    };
    let mut pts: Vec<VecD<D>> = pts;
    if shuffle {
        // A fixed pseudo-random order: what long runs drift towards as particles mix.
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        for i in (1..pts.len()).rev() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            pts.swap(i, (state % (i as u64 + 1)) as usize);
        }
    }
    sim.add_sediment(&pts, sand(dp_match), InitialStress::Geostatic)
        .unwrap();
    sim.step(warm).unwrap();
    let start = Instant::now();
    sim.step(steps).unwrap();
    let secs = start.elapsed().as_secs_f64();
    let p_steps = sim.sediment.len() as f64 * steps as f64;
    println!(
        "{D}D, {} particles{}{}, {steps} steps, {} threads: {:.3} s, {:.3e} particle-steps/s, {:.0} ns/particle-step",
        sim.sediment.len(),
        if shuffle { " (shuffled)" } else { "" },
        if reorder { "" } else { " (unordered)" },
        sim.threads(),
        secs,
        p_steps / secs,
        1e9 * secs / p_steps
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |k: usize, default: &str| args.get(k).cloned().unwrap_or_else(|| default.into());
    let dim: usize = arg(0, "2").parse().expect("dimension: 2 or 3");
    let n: usize = arg(1, "20000").parse().expect("particle count");
    let steps: u64 = arg(2, "200").parse().expect("steps");
    let threads: Option<usize> = args.get(3).map(|t| t.parse().expect("threads"));
    let flags = args.get(4).cloned().unwrap_or_default();
    let shuffle = flags.split(',').any(|f| f == "shuffled");
    let reorder = !flags.split(',').any(|f| f == "unordered");
    let warm: u64 = flags
        .split(',')
        .find_map(|f| f.strip_prefix("warm="))
        .map_or(10, |w| w.parse().expect("warm=N: a number of steps"));
    match dim {
        2 => run::<2>(n, steps, threads, shuffle, reorder, warm),
        3 => run::<3>(n, steps, threads, shuffle, reorder, warm),
        _ => panic!("dimension must be 2 or 3"),
    }
}
