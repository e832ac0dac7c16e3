//! Runs a collapsing column for a fixed number of steps and prints the throughput; a
//! target for `perf record` when looking for where a step spends its time.
//!
//! `cargo run --release --example profile_step -- 2 20000 200 [threads] [flags]`
//! (dimension, approximate particle count, steps, threads; flags, comma-separated:
//! `shuffled` adds the particles in a random order instead of the lattice's,
//! `unordered` turns off the cell-order storage, `symmetric` cuts the scene by mirror
//! planes (a half column in 2D, a quarter cylinder in 3D, as the examples run them),
//! `stored` stores the 3D kernel-gradient factors (`Config::store_kernel_gradients`),
//! `warm=N` runs N steps of the collapse
//! before the timing instead of 10, so that the sand is flowing: the elastic states
//! are then no longer aligned with the lattice axes, as they are at rest;
//! `pass=neighbors` (the neighbour rebuild with the start-of-step geometry),
//! `pass=geometry`, `pass=stress` or `pass=momentum` times that pass alone, run STEPS
//! times on the state after the warm-up, instead of whole steps).

#[path = "../benches/support/mod.rs"]
mod support;

use sph_core::simulation::Pass;
use std::time::Instant;
use support::{collapse, SceneFlags};

/// The scene and timing flags of the command line (see the module's documentation).
struct Flags {
    scene: SceneFlags,
    warm: u64,
    pass: Option<Pass>,
}

fn run<const D: usize>(n: usize, steps: u64, threads: Option<usize>, flags: &Flags) {
    let Flags { scene, warm, pass } = *flags;
    let mut sim = collapse::<D>(n, threads, scene);
    sim.step(warm).unwrap();
    let start = Instant::now();
    match pass {
        Some(p) => {
            for _ in 0..steps {
                sim.run_pass(p).unwrap();
            }
        }
        None => sim.step(steps).unwrap(),
    }
    let secs = start.elapsed().as_secs_f64();
    let p_steps = sim.sediment.len() as f64 * steps as f64;
    println!(
        "{D}D, {} particles{}{}{}{}, {steps} {}, {} threads: {:.3} s, {:.3e} particle-steps/s, {:.0} ns/particle-step",
        sim.sediment.len(),
        if scene.symmetric { " (mirror planes)" } else { "" },
        if scene.shuffle { " (shuffled)" } else { "" },
        if scene.unordered { " (unordered)" } else { "" },
        if scene.store_kernel_gradients { " (stored factors)" } else { "" },
        pass.map_or("steps".to_string(), |p| format!("{p:?} passes")),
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
    let has = |name: &str| flags.split(',').any(|f| f == name);
    let scene = SceneFlags {
        shuffle: has("shuffled"),
        unordered: has("unordered"),
        symmetric: has("symmetric"),
        store_kernel_gradients: has("stored"),
    };
    let warm: u64 = flags
        .split(',')
        .find_map(|f| f.strip_prefix("warm="))
        .map_or(10, |w| w.parse().expect("warm=N: a number of steps"));
    let pass = flags
        .split(',')
        .find_map(|f| f.strip_prefix("pass="))
        .map(|p| match p {
            "neighbors" => Pass::Neighbors,
            "geometry" => Pass::Geometry,
            "stress" => Pass::DeformationAndStress,
            "momentum" => Pass::Momentum,
            other => panic!("pass= must be neighbors, geometry, stress or momentum, got `{other}`"),
        });
    let flags = Flags { scene, warm, pass };
    match dim {
        2 => run::<2>(n, steps, threads, &flags),
        3 => run::<3>(n, steps, threads, &flags),
        _ => panic!("dimension must be 2 or 3"),
    }
}
