//! Times the start-of-step geometry pass (the in-support partition and, in 2D, the
//! kernel-gradient factors) with the AVX-512 path and the scalar one, alternated call
//! by call on the same state, so that the machine's drifts cancel; prints the medians.
//!
//! `cargo run --release --example ab_geometry -- [particles] [repeats] [threads]`

#[path = "../benches/support/mod.rs"]
mod support;

use sph_core::boundary::WallMotion;
use sph_core::material::DruckerPragerMatch;
use sph_core::neighbors::set_simd_enabled;
use sph_core::simulation::{Config, InitialStress, Pass, Simulation};
use std::time::Instant;
use support::{lattice, sand};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args
        .first()
        .map_or(20000, |a| a.parse().expect("particles"));
    let repeats: usize = args.get(1).map_or(200, |a| a.parse().expect("repeats"));
    let threads: Option<usize> = args.get(2).map(|a| a.parse().expect("threads"));
    let dx = 0.01;
    let mut sim = Simulation::<2>::new(Config::new(dx), threads).unwrap();
    let w = ((n as f64 / 2.0).sqrt()).round() as usize;
    sim.add_wall(
        &lattice([-((6 * w) as f64) * dx, -3.0 * dx], [12 * w, 3], dx),
        WallMotion::fixed(),
    )
    .unwrap();
    sim.add_sediment(
        &lattice([-(w as f64) * dx, 0.0], [w, 2 * w], dx),
        sand(DruckerPragerMatch::PlaneStrain),
        InitialStress::Geostatic,
    )
    .unwrap();
    sim.step(200).unwrap();
    let (mut off, mut on) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        for (enabled, times) in [(false, &mut off), (true, &mut on)] {
            set_simd_enabled(enabled);
            let t = Instant::now();
            sim.run_pass(Pass::Geometry).unwrap();
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let per = |t: f64| 1e9 * t / sim.sediment.len() as f64;
    let (a, b) = (median(&mut off), median(&mut on));
    println!(
        "geometry pass, {} particles, {} threads, median of {repeats}: scalar {:.1} ns/particle, AVX-512 {:.1} ns/particle, ratio {:.2}",
        sim.sediment.len(),
        sim.threads(),
        per(a),
        per(b),
        a / b
    );
}
