//! Throughput of the material update (updates per second): plane strain one particle a
//! call (`DruckerPrager::update`, the element-test path), plane strain eight particles a
//! call (`material::planar::update`, the simulation's path), 3D one particle a call and
//! 3D eight particles a call (`material::spatial::update`, the simulation's path).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
mod support;

use sph_core::material::planar::{self, PlanarInput, PlanarOutput, LANES};
use sph_core::material::spatial::{self, SpatialInput, SpatialOutput};
use sph_core::material::{DruckerPrager, DruckerPragerMatch};
use sph_core::math::{Mat3, Vec3};
use std::hint::black_box;

/// Deterministic pseudo-random numbers in [-1, 1) (a fixed LCG: fixed benchmark inputs).
fn uniform(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

fn inputs(n: usize, plane_strain: bool, mat: &DruckerPrager) -> Vec<(Mat3, Mat3)> {
    let mut s = 12345u64;
    (0..n)
        .map(|_| {
            let mut f = Mat3::identity() + Mat3::from_fn(|_, _| 2e-3 * uniform(&mut s));
            if plane_strain {
                f[(0, 2)] = 0.0;
                f[(1, 2)] = 0.0;
                f[(2, 0)] = 0.0;
                f[(2, 1)] = 0.0;
                f[(2, 2)] = 1.0;
            }
            // A confined prior state, so that the mix of elastic and plastic steps is
            // that of a flowing granular mass.
            let p = -2e4 * (1.0 + uniform(&mut s).abs());
            let tau = Mat3::from_diagonal(&Vec3::new(0.6 * p, p, 0.6 * p));
            let be = mat.elastic_state_from_stress(&tau, plane_strain).unwrap();
            (f, be)
        })
        .collect()
}

fn material_update(c: &mut Criterion) {
    let mat = support::sand(DruckerPragerMatch::PlaneStrain);
    let n = 10_000;
    let mut group = c.benchmark_group("material_update");
    group.throughput(Throughput::Elements(n as u64));
    // `3d_general`: the per-particle general path (the Mohr–Coulomb surface's, and the
    // lanes' reference), with the trigonometric closed-form decomposition.
    for (name, plane_strain, general) in [
        ("plane_strain", true, false),
        ("3d", false, false),
        ("3d_general", false, true),
    ] {
        let data = inputs(n, plane_strain, &mat);
        group.bench_with_input(BenchmarkId::new(name, n), &data, |b, data| {
            b.iter(|| {
                let mut acc = 0.0;
                for (f, be) in data {
                    let (f, be) = (black_box(f), black_box(be));
                    let u = if general {
                        mat.update_general(f, be, plane_strain)
                    } else {
                        mat.update(f, be, plane_strain)
                    }
                    .unwrap();
                    acc += u.kirchhoff_stress[(1, 1)];
                }
                black_box(acc)
            })
        });
    }
    let lanes: Vec<PlanarInput> = inputs(n, true, &mat)
        .chunks(LANES)
        .map(|chunk| {
            let mut input = PlanarInput::default();
            for (l, (f, be)) in chunk.iter().enumerate() {
                input.set_state(l, f, be);
                input.set_material(l, &mat);
            }
            input
        })
        .collect();
    group.bench_with_input(
        BenchmarkId::new("plane_strain_lanes", n),
        &lanes,
        |b, lanes| {
            b.iter(|| {
                let mut acc = 0.0;
                let mut out = PlanarOutput::default();
                for input in lanes {
                    planar::update(black_box(input), &mut out);
                    acc += out.tau[2].iter().sum::<f64>();
                }
                black_box(acc)
            })
        },
    );
    let lanes: Vec<SpatialInput> = inputs(n, false, &mat)
        .chunks(LANES)
        .map(|chunk| {
            let mut input = SpatialInput::default();
            for (l, (f, be)) in chunk.iter().enumerate() {
                input.set_state(l, f, be);
                input.set_material(l, &mat);
            }
            input
        })
        .collect();
    group.bench_with_input(BenchmarkId::new("3d_lanes", n), &lanes, |b, lanes| {
        b.iter(|| {
            let mut acc = 0.0;
            let mut out = SpatialOutput::default();
            for input in lanes {
                spatial::update(black_box(input), &mut out);
                acc += out.tau[1].iter().sum::<f64>();
            }
            black_box(acc)
        })
    });
    group.finish();
}

criterion_group!(benches, material_update);
criterion_main!(benches);
