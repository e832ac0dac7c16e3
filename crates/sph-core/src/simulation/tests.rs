//! Unit tests of the simulation: bit identity across thread counts, SIMD copies and
//! storage orders, mirror symmetry, conservation and the geostatic start, the hard-case
//! options, and the errors and diagnoses.

use super::stress::cofactors;
use super::*;
use crate::material::DruckerPragerMatch;

/// The seed's sand (cases.md §1) with the plane-strain cone.
fn sand() -> DruckerPrager {
    crate::material::drucker_prager::tests::sand(DruckerPragerMatch::PlaneStrain, 37.0, 0.0, 0.0)
}

fn lattice(nx: usize, ny: usize, dx: f64, y0: f64) -> Vec<VecD<2>> {
    (0..nx * ny)
        .map(|k| {
            VecD::<2>::new(
                ((k % nx) as f64 + 0.5) * dx,
                y0 + ((k / nx) as f64 + 0.5) * dx,
            )
        })
        .collect()
}

fn column(threads: usize) -> Simulation<2> {
    let dx = 0.02;
    let mut sim = Simulation::<2>::new(Config::new(dx), Some(threads)).unwrap();
    let floor: Vec<VecD<2>> = lattice(40, 3, dx, -3.0 * dx)
        .into_iter()
        .map(|x| x - VecD::<2>::new(10.0 * dx, 0.0))
        .collect();
    sim.add_wall(&floor, WallMotion::fixed()).unwrap();
    sim.add_sediment(&lattice(10, 20, dx, 0.0), sand(), InitialStress::Geostatic)
        .unwrap();
    sim
}

#[test]
fn bit_identical_for_any_thread_count() {
    let mut one = column(1);
    let mut two = column(2);
    one.step(400).unwrap();
    two.step(400).unwrap();
    assert_eq!(one.sediment.position, two.sediment.position);
    assert_eq!(one.sediment.kirchhoff_stress, two.sediment.kirchhoff_stress);
    assert!(one.kinetic_energy() > 0.0);
}

/// Cell centres of a box of `n` cells of side `dx` from the origin, x fastest, moved
/// by `shift`.
fn lattice_3d(n: [usize; 3], dx: f64, shift: VecD<3>) -> Vec<VecD<3>> {
    (0..n[0] * n[1] * n[2])
        .map(|k| {
            let (a, b, c) = (k % n[0], (k / n[0]) % n[1], k / (n[0] * n[1]));
            VecD::<3>::new(a as f64 + 0.5, b as f64 + 0.5, c as f64 + 0.5) * dx + shift
        })
        .collect()
}

/// A small 3D block of 6 x 6 x 8 particles on a floor, collapsing.
fn block_3d(threads: usize) -> Simulation<3> {
    block_3d_with(threads, Config::new(0.02))
}

/// [`block_3d`] with the settings `config` (spacing 0.02 m).
fn block_3d_with(threads: usize, config: Config<3>) -> Simulation<3> {
    let dx = config.particle_spacing;
    let grid = |n: [usize; 3], z0: f64| lattice_3d(n, dx, VecD::<3>::new(0.0, 0.0, z0));
    let mut sim = Simulation::<3>::new(config, Some(threads)).unwrap();
    let floor: Vec<VecD<3>> = grid([16, 16, 3], -3.0 * dx)
        .into_iter()
        .map(|x| x - VecD::<3>::new(5.0 * dx, 5.0 * dx, 0.0))
        .collect();
    sim.add_wall(&floor, WallMotion::fixed()).unwrap();
    sim.add_sediment(&grid([6, 6, 8], 0.0), sand(), InitialStress::Geostatic)
        .unwrap();
    sim
}

/// The bits of the positions, Kirchhoff stresses, velocities and densities.
/// A 3D block of `2n x 2n x h` particles centred on the z axis on a floor, or with
/// `quarter` the quarter `x, y > 0` of it between mirror planes at `x = 0` and `y =
/// 0`, on the quarter of the floor extended across the planes.
fn centred_block(quarter: bool, n: usize, h: usize) -> Simulation<3> {
    let dx = 0.02;
    let lattice = |lo: i64, hi: i64, layers: std::ops::Range<i64>| -> Vec<VecD<3>> {
        let mut out = Vec::new();
        for c in layers {
            for b in lo..hi {
                for a in lo..hi {
                    out.push(VecD::<3>::new(a as f64 + 0.5, b as f64 + 0.5, c as f64 + 0.5) * dx);
                }
            }
        }
        out
    };
    let mut config = Config::new(dx);
    let lo = if quarter {
        config.symmetry_planes = vec![
            SymmetryPlane {
                axis: 0,
                position: 0.0,
            },
            SymmetryPlane {
                axis: 1,
                position: 0.0,
            },
        ];
        0
    } else {
        -(n as i64)
    };
    let mut sim = Simulation::<3>::new(config, Some(2)).unwrap();
    // The quarter's floor reaches three layers across the planes, as the scenes'.
    let floor_lo = if quarter { -3 } else { -(n as i64) - 5 };
    sim.add_wall(&lattice(floor_lo, n as i64 + 5, -3..0), WallMotion::fixed())
        .unwrap();
    sim.add_sediment(
        &lattice(lo, n as i64, 0..h as i64),
        sand(),
        InitialStress::Geostatic,
    )
    .unwrap();
    sim
}

/// The mirror images' pair sums (the eight-lane sums at the preimage of each particle,
/// over the image lists' in-support pairs): a quarter block between two mirror
/// planes moves as the quarter of the whole block does, to round-off.
#[test]
fn a_quarter_between_mirrors_moves_as_the_whole_block() {
    let (n, h) = (5, 6);
    let mut full = centred_block(false, n, h);
    let mut quarter = centred_block(true, n, h);
    full.step(40).unwrap();
    quarter.step(40).unwrap();
    let velocity = |sim: &Simulation<3>| sim.in_insertion_order(&sim.sediment.velocity);
    let position = |sim: &Simulation<3>| sim.in_insertion_order(&sim.sediment.position);
    let (vf, xf) = (velocity(&full), position(&full));
    let (vq, xq) = (velocity(&quarter), position(&quarter));
    let speed = vf.iter().map(|v| v.norm()).fold(0.0, f64::max);
    assert!(speed > 1e-3, "the block must be moving: {speed} m/s");
    // Insertion order: layer by layer, rows of 2n (full) or n (quarter).
    let (mut worst_v, mut worst_x) = (0.0f64, 0.0f64);
    for (q, (v, x)) in vq.iter().zip(&xq).enumerate() {
        let (a, b, c) = (q % n, (q / n) % n, q / (n * n));
        let f = (a + n) + 2 * n * (b + n) + 4 * n * n * c;
        worst_v = worst_v.max((v - vf[f]).norm());
        worst_x = worst_x.max((x - xf[f]).norm());
    }
    assert!(
        worst_v <= 1e-9 * speed,
        "velocity off by {worst_v} m/s of {speed}"
    );
    assert!(worst_x <= 1e-12, "position off by {worst_x} m");
}

fn state_bits<const D: usize>(sim: &Simulation<D>) -> Vec<u64> {
    let s = &sim.sediment;
    s.position
        .iter()
        .flat_map(|x| x.iter().copied())
        .chain(s.kirchhoff_stress.iter().flat_map(|t| t.0))
        .chain(s.velocity.iter().flat_map(|v| v.iter().copied()))
        .chain(s.density.iter().copied())
        .map(f64::to_bits)
        .collect()
}

#[test]
fn bit_identical_with_and_without_the_simd_paths() {
    use crate::neighbors::SimdLevel;
    let _cap = crate::neighbors::simd::hold_cap();
    let mut runs = Vec::new();
    let levels = [SimdLevel::Baseline, SimdLevel::Avx2, SimdLevel::Avx512];
    for level in levels {
        crate::neighbors::set_simd_cap(level);
        let mut sim = column(2);
        sim.step(400).unwrap();
        let mut sim3 = block_3d(2);
        sim3.step(60).unwrap();
        assert!(sim3.kinetic_energy() > 0.0);
        // A quarter block between two mirror planes: the image pairs' sums too.
        let mut quarter = centred_block(true, 4, 6);
        quarter.step(60).unwrap();
        assert!(quarter.kinetic_energy() > 0.0);
        runs.push((state_bits(&sim), state_bits(&sim3), state_bits(&quarter)));
    }
    crate::neighbors::set_simd_enabled(true);
    for (level, run) in levels.iter().zip(&runs).skip(1) {
        assert!(
            run.0 == runs[0].0,
            "the {level:?} and baseline paths differ in 2D"
        );
        assert!(
            run.1 == runs[0].1,
            "the {level:?} and baseline paths differ in 3D"
        );
        assert!(
            run.2 == runs[0].2,
            "the {level:?} and baseline paths differ in 3D with mirror planes"
        );
    }
}

/// The stored kernel-gradient factors of 3D (`store_kernel_gradients`) are the
/// factors the pair sums would compute: the same bits with and without them, on
/// the vector paths and the baseline, for a block on a floor (one wall group: its
/// sediment–wall pairs in the eight-lane pair sums), the same block beside a second
/// wall group (the sediment–wall pairs one at a time) and a quarter block between two
/// mirror planes (image pairs, whose factors are always computed).
#[test]
fn stored_kernel_gradients_change_no_bit_in_3d() {
    use crate::neighbors::SimdLevel;
    let _cap = crate::neighbors::simd::hold_cap();
    let dx = 0.02;
    let run = |store: bool, scene: usize| {
        let mut sim = match scene {
            0 | 1 => {
                let mut config = Config::new(dx);
                config.store_kernel_gradients = store;
                let mut sim = block_3d_with(2, config);
                if scene == 1 {
                    // A wall of its own group at x = -dx, beside the block.
                    let side: Vec<VecD<3>> = (0..3 * 6 * 8)
                        .map(|k| {
                            let (a, b, c) = (k % 3, (k / 3) % 6, k / 18);
                            VecD::<3>::new(-(a as f64) - 0.5, b as f64 + 0.5, c as f64 + 0.5) * dx
                        })
                        .collect();
                    sim.add_wall(&side, WallMotion::fixed()).unwrap();
                }
                sim
            }
            _ => {
                let mut sim = centred_block(true, 4, 6);
                sim.config.store_kernel_gradients = store;
                sim
            }
        };
        sim.step(60).unwrap();
        assert!(sim.kinetic_energy() > 0.0);
        state_bits(&sim)
    };
    for level in [SimdLevel::Baseline, SimdLevel::Avx2, SimdLevel::Avx512] {
        crate::neighbors::set_simd_cap(level);
        for scene in 0..3 {
            assert!(
                run(true, scene) == run(false, scene),
                "scene {scene}, {level:?}: the stored factors change the results"
            );
        }
    }
    crate::neighbors::set_simd_enabled(true);
}

#[test]
fn cofactors_give_the_inverse_transpose_and_the_determinant() {
    // Deformation gradients near the identity and far from it (with shear and a
    // reflection-free rotation), against nalgebra's inverse and determinant.
    let cases = [
        Mat3::identity(),
        Mat3::new(1.01, 0.002, -0.003, 0.004, 0.99, 0.001, -0.002, 0.003, 1.02),
        Mat3::new(0.6, 0.8, 0.1, -0.8, 0.6, 0.2, 0.05, -0.1, 1.7),
        Mat3::new(2.0, 0.0, 0.0, 0.0, 0.5, 0.3, 0.0, 0.0, 1.0),
    ];
    for f in cases {
        let (c, det) = cofactors(&f);
        let inv_t = f.try_inverse().unwrap().transpose();
        assert!((det - f.determinant()).abs() <= 1e-15 * det.abs(), "{f}");
        assert!((c / det - inv_t).norm() <= 1e-14 * inv_t.norm(), "{f}");
    }
}

#[test]
fn momentum_is_conserved_without_gravity_or_walls() {
    let mut config = Config::<2>::new(0.02);
    config.gravity = VecD::<2>::zeros();
    let mut sim = Simulation::<2>::new(config, Some(2)).unwrap();
    let pts = lattice(12, 12, 0.02, 0.0);
    let stress = vec![Mat3::from_diagonal(&Vec3::new(-3e3, -1e3, -2e3)); pts.len()];
    sim.add_sediment(&pts, sand(), InitialStress::Prescribed(stress))
        .unwrap();
    let v: Vec<VecD<2>> = (0..pts.len())
        .map(|i| VecD::<2>::new((i as f64 * 0.37).sin(), (i as f64 * 0.11).cos()) * 0.05)
        .collect();
    sim.set_velocities(&v).unwrap();
    let p0 = sim.momentum();
    sim.step(300).unwrap();
    let scale: f64 = sim.sediment.mass.iter().sum::<f64>() * 0.05;
    assert!((sim.momentum() - p0).norm() < 1e-12 * scale);
}

#[test]
fn geostatic_column_starts_in_equilibrium_with_the_floor() {
    let mut sim = column(2);
    sim.prepare().unwrap();
    let weight: f64 = sim.sediment.mass.iter().sum::<f64>() * 9.81;
    let floor = sim.wall_forces()[0];
    assert!(
        (floor[1] - weight).abs() < 0.02 * weight,
        "{floor} vs {weight}"
    );
}

/// The column of [`column`], its particles added in reverse lattice order.
fn reversed_column(reorder: bool) -> (Simulation<2>, Vec<VecD<2>>) {
    let dx = 0.02;
    let mut config = Config::new(dx);
    config.reorder = reorder;
    let mut sim = Simulation::<2>::new(config, Some(2)).unwrap();
    let floor: Vec<VecD<2>> = lattice(40, 3, dx, -3.0 * dx)
        .into_iter()
        .map(|x| x - VecD::<2>::new(10.0 * dx, 0.0))
        .collect();
    sim.add_wall(&floor, WallMotion::fixed()).unwrap();
    let pts: Vec<VecD<2>> = lattice(10, 20, dx, 0.0).into_iter().rev().collect();
    sim.add_sediment(&pts, sand(), InitialStress::Geostatic)
        .unwrap();
    (sim, pts)
}

#[test]
fn cell_order_storage_keeps_insertion_order_outside() {
    let (mut sim, pts) = reversed_column(true);
    sim.prepare().unwrap();
    let ids = sim.insertion_indices();
    assert!(
        ids.windows(2).any(|w| w[0] > w[1]),
        "storage was not reordered"
    );
    assert_eq!(sim.in_insertion_order(&sim.sediment.position), pts);
    let v: Vec<VecD<2>> = (0..pts.len())
        .map(|i| VecD::<2>::new(1e-3 * i as f64, 0.0))
        .collect();
    sim.set_velocities(&v).unwrap();
    assert_eq!(sim.in_insertion_order(&sim.sediment.velocity), v);
    let f = sim
        .deformation_gradients(&vec![VecD::<2>::zeros(); pts.len()])
        .unwrap();
    assert!(f.iter().all(|f| *f == Mat3::identity()));
}

#[test]
fn cell_order_storage_changes_results_only_by_round_off() {
    let (mut ordered, _) = reversed_column(true);
    let (mut plain, _) = reversed_column(false);
    ordered.step(1500).unwrap();
    plain.step(1500).unwrap();
    assert!(ordered.diagnostics().neighbor_builds > 1);
    assert_same_but_for_round_off(&ordered, &plain);
}

/// The particles of a run stored in cell order and of the same run unordered, in
/// insertion order, within 1e-9 m of each other (5e-8 of the spacing): sums in another
/// order differ by round-off (1e-16 relative), which the collapse amplifies. And the
/// run moved.
fn assert_same_but_for_round_off<const D: usize>(ordered: &Simulation<D>, plain: &Simulation<D>) {
    let a = ordered.in_insertion_order(&ordered.sediment.position);
    let b = plain.in_insertion_order(&plain.sediment.position);
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "largest position difference {worst:e} m");
    assert!(ordered.kinetic_energy() > 0.0);
}

/// A block of `nx` by `ny` lattice points in the frame rotated by `theta` (its sides
/// along and across a bed inclined at `theta`), with gravity `g (sin, -cos)` in that
/// frame: the line tops against the depth to the top face along gravity.
fn inclined_block_depth_errors(theta_deg: f64, nx: usize, ny: usize) -> (f64, usize) {
    let dx = 0.01;
    let theta = theta_deg.to_radians();
    let down = VecD::<2>::new(theta.sin(), -theta.cos());
    let pts = lattice(nx, ny, dx, 0.0);
    let top_face = ny as f64 * dx;
    let tops = line_tops(&pts, &down, dx);
    let mut worst: f64 = 0.0;
    let mut through_top = 0;
    for (x, top) in pts.iter().zip(&tops) {
        // Along `-down` from x: the top face at t_top, the upper end x = 0 at t_back.
        let t_top = (top_face - x[1]) / theta.cos();
        let t_back = if theta > 0.0 {
            x[0] / theta.sin()
        } else {
            f64::INFINITY
        };
        if t_top < t_back {
            through_top += 1;
            let depth = top + 0.5 * dx - (-down.dot(x));
            worst = worst.max((depth - t_top).abs() / dx);
        }
    }
    (worst, through_top)
}

#[test]
fn geostatic_lines_follow_gravity() {
    // Gravity along an axis: each column's own top, exactly (the depth below it is
    // a whole number of spacings, plus dx/2 at the top face).
    let dx = 0.01;
    let pts = lattice(7, 9, dx, 0.0);
    let tops = line_tops(&pts, &VecD::<2>::new(0.0, -1.0), dx);
    for (x, top) in pts.iter().zip(&tops) {
        assert_eq!(*top, 8.5 * dx, "at {x}");
    }
    // Inclined gravity: within half a spacing of the depth to the top face along
    // gravity (the lattice's own resolution), where rounding the horizontal offset
    // a component at a time put whole diagonals in the wrong bins (errors of 6 to
    // 10 spacings in the flume).
    for theta in [30.0, 45.0, 65.0] {
        let (worst, n) = inclined_block_depth_errors(theta, 50, 30);
        assert!(n > 500, "{theta}: {n}");
        assert!(worst <= 0.5, "{theta} deg: a depth off by {worst} dx");
    }
    // At 45 degrees a line is its own diagonal, whose top particle lies dx/2 below
    // the face, sqrt(2) dx/2 along gravity, where the rule adds dx/2: every depth
    // is off by (sqrt(2) - 1) dx/2 exactly, and none by more.
    let (worst, _) = inclined_block_depth_errors(45.0, 50, 30);
    assert!((worst - (2f64.sqrt() - 1.0) / 2.0).abs() < 1e-9, "{worst}");
}

#[test]
fn thread_counts_out_of_range_are_refused() {
    for threads in [0, MAX_THREADS + 1] {
        let err = Simulation::<2>::new(Config::new(0.02), Some(threads))
            .err()
            .expect("refused")
            .to_string();
        assert!(err.contains("`threads`") && err.contains("1024"), "{err}");
    }
    assert!(Simulation::<2>::new(Config::new(0.02), Some(2)).is_ok());
}

#[test]
fn hard_case_options_out_of_range_are_refused() {
    type Set = fn(&mut Config<2>, Real);
    let options: [(&str, &str, Set, [Real; 4]); 2] = [
        (
            "wall_contact",
            "[0, 1]",
            |c, v| c.wall_contact = v,
            [-0.1, 1.5, Real::NAN, Real::INFINITY],
        ),
        (
            "min_density_ratio",
            "[0, 1)",
            |c, v| c.min_density_ratio = v,
            [-0.1, 1.0, Real::NAN, Real::INFINITY],
        ),
    ];
    for (name, allowed, set, values) in options {
        for value in values {
            let mut config = Config::<2>::new(0.02);
            set(&mut config, value);
            let err = Simulation::<2>::new(config, Some(1))
                .err()
                .expect("refused")
                .to_string();
            assert!(err.contains(name) && err.contains(allowed), "{err}");
        }
    }
}

#[test]
fn the_density_floor_holds_eq_26_above_it_and_lets_nan_through() {
    let dx = 0.02;
    let make = |floor: Real| {
        let mut config = Config::<2>::new(dx);
        config.min_density_ratio = floor;
        let mut sim = Simulation::<2>::new(config, Some(1)).unwrap();
        sim.add_sediment(&lattice(2, 2, dx, 0.0), sand(), InitialStress::None)
            .unwrap();
        sim
    };
    let (off, on) = (make(0.0), make(0.25));
    let rho0 = off.sediment.reference_density[0];
    for det in [0.5, 1.0, 3.9] {
        assert_eq!(on.next_density(0, det), rho0 / det);
        assert_eq!(off.next_density(0, det), rho0 / det);
    }
    // Eq. 26 would give rho_0 / 10: the floor holds it at rho_0 / 4.
    assert_eq!(on.next_density(0, 10.0), 0.25 * rho0);
    assert_eq!(off.next_density(0, 10.0), rho0 / 10.0);
    assert!(on.next_density(0, Real::NAN).is_nan());
}

/// A particle 0.44 dx above a wall's face and one far from the wall, without gravity,
/// stress-free: the contact adds exactly its spring's acceleration to the first, the
/// opposite force to the wall, and nothing to the second.
#[test]
fn wall_contact_pushes_sediment_out_of_walls_and_the_walls_feel_it() {
    let dx = 0.02;
    let near = VecD::<2>::new(4.6 * dx, 0.05 * dx);
    let far = VecD::<2>::new(4.5 * dx, 5.0 * dx);
    let scene_on = |kappa: Real, threads: usize| {
        let mut config = Config::<2>::new(dx);
        config.gravity = VecD::<2>::zeros();
        config.wall_contact = kappa;
        let mut sim = Simulation::<2>::new(config, Some(threads)).unwrap();
        sim.add_wall(&lattice(10, 3, dx, -3.0 * dx), WallMotion::fixed())
            .unwrap();
        sim.add_sediment(&[near, far], sand(), InitialStress::None)
            .unwrap();
        sim.prepare().unwrap();
        sim
    };
    let scene = |kappa: Real| scene_on(kappa, 1);
    let (mut off, mut on) = (scene(0.0), scene(0.1));
    assert_eq!(off.contact_energy().unwrap(), 0.0);
    let wall = VecD::<2>::new(4.5 * dx, -0.5 * dx);
    let r = (near - wall).norm();
    let range = WALL_CONTACT_FRACTION * 3.0 * dx;
    assert!(r < range && (r - 0.559 * dx).abs() < 0.001 * dx, "{r}");
    let k = 0.1 * sand().params().youngs_modulus;
    let spring = (near - wall) * (k * (range - r) / r);
    let by_insertion = |sim: &Simulation<2>| sim.in_insertion_order(&sim.sediment.acceleration);
    let (a_off, a_on) = (by_insertion(&off), by_insertion(&on));
    let mass = off.sediment.mass[0];
    let expected = spring / mass;
    assert!(expected[1] > 5.0 * expected[0].abs());
    assert!(
        ((a_on[0] - a_off[0]) - expected).norm() < 1e-9 * expected.norm(),
        "{:?} against {expected:?}",
        a_on[0] - a_off[0]
    );
    assert_eq!(a_on[1], a_off[1]);
    let force = on.wall_forces()[0] - off.wall_forces()[0];
    assert!((force - spring).norm() < 1e-9 * spring.norm(), "{force:?}");
    let energy = 0.5 * k * (range - r) * (range - r);
    assert!((on.contact_energy().unwrap() - energy).abs() < 1e-12 * energy);
    // Stepping on, the spring pushes the particle out of the wall's reach, the same
    // on any thread count.
    let mut two = scene_on(0.1, 2);
    on.step(300).unwrap();
    two.step(300).unwrap();
    assert_eq!(on.sediment.position, two.sediment.position);
    assert_eq!(on.wall_impulses(), two.wall_impulses());
    let out = on.in_insertion_order(&on.sediment.position)[0];
    assert!((out - wall).norm() > range, "{out:?}");
    assert!(on.wall_impulses()[0][1] > 0.0);
}

#[test]
fn errors_name_particles_by_insertion_index() {
    let (mut sim, _) = reversed_column(true);
    let dx = 0.02;
    // One more block whose 5th particle sits inside the floor.
    let mut pts = lattice(3, 3, dx, 0.5);
    pts[4] = VecD::<2>::new(0.5 * dx, -1.5 * dx);
    sim.add_sediment(&pts, sand(), InitialStress::None).unwrap();
    let message = sim.prepare().unwrap_err().to_string();
    assert!(
        message.contains("sediment particle 204 lies inside a wall"),
        "{message}"
    );
}

/// A particle that has dilated to a tenth of rho_0 and then goes non-finite: the
/// diagnosis gives its place and density, and points to the density floor where
/// the floor is off.
#[test]
fn an_unstable_dilated_particle_is_diagnosed_with_its_density() {
    let dx = 0.02;
    for floor in [0.0, 0.05] {
        let mut config = Config::<2>::new(dx);
        config.gravity = VecD::<2>::zeros();
        config.min_density_ratio = floor;
        let mut sim = Simulation::<2>::new(config, Some(1)).unwrap();
        sim.add_sediment(&lattice(3, 3, dx, 0.0), sand(), InitialStress::None)
            .unwrap();
        sim.prepare().unwrap();
        // The first particle: every neighbour it throws off fails too, and the
        // diagnosis names the first.
        let i = sim.insertion_index.iter().position(|&k| k == 0).unwrap();
        sim.sediment.density[i] = 0.1 * sim.sediment.reference_density[i];
        sim.sediment.velocity[i] = VecD::<2>::new(1e300, 1e300);
        let message = sim.step(1).unwrap_err().to_string();
        assert!(message.contains("at step 0, particle 0"), "{message}");
        assert!(
            message.contains("at the step's start at (0.0100, 0.0100) m, density 0.100 rho_0"),
            "{message}"
        );
        assert_eq!(
            message.contains("`min_density_ratio` bounds that"),
            floor == 0.0,
            "{message}"
        );
    }
}

#[test]
fn large_time_step_is_refused_unless_allowed() {
    let mut config = Config::<2>::new(0.02);
    config.dt = Some(2e-4);
    let mut sim = Simulation::<2>::new(config.clone(), Some(1)).unwrap();
    sim.add_sediment(&lattice(3, 3, 0.02, 0.0), sand(), InitialStress::None)
        .unwrap();
    assert!(matches!(
        sim.step(1),
        Err(SphError::TimeStepTooLarge { .. })
    ));
    config.allow_large_dt = true;
    let mut ok = Simulation::<2>::new(config, Some(1)).unwrap();
    ok.add_sediment(&lattice(3, 3, 0.02, 0.0), sand(), InitialStress::None)
        .unwrap();
    assert!(ok.step(1).is_ok());
}

#[test]
fn cfl_bound_and_its_message_follow_the_constants() {
    let mut config = Config::<2>::new(0.02);
    config.cfl = MAX_CFL;
    assert!(Simulation::<2>::new(config.clone(), Some(1)).is_ok());
    config.cfl = MAX_CFL * (1.0 + 1e-12);
    let err = Simulation::<2>::new(config, Some(1))
        .err()
        .expect("cfl above MAX_CFL");
    let msg = err.to_string();
    assert!(msg.contains("cfl"), "{msg}");
    assert!(msg.contains(&format!("(0, {MAX_CFL}]")), "{msg}");
    assert!(msg.contains(&format!("above {MAX_SAFE_CFL}")), "{msg}");
}

#[test]
fn a_requested_dt_has_the_bound_of_cfl_even_with_allow_large_dt() {
    let mut config = Config::<2>::new(0.02);
    config.allow_large_dt = true;
    let h = config.smoothing_length;
    let scene = |config: &Config<2>| {
        let mut sim = Simulation::<2>::new(config.clone(), Some(1)).unwrap();
        sim.add_sediment(&lattice(3, 3, 0.02, 0.0), sand(), InitialStress::None)
            .unwrap();
        sim
    };
    let cv = scene(&config).max_wave_speed();
    config.dt = Some(MAX_CFL * h / cv);
    let mut at_bound = scene(&config);
    assert!(at_bound.step(1).is_ok());
    config.dt = Some(MAX_CFL * h / cv * 1.001);
    let mut above = scene(&config);
    let err = above.step(1).expect_err("dt above MAX_CFL h / c_v");
    assert!(
        matches!(err, SphError::InvalidParameter { name: "dt", .. }),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains(&format!("at most {MAX_CFL} h / c_v")),
        "{err}"
    );
    assert_eq!(above.step_count(), 0);
}

#[test]
fn a_wall_force_buffer_beyond_its_bound_is_refused_before_it_is_allocated() {
    // 2^32 bytes of 2D vectors (16 bytes) are 2^28 particle-group entries: 4,097 wall
    // groups and 65,536 sediment particles pass it by one group's worth.
    let mut sim = Simulation::<2>::new(Config::new(0.02), Some(1)).unwrap();
    sim.add_sediment(&lattice(256, 256, 0.02, 0.0), sand(), InitialStress::None)
        .unwrap();
    for k in 0..4097 {
        let x = VecD::<2>::new(
            0.01 + 0.02 * (k % 256) as Real,
            -0.05 - 0.02 * (k / 256) as Real,
        );
        sim.add_wall(&[x], WallMotion::fixed()).unwrap();
    }
    let err = sim
        .step(1)
        .expect_err("a wall-force buffer of 4 GiB and more");
    assert!(
        matches!(&err, SphError::InvalidInput(m) if m.contains("4097 wall groups")),
        "{err}"
    );
    assert_eq!(sim.step_count(), 0);
}

/// A 3D bar of 44 x 4 x 5 particles on a floor, its particles added in reverse lattice
/// order: 44 particles are 26 cells of the neighbour grid along x, more than one
/// storage column (`STORAGE_COLUMN_CELLS`).
fn reversed_bar(reorder: bool) -> Simulation<3> {
    let dx = 0.02;
    let mut config = Config::new(dx);
    config.reorder = reorder;
    let grid = |n: [usize; 3], shift: VecD<3>| lattice_3d(n, dx, shift);
    let mut sim = Simulation::<3>::new(config, Some(2)).unwrap();
    let floor = grid([50, 12, 3], VecD::<3>::new(-3.0, -4.0, -3.0) * dx);
    sim.add_wall(&floor, WallMotion::fixed()).unwrap();
    let pts: Vec<VecD<3>> = grid([44, 4, 5], VecD::<3>::zeros())
        .into_iter()
        .rev()
        .collect();
    sim.add_sediment(&pts, sand(), InitialStress::Geostatic)
        .unwrap();
    sim
}

#[test]
fn storage_in_columns_changes_3d_results_only_by_round_off() {
    let mut ordered = reversed_bar(true);
    let mut plain = reversed_bar(false);
    ordered.prepare().unwrap();
    // In columns, the top layer of the first column (z = 4.5 dx) is stored before the
    // bottom layer of the next (0.5 dx): a drop of 4 dx from a particle to a later one.
    // Row-major through the whole bar, the largest such drop is within one layer of
    // cells: 2 dx. (The test needs the bar's five particles to span two layers of
    // cells of 1.65 dx; in one layer the reversed insertion order would drop as far.)
    let z: Vec<f64> = ordered.sediment.position.iter().map(|x| x[2]).collect();
    let mut lowest_after = f64::INFINITY;
    let mut drop = 0.0_f64;
    for &zk in z.iter().rev() {
        drop = drop.max(zk - lowest_after);
        lowest_after = lowest_after.min(zk);
    }
    assert!(
        drop > 3.0 * 0.02,
        "not stored in columns: largest drop {drop} m"
    );
    ordered.step(1500).unwrap();
    plain.step(1500).unwrap();
    // Stored in columns again from storage in columns, at least once.
    let builds = ordered.diagnostics().neighbor_builds;
    assert!(builds > 1, "{builds} neighbour builds");
    assert_same_but_for_round_off(&ordered, &plain);
}
