//! Throughput of the SPH step and its passes (particles per second), 2D and 3D.
//!
//! Scenes: a 2D column of 100 x 200 particles on a floor (20,000 particles) and a 3D
//! cylinder of radius 15 dx and height 30 dx on a floor (about 21,000 particles), both
//! after 20 steps of collapse so that the state is a flowing one.

mod support;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sph_core::boundary::WallMotion;
use sph_core::material::DruckerPragerMatch;
use sph_core::math::VecD;
use sph_core::simulation::{Config, InitialStress, Pass, Simulation};
use support::{lattice, sand};

fn column_2d() -> Simulation<2> {
    let dx = 0.002;
    let mut sim = Simulation::<2>::new(Config::new(dx), None).unwrap();
    sim.add_wall(
        &lattice([-0.6, -3.0 * dx], [600, 3], dx),
        WallMotion::fixed(),
    )
    .unwrap();
    let sand_pts = lattice([-0.1, 0.0], [100, 200], dx);
    sim.add_sediment(
        &sand_pts,
        sand(DruckerPragerMatch::PlaneStrain),
        InitialStress::Geostatic,
    )
    .unwrap();
    sim.step(20).unwrap();
    sim
}

fn cylinder_3d() -> Simulation<3> {
    let dx = 0.01;
    let r = 15.0 * dx;
    let mut sim = Simulation::<3>::new(Config::new(dx), None).unwrap();
    sim.add_wall(
        &lattice([-0.4, -0.4, -3.0 * dx], [80, 80, 3], dx),
        WallMotion::fixed(),
    )
    .unwrap();
    let pts: Vec<VecD<3>> = lattice([-r, -r, 0.0], [30, 30, 30], dx)
        .into_iter()
        .filter(|x| x[0] * x[0] + x[1] * x[1] < r * r)
        .collect();
    sim.add_sediment(
        &pts,
        sand(DruckerPragerMatch::CompressionCone),
        InitialStress::Geostatic,
    )
    .unwrap();
    sim.step(20).unwrap();
    sim
}

fn bench_scene<const D: usize>(c: &mut Criterion, name: &str, mut sim: Simulation<D>) {
    let n = sim.sediment.len() as u64;
    let mut group = c.benchmark_group(format!("step_{name}"));
    group.sample_size(10);
    group.throughput(Throughput::Elements(n));
    for (label, pass) in [
        ("neighbor_build", Pass::Neighbors),
        ("geometry", Pass::Geometry),
        ("deformation_and_stress", Pass::DeformationAndStress),
        ("momentum", Pass::Momentum),
    ] {
        group.bench_function(BenchmarkId::new(label, n), |b| {
            b.iter(|| sim.run_pass(pass).unwrap())
        });
    }
    group.bench_function(BenchmarkId::new("full_step", n), |b| {
        b.iter(|| sim.step(1).unwrap())
    });
    group.finish();
}

fn steps(c: &mut Criterion) {
    bench_scene(c, "2d", column_2d());
    bench_scene(c, "3d", cylinder_3d());
}

criterion_group!(benches, steps);
criterion_main!(benches);
