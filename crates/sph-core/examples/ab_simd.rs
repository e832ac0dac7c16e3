//! Times the AVX-512 paths against the scalar ones, alternated call by call on the same
//! evolving state (the two give the same results bit for bit), so that the machine's
//! drifts cancel; prints the medians.
//!
//! `cargo run --release --example ab_simd -- DIM PARTICLES REPEATS [THREADS] [WHAT]
//! [A:B]` with WHAT `step` (the default: five steps a call) or `geometry` (the
//! start-of-step partition alone), and A:B the two levels compared (`baseline`, `avx2`
//! or `avx512`; default `baseline:avx512`). The scene is profile_step's: a column (2D) or cylinder (3D)
//! collapsing on a floor, after 200 steps.

#[path = "../benches/support/mod.rs"]
mod support;

use sph_core::neighbors::{set_simd_cap, SimdLevel};
use sph_core::simulation::Pass;
use std::time::Instant;
use support::{collapse, SceneFlags};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn level(name: &str) -> SimdLevel {
    match name {
        "baseline" => SimdLevel::Baseline,
        "avx2" => SimdLevel::Avx2,
        "avx512" => SimdLevel::Avx512,
        other => panic!("a level is baseline, avx2 or avx512, got `{other}`"),
    }
}

fn run<const D: usize>(
    n: usize,
    repeats: usize,
    threads: Option<usize>,
    what: &str,
    levels: (&str, &str),
) {
    let mut sim = collapse::<D>(n, threads, SceneFlags::default());
    sim.step(200).unwrap();
    let (mut off, mut on) = (Vec::new(), Vec::new());
    let steps = if what == "step" { 5 } else { 1 };
    for _ in 0..repeats {
        for (cap, times) in [(levels.0, &mut off), (levels.1, &mut on)] {
            set_simd_cap(level(cap));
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
    set_simd_cap(SimdLevel::Avx512);
    let (a, b) = (median(&mut off), median(&mut on));
    println!(
        "{D}D {what}, {} particles, {} threads, median of {repeats}: {} {:.1} ns/particle, {} {:.1} ns/particle, ratio {:.2}",
        sim.sediment.len(),
        sim.threads(),
        levels.0,
        per(a),
        levels.1,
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
    let pair = args.get(5).map_or("baseline:avx512", |a| a.as_str());
    let levels = pair
        .split_once(':')
        .expect("levels: A:B, for example baseline:avx2");
    match dim {
        2 => run::<2>(n, repeats, threads, what, levels),
        3 => run::<3>(n, repeats, threads, what, levels),
        _ => panic!("dimension must be 2 or 3"),
    }
}
