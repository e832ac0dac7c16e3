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

use sph_core::boundary::WallMotion;
use sph_core::material::DruckerPragerMatch;
use sph_core::math::VecD;
use sph_core::neighbors::set_simd_enabled;
use sph_core::simulation::{Config, InitialStress, Pass, Simulation};
use std::time::Instant;
use support::{lattice, sand};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn scene<const D: usize>(n: usize, threads: Option<usize>) -> Simulation<D> {
    let dx = 0.01;
    let mut sim = Simulation::<D>::new(Config::new(dx), threads).unwrap();
    if D == 2 {
        let w = ((n as f64 / 2.0).sqrt()).round() as usize;
        let floor = lattice::<D>(
            std::array::from_fn(|d| {
                if d == 0 {
                    -((6 * w) as f64) * dx
                } else {
                    -3.0 * dx
                }
            }),
            std::array::from_fn(|d| if d == 0 { 12 * w } else { 3 }),
            dx,
        );
        sim.add_wall(&floor, WallMotion::fixed()).unwrap();
        let column = lattice::<D>(
            std::array::from_fn(|d| if d == 0 { -(w as f64) * dx } else { 0.0 }),
            std::array::from_fn(|d| if d == 0 { w } else { 2 * w }),
            dx,
        );
        sim.add_sediment(
            &column,
            sand(DruckerPragerMatch::PlaneStrain),
            InitialStress::Geostatic,
        )
        .unwrap();
    } else {
        let r = ((n as f64 / std::f64::consts::PI).cbrt()).round() as usize;
        let rr = r as f64 * dx;
        let floor = lattice::<D>(
            std::array::from_fn(|d| if d == D - 1 { -3.0 * dx } else { -3.0 * rr }),
            std::array::from_fn(|d| if d == D - 1 { 3 } else { 6 * r }),
            dx,
        );
        sim.add_wall(&floor, WallMotion::fixed()).unwrap();
        let cylinder: Vec<VecD<D>> = lattice::<D>(
            std::array::from_fn(|d| if d == D - 1 { 0.0 } else { -rr }),
            std::array::from_fn(|d| if d == D - 1 { r } else { 2 * r }),
            dx,
        )
        .into_iter()
        .filter(|x| x[0] * x[0] + x[1] * x[1] < rr * rr)
        .collect();
        sim.add_sediment(
            &cylinder,
            sand(DruckerPragerMatch::CompressionCone),
            InitialStress::Geostatic,
        )
        .unwrap();
    }
    sim.step(200).unwrap();
    sim
}

fn run<const D: usize>(n: usize, repeats: usize, threads: Option<usize>, what: &str) {
    let mut sim = scene::<D>(n, threads);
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
