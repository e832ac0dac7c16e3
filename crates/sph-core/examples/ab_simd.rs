//! Times the AVX-512 paths against the scalar ones, alternated call by call on the same
//! evolving state (the two give the same results bit for bit), so that the machine's
//! drifts cancel; prints the medians.
//!
//! `cargo run --release --example ab_simd -- DIM PARTICLES REPEATS [THREADS] [WHAT]`
//! with WHAT `step` (the default: five steps a call) or `geometry` (the start-of-step
//! partition alone). The scene is profile_step's: a column (2D) or cylinder (3D)
//! collapsing on a floor, after 200 steps.

#[path = "../benches/support/mod.rs"]
mod support;

use sph_core::neighbors::set_simd_enabled;
use sph_core::simulation::Pass;
use std::time::Instant;
use support::collapse;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn run<const D: usize>(n: usize, repeats: usize, threads: Option<usize>, what: &str) {
    let mut sim = collapse::<D>(n, threads, false, true);
    sim.step(200).unwrap();
    let (mut off, mut on) = (Vec::new(), Vec::new());
    let steps = if what == "step" { 5 } else { 1 };
    for _ in 0..repeats {
        for (enabled, times) in [(false, &mut off), (true, &mut on)] {
            set_simd_enabled(enabled);
            let t = Instant::now();
            match what {
                "step" => sim.step(steps).unwrap(),
                "geometry" => sim.run_pass(Pass::Geometry).unwrap(),
                other => panic!("WHAT must be `step` or `geometry`, got `{other}`"),
            }
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let per = |t: f64| 1e9 * t / (sim.sediment.len() as f64 * steps as f64);
    let (a, b) = (median(&mut off), median(&mut on));
    println!(
        "{D}D {what}, {} particles, {} threads, median of {repeats}: scalar {:.1} ns/particle, AVX-512 {:.1} ns/particle, ratio {:.2}",
        sim.sediment.len(),
        sim.threads(),
        per(a),
        per(b),
        a / b
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dim: usize = args
        .first()
        .map_or(2, |a| a.parse().expect("dimension: 2 or 3"));
    let n: usize = args.get(1).map_or(20000, |a| a.parse().expect("particles"));
    let repeats: usize = args.get(2).map_or(100, |a| a.parse().expect("repeats"));
    let threads: Option<usize> = args.get(3).map(|a| a.parse().expect("threads"));
    let what = args.get(4).map_or("step", |a| a.as_str());
    match dim {
        2 => run::<2>(n, repeats, threads, what),
        3 => run::<3>(n, repeats, threads, what),
        _ => panic!("dimension must be 2 or 3"),
    }
}
