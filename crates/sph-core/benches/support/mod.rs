//! Scene pieces shared by the benchmarks and the profiling examples: the seed's sand,
//! lattices of particles and the profiling scene.

use sph_core::boundary::WallMotion;
use sph_core::material::{DruckerPrager, DruckerPragerMatch, MaterialParams};
use sph_core::math::VecD;
use sph_core::simulation::{Config, InitialStress, Simulation};
use sph_core::symmetry::SymmetryPlane;

/// The seed's sand (cases.md §1) with the given Drucker–Prager match.
pub fn sand(dp_match: DruckerPragerMatch) -> DruckerPrager {
    DruckerPrager::new(MaterialParams {
        density: 2016.0,
        youngs_modulus: 20.16e6,
        poisson_ratio: 0.3,
        friction_angle: 37.0,
        dilation_angle: 0.0,
        cohesion: 0.0,
        dp_match,
    })
    .unwrap()
}

/// Cell centres of a box of `n[d]` cells of side `dx` starting at `lo`.
#[allow(dead_code)]
pub fn lattice<const D: usize>(lo: [f64; D], n: [usize; D], dx: f64) -> Vec<VecD<D>> {
    let total: usize = n.iter().product();
    (0..total)
        .map(|mut k| {
            let mut x = VecD::<D>::zeros();
            for d in 0..D {
                x[d] = lo[d] + ((k % n[d]) as f64 + 0.5) * dx;
                k /= n[d];
            }
            x
        })
        .collect()
}

/// How [`collapse`] sets up its scene; the default is the lattice's order, stored in
/// cell order, the whole scene, kernel-gradient factors as the dimension's default.
#[allow(dead_code)]
#[derive(Clone, Copy, Debug, Default)]
pub struct SceneFlags {
    /// Add the particles in a fixed pseudo-random order (what long runs drift towards
    /// as particles mix).
    pub shuffle: bool,
    /// Turn off the cell-order storage (`Config::reorder`).
    pub unordered: bool,
    /// Cut the scene by mirror planes `x[d] = 0` for every horizontal axis, as the
    /// examples run their scenes: in 2D the column stands against its plane (a half
    /// column), in 3D the cylinder (of about `4 n` particles whole) is cut to its quarter
    /// of positive `x` and `y`.
    pub symmetric: bool,
    /// `Config::store_kernel_gradients` (3D).
    pub store_kernel_gradients: bool,
}

/// The profiling scene: an aspect-2 column (2D, plane-strain match) or an aspect-1
/// cylinder (3D, compression cone) of about `n` particles at dx = 0.01 m on a floor of
/// three layers, stress at rest, set up as `flags` say.
#[allow(dead_code)]
pub fn collapse<const D: usize>(
    n: usize,
    threads: Option<usize>,
    flags: SceneFlags,
) -> Simulation<D> {
    let SceneFlags {
        shuffle,
        unordered,
        symmetric,
        store_kernel_gradients,
    } = flags;
    let dx = 0.01;
    let mut config = Config::new(dx);
    config.reorder = !unordered;
    config.store_kernel_gradients = store_kernel_gradients;
    let n = if symmetric && D == 3 { 4 * n } else { n };
    if symmetric {
        config.symmetry_planes = (0..D - 1)
            .map(|axis| SymmetryPlane {
                axis,
                position: 0.0,
            })
            .collect();
    }
    let mut sim = Simulation::<D>::new(config, threads).unwrap();
    // The part of the scene on the positive side of the planes.
    let kept = |x: &VecD<D>| !symmetric || (0..D - 1).all(|d| x[d] > 0.0);
    let (pts, dp_match) = if D == 2 {
        // Aspect-2 column: width w, height 2w.
        let w = ((n as f64 / 2.0).sqrt()).round() as usize;
        let mut lo = [0.0; D];
        lo[0] = if symmetric { 0.0 } else { -(w as f64) * dx };
        let mut cells = [w; D];
        cells[1] = 2 * w;
        let mut floor_lo = [0.0; D];
        floor_lo[0] = -((6 * w) as f64) * dx;
        floor_lo[1] = -3.0 * dx;
        let mut floor_n = [12 * w; D];
        floor_n[1] = 3;
        let floor: Vec<_> = lattice(floor_lo, floor_n, dx)
            .into_iter()
            .filter(kept)
            .collect();
        sim.add_wall(&floor, WallMotion::fixed()).unwrap();
        let pts = lattice(lo, cells, dx).into_iter().filter(kept).collect();
        (pts, DruckerPragerMatch::PlaneStrain)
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
        let floor: Vec<_> = lattice(floor_lo, floor_n, dx)
            .into_iter()
            .filter(kept)
            .collect();
        sim.add_wall(&floor, WallMotion::fixed()).unwrap();
        let pts = lattice(lo, cells, dx)
            .into_iter()
            .filter(|x| x[0] * x[0] + x[1] * x[1] < rr * rr && kept(x))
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
    sim
}
