//! Scene pieces shared by the benchmarks and the profiling example: the seed's sand and
//! lattices of particles.

use sph_core::material::{DruckerPrager, DruckerPragerMatch, MaterialParams};
use sph_core::math::VecD;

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
