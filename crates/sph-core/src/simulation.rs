//! The simulation: scene set-up, the updated-Lagrangian time step, health checks.
//!
//! One step follows physics.md's eight points (Eqs. 20–29 of the seed paper, corrected):
//! semi-implicit Euler kinematics, the relative deformation gradient over sediment and
//! wall neighbours (walls carry the mirrored Shepard average of the sediment
//! displacement), the material update, the density, the first Piola–Kirchhoff stress,
//! the wall stress with the isotropic gravity correction, the accelerations, and the
//! neighbour update. Every pass is a per-particle gather over fixed neighbour lists, so
//! results are bit-identical for any number of threads.

use crate::boundary::WallMotion;
use crate::error::{check, Result, SphError};
use crate::kernel::{Kernel, WendlandC6};
use crate::material::{planar, spatial, DruckerPrager, LaneInput, LaneOutput, ReturnBranch};
use crate::math::{Mat3, MatD, Real, SymTensor, Vec3, VecD};
use crate::neighbors::{ActivePairs, SceneNeighbors};
use crate::pair_sums::Pairs;
use crate::particles::{Sediment, Walls};
use crate::symmetry::{self, Image, SymmetryPlane};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;

/// How a block of sediment starts.
#[derive(Debug, Clone, PartialEq)]
pub enum InitialStress {
    /// Geostatic: `sigma_v = -rho_0 g (h_top - z)`, lateral `K0 sigma_v`,
    /// `K0 = nu/(1 - nu)`, returned onto the cone where it violates it.
    Geostatic,
    /// Stress-free (`be = 1`).
    None,
    /// A prescribed Cauchy stress per particle (Pa), returned onto the cone where it
    /// violates it.
    Prescribed(Vec<Mat3>),
}

/// The largest CFL number `alpha` a step may use unless explicitly allowed: half the
/// largest stable value measured (the 2D column and the flume at dx = 0.02 m ran stably
/// at alpha = 1.2 and went unstable within 25 steps at 1.5; `docs/stability.md`).
pub const MAX_SAFE_CFL: Real = 0.6;
/// The Poisson's ratio of the materials on which [`MAX_SAFE_CFL`] was measured; a
/// material of larger ratio gets a proportionally lower limit ([`Simulation::time_step`]).
pub const SAFE_CFL_POISSON_RATIO: Real = 0.3;
/// The closest two sediment particles may start, as a fraction of the particle spacing:
/// closer, they coincide (a block added twice, or two blocks on one lattice that
/// overlap). A flow brings pairs far closer than a lattice's spacing (0.46 of it in the
/// a = 2 column's collapse, 0.16 in the 65-degree flume's impact, 0.58 to 0.65 in
/// settled deposits), so a scene restarted from a flow's positions must pass; blocks
/// that overlap without coinciding, and lattices finer than the spacing, are caught by
/// their kernel sums instead ([`MAX_START_PACKING`]).
pub const MIN_START_SPACING: Real = 0.01;
/// The densest start accepted, as a sediment particle's kernel sum over a square (cubic)
/// lattice's: a hexagonal packing of spacing `particle_spacing` reads 1.155 in 2D, a
/// scene restarted from a flow's positions up to 1.12 (the 65-degree flume's impact
/// zone); two blocks that overlap by a fifth of a spacing read 1.5, a square lattice of
/// 0.88 of the spacing 1.29.
pub const MAX_START_PACKING: Real = 1.25;

/// The largest CFL number `alpha` a simulation accepts at all, with `allow_large_dt`.
pub const MAX_CFL: Real = 3.0;

/// Below this density ratio `rho / rho_0` an unstable particle's diagnosis points to
/// [`Config::min_density_ratio`].
const DILATED_DENSITY_RATIO: Real = 0.25;

/// The largest wall-contact stiffness `kappa` ([`Config::wall_contact`]).
pub const MAX_WALL_CONTACT: Real = 1.0;

/// The wall contact's range as a fraction of the support `H`: where the kernel gradient
/// peaks ([`crate::kernel::GRADIENT_PEAK_Q`]).
pub const WALL_CONTACT_FRACTION: Real = crate::kernel::GRADIENT_PEAK_Q;

/// Settings of a simulation (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct Config<const D: usize> {
    /// Initial particle spacing `dx` (m).
    pub particle_spacing: Real,
    /// Smoothing length `h` (m); the support is `H = 2h`.
    pub smoothing_length: Real,
    /// Gravity (m/s^2).
    pub gravity: VecD<D>,
    /// CFL number `alpha` of `dt = alpha h / c_v` (Eq. 22).
    pub cfl: Real,
    /// A fixed time step (s) instead of the CFL rule; checked against the CFL limit.
    pub dt: Option<Real>,
    /// Accept a `dt` above the CFL limit.
    pub allow_large_dt: bool,
    /// First-order kernel-gradient correction in the deformation gradient.
    pub gradient_correction: bool,
    /// Verlet skin as a fraction of the support `H`.
    pub skin_fraction: Real,
    /// Store the sediment in cell order, renewed at each neighbour rebuild, so that
    /// neighbours lie close in memory (results are then deterministic but not bitwise
    /// equal to an unordered run's: sums run in another order). Every per-particle input
    /// and output stays in insertion order.
    pub reorder: bool,
    /// The domain box; particles outside it are counted as escaped. `None`: the bounding
    /// box of the scene grown by its size on every side.
    pub domain: Option<(VecD<D>, VecD<D>)>,
    /// Mirror symmetry planes: the scene is one half (quarter) of a symmetric one, the
    /// rest represented by images. At most two per axis; two normal to one axis bound a
    /// slice of sediment between them (a plane-strain slab in 3D, or frictionless side
    /// walls) and must lie at least the neighbour radius `H (1 + skin)` apart.
    pub symmetry_planes: Vec<SymmetryPlane>,
    /// Monaghan artificial viscosity `(alpha, beta)`; `(0, 0)` (default) is none, as in the
    /// seed paper. `Pi_ij = (-alpha c mu_ij + beta mu_ij^2) / rho_ij`, `mu_ij = h v_ij.x_ij /
    /// (r_ij^2 + 0.01 h^2)`, for approaching pairs (`v_ij.x_ij < 0`), `rho_ij` the pair's
    /// mean density (the particle's own against a wall).
    pub artificial_viscosity: (Real, Real),
    /// Duration (s) over which gravity ramps up linearly from zero, for equilibration;
    /// 0 (default): full gravity from the start.
    pub gravity_ramp: Real,
    /// 3D: store each listed pair's kernel-gradient factor `F(r_ij)` at the start of the
    /// step, for the deformation-gradient and momentum passes, instead of computing it
    /// in both. 8 bytes a listed neighbour: about 1.1 KiB a particle more at `h = 1.5
    /// dx`, for a step about 1.1x faster (docs/performance.md). The results are the same
    /// bit for bit either way. 2D always stores them. `false` (default) keeps a 3D scene
    /// within about 1.4 KiB a particle.
    pub store_kernel_gradients: bool,
    /// Contact stiffness between sediment and wall particles, as a fraction `kappa` of
    /// the sediment's Young's modulus; 0 (default) is none, as in the seed paper. A
    /// sediment particle closer than [`WALL_CONTACT_FRACTION`]` H` to a wall particle
    /// (the distance at which the kernel gradient peaks, about 0.65 dx at `h = 1.5 dx`;
    /// closer than that the kernel's own repulsion weakens as the pair closes) is pushed
    /// away by a spring `F = kappa E dx^(D-2) (r_c - r)` along the pair (N; N/m in plane
    /// strain). The springs' pushes are part of the walls' force on the sediment
    /// (`wall_forces`, `wall_impulses`), whose negative the walls carry; their energy is
    /// [`Simulation::contact_energy`]. Values in [0, 1]: one contact oscillates at
    /// `omega dt = sqrt(kappa) alpha h / dx`, 0.3 at `kappa = 1` and the default `alpha =
    /// 0.2` (a lattice bond's is the same), against the explicit step's limit of 2; a
    /// large `alpha` (with `allow_large_dt`) raises it in proportion (docs/stability.md).
    pub wall_contact: Real,
    /// The lowest density a sediment particle may take, as a fraction of its reference
    /// density `rho_0`; 0 (default) is none, as in the seed paper (Eq. 26 alone). Where
    /// Eq. 26 would take a particle below it, the particle keeps `min_density_ratio
    /// rho_0`, so that its volume `m / rho` stays within `1 / min_density_ratio` of its
    /// reference volume in every sum. Values in [0, 1).
    pub min_density_ratio: Real,
}

impl<const D: usize> Config<D> {
    /// Defaults for a spacing `dx`: `h = 1.5 dx`, `g = 9.81 m/s^2` along the last axis,
    /// `alpha = 0.2`.
    pub fn new(particle_spacing: Real) -> Self {
        let mut gravity = VecD::<D>::zeros();
        gravity[D - 1] = -9.81;
        Self {
            particle_spacing,
            smoothing_length: 1.5 * particle_spacing,
            gravity,
            cfl: 0.2,
            dt: None,
            allow_large_dt: false,
            gradient_correction: false,
            skin_fraction: 0.1,
            reorder: true,
            domain: None,
            symmetry_planes: Vec::new(),
            artificial_viscosity: (0.0, 0.0),
            gravity_ramp: 0.0,
            store_kernel_gradients: false,
            wall_contact: 0.0,
            min_density_ratio: 0.0,
        }
    }

    fn validate(&self) -> Result<()> {
        check(
            "particle_spacing",
            self.particle_spacing,
            self.particle_spacing > 0.0,
            "> 0 (m)",
        )?;
        check(
            "smoothing_length",
            self.smoothing_length,
            self.smoothing_length >= 0.5 * self.particle_spacing
                && self.smoothing_length <= 5.0 * self.particle_spacing,
            "in [0.5, 5] particle_spacing (m)",
        )?;
        check(
            "cfl",
            self.cfl,
            self.cfl > 0.0 && self.cfl <= MAX_CFL,
            // MAX_CFL and MAX_SAFE_CFL, spelled out for the message.
            "in (0, 3] (above 0.6 only with allow_large_dt)",
        )?;
        for g in self.gravity.iter() {
            check("gravity", *g, true, "finite (m/s^2)")?;
        }
        if let Some(dt) = self.dt {
            check("dt", dt, dt > 0.0, "> 0 (s)")?;
        }
        let (alpha, beta) = self.artificial_viscosity;
        check("artificial_viscosity alpha", alpha, alpha >= 0.0, ">= 0")?;
        check("artificial_viscosity beta", beta, beta >= 0.0, ">= 0")?;
        check(
            "gravity_ramp",
            self.gravity_ramp,
            self.gravity_ramp >= 0.0,
            ">= 0 (s)",
        )?;
        check(
            "wall_contact",
            self.wall_contact,
            (0.0..=MAX_WALL_CONTACT).contains(&self.wall_contact),
            "in [0, 1] (a fraction of Young's modulus)",
        )?;
        check(
            "min_density_ratio",
            self.min_density_ratio,
            (0.0..1.0).contains(&self.min_density_ratio),
            "in [0, 1) (a fraction of the reference density)",
        )?;
        check(
            "skin_fraction",
            self.skin_fraction,
            self.skin_fraction >= 0.0 && self.skin_fraction <= 1.0,
            "in [0, 1]",
        )?;
        Ok(())
    }
}

/// A pass of the time step, for [`Simulation::run_pass`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pass {
    /// Neighbour lists from scratch (cell grid and Verlet lists).
    Neighbors,
    /// Volumes and kernel gradients of the start-of-step positions.
    Geometry,
    /// Deformation gradient, material update, density and Piola stress (points 2b–5).
    DeformationAndStress,
    /// Accelerations (point 7).
    Momentum,
}

/// Health counters of a run, updated every step at negligible cost.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Diagnostics {
    /// Apex (tension cut-off) returns in the last step.
    pub apex_returns: usize,
    /// Apex returns over the whole run.
    pub apex_returns_total: u64,
    /// Particles on the yield surface (cone or apex) after the last step.
    pub plastic_particles: usize,
    /// Sediment particles outside the domain box at the last neighbour build.
    pub escaped: usize,
    /// Sediment particles closer than `dx/2` to a wall particle (through a wall) at the
    /// last neighbour build.
    pub inside_walls: usize,
    /// Neighbour-list builds so far.
    pub neighbor_builds: u64,
    /// Particles whose geostatic stress violated the cone and was returned onto it.
    pub geostatic_returned: usize,
    /// Sediment particles that crossed a symmetry plane and were replaced by their image.
    pub plane_reflections: u64,
}

/// A granular-flow simulation in `D` dimensions (2 = plane strain, 3).
pub struct Simulation<const D: usize> {
    config: Config<D>,
    kernel: WendlandC6,
    /// Squared support radius `H^2` (m^2).
    support2: Real,
    materials: Vec<DruckerPrager>,
    images: Vec<Image<D>>,
    /// Largest elastic wave speed of the materials (m/s).
    wave_speed: Real,
    /// Which side of each symmetry plane the sediment lies on (+1 or -1).
    plane_side: Vec<Real>,
    /// Sediment particles, in storage order: with [`Config::reorder`] the order of the
    /// neighbour grid's cells, renewed at each rebuild ([`Simulation::insertion_indices`]
    /// maps slots to the order of `add_sediment`; the per-particle methods of
    /// `Simulation` take and return insertion order).
    pub sediment: Sediment<D>,
    /// Wall particles.
    pub walls: Walls<D>,
    /// Insertion index of the particle stored in each slot of `sediment`.
    insertion_index: Vec<u32>,
    /// Slot of `sediment` that holds each particle, by insertion index.
    slot: Vec<u32>,
    motions: Vec<WallMotion<D>>,
    neighbors: SceneNeighbors<D>,
    domain: (VecD<D>, VecD<D>),
    time: Real,
    step_count: u64,
    dt: Real,
    prepared: bool,
    /// The error of a step that went unstable: its state is partly updated (velocities,
    /// stresses, wall impulses), so no further step is taken.
    failed: Option<SphError>,
    diagnostics: Diagnostics,
    pool: Arc<rayon::ThreadPool>,
    threads: usize,
    // Scratch of the step, kept to avoid allocation.
    displacement: Vec<VecD<D>>,
    /// Scratch of the neighbour rebuild: the sediment particles near the planes, for
    /// sediment and for wall queries.
    image_scratch: (Vec<u32>, Vec<u32>),
    /// Scratch of the step: each wall group's prescribed displacement over the step and
    /// its acceleration at the step's end.
    group_scratch: (Vec<VecD<D>>, Vec<VecD<D>>),
    /// Scratch of the neighbour rebuild: the cycles of the cell-order permutation.
    reorder_cycles: Cycles,
    /// Sediment volumes `m / rho` at the start of the step.
    volume: Vec<Real>,
    /// The sediment–sediment and sediment–wall pairs inside the support at the start of
    /// the step, with their kernel gradients `grad_i W_ij` in 2D (where they are cheap to
    /// store; 3D recomputes them).
    sediment_pairs: ActivePairs<D>,
    /// The in-support pairs of each image's sediment list (3D; empty in 2D, which tests
    /// its image candidates pair by pair).
    image_pairs: Vec<ActivePairs<D>>,
    wall_pairs: ActivePairs<D>,
    density_next: Vec<Real>,
    status: Vec<u8>,
    /// Per sediment particle and wall group, the wall force of the last accelerations.
    wall_force: Vec<VecD<D>>,
    /// Per wall group, the time integral of its force on the sediment over the steps
    /// taken (see `wall_impulses`).
    wall_impulse: Vec<VecD<D>>,
}

const STATUS_OK: u8 = 0;
const STATUS_DEFORMATION: u8 = 1;
const STATUS_STRESS: u8 = 2;
const STATUS_ACCELERATION: u8 = 3;
/// No particle (for "first failed particle" reductions).
const NONE: usize = usize::MAX;
/// Most in-support pairs of one particle whose kernel-gradient factors the 3D pair
/// loops outside `pair_sums` (the wall pairs of several wall groups, the viscosity, the
/// gradient correction) compute at once into a stack scratch (4 KiB); a particle with
/// more (never at `h` <= 2 dx in a continuum) is taken in chunks of this size.
const FACTOR_SCRATCH: usize = 512;

/// The smallest singular value of the moment matrix `M = sum_j V_j (x_j - x_i) (x)
/// grad W_ij` (about 0.99 in the interior, about 0.5 across a free surface, above 0.25 at
/// a lattice corner) under which the first-order gradient correction is not applied:
/// there the neighbourhood does not span the space (a sheet one particle thick, a lone
/// grain) and `M^-1` would amplify the displacement noise without bound.
const CORRECTION_MIN_SINGULAR_VALUE: Real = 0.25;

/// The per-particle outputs of a stress pass, taken out of the simulation while it runs.
struct StressBuffers<const D: usize> {
    be: Vec<SymTensor>,
    tau: Vec<SymTensor>,
    branch: Vec<ReturnBranch>,
    rho_next: Vec<Real>,
    piola: Vec<MatD<D>>,
    status: Vec<u8>,
}

/// Return branches of one stress pass, and its first failed particle (the lowest
/// insertion index, so that the diagnosis does not depend on the storage order),
/// reduced in the pass's own parallel region.
#[derive(Debug, Clone, Copy)]
struct BranchTally {
    apex: usize,
    plastic: usize,
    first_bad: usize,
}

impl Default for BranchTally {
    fn default() -> Self {
        Self {
            apex: 0,
            plastic: 0,
            first_bad: NONE,
        }
    }
}

impl BranchTally {
    /// The tally of one particle, by its insertion index `id`.
    fn of(id: u32, branch: ReturnBranch, status: u8) -> Self {
        Self {
            apex: usize::from(branch == ReturnBranch::Apex),
            plastic: usize::from(branch != ReturnBranch::Elastic),
            first_bad: if status == STATUS_OK {
                NONE
            } else {
                id as usize
            },
        }
    }
    fn merge(a: Self, b: Self) -> Self {
        Self {
            apex: a.apex + b.apex,
            plastic: a.plastic + b.plastic,
            first_bad: a.first_bad.min(b.first_bad),
        }
    }
}

#[inline]
fn padded<const D: usize>(m: &MatD<D>) -> Mat3 {
    let mut out = Mat3::identity();
    for a in 0..D {
        for b in 0..D {
            out[(a, b)] = if a == b { 1.0 } else { 0.0 } + m[(a, b)];
        }
    }
    out
}

#[inline]
fn in_plane<const D: usize>(m: &Mat3) -> MatD<D> {
    MatD::<D>::from_fn(|a, b| m[(a, b)])
}

#[inline]
fn to_3d<const D: usize>(v: &VecD<D>) -> Vec3 {
    let mut out = Vec3::zeros();
    for d in 0..D {
        out[d] = v[d];
    }
    out
}

/// The height `-down . x` of the highest of `points` within a horizontal distance (normal
/// to the unit vector `down`) of `dx/2` of each point, itself included. Cells of `dx/2`
/// over the horizontal offsets, each scanned from its highest point down to the first
/// one within reach: on a lattice column that is the column's top at once. Under
/// inclined gravity a neighbouring cell's higher points out of reach are scanned too,
/// so the cost grows with the lines' length there (the flume's 6,000 particles: a few
/// milliseconds).
fn line_tops<const D: usize>(points: &[VecD<D>], down: &VecD<D>, dx: Real) -> Vec<Real> {
    let reach = 0.5 * dx;
    let height = |x: &VecD<D>| -down.dot(x);
    let horizontal = |x: &VecD<D>| x - down * down.dot(x);
    let cell = |h: &VecD<D>| -> [i64; 3] {
        let mut k = [0i64; 3];
        for d in 0..D {
            k[d] = (h[d] / reach).floor() as i64;
        }
        k
    };
    let mut cells: HashMap<[i64; 3], Vec<(Real, VecD<D>)>> = HashMap::new();
    for x in points {
        let h = horizontal(x);
        cells.entry(cell(&h)).or_default().push((height(x), h));
    }
    for members in cells.values_mut() {
        members.sort_by(|a, b| b.0.total_cmp(&a.0));
    }
    let offsets: Vec<[i64; 3]> = (0..3i64.pow(D as u32))
        .map(|n| {
            let mut o = [0i64; 3];
            let mut rest = n;
            for o in o.iter_mut().take(D) {
                *o = rest % 3 - 1;
                rest /= 3;
            }
            o
        })
        .collect();
    points
        .iter()
        .map(|x| {
            let (own, h) = (height(x), horizontal(x));
            let k = cell(&h);
            let mut top = own;
            for o in &offsets {
                let key = std::array::from_fn(|d| k[d] + o[d]);
                let Some(members) = cells.get(&key) else {
                    continue;
                };
                // The cell's highest point within reach; none above `top` is left once
                // the scan passes it.
                for (z, hj) in members.iter().take_while(|(z, _)| *z > top) {
                    if (hj - h).norm_squared() < reach * reach {
                        top = *z;
                        break;
                    }
                }
            }
            top
        })
        .collect()
}

/// Most worker threads a simulation takes (the probes' limit too); a pool of many
/// thousands takes seconds to start and gains nothing.
pub const MAX_THREADS: usize = 1024;

/// `GRANUSPH_NUM_THREADS`, if set and not empty: a thread count from 1 to [`MAX_THREADS`].
fn threads_from_environment() -> Result<Option<usize>> {
    let Ok(text) = std::env::var("GRANUSPH_NUM_THREADS") else {
        return Ok(None);
    };
    if text.trim().is_empty() {
        return Ok(None);
    }
    match text.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_THREADS).contains(&n) => Ok(Some(n)),
        _ => Err(SphError::InvalidInput(format!(
            "the environment variable GRANUSPH_NUM_THREADS = {text:?} must be a thread count \
             from 1 to {MAX_THREADS} (or unset, for all cores)"
        ))),
    }
}

impl<const D: usize> Simulation<D> {
    /// A new, empty simulation. `threads = None` uses `GRANUSPH_NUM_THREADS` or all cores.
    pub fn new(config: Config<D>, threads: Option<usize>) -> Result<Self> {
        check("dim", D as f64, D == 2 || D == 3, "2 or 3")?;
        config.validate()?;
        crate::neighbors::simd::check_environment().map_err(SphError::InvalidInput)?;
        let threads = match threads {
            Some(n) if n == 0 || n > MAX_THREADS => {
                return Err(SphError::InvalidParameter {
                    name: "threads",
                    value: n as f64,
                    allowed: "1 to 1024, or None for all cores",
                })
            }
            Some(n) => n,
            None => threads_from_environment()?.unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
                    .min(MAX_THREADS)
            }),
        };
        // Two mirrors normal to one axis bound a slice; reflecting by both is a
        // translation (symmetry.rs), which only the walls built across a plane reach
        // while the mirrors lie at least the neighbour radius apart (checked there).
        let g = config.gravity;
        for (k, p) in config.symmetry_planes.iter().enumerate() {
            if p.axis < D && g[p.axis].abs() > 1e-12 * g.norm() {
                return Err(SphError::InvalidInput(format!(
                    "symmetry plane {k} is normal to axis {}, along which gravity has a component: the scene is not symmetric",
                    p.axis
                )));
            }
        }
        let neighbour_radius = 2.0 * config.smoothing_length * (1.0 + config.skin_fraction);
        let images = symmetry::images::<D>(&config.symmetry_planes, neighbour_radius)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| {
                SphError::InvalidInput(format!("could not start {threads} threads: {e}"))
            })?;
        Ok(Self {
            kernel: WendlandC6::new(D, config.smoothing_length)?,
            support2: (2.0 * config.smoothing_length).powi(2),
            images,
            plane_side: Vec::new(),
            wave_speed: 0.0,
            config,
            materials: Vec::new(),
            sediment: Sediment::default(),
            walls: Walls::default(),
            insertion_index: Vec::new(),
            slot: Vec::new(),
            motions: Vec::new(),
            neighbors: SceneNeighbors::default(),
            domain: (VecD::<D>::zeros(), VecD::<D>::zeros()),
            time: 0.0,
            step_count: 0,
            dt: 0.0,
            prepared: false,
            failed: None,
            diagnostics: Diagnostics::default(),
            pool: Arc::new(pool),
            threads,
            displacement: Vec::new(),
            image_scratch: Default::default(),
            group_scratch: Default::default(),
            reorder_cycles: Cycles::default(),
            volume: Vec::new(),
            sediment_pairs: ActivePairs::default(),
            image_pairs: Vec::new(),
            wall_pairs: ActivePairs::default(),
            density_next: Vec::new(),
            status: Vec::new(),
            wall_force: Vec::new(),
            wall_impulse: Vec::new(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &Config<D> {
        &self.config
    }
    /// Simulated time (s).
    pub fn time(&self) -> Real {
        self.time
    }
    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.step_count
    }
    /// Number of worker threads.
    pub fn threads(&self) -> usize {
        self.threads
    }
    /// Health counters.
    pub fn diagnostics(&self) -> &Diagnostics {
        &self.diagnostics
    }
    /// The kernel.
    pub fn kernel(&self) -> &WendlandC6 {
        &self.kernel
    }
    /// The materials, by index.
    pub fn materials(&self) -> &[DruckerPrager] {
        &self.materials
    }
    /// The domain box (valid once stepping has started).
    pub fn domain(&self) -> (VecD<D>, VecD<D>) {
        self.domain
    }

    /// The largest elastic wave speed `sqrt(E / rho_0)` of the materials (m/s); 0 without.
    fn max_wave_speed(&self) -> Real {
        self.materials
            .iter()
            .map(|m| m.wave_speed())
            .fold(0.0, Real::max)
    }

    /// The stable time step `alpha h / c_v` of the CFL rule (Eqs. 22–23), with `c_v` the
    /// largest elastic wave speed of the materials; `None` without sediment.
    pub fn cfl_time_step(&self) -> Option<Real> {
        let cv = self.max_wave_speed();
        (cv > 0.0).then(|| self.config.cfl * self.config.smoothing_length / cv)
    }

    /// The time step the simulation uses (s): the requested one, or the CFL rule's.
    ///
    /// Either must stay within the safe limit unless `allow_large_dt` is set:
    /// `MAX_SAFE_CFL h / c_v` (measured at Poisson's ratio 0.3, docs/stability.md),
    /// lowered by `(c_p/c_v)(0.3) / (c_p/c_v)(nu)` for each material whose pressure
    /// waves travel faster against the rule's `c_v = sqrt(E / rho_0)` than at 0.3 (a
    /// ratio above 0.3, or below -3/7): 12.9 times `c_v` at `nu = 0.499`,
    /// against 1.16 at 0.3.
    pub fn time_step(&self) -> Result<Real> {
        let cv = self.max_wave_speed();
        if cv == 0.0 {
            return Err(SphError::InvalidInput(
                "the scene has no sediment particles".into(),
            ));
        }
        let h = self.config.smoothing_length;
        let dt = self.config.dt.unwrap_or(self.config.cfl * h / cv);
        let reference = DruckerPrager::pressure_wave_ratio_at(SAFE_CFL_POISSON_RATIO);
        let limit = self
            .materials
            .iter()
            .map(|m| {
                MAX_SAFE_CFL * (reference / m.pressure_wave_ratio()).min(1.0) * h / m.wave_speed()
            })
            .fold(Real::INFINITY, Real::min);
        if dt <= limit * (1.0 + 1e-12) || self.config.allow_large_dt {
            Ok(dt)
        } else {
            let alpha = limit * cv / h;
            Err(SphError::TimeStepTooLarge {
                requested: dt,
                limit,
                alpha,
                note: if alpha < MAX_SAFE_CFL * (1.0 - 1e-12) {
                    "; the limit is lowered below 0.6 for a material whose pressure waves \
                     travel faster, against sqrt(E / rho_0), than at a Poisson's ratio of 0.3 \
                     (a ratio above 0.3, or below -3/7)"
                } else {
                    ""
                },
            })
        }
    }

    /// Adds a block of sediment particles of one material, on the lattice of spacing `dx`
    /// (mass `rho_0 dx^D`). Returns the index of the first new particle.
    pub fn add_sediment(
        &mut self,
        positions: &[VecD<D>],
        material: DruckerPrager,
        initial: InitialStress,
    ) -> Result<usize> {
        if self.step_count > 0 {
            return Err(SphError::InvalidInput(
                "particles can only be added before the first step".into(),
            ));
        }
        check_positions("positions", positions)?;
        // Everything is checked and computed before the scene changes: a call that fails
        // leaves the scene as it was. Errors name particles by insertion index.
        let first = self.sediment.len();
        let stresses = match initial {
            InitialStress::Geostatic => self.geostatic_stress(positions, &material),
            InitialStress::None => vec![Mat3::zeros(); positions.len()],
            InitialStress::Prescribed(s) => {
                if s.len() != positions.len() {
                    return Err(SphError::InvalidInput(format!(
                        "the initial stress must have one tensor per particle ({}), got {}",
                        positions.len(),
                        s.len()
                    )));
                }
                if let Some(k) = s.iter().position(|t| t.iter().any(|x| !x.is_finite())) {
                    return Err(SphError::InvalidInput(format!(
                        "the initial stress of particle {} has a non-finite entry",
                        first + k
                    )));
                }
                if let Some(k) = s
                    .iter()
                    .position(|t| (t - t.transpose()).norm() > 1e-12 * t.norm())
                {
                    return Err(SphError::InvalidInput(format!(
                        "the initial stress of particle {} is not symmetric",
                        first + k
                    )));
                }
                // Plane strain's out-of-plane coupling is refused, particle by particle,
                // by `elastic_state_from_stress` below.
                s
            }
        };
        let plane_strain = D == 2;
        let mut states = Vec::with_capacity(positions.len());
        let mut returned_count = 0;
        for (k, tau0) in stresses.into_iter().enumerate() {
            let named = |e: SphError| match e {
                SphError::InvalidInput(m) | SphError::InvalidDeformation(m) => {
                    SphError::InvalidInput(format!(
                        "the initial stress of particle {}: {m}",
                        first + k
                    ))
                }
                other => other,
            };
            let mut tau = tau0;
            let mut be = material
                .elastic_state_from_stress(&tau, plane_strain)
                .map_err(named)?;
            if material.yield_function(&tau) > 1e-12 * (tau.norm() + material.kappa()) {
                let returned = material
                    .update(&Mat3::identity(), &be, plane_strain)
                    .map_err(named)?;
                tau = returned.kirchhoff_stress;
                be = returned.elastic_left_cauchy_green;
                returned_count += 1;
            }
            states.push((tau, be));
        }
        let mat_index = self.materials.len() as u32;
        self.materials.push(material);
        self.diagnostics.geostatic_returned += returned_count;
        let dx = self.config.particle_spacing;
        let rho0 = material.density();
        let mass = rho0 * dx.powi(D as i32);
        self.sediment.reserve_exact(positions.len());
        self.insertion_index.reserve_exact(positions.len());
        self.slot.reserve_exact(positions.len());
        for (x, (tau, be)) in positions.iter().zip(states) {
            let s = &mut self.sediment;
            s.position.push(*x);
            s.velocity.push(VecD::<D>::zeros());
            s.acceleration.push(VecD::<D>::zeros());
            s.mass.push(mass);
            s.reference_density.push(rho0);
            s.density.push(rho0);
            s.elastic_left_cauchy_green.push(SymTensor::from_upper(&be));
            s.kirchhoff_stress.push(SymTensor::from_upper(&tau));
            s.piola_stress.push(in_plane(&tau));
            s.material.push(mat_index);
            s.branch.push(ReturnBranch::Elastic);
            let id = self.insertion_index.len() as u32;
            self.insertion_index.push(id);
            self.slot.push(id);
        }
        self.prepared = false;
        Ok(first)
    }

    /// Geostatic stress of a block: each particle's depth below the top of its own
    /// vertical line of particles (plus `dx/2`), vertical along gravity. The line is the
    /// particles whose horizontal offset from it (normal to gravity) is under `dx/2`: on
    /// a lattice under gravity along an axis, exactly its column of particles; under
    /// inclined gravity, the particles nearest the vertical through it, from every
    /// lattice line within that distance (for a 45° slope only its own diagonal).
    fn geostatic_stress(&self, positions: &[VecD<D>], material: &DruckerPrager) -> Vec<Mat3> {
        let g = self.config.gravity;
        let g_norm = g.norm();
        if g_norm == 0.0 {
            return vec![Mat3::zeros(); positions.len()];
        }
        let down = g / g_norm;
        let dx = self.config.particle_spacing;
        let top = line_tops(positions, &down, dx);
        let k0 = material.earth_pressure_at_rest();
        let e = to_3d(&down);
        let shape = (Mat3::identity() - e * e.transpose()) * k0 + e * e.transpose();
        positions
            .iter()
            .zip(&top)
            .map(|(x, top)| {
                let depth = top + 0.5 * dx - (-down.dot(x));
                shape * (-material.density() * g_norm * depth)
            })
            .collect()
    }

    /// Adds a group of wall particles (volume `dx^D` each) with a prescribed motion.
    /// Returns the group index.
    pub fn add_wall(&mut self, positions: &[VecD<D>], motion: WallMotion<D>) -> Result<usize> {
        if self.step_count > 0 {
            return Err(SphError::InvalidInput(
                "walls can only be added before the first step".into(),
            ));
        }
        check_positions("positions", positions)?;
        let group = self.motions.len();
        let start = motion.displacement(0.0);
        self.motions.push(motion);
        let w = &mut self.walls;
        w.reserve_exact(positions.len());
        for x in positions {
            w.position.push(x + start);
            w.initial_position.push(*x);
            w.group.push(group as u32);
            w.piola_stress.push(MatD::<D>::zeros());
            w.mirrored_displacement.push(VecD::<D>::zeros());
            w.shepard.push(0.0);
        }
        self.prepared = false;
        Ok(group)
    }

    fn default_domain(&self) -> (VecD<D>, VecD<D>) {
        let mut lo = VecD::<D>::repeat(Real::INFINITY);
        let mut hi = VecD::<D>::repeat(Real::NEG_INFINITY);
        for x in self.sediment.position.iter().chain(&self.walls.position) {
            lo = lo.inf(x);
            hi = hi.sup(x);
        }
        let size = (hi - lo).max().max(4.0 * self.kernel.support_radius());
        (lo.add_scalar(-size), hi.add_scalar(size))
    }

    fn pool(&self) -> Arc<rayon::ThreadPool> {
        Arc::clone(&self.pool)
    }

    /// Validates the scene and computes the initial stresses and accelerations. Called
    /// by the first step; safe to call again.
    pub fn prepare(&mut self) -> Result<()> {
        if self.prepared {
            return Ok(());
        }
        if self.sediment.is_empty() {
            return Err(SphError::InvalidInput(
                "the scene has no sediment particles: add some before stepping".into(),
            ));
        }
        self.dt = self.time_step()?;
        self.wave_speed = self.max_wave_speed();
        self.domain = match self.config.domain {
            Some(d) => d,
            None => self.default_domain(),
        };
        let n = self.sediment.len();
        self.displacement = vec![VecD::<D>::zeros(); n];
        self.density_next = self.sediment.density.clone();
        self.status = vec![STATUS_OK; n];
        self.plane_side = self
            .config
            .symmetry_planes
            .iter()
            .map(|p| {
                let mean = self
                    .sediment
                    .position
                    .iter()
                    .map(|x| x[p.axis])
                    .sum::<Real>()
                    / n as Real;
                if mean >= p.position {
                    1.0
                } else {
                    -1.0
                }
            })
            .collect();
        let planes = &self.config.symmetry_planes;
        for (k, p) in planes.iter().enumerate() {
            if let Some(m) = (0..k).find(|&m| planes[m].axis == p.axis) {
                if self.plane_side[m] == self.plane_side[k] {
                    return Err(SphError::InvalidInput(format!(
                        "symmetry planes {m} and {k} are both normal to axis {}: the sediment must lie between them",
                        p.axis
                    )));
                }
            }
        }
        let dx = self.config.particle_spacing;
        for (k, p) in self.config.symmetry_planes.iter().enumerate() {
            if let Some(i) = (0..n)
                .find(|&i| {
                    (self.sediment.position[i][p.axis] - p.position).abs()
                        < 0.5 * MIN_START_SPACING * dx
                })
                .map(|i| self.insertion_index[i])
            {
                return Err(SphError::InvalidInput(format!(
                    "sediment particle {i} lies on symmetry plane {k} (closer than {} particle_spacing): it would coincide with its own image; place particles at cell centres",
                    0.5 * MIN_START_SPACING
                )));
            }
        }
        let pool = self.pool();
        pool.install(|| -> Result<()> {
            self.rebuild_neighbors();
            let (lo, hi) = self.domain;
            if let Some(i) = (0..n)
                .find(|&i| self.outside(&self.sediment.position[i], lo, hi))
                .map(|i| self.insertion_index[i])
            {
                return Err(SphError::InvalidInput(format!(
                    "sediment particle {i} lies outside the domain box or on the wrong side of a symmetry plane"
                )));
            }
            if let Some((i, w, r)) = self.first_inside_wall() {
                let i = self.insertion_index[i];
                return Err(SphError::InvalidInput(format!(
                    "sediment particle {i} lies inside a wall: {r:.3e} m from wall particle {w}, closer than particle_spacing/2"
                )));
            }
            if self.step_count == 0 {
                if let Some((i, j, r)) = self.first_overlapping_pair(MIN_START_SPACING * dx) {
                    let (i, j) = (self.insertion_index[i], self.insertion_index[j]);
                    return Err(SphError::InvalidInput(format!(
                        "sediment particles {i} and {j} coincide ({r:.3e} m apart, closer \
                         than {MIN_START_SPACING} particle_spacing): each particle carries \
                         the mass rho_0 dx^dim of one lattice cell, so the sediment must not \
                         overlap itself (a block added twice, or two blocks that overlap)"
                    )));
                }
                let (k, sum) = self.densest_particle();
                let ratio = sum / self.lattice_kernel_sum();
                if ratio > MAX_START_PACKING {
                    return Err(SphError::InvalidInput(format!(
                        "sediment particle {} has a kernel sum {ratio:.3} times that of a \
                         lattice of spacing particle_spacing (at most {MAX_START_PACKING} is \
                         accepted): the sediment overlaps itself there (two blocks, or a \
                         particle and its mirror image) or is packed closer than \
                         particle_spacing, and each particle carries the mass rho_0 dx^dim \
                         of one lattice cell",
                        self.insertion_index[k]
                    )));
                }
            }
            self.start_of_step_geometry();
            // Initial Piola stress with f = 1: P = (rho/rho_0) tau.
            let s = &mut self.sediment;
            s.piola_stress
                .par_iter_mut()
                .zip(s.kirchhoff_stress.par_iter())
                .zip(s.density.par_iter().zip(s.reference_density.par_iter()))
                .for_each(|((p, tau), (rho, rho0))| {
                    *p = in_plane(&(tau.to_mat3() * (rho / rho0)))
                });
            // The walls' mirrored displacement as a step forms it, for the viscosity's
            // wall velocity in the first accelerations: the sediment's `dt v` and the
            // walls' prescribed displacement over the next step (zero for a scene that
            // starts at rest between fixed walls, as before).
            let dt = self.dt;
            let (velocity, displacement) = (&self.sediment.velocity, &mut self.displacement);
            for (du, v) in displacement.iter_mut().zip(velocity) {
                *du = v * dt;
            }
            let mut group_du = Vec::new();
            self.wall_displacements(self.time, dt, &mut group_du);
            self.wall_shepard_and_displacement(&group_du);
            let mut wall_acc = Vec::new();
            self.wall_accelerations(self.time, &mut wall_acc);
            self.wall_stress(&wall_acc, self.time);
            self.accelerations(self.time)?;
            Ok(())
        })?;
        self.prepared = true;
        Ok(())
    }

    /// A particle that crossed a symmetry plane is replaced by its image, which is the
    /// twin that crossed from the other side in the full scene: position, velocity,
    /// acceleration and tensors are reflected.
    fn reflect_across_planes(&mut self) -> u64 {
        let planes = &self.config.symmetry_planes;
        if planes.is_empty() {
            return 0;
        }
        let s = &mut self.sediment;
        let mut crossed = 0;
        for (k, (plane, side)) in planes.iter().zip(&self.plane_side).enumerate() {
            let image = &self.images[(1usize << k) - 1];
            for i in 0..s.len() {
                if (s.position[i][plane.axis] - plane.position) * side < 0.0 {
                    s.position[i] = image.point(&s.position[i]);
                    s.velocity[i] = image.vector(&s.velocity[i]);
                    s.acceleration[i] = image.vector(&s.acceleration[i]);
                    s.piola_stress[i] = image.tensor(&s.piola_stress[i]);
                    s.kirchhoff_stress[i] = s.kirchhoff_stress[i].reflected(plane.axis);
                    s.elastic_left_cauchy_green[i] =
                        s.elastic_left_cauchy_green[i].reflected(plane.axis);
                    crossed += 1;
                }
            }
        }
        self.diagnostics.plane_reflections += crossed;
        crossed
    }

    /// Outside the domain box, or across a symmetry plane.
    fn outside(&self, x: &VecD<D>, lo: VecD<D>, hi: VecD<D>) -> bool {
        (0..D).any(|k| x[k] < lo[k] || x[k] > hi[k])
            || self
                .config
                .symmetry_planes
                .iter()
                .zip(&self.plane_side)
                .any(|(p, side)| (x[p.axis] - p.position) * side < 0.0)
    }

    /// The first wall particle closer than `dx/2` to sediment particle `i` (at or
    /// beyond the wall's face), with its distance.
    fn wall_too_close(&self, i: usize) -> Option<(usize, Real)> {
        self.walls_within(i, 0.5 * self.config.particle_spacing)
            .next()
            .map(|(w, _, r)| (w, r))
    }

    /// The wall particles `w` closer than `radius` (at most the support) to sediment
    /// particle `i`, in list order, with `x_i - x_w` and the distance. The Verlet list
    /// holds every wall particle within the support at the current positions, start of
    /// step or end.
    #[inline]
    fn walls_within(
        &self,
        i: usize,
        radius: Real,
    ) -> impl Iterator<Item = (usize, VecD<D>, Real)> + '_ {
        let xi = self.sediment.position[i];
        self.neighbors
            .sediment_wall
            .of(i)
            .iter()
            .map(move |&w| {
                let xiw = xi - self.walls.position[w as usize];
                (w as usize, xiw, xiw.norm())
            })
            .filter(move |&(_, _, r)| r < radius)
    }

    /// The sediment particle of the largest kernel sum `sum_j V_j W_ij` (itself, its
    /// sediment neighbours and their images; no walls) at the current positions, the
    /// lowest insertion index among equals, with that sum (storage index).
    fn densest_particle(&self) -> (usize, Real) {
        let sums = self.stored_kernel_sums();
        let mut best = 0;
        for (i, &sum) in sums.iter().enumerate().skip(1) {
            let order = sum.total_cmp(&sums[best]);
            if order.is_gt()
                || (order.is_eq() && self.insertion_index[i] < self.insertion_index[best])
            {
                best = i;
            }
        }
        (best, sums[best])
    }

    /// The kernel sum of an interior particle of the square (cubic) lattice of spacing
    /// `particle_spacing` at the reference density: the sum of `dx^D W` over the lattice
    /// points within the support (1.003 at `h = 1.5 dx`).
    fn lattice_kernel_sum(&self) -> Real {
        let dx = self.config.particle_spacing;
        let support = self.kernel.support_radius();
        let reach = (support / dx).ceil() as i64;
        let third = if D == 3 { reach } else { 0 };
        let mut sum = 0.0;
        for a in -reach..=reach {
            for b in -reach..=reach {
                for c in -third..=third {
                    let r = dx * ((a * a + b * b + c * c) as Real).sqrt();
                    sum += self.kernel.value(r);
                }
            }
        }
        sum * dx.powi(D as i32)
    }

    /// The first sediment pair `(i, j, r)` (storage indices, `i < j`) closer than
    /// `limit` (m), from the neighbour lists.
    fn first_overlapping_pair(&self, limit: Real) -> Option<(usize, usize, Real)> {
        let s = &self.sediment.position;
        (0..s.len()).find_map(|i| {
            self.neighbors
                .sediment_sediment
                .of(i)
                .iter()
                .map(|&j| j as usize)
                .filter(|&j| j > i)
                .map(|j| (j, (s[j] - s[i]).norm()))
                .find(|&(_, r)| r < limit)
                .map(|(j, r)| (i, j, r))
        })
    }

    fn first_inside_wall(&self) -> Option<(usize, usize, Real)> {
        (0..self.sediment.len()).find_map(|i| self.wall_too_close(i).map(|(w, r)| (i, w, r)))
    }

    fn rebuild_neighbors(&mut self) {
        if self.config.reorder {
            self.reorder_by_cell();
        }
        let support = self.kernel.support_radius();
        self.neighbors.build(
            &self.sediment.position,
            &self.walls.position,
            support,
            self.config.skin_fraction * support,
            self.domain,
        );
        let radius = self.neighbors.radius();
        // Walls extend across a plane: a wall particle at depth d behind it needs the
        // images of sediment up to d + radius from the plane.
        let planes = &self.config.symmetry_planes;
        let wall_depth = planes
            .iter()
            .zip(&self.plane_side)
            .flat_map(|(p, side)| {
                self.walls
                    .position
                    .iter()
                    .map(move |x| ((p.position - x[p.axis]) * side).max(0.0))
            })
            .fold(0.0, Real::max);
        // Scratch kept between rebuilds (large buffers freed and taken again at each
        // rebuild come back as fresh pages).
        let (for_sediment, for_walls) = &mut self.image_scratch;
        for image in &self.images {
            let pos = &self.sediment.position;
            let near = |out: &mut Vec<u32>, r: Real| {
                out.clear();
                out.extend((0..pos.len() as u32).filter(|&j| image.near(&pos[j as usize], r)));
            };
            near(for_sediment, radius);
            near(for_walls, radius + wall_depth);
            self.neighbors.add_image(
                pos,
                &self.walls.position,
                |x| image.point(x),
                for_sediment,
                for_walls,
                self.domain,
            );
        }
        let (lo, hi) = self.domain;
        let escaped = {
            let this = &*self;
            this.sediment
                .position
                .par_iter()
                .filter(|x| this.outside(x, lo, hi))
                .count()
        };
        let d = &mut self.diagnostics;
        d.neighbor_builds = self.neighbors.builds;
        d.escaped = escaped;
        let inside = {
            let this = &*self;
            (0..this.sediment.len())
                .into_par_iter()
                .filter(|&i| this.wall_too_close(i).is_some())
                .count()
        };
        self.diagnostics.inside_walls = inside;
    }

    /// Stores the sediment in the cell order of the neighbour grid (cells in row-major
    /// order, particles in their previous order within a cell), so that the neighbours
    /// of a particle, and the particles of neighbouring cells, lie close in memory.
    fn reorder_by_cell(&mut self) {
        let radius = self.kernel.support_radius() * (1.0 + self.config.skin_fraction);
        let order = self
            .neighbors
            .cell_order(&self.sediment.position, radius, self.domain);
        if order.iter().enumerate().all(|(k, &i)| k == i as usize) {
            return;
        }
        self.reorder_cycles.rebuild(order);
        let cycles = &self.reorder_cycles;
        let s = &mut self.sediment;
        cycles.apply(&mut s.position);
        cycles.apply(&mut s.velocity);
        cycles.apply(&mut s.acceleration);
        cycles.apply(&mut s.mass);
        cycles.apply(&mut s.reference_density);
        cycles.apply(&mut s.density);
        cycles.apply(&mut s.elastic_left_cauchy_green);
        cycles.apply(&mut s.kirchhoff_stress);
        cycles.apply(&mut s.piola_stress);
        cycles.apply(&mut s.material);
        cycles.apply(&mut s.branch);
        cycles.apply(&mut self.insertion_index);
        // The per-particle wall forces of the last step are only ever summed: they need
        // no reordering.
        for (k, &id) in self.insertion_index.iter().enumerate() {
            self.slot[id as usize] = k as u32;
        }
    }

    /// A per-particle quantity of the stored sediment, in insertion order (the order of
    /// `add_sediment`).
    pub fn in_insertion_order<T: Copy + Send + Sync>(&self, stored: &[T]) -> Vec<T> {
        self.slot.par_iter().map(|&k| stored[k as usize]).collect()
    }

    /// A per-particle quantity given in insertion order, in storage order.
    fn in_storage_order<T: Copy + Send + Sync>(&self, by_insertion: &[T]) -> Vec<T> {
        self.insertion_index
            .par_iter()
            .map(|&id| by_insertion[id as usize])
            .collect()
    }

    /// Insertion index of the particle in each storage slot of `sediment`.
    pub fn insertion_indices(&self) -> &[u32] {
        &self.insertion_index
    }

    /// Per wall group: prescribed displacement over `[t, t + dt]`, into `out` (cleared
    /// first; its buffer reused).
    fn wall_displacements(&self, t: Real, dt: Real, out: &mut Vec<VecD<D>>) {
        out.clear();
        out.extend(
            self.motions
                .iter()
                .map(|m| m.displacement(t + dt) - m.displacement(t)),
        );
    }

    /// Per wall group: acceleration at `t`, into `out` (cleared first; its buffer
    /// reused).
    fn wall_accelerations(&self, t: Real, out: &mut Vec<VecD<D>>) {
        let dt = if self.dt > 0.0 { self.dt } else { 1e-6 };
        out.clear();
        out.extend(self.motions.iter().map(|m| m.acceleration(t, dt)));
    }

    /// Gravity at time `t`, with the optional linear ramp.
    fn gravity_at(&self, t: Real) -> VecD<D> {
        let ramp = self.config.gravity_ramp;
        if ramp > 0.0 && t < ramp {
            self.config.gravity * (t / ramp)
        } else {
            self.config.gravity
        }
    }

    /// Volumes, the in-support pairs and (in 2D) their kernel-gradient factors at the
    /// start-of-step positions: computed once, used by the deformation-gradient and
    /// momentum passes.
    fn start_of_step_geometry(&mut self) {
        self.start_of_step(None);
    }

    /// [`Self::start_of_step_geometry`], and with `step = Some((dt, group_du))` point 1 of
    /// the step in the same loop as the volumes (`v_{n+1} = v_n + dt a_n`,
    /// `du = dt v_{n+1}`) followed by point 2a, the walls' Shepard sums and mirrored
    /// displacements (for the walls' prescribed displacements `group_du`). The partitions
    /// run beside them under one join, so that the pool synchronises twice a step here,
    /// not five times (what small scenes pay for most).
    fn start_of_step(&mut self, step: Option<(Real, &[VecD<D>])>) {
        let n = self.sediment.len();
        let cache = self.cache_gradients();
        self.volume.resize(n, 0.0);
        // Sized by `prepare` (which every change of the particle count calls again).
        debug_assert_eq!(self.displacement.len(), n);
        let (volume, displacement) = (&mut self.volume, &mut self.displacement);
        let kernel = &self.kernel;
        let s = &mut self.sediment;
        let (velocity, acceleration) = (&mut s.velocity, &s.acceleration);
        let (position, mass, density) = (&s.position, &s.mass, &s.density);
        let SceneNeighbors {
            sediment_sediment,
            sediment_wall,
            wall_sediment,
            sediment_image,
            wall_image,
            ..
        } = &mut self.neighbors;
        let w = &mut self.walls;
        let (wall_position, wall_group) = (&w.position, &w.group);
        let (shepard, mirrored) = (&mut w.shepard, &mut w.mirrored_displacement);
        let images = &self.images;
        let (sediment_pairs, wall_pairs) = (&mut self.sediment_pairs, &mut self.wall_pairs);
        sediment_pairs.reserve(sediment_sediment, cache);
        wall_pairs.reserve(sediment_wall, cache);
        let image_pairs = &mut self.image_pairs;
        let image_lists = &mut sediment_image[..if D == 3 { images.len() } else { 0 }];
        image_pairs.resize_with(image_lists.len(), ActivePairs::default);
        for (pairs, list) in image_pairs.iter_mut().zip(image_lists.iter()) {
            pairs.reserve(list, false);
        }
        rayon::join(
            || {
                let volumes = volume
                    .par_iter_mut()
                    .zip(mass.par_iter().zip(density.par_iter()))
                    .with_min_len(crate::parallel::LIGHT);
                let Some((dt, group_du)) = step else {
                    volumes.for_each(|(vol, (m, rho))| *vol = m / rho);
                    return;
                };
                volumes
                    .zip(velocity.par_iter_mut())
                    .zip(acceleration.par_iter().zip(displacement.par_iter_mut()))
                    .for_each(|(((vol, (m, rho)), v), (a, du))| {
                        *vol = m / rho;
                        *v += a * dt;
                        *du = *v * dt;
                    });
                shepard_and_displacement(
                    kernel,
                    position,
                    volume,
                    displacement,
                    wall_sediment,
                    (images, wall_image),
                    (wall_position, wall_group, group_du),
                    (shepard, mirrored),
                );
            },
            || {
                rayon::join(
                    || {
                        sediment_pairs.update(
                            sediment_sediment,
                            |i| position[i],
                            position,
                            kernel,
                            cache,
                        )
                    },
                    || {
                        wall_pairs.update(
                            sediment_wall,
                            |i| position[i],
                            wall_position,
                            kernel,
                            cache,
                        );
                        // The image pairs (3D): `|x_i - image(x_j)| = |preimage(x_i) -
                        // x_j|`, the distance the image pair sums form.
                        for ((pairs, list), image) in image_pairs
                            .iter_mut()
                            .zip(image_lists.iter_mut())
                            .zip(images)
                        {
                            pairs.update(
                                list,
                                |i| image.preimage(&position[i]),
                                position,
                                kernel,
                                false,
                            );
                        }
                    },
                )
            },
        );
    }

    /// Whether the sediment and wall pairs' kernel-gradient factors are stored by the
    /// start-of-step partition (2D always; 3D with `store_kernel_gradients`) or
    /// computed where they are used. The image pairs' are always computed.
    #[inline(always)]
    fn cache_gradients(&self) -> bool {
        D == 2 || self.config.store_kernel_gradients
    }

    /// The in-support sediment pairs of particle `i` with their stored factors, and the
    /// data [`crate::pair_sums_2d`] gathers (2D only: 3D has no such layout).
    #[inline(always)]
    fn planar_pairs(&self, i: usize) -> crate::pair_sums_2d::Planar<'_> {
        debug_assert!(D == 2 && self.cache_gradients());
        let (index, factor) = self
            .sediment_pairs
            .with_factors(&self.neighbors.sediment_sediment, i);
        crate::pair_sums_2d::Planar {
            index,
            factor,
            position: crate::math::flat(&self.sediment.position),
            volume: &self.volume,
        }
    }

    /// Calls `visit(j, grad_i W_ij)` for the sediment neighbours of `i` inside the support.
    #[inline(always)]
    fn for_each_sediment_pair(&self, i: usize, visit: impl FnMut(usize, VecD<D>)) {
        self.for_each_active_pair(
            &self.sediment_pairs,
            &self.neighbors.sediment_sediment,
            &self.sediment.position,
            i,
            visit,
        );
    }

    /// Calls `visit(w, grad_i W_iw)` for the wall neighbours of `i` inside the support.
    #[inline(always)]
    fn for_each_wall_pair(&self, i: usize, visit: impl FnMut(usize, VecD<D>)) {
        self.for_each_active_pair(
            &self.wall_pairs,
            &self.neighbors.sediment_wall,
            &self.walls.position,
            i,
            visit,
        );
    }

    #[inline(always)]
    fn for_each_active_pair(
        &self,
        pairs: &ActivePairs<D>,
        list: &crate::neighbors::NeighborList,
        to: &[VecD<D>],
        i: usize,
        mut visit: impl FnMut(usize, VecD<D>),
    ) {
        let xi = self.sediment.position[i];
        // Every index of the list is below list.targets(): the loops below read `to`
        // (and the visitors their per-neighbour data, checked likewise) unchecked.
        assert!(to.len() >= list.targets());
        if self.cache_gradients() {
            let (index, factor) = pairs.with_factors(list, i);
            for (&j, f) in index.iter().zip(factor) {
                // SAFETY: j < list.targets() <= to.len() (asserted above).
                let xj = unsafe { gather(to, j as usize) };
                visit(j as usize, (xi - xj) * *f);
            }
        } else {
            // The factors into a stack scratch a chunk at a time (the vectorised factor
            // loop), then one visit loop: a single call site, so that the visitor is
            // inlined into it.
            let mut scratch = [std::mem::MaybeUninit::<Real>::uninit(); FACTOR_SCRATCH];
            for chunk in pairs.of(list, i).chunks(FACTOR_SCRATCH) {
                let factor = self.gradient_factors(chunk, &xi, to, &mut scratch);
                for (&j, f) in chunk.iter().zip(factor) {
                    // SAFETY: j < list.targets() <= to.len() (asserted above).
                    let xj = unsafe { gather(to, j as usize) };
                    visit(j as usize, (xi - xj) * *f);
                }
            }
        }
    }

    /// The kernel-gradient factors `F(|x_i - x_j|)` of the neighbours `chunk` (at most
    /// [`FACTOR_SCRATCH`], all inside the support) of the particle at `xi`, written
    /// into the front of `scratch`: the squared distances, then the vectorised factor
    /// loop over them. Every index of `chunk` must be below `to.len()` (asserted by the
    /// caller, [`Self::for_each_active_pair`]).
    #[inline(always)]
    fn gradient_factors<'s>(
        &self,
        chunk: &[u32],
        xi: &VecD<D>,
        to: &[VecD<D>],
        scratch: &'s mut [std::mem::MaybeUninit<Real>; FACTOR_SCRATCH],
    ) -> &'s [Real] {
        let out = &mut scratch[..chunk.len()];
        for (f, &j) in out.iter_mut().zip(chunk) {
            // SAFETY: j < to.len() (the caller's assertion).
            f.write((xi - unsafe { gather(to, j as usize) }).norm_squared());
        }
        // SAFETY: all chunk.len() elements were written.
        let factors =
            unsafe { std::slice::from_raw_parts_mut(out.as_mut_ptr() as *mut Real, out.len()) };
        // The pairs lie inside the support (the partition put them there).
        crate::neighbors::simd::factors_from_squared_distances(factors, &self.kernel);
        factors
    }

    /// The kernel, the neighbours' positions and their volumes for the 3D pair sums
    /// (`pair_sums`): of the sediment neighbours, or with `walls` of the wall ones.
    #[inline(always)]
    fn pair_geometry(&self, walls: bool) -> crate::pair_sums::PairGeometry<'_> {
        use crate::pair_sums::{PairGeometry, Volumes};
        if walls {
            PairGeometry {
                kernel: &self.kernel,
                position: crate::math::flat(&self.walls.position),
                volume: Volumes::All(self.config.particle_spacing.powi(D as i32)),
            }
        } else {
            PairGeometry {
                kernel: &self.kernel,
                position: crate::math::flat(&self.sediment.position),
                volume: Volumes::Each(&self.volume),
            }
        }
    }

    /// Checks that the per-particle data a pair loop reads by neighbour index without
    /// bounds checks covers every index of the sediment-sediment list (`sediment`) and
    /// of the sediment-wall list (`walls`): one check a particle instead of several a
    /// pair.
    #[inline(always)]
    fn check_gather_lengths(&self, sediment: &[usize], walls: &[usize]) {
        let n = self.neighbors.sediment_sediment.targets();
        let w = self.neighbors.sediment_wall.targets();
        assert!(
            sediment.iter().all(|&len| len >= n) && walls.iter().all(|&len| len >= w),
            "per-particle data shorter than the neighbour lists"
        );
    }

    /// Calls `visit(image, j, grad_i W_ij')` for the image neighbours `j'` of sediment
    /// particle `i` inside the support (none without symmetry planes).
    #[inline(always)]
    fn for_each_image_pair(&self, i: usize, mut visit: impl FnMut(&Image<D>, usize, VecD<D>)) {
        let x = &self.sediment.position;
        let xi = x[i];
        for (image, list) in self.images.iter().zip(&self.neighbors.sediment_image) {
            for &j in list.of(i) {
                let xij = xi - image.point(&x[j as usize]);
                let r2 = xij.norm_squared();
                if r2 < self.support2 {
                    visit(
                        image,
                        j as usize,
                        xij * self.kernel.gradient_factor(r2.sqrt()),
                    );
                }
            }
        }
    }

    /// Calls `visit(image, index)` with the in-support image neighbours `index` of
    /// sediment particle `i` for each image that has some (3D: the start-of-step
    /// partition of the image lists, at `preimage(x_i)`).
    #[inline(always)]
    fn for_each_image_group(&self, i: usize, mut visit: impl FnMut(&Image<D>, &[u32])) {
        let lists = &self.neighbors.sediment_image;
        for ((image, list), pairs) in self.images.iter().zip(lists).zip(&self.image_pairs) {
            let index = pairs.of(list, i);
            if !index.is_empty() {
                visit(image, index);
            }
        }
    }

    /// Shepard normalisation of each wall and its mirrored displacement
    /// `du_w = 2 du_wall - sum_s V_s du_s W~_ws` (physics.md, "Walls").
    fn wall_shepard_and_displacement(&mut self, group_du: &[VecD<D>]) {
        let w = &mut self.walls;
        shepard_and_displacement(
            &self.kernel,
            &self.sediment.position,
            &self.volume,
            &self.displacement,
            &self.neighbors.wall_sediment,
            (&self.images, &self.neighbors.wall_image),
            (&w.position, &w.group, group_du),
            (&mut w.shepard, &mut w.mirrored_displacement),
        );
    }

    /// Wall stress (point 6): `P_w = sum_s V_s [P_s + rho_s ((g - a_w).(x_s - x_w)) 1] W~_ws`.
    fn wall_stress(&mut self, group_acc: &[VecD<D>], t: Real) {
        let kernel = self.kernel;
        let g = self.gravity_at(t);
        let sed = &self.sediment;
        let volume = &self.volume;
        let lists = &self.neighbors.wall_sediment;
        let (images, image_lists) = (&self.images, &self.neighbors.wall_image);
        let w = &mut self.walls;
        let (pos, shep, group) = (&w.position, &w.shepard, &w.group);
        w.piola_stress
            .par_iter_mut()
            .enumerate()
            .with_min_len(crate::parallel::HEAVY)
            .for_each(|(k, pw)| {
                *pw = MatD::<D>::zeros();
                if shep[k] == 0.0 {
                    return;
                }
                let xw = pos[k];
                let body = g - group_acc[group[k] as usize];
                let mut sum = MatD::<D>::zeros();
                let mut hydro = 0.0;
                for &s in lists.of(k) {
                    let s = s as usize;
                    let r = sed.position[s] - xw;
                    let wk = kernel.value(r.norm());
                    if wk > 0.0 {
                        let vw = volume[s] * wk;
                        sum += sed.piola_stress[s] * vw;
                        hydro += sed.density[s] * body.dot(&r) * vw;
                    }
                }
                for (image, list) in images.iter().zip(image_lists) {
                    for &s in list.of(k) {
                        let s = s as usize;
                        let r = image.point(&sed.position[s]) - xw;
                        let wk = kernel.value(r.norm());
                        if wk > 0.0 {
                            let vw = volume[s] * wk;
                            sum += image.tensor(&sed.piola_stress[s]) * vw;
                            hydro += sed.density[s] * body.dot(&r) * vw;
                        }
                    }
                }
                *pw = (sum + MatD::<D>::identity() * hydro) * shep[k];
            });
    }

    /// Accelerations (point 7, Eq. 25) at the start-of-step positions and densities:
    /// `a_i = sum_j V_j (P_i + P_j) . grad W_ij / rho_i + g` (`m_j / rho_j = V_j`).
    fn accelerations(&mut self, t: Real) -> Result<()> {
        let g = self.gravity_at(t);
        let groups = self.motions.len().max(1);
        let mut acc = std::mem::take(&mut self.sediment.acceleration);
        let mut status = std::mem::take(&mut self.status);
        let mut wall_force = std::mem::take(&mut self.wall_force);
        wall_force.resize(acc.len() * groups, VecD::<D>::zeros());
        let this = &*self;
        let wide = wide_pair_loops();
        let first_bad = acc
            .par_iter_mut()
            .zip(status.par_iter_mut())
            .zip(wall_force.par_chunks_mut(groups))
            .enumerate()
            .with_min_len(crate::parallel::HEAVY)
            .map(|(i, ((a, st), forces))| {
                *a = this.acceleration_of_dispatched(wide, i, forces) + g;
                if a.iter().all(|x| x.is_finite()) {
                    NONE
                } else {
                    *st = STATUS_ACCELERATION;
                    this.insertion_index[i] as usize
                }
            })
            .reduce(|| NONE, usize::min);
        self.sediment.acceleration = acc;
        self.status = status;
        self.wall_force = wall_force;
        self.check_status(first_bad)
    }

    /// `sum_j V_j (P_i + P_j) . grad W_ij / rho_i` over sediment, wall and image
    /// neighbours; the wall terms, as forces on particle i (`m_i` times them), are also
    /// written into `wall_force` by wall group. `STORED`: the partition stored the
    /// sediment and wall pairs' kernel-gradient factors (3D; 2D always reads them).
    #[inline(always)]
    fn acceleration_of<const STORED: bool>(
        &self,
        wide: bool,
        i: usize,
        wall_force: &mut [VecD<D>],
    ) -> VecD<D> {
        let sed = &self.sediment;
        let volume = &self.volume;
        let wall_p = &self.walls.piola_stress;
        let pi = sed.piola_stress[i];
        let mut sum = VecD::<D>::zeros();
        self.check_gather_lengths(
            &[sed.piola_stress.len(), volume.len(), sed.position.len()],
            &[
                wall_p.len(),
                self.walls.group.len(),
                self.walls.position.len(),
            ],
        );
        wall_force.fill(VecD::<D>::zeros());
        if D == 3 {
            // Four pairs at a time, the kernel gradients in the same loop (`pair_sums`):
            // another order of the same terms. The walls too where they form one group
            // (their terms are then that group's force).
            let xi = std::array::from_fn(|a| sed.position[i][a]);
            let pi = std::array::from_fn(|c| pi.as_slice()[c]);
            let n = &self.neighbors;
            let sediment_pairs =
                self.pairs_3d::<STORED>(&self.sediment_pairs, &n.sediment_sediment, i);
            let wall_pairs = self.pairs_3d::<STORED>(&self.wall_pairs, &n.sediment_wall, i);
            // SAFETY (each call of `momentum_3d`): every index is below its list's targets, and
            // so below the lengths checked above (check_gather_lengths), as is i (an image
            // list indexes the sediment); the pairs lie inside the support at `xi` (the
            // start-of-step partition put them there, at the preimage for an image); the
            // stored factors are one a pair; `wide` only with AVX2.
            let part = unsafe {
                self.momentum_3d(
                    wide,
                    (xi, pi),
                    sediment_pairs,
                    false,
                    crate::math::flat(&sed.piola_stress),
                )
            };
            for a in 0..D {
                sum[a] = part[a];
            }
            if wall_force.len() == 1 {
                let part = unsafe {
                    self.momentum_3d(wide, (xi, pi), wall_pairs, true, crate::math::flat(wall_p))
                };
                for a in 0..D {
                    sum[a] += part[a];
                    wall_force[0][a] = part[a];
                }
            } else {
                self.add_wall_momentum(i, &mut sum, wall_force);
            }
            // The image pairs through the same sums: with `g = S g'` (see
            // `deformation_sums`), `(P_i + S P_j S) g = S (P_j g' + S P_i S g')`.
            self.for_each_image_group(i, |image, index| {
                let y = image.preimage(&sed.position[i]);
                let pi = image.tensor(&sed.piola_stress[i]);
                let part = unsafe {
                    self.momentum_3d(
                        wide,
                        (
                            std::array::from_fn(|a| y[a]),
                            std::array::from_fn(|c| pi.as_slice()[c]),
                        ),
                        Pairs::computed(index),
                        false,
                        crate::math::flat(&sed.piola_stress),
                    )
                };
                sum += image.vector(&VecD::<D>::from_column_slice(&part));
            });
        } else {
            // 2D (which always stores its factors): one pair's tensor in the lanes of a
            // register (`pair_sums_2d`), the same operations as the pair-by-pair
            // `(P_i + P_j) (((x_i - x_j) F_ij) V_j)`, bit for bit.
            let xi = &sed.position[i];
            // SAFETY: every index is below the list's targets, and so below the lengths
            // checked above; one stored factor a pair; `wide` only with AVX2.
            let part = unsafe {
                crate::pair_sums_2d::momentum(
                    wide,
                    std::array::from_fn(|a| xi[a]),
                    std::array::from_fn(|c| pi.as_slice()[c]),
                    self.planar_pairs(i),
                    crate::math::flat(&sed.piola_stress),
                )
            };
            for a in 0..D {
                sum[a] = part[a];
            }
            self.add_wall_momentum(i, &mut sum, wall_force);
            self.for_each_image_pair(i, |image, j, gw| {
                sum += (pi + image.tensor(&sed.piola_stress[j])) * (gw * volume[j]);
            });
        }
        let to_force = sed.mass[i] / sed.density[i];
        for f in wall_force.iter_mut() {
            *f *= to_force;
        }
        let (alpha, beta) = self.config.artificial_viscosity;
        let mut a = sum / sed.density[i];
        if alpha > 0.0 || beta > 0.0 {
            a += self.viscous_acceleration(i, alpha, beta, wall_force);
        }
        if self.config.wall_contact > 0.0 {
            a += self.wall_contact_acceleration(i, wall_force);
        }
        a
    }

    /// The wall contact's spring constant for sediment particle `i` (N/m; N/m per m
    /// in plane strain): `kappa E dx^(D-2)` ([`Config::wall_contact`]).
    #[inline]
    fn wall_contact_stiffness(&self, i: usize) -> Real {
        let material = &self.materials[self.sediment.material[i] as usize];
        self.config.wall_contact
            * material.params().youngs_modulus
            * self.config.particle_spacing.powi(D as i32 - 2)
    }

    /// The wall particles inside the wall contact's range `r_c` of sediment particle `i`,
    /// as [`Self::walls_within`] gives them, with the overlap `r_c - r`.
    #[inline]
    fn wall_contacts(&self, i: usize) -> impl Iterator<Item = (usize, VecD<D>, Real, Real)> + '_ {
        let range = WALL_CONTACT_FRACTION * self.kernel.support_radius();
        self.walls_within(i, range)
            .map(move |(w, xiw, r)| (w, xiw, r, range - r))
    }

    /// The wall contact's acceleration of sediment particle `i` ([`Config::wall_contact`]);
    /// its forces are added to `wall_force` by wall group.
    #[inline(never)]
    fn wall_contact_acceleration(&self, i: usize, wall_force: &mut [VecD<D>]) -> VecD<D> {
        let k = self.wall_contact_stiffness(i);
        let mut force = VecD::<D>::zeros();
        for (w, xiw, r, overlap) in self.wall_contacts(i) {
            // A sediment particle exactly on a wall particle has no direction to be
            // pushed in; it is reported by the inside-wall count.
            if r > 0.0 {
                let f = xiw * (k * overlap / r);
                force += f;
                wall_force[self.walls.group[w] as usize] += f;
            }
        }
        force / self.sediment.mass[i]
    }

    /// The energy stored in the wall contact's springs, `sum k (r_c - r)^2 / 2` over the
    /// sediment–wall pairs in contact (J; J/m in 2D; 0 without [`Config::wall_contact`]).
    /// It belongs to the total energy with the elastic energy. Builds the neighbour
    /// lists if no step has yet.
    pub fn contact_energy(&mut self) -> Result<Real> {
        if self.config.wall_contact <= 0.0 {
            return Ok(0.0);
        }
        self.prepare()?;
        let mut energy = 0.0;
        for i in 0..self.sediment.len() {
            let k = self.wall_contact_stiffness(i);
            for (_, _, _, overlap) in self.wall_contacts(i) {
                energy += 0.5 * k * overlap * overlap;
            }
        }
        Ok(energy)
    }

    /// [`crate::pair_sums::momentum`] of the particle at `xi` with stress `pi` over its
    /// sediment neighbours `pairs`, or with `walls` its wall ones (their stresses in
    /// `piola`).
    ///
    /// # Safety
    /// As [`crate::pair_sums::momentum`].
    #[inline(always)]
    unsafe fn momentum_3d(
        &self,
        wide: bool,
        (xi, pi): ([Real; 3], [Real; 9]),
        pairs: Pairs<'_>,
        walls: bool,
        piola: &[Real],
    ) -> [Real; 3] {
        // SAFETY: as the caller promised.
        unsafe { crate::pair_sums::momentum(wide, xi, pi, pairs, self.pair_geometry(walls), piola) }
    }

    /// [`crate::pair_sums::deformation`] of the particle at `xi` with displacement `dui`
    /// over its sediment neighbours `pairs`, or with `walls` its wall ones (their
    /// displacements in `displacement`).
    ///
    /// # Safety
    /// As [`crate::pair_sums::deformation`].
    #[inline(always)]
    unsafe fn deformation_3d(
        &self,
        wide: bool,
        (xi, dui): ([Real; 3], [Real; 3]),
        pairs: Pairs<'_>,
        walls: bool,
        displacement: &[Real],
    ) -> [Real; 9] {
        // SAFETY: as the caller promised.
        unsafe {
            crate::pair_sums::deformation(
                wide,
                xi,
                dui,
                pairs,
                self.pair_geometry(walls),
                displacement,
            )
        }
    }

    /// The in-support pairs of particle `i` in `list` (partitioned by `pairs`) for the
    /// 3D pair sums, with their factors if `STORED`.
    #[inline(always)]
    fn pairs_3d<'a, const STORED: bool>(
        &'a self,
        pairs: &'a ActivePairs<D>,
        list: &'a crate::neighbors::NeighborList,
        i: usize,
    ) -> Pairs<'a> {
        if STORED {
            let (index, factor) = pairs.with_factors(list, i);
            Pairs::stored(index, factor)
        } else {
            Pairs::computed(pairs.of(list, i))
        }
    }

    /// Adds the wall terms of [`Self::acceleration_of`] to `sum`, pair by pair, and each
    /// to its wall group's entry of `wall_force` (zeroed by the caller).
    #[inline(always)]
    fn add_wall_momentum(&self, i: usize, sum: &mut VecD<D>, wall_force: &mut [VecD<D>]) {
        let pi = self.sediment.piola_stress[i];
        let wall_p = &self.walls.piola_stress;
        let wall_volume = self.config.particle_spacing.powi(D as i32);
        self.for_each_wall_pair(i, |w, gw| {
            // SAFETY: w < the list's targets (checked by the caller against these lengths).
            let (pw, group) = unsafe { (gather(wall_p, w), gather(&self.walls.group, w)) };
            let term = (pi + pw) * (gw * wall_volume);
            *sum += term;
            wall_force[group as usize] += term;
        });
    }

    /// [`Self::acceleration_of`], in its AVX2 copy when `wide` ([`wide_pair_loops`]).
    #[inline(always)]
    fn acceleration_of_dispatched(
        &self,
        wide: bool,
        i: usize,
        wall_force: &mut [VecD<D>],
    ) -> VecD<D> {
        let stored = self.cache_gradients();
        #[cfg(target_arch = "x86_64")]
        if wide {
            // SAFETY: `wide` is `wide_pair_loops()`, which checked that the processor
            // has AVX2.
            return unsafe {
                if stored {
                    self.acceleration_of_avx2::<true>(i, wall_force)
                } else {
                    self.acceleration_of_avx2::<false>(i, wall_force)
                }
            };
        }
        if stored {
            self.acceleration_of::<true>(wide, i, wall_force)
        } else {
            self.acceleration_of::<false>(wide, i, wall_force)
        }
    }

    /// [`Self::acceleration_of`] compiled for AVX2 (not FMA): the same result bit for bit.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn acceleration_of_avx2<const STORED: bool>(
        &self,
        i: usize,
        wall_force: &mut [VecD<D>],
    ) -> VecD<D> {
        self.acceleration_of::<STORED>(true, i, wall_force)
    }

    /// Monaghan artificial viscosity `-sum_j m_j Pi_ij grad W_ij` (off by default). Walls
    /// take part with their mirrored velocity and the sediment's density; their viscous
    /// forces on particle i are added to `wall_force` by wall group, so that the wall
    /// force is the whole of what the walls exert.
    #[inline(always)]
    fn viscous_acceleration(
        &self,
        i: usize,
        alpha: Real,
        beta: Real,
        wall_force: &mut [VecD<D>],
    ) -> VecD<D> {
        let sed = &self.sediment;
        let h = self.config.smoothing_length;
        let c = self.wave_speed;
        let eps = 0.01 * h * h;
        let (xi, vi, rho_i) = (sed.position[i], sed.velocity[i], sed.density[i]);
        let pi_ij = |xij: VecD<D>, vij: VecD<D>, rho_bar: Real| {
            let vr = vij.dot(&xij);
            if vr >= 0.0 {
                return 0.0;
            }
            let mu = h * vr / (xij.norm_squared() + eps);
            (-alpha * c * mu + beta * mu * mu) / rho_bar
        };
        let mut a = VecD::<D>::zeros();
        self.for_each_sediment_pair(i, |j, gw| {
            let p = pi_ij(
                xi - sed.position[j],
                vi - sed.velocity[j],
                0.5 * (rho_i + sed.density[j]),
            );
            a -= gw * (sed.mass[j] * p);
        });
        let wall_mass = rho_i * self.config.particle_spacing.powi(D as i32);
        let inv_dt = if self.dt > 0.0 { 1.0 / self.dt } else { 0.0 };
        let mass_i = sed.mass[i];
        self.for_each_wall_pair(i, |w, gw| {
            let vw = self.walls.mirrored_displacement[w] * inv_dt;
            let p = pi_ij(xi - self.walls.position[w], vi - vw, rho_i);
            let term = gw * (wall_mass * p);
            a -= term;
            wall_force[self.walls.group[w] as usize] -= term * mass_i;
        });
        self.for_each_image_pair(i, |image, j, gw| {
            let xj = image.point(&sed.position[j]);
            let vj = image.vector(&sed.velocity[j]);
            let p = pi_ij(xi - xj, vi - vj, 0.5 * (rho_i + sed.density[j]));
            a -= gw * (sed.mass[j] * p);
        });
        a
    }

    /// The error of the first failed particle of a pass (`first_bad`, its insertion
    /// index; [`NONE`] if none).
    fn check_status(&self, first_bad: usize) -> Result<()> {
        if first_bad != NONE {
            let i = self.slot[first_bad] as usize;
            let quantity = match self.status[i] {
                STATUS_DEFORMATION => {
                    "the deformation gradient is inverted or non-finite (det f <= 0 or NaN), or be is not positive definite"
                }
                STATUS_STRESS => "the stress or the density is not finite",
                _ => "the acceleration is not finite",
            };
            let s = &self.sediment;
            let ratio = s.density[i] / s.reference_density[i];
            let x: Vec<String> = s.position[i].iter().map(|c| format!("{c:.4}")).collect();
            let mut detail = format!(
                "; at the step's start at ({}) m, density {ratio:.3} rho_0",
                x.join(", ")
            );
            if ratio < DILATED_DENSITY_RATIO && self.config.min_density_ratio == 0.0 {
                detail += &format!(
                    ": a particle dilated this far (repeated returns to the apex) weighs \
                     {:.0} times its reference volume in its neighbours' sums; \
                     `min_density_ratio` bounds that (docs/stability.md)",
                    1.0 / ratio
                );
            }
            return Err(SphError::NonFinite {
                step: self.step_count,
                particle: first_bad,
                quantity,
                detail,
            });
        }
        Ok(())
    }

    /// Relative deformation gradients `f_i = 1 + sum_j V_j (du_j - du_i) (x) grad W_ij`
    /// (Eq. 24) for the sediment displacements in `self.displacement` and the walls'
    /// mirrored displacements, at the current positions.
    /// `STORED` as in [`Self::acceleration_of`].
    #[inline(always)]
    fn deformation_gradient_of<const STORED: bool>(&self, wide: bool, i: usize) -> Mat3 {
        // The correction's test is taken out of the pair loops (as a constant of two
        // copies of them), which the compiler does not do on its own.
        if self.config.gradient_correction {
            let (grad, moment) = self.deformation_sums::<true, STORED>(wide, i);
            // Corrected gradient M^-T grad W: exact for linear fields where the
            // neighbourhood spans the space; elsewhere the plain sum (see
            // CORRECTION_MIN_SINGULAR_VALUE).
            let embedded = Mat3::from_fn(|a, b| {
                if a < D && b < D {
                    moment[(a, b)]
                } else if a == b {
                    1.0
                } else {
                    0.0
                }
            });
            let well_posed = embedded.singular_values().min() >= CORRECTION_MIN_SINGULAR_VALUE;
            match moment.try_inverse() {
                Some(inv) if well_posed => padded(&(grad * inv)),
                _ => padded(&grad),
            }
        } else {
            padded(&self.deformation_sums::<false, STORED>(wide, i).0)
        }
    }

    /// [`Self::deformation_gradient_of`], in its AVX2 copy when `wide`
    /// ([`wide_pair_loops`]).
    #[inline(always)]
    fn deformation_gradient_dispatched(&self, wide: bool, i: usize) -> Mat3 {
        let stored = self.cache_gradients();
        #[cfg(target_arch = "x86_64")]
        if wide {
            // SAFETY: `wide` is `wide_pair_loops()`, which checked that the processor
            // has AVX2.
            return unsafe {
                if stored {
                    self.deformation_gradient_avx2::<true>(i)
                } else {
                    self.deformation_gradient_avx2::<false>(i)
                }
            };
        }
        if stored {
            self.deformation_gradient_of::<true>(wide, i)
        } else {
            self.deformation_gradient_of::<false>(wide, i)
        }
    }

    /// [`Self::deformation_gradient_of`] compiled for AVX2 (not FMA): the same result bit
    /// for bit.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn deformation_gradient_avx2<const STORED: bool>(&self, i: usize) -> Mat3 {
        self.deformation_gradient_of::<STORED>(true, i)
    }

    /// `sum_j V_j (du_j - du_i) (x) grad W_ij` and, with `CORRECT`, the moment
    /// `sum_j V_j (x_j - x_i) (x) grad W_ij`, over sediment, wall and image neighbours.
    /// `STORED` as in [`Self::acceleration_of`].
    #[inline(always)]
    fn deformation_sums<const CORRECT: bool, const STORED: bool>(
        &self,
        wide: bool,
        i: usize,
    ) -> (MatD<D>, MatD<D>) {
        let sed = &self.sediment;
        let walls = &self.walls;
        let du = &self.displacement;
        let volume = &self.volume;
        let wall_volume = self.config.particle_spacing.powi(D as i32);
        let xi = sed.position[i];
        let dui = du[i];
        let mut grad = MatD::<D>::zeros();
        let mut moment = MatD::<D>::zeros();
        self.check_gather_lengths(
            &[volume.len(), du.len(), sed.position.len()],
            &[walls.mirrored_displacement.len(), walls.position.len()],
        );
        if D == 3 && !CORRECT {
            // Four pairs at a time, the kernel gradients in the same loop (`pair_sums`):
            // another order of the same terms.
            let n = &self.neighbors;
            let sediment_pairs =
                self.pairs_3d::<STORED>(&self.sediment_pairs, &n.sediment_sediment, i);
            let wall_pairs = self.pairs_3d::<STORED>(&self.wall_pairs, &n.sediment_wall, i);
            let (x3, du3) = (
                std::array::from_fn(|a| xi[a]),
                std::array::from_fn(|a| dui[a]),
            );
            // SAFETY (each call of `deformation_3d`): every index is below its list's
            // targets, and so below the lengths checked above (check_gather_lengths), as
            // is i (an image list indexes the sediment); the pairs lie inside the support
            // at `xi` (the start-of-step partition put them there, at the preimage for an
            // image); the stored factors are one a pair; `wide` only with AVX2.
            let sediment = unsafe {
                self.deformation_3d(
                    wide,
                    (x3, du3),
                    sediment_pairs,
                    false,
                    crate::math::flat(du),
                )
            };
            let wall = unsafe {
                self.deformation_3d(
                    wide,
                    (x3, du3),
                    wall_pairs,
                    true,
                    crate::math::flat(&walls.mirrored_displacement),
                )
            };
            for (c, g) in grad.as_mut_slice().iter_mut().enumerate() {
                *g = sediment[c] + wall[c];
            }
            // The image pairs through the same sums: with `d' = preimage(x_i) - x_j = S
            // d` and `g = S g'`, `(S du_j - du_i) (x) g = S ((du_j - S du_i) (x) g') S`.
            self.for_each_image_group(i, |image, index| {
                let y = image.preimage(&xi);
                let dy = image.vector(&dui);
                let part = unsafe {
                    self.deformation_3d(
                        wide,
                        (
                            std::array::from_fn(|a| y[a]),
                            std::array::from_fn(|a| dy[a]),
                        ),
                        Pairs::computed(index),
                        false,
                        crate::math::flat(du),
                    )
                };
                grad += image.tensor(&MatD::<D>::from_column_slice(&part));
            });
        } else {
            if D == 2 && STORED && !CORRECT {
                // 2D (which always stores its factors) without the correction: as in
                // `acceleration_of`, the same operations as the closure below.
                let part = unsafe {
                    // SAFETY: every index is below the list's targets, and so below the
                    // lengths checked above; one stored factor a pair; `wide` only with
                    // AVX2.
                    crate::pair_sums_2d::deformation(
                        wide,
                        std::array::from_fn(|a| xi[a]),
                        std::array::from_fn(|a| dui[a]),
                        self.planar_pairs(i),
                        crate::math::flat(du),
                    )
                };
                grad.as_mut_slice().copy_from_slice(&part[..D * D]);
            } else {
                self.for_each_sediment_pair(i, |j, gw| {
                    // SAFETY: j < the list's targets (checked against these lengths above).
                    let (vj, duj) = unsafe { (gather(volume, j), gather(du, j)) };
                    let gw = gw * vj;
                    grad += (duj - dui) * gw.transpose();
                    if CORRECT {
                        moment += (sed.position[j] - xi) * gw.transpose();
                    }
                });
            }
            self.for_each_wall_pair(i, |w, gw| {
                let gw = gw * wall_volume;
                // SAFETY: w < the list's targets (checked against these lengths above).
                let duw = unsafe { gather(&walls.mirrored_displacement, w) };
                grad += (duw - dui) * gw.transpose();
                if CORRECT {
                    moment += (walls.position[w] - xi) * gw.transpose();
                }
            });
            self.for_each_image_pair(i, |image, j, gw| {
                let gw = gw * volume[j];
                grad += (image.vector(&du[j]) - dui) * gw.transpose();
                if CORRECT {
                    moment += (image.point(&sed.position[j]) - xi) * gw.transpose();
                }
            });
        }
        (grad, moment)
    }

    /// The deformation gradients that a displacement field `du` (one per sediment
    /// particle, walls held still and mirrored) would produce at the current positions:
    /// a diagnostic of the discrete operator, not a step.
    pub fn deformation_gradients(&mut self, du: &[VecD<D>]) -> Result<Vec<Mat3>> {
        if du.len() != self.sediment.len() {
            return Err(SphError::InvalidInput(format!(
                "`displacements` must have one row per sediment particle ({}), got {}",
                self.sediment.len(),
                du.len()
            )));
        }
        if self.sediment.is_empty() {
            // The scene's own error ("no sediment"), before the input's.
            self.prepare()?;
        }
        check_positions("displacements", du)?;
        self.prepare()?;
        let pool = self.pool();
        let du = self.in_storage_order(du);
        let saved = std::mem::replace(&mut self.displacement, du);
        let zeros = vec![VecD::<D>::zeros(); self.motions.len()];
        let wide = wide_pair_loops();
        let out = pool.install(|| {
            self.start_of_step_geometry();
            self.wall_shepard_and_displacement(&zeros);
            (0..self.sediment.len())
                .into_par_iter()
                .map(|i| self.deformation_gradient_dispatched(wide, i))
                .collect::<Vec<_>>()
        });
        self.displacement = saved;
        Ok(self.in_insertion_order(&out))
    }

    /// Advances `n` steps. Stops at the first non-finite value with a diagnosis. The
    /// state is then that of the failed step, partly updated (velocities, stresses and
    /// the wall impulses, not yet the positions or the time), and every later call
    /// returns the same error.
    pub fn step(&mut self, n: u64) -> Result<()> {
        if let Some(e) = &self.failed {
            return Err(stopped_earlier(e));
        }
        self.prepare()?;
        let pool = self.pool();
        let result: Result<()> = pool.install(|| {
            for _ in 0..n {
                self.step_once()?;
            }
            Ok(())
        });
        if let Err(e) = &result {
            self.failed = Some(e.clone());
        }
        result
    }

    /// Points 2b–5 of the step: deformation gradient, material update, density and
    /// Piola stress of every sediment particle. `be`, `tau` and the return branch are
    /// updated in place (a particle's update reads only its own `be_n`); the density
    /// goes into the next-state buffer, since the accelerations use the start-of-step
    /// value. After a failed pass the state is that of the failed step.
    fn stress_pass(&mut self) -> Result<BranchTally> {
        let mut out = StressBuffers {
            be: std::mem::take(&mut self.sediment.elastic_left_cauchy_green),
            tau: std::mem::take(&mut self.sediment.kirchhoff_stress),
            branch: std::mem::take(&mut self.sediment.branch),
            rho_next: std::mem::take(&mut self.density_next),
            piola: std::mem::take(&mut self.sediment.piola_stress),
            status: std::mem::take(&mut self.status),
        };
        // The eight-lane updates know the cones, not the Mohr–Coulomb surface: a scene
        // with it takes the per-particle update.
        let tally = if self.materials.iter().any(|m| m.is_mohr_coulomb()) {
            self.general_updates(&mut out)
        } else if D == 2 {
            self.lane_updates(&mut out, planar::update)
        } else {
            self.lane_updates(&mut out, spatial::update)
        };
        let s = &mut self.sediment;
        s.elastic_left_cauchy_green = out.be;
        s.kirchhoff_stress = out.tau;
        s.branch = out.branch;
        s.piola_stress = out.piola;
        self.density_next = out.rho_next;
        self.status = out.status;
        self.check_status(tally.first_bad)?;
        Ok(tally)
    }

    /// The material updates of [`Self::stress_pass`] one particle at a time: the scenes
    /// with a Mohr–Coulomb material.
    fn general_updates(&self, out: &mut StressBuffers<D>) -> BranchTally {
        let wide = wide_pair_loops();
        out.be
            .par_iter_mut()
            .zip(out.tau.par_iter_mut())
            .zip(out.rho_next.par_iter_mut())
            .zip(out.branch.par_iter_mut())
            .zip(out.piola.par_iter_mut())
            .zip(out.status.par_iter_mut())
            .enumerate()
            .map(|(i, (((((be, tau), rho), branch), p), st))| {
                let s = &self.sediment;
                let f = self.deformation_gradient_dispatched(wide, i);
                let mat = &self.materials[s.material[i] as usize];
                match mat.update(&f, &be.to_mat3(), D == 2) {
                    Ok(u) => {
                        *be = SymTensor::from_upper(&u.elastic_left_cauchy_green);
                        *tau = SymTensor::from_upper(&u.kirchhoff_stress);
                        *branch = u.branch;
                        // P = det(f) sigma f^-T = (rho_n / rho_0) tau f^-T, with
                        // f^-T = cof(f) / det(f) (the update has checked det(f) > 0).
                        let (cofactor, det) = cofactors(&f);
                        let scale = s.density[i] / s.reference_density[i] / det;
                        *p = in_plane(&(u.kirchhoff_stress * cofactor * scale));
                        *rho = self.next_density(i, det);
                        *st = if p.iter().all(|x| x.is_finite()) && rho.is_finite() {
                            STATUS_OK
                        } else {
                            STATUS_STRESS
                        };
                    }
                    Err(_) => *st = STATUS_DEFORMATION,
                }
                BranchTally::of(self.insertion_index[i], *branch, *st)
            })
            .reduce(BranchTally::default, BranchTally::merge)
    }

    /// Eq. 26, `rho_{n+1} = rho_n / det f`, held at or above [`Config::min_density_ratio`]
    /// `rho_0` (a NaN stays NaN, for the status check).
    #[inline(always)]
    fn next_density(&self, i: usize, det: Real) -> Real {
        let s = &self.sediment;
        let rho = s.density[i] / det;
        let floor = self.config.min_density_ratio * s.reference_density[i];
        if rho < floor {
            floor
        } else {
            rho
        }
    }

    /// The material updates of [`Self::stress_pass`], [`planar::LANES`] particles at a
    /// time: [`planar::update`] in plane strain, [`spatial::update`] in 3D (vector
    /// instructions where the processor has them), the same arithmetic for every thread
    /// count and instruction set.
    fn lane_updates<I: LaneInput, O: LaneOutput>(
        &self,
        out: &mut StressBuffers<D>,
        update: fn(&I, &mut O),
    ) -> BranchTally {
        const L: usize = planar::LANES;
        let wide = wide_pair_loops();
        out.be
            .par_chunks_mut(L)
            .zip(out.tau.par_chunks_mut(L))
            .zip(out.rho_next.par_chunks_mut(L))
            .zip(out.branch.par_chunks_mut(L))
            .zip(out.piola.par_chunks_mut(L))
            .zip(out.status.par_chunks_mut(L))
            .enumerate()
            .with_min_len((crate::parallel::HEAVY / L).max(1))
            .map(|(chunk, (((((be, tau), rho), branch), p), st))| {
                let s = &self.sediment;
                let base = chunk * L;
                let mut input = I::default();
                for (l, b) in be.iter().enumerate() {
                    let i = base + l;
                    let f = self.deformation_gradient_dispatched(wide, i);
                    let ratio = s.density[i] / s.reference_density[i];
                    input.set_lane(l, &f, b, ratio, &self.materials[s.material[i] as usize]);
                }
                let mut res = O::default();
                update(&input, &mut res);
                let mut tally = BranchTally::default();
                for l in 0..be.len() {
                    let i = base + l;
                    if res.valid(l) {
                        be[l] = res.elastic_left_cauchy_green(l);
                        tau[l] = res.kirchhoff_stress(l);
                        branch[l] = res.branch(l);
                        p[l] = MatD::<D>::from_fn(|r, c| res.piola(r, c, l));
                        rho[l] = self.next_density(i, res.det(l));
                        st[l] = if p[l].iter().all(|x| x.is_finite()) && rho[l].is_finite() {
                            STATUS_OK
                        } else {
                            STATUS_STRESS
                        };
                    } else {
                        st[l] = STATUS_DEFORMATION;
                    }
                    tally = BranchTally::merge(
                        tally,
                        BranchTally::of(self.insertion_index[i], branch[l], st[l]),
                    );
                }
                tally
            })
            .reduce(BranchTally::default, BranchTally::merge)
    }

    /// Runs one pass of the step on the current state without advancing time, for
    /// benchmarks and profiling. The state stays a valid one: [`Pass::DeformationAndStress`]
    /// applies the last step's displacement increment to `be` once more (as a step
    /// would), the other passes only recompute.
    pub fn run_pass(&mut self, pass: Pass) -> Result<()> {
        self.prepare()?;
        let pool = self.pool();
        pool.install(|| match pass {
            Pass::Neighbors => {
                self.rebuild_neighbors();
                self.start_of_step_geometry();
                Ok(())
            }
            Pass::Geometry => {
                self.start_of_step_geometry();
                Ok(())
            }
            Pass::DeformationAndStress => self.stress_pass().map(|_| ()),
            Pass::Momentum => self.accelerations(self.time),
        })
    }

    fn step_once(&mut self) -> Result<()> {
        let dt = self.dt;
        let t = self.time;
        // The wall forces of the last accelerations are those that drive this step's
        // velocity update: their impulse over the step.
        let mut impulse = std::mem::take(&mut self.wall_impulse);
        impulse.resize(self.motions.len(), VecD::<D>::zeros());
        self.add_wall_forces(&mut impulse, dt);
        self.wall_impulse = impulse;
        // The wall groups' displacements and accelerations, in buffers kept between
        // steps (a step allocates nothing).
        let (mut group_du, mut group_acc) = std::mem::take(&mut self.group_scratch);
        self.wall_displacements(t, dt, &mut group_du);
        // The accelerations built in this step drive the next one, from t + dt: the wall
        // acceleration and the gravity ramp are taken there.
        self.wall_accelerations(t + dt, &mut group_acc);
        // 1. Kinematics: v_{n+1} = v_n + dt a_n, du = dt v_{n+1}; with it the volumes, the
        // in-support pairs at the start-of-step positions and (2a) the wall displacement
        // mirrored from the sediment.
        self.start_of_step(Some((dt, &group_du)));
        // 2b–5. Deformation gradient, material update, density, Piola stress.
        let tally = self.stress_pass()?;
        // 6. Wall stress from the new sediment stress.
        self.wall_stress(&group_acc, t + dt);
        self.group_scratch = (group_du, group_acc);
        // 7. Accelerations at the start-of-step positions and densities.
        self.accelerations(t + dt)?;
        // 8. Commit the step and move; the same pass tests the neighbour lists' skin.
        let s = &mut self.sediment;
        std::mem::swap(&mut s.density, &mut self.density_next);
        let mut rebuild = match self.neighbors.sediment_at_build(s.len()) {
            Some(at_build) => {
                let limit2 = self.neighbors.rebuild_distance().powi(2);
                s.position
                    .par_iter_mut()
                    .zip(self.displacement.par_iter())
                    .zip(at_build.par_iter())
                    .with_min_len(crate::parallel::LIGHT)
                    .map(|((x, du), x0)| {
                        *x += du;
                        (*x - x0).norm_squared() > limit2
                    })
                    .reduce(|| false, |a, b| a || b)
            }
            None => {
                s.position
                    .par_iter_mut()
                    .zip(self.displacement.par_iter())
                    .with_min_len(crate::parallel::LIGHT)
                    .for_each(|(x, du)| *x += du);
                true
            }
        };
        let crossed = self.reflect_across_planes();
        self.time = t + dt;
        self.step_count += 1;
        let time = self.time;
        if self.motions.iter().any(|m| !m.is_fixed()) {
            let motions = &self.motions;
            let w = &mut self.walls;
            w.position
                .par_iter_mut()
                .zip(w.initial_position.par_iter())
                .zip(w.group.par_iter())
                .with_min_len(crate::parallel::LIGHT)
                .for_each(|((x, x0), g)| *x = x0 + motions[*g as usize].displacement(time));
            rebuild = rebuild || self.neighbors.walls_moved(&self.walls.position);
        }
        self.diagnostics.apex_returns = tally.apex;
        self.diagnostics.apex_returns_total += tally.apex as u64;
        self.diagnostics.plastic_particles = tally.plastic;
        // A particle reflected across a plane jumps to its image: test it afresh.
        if rebuild
            || (crossed > 0
                && self
                    .neighbors
                    .needs_rebuild(&self.sediment.position, &self.walls.position))
        {
            self.rebuild_neighbors();
        }
        Ok(())
    }

    /// Sets the sediment velocities (m/s), for example an initial perturbation.
    pub fn set_velocities(&mut self, velocities: &[VecD<D>]) -> Result<()> {
        if velocities.len() != self.sediment.len() {
            return Err(SphError::InvalidInput(format!(
                "`velocities` must have one row per sediment particle ({}), got {}",
                self.sediment.len(),
                velocities.len()
            )));
        }
        check_positions("velocities", velocities)?;
        self.sediment.velocity = self.in_storage_order(velocities);
        Ok(())
    }

    /// The force (N; N/m in plane strain) that each wall group exerts on the sediment in
    /// the accelerations of the last step: the wall terms of Eq. 25,
    /// `sum_i sum_{w in group} m_i V_w (P_i + P_w)/rho_i grad W_iw`, at the positions and
    /// densities the step used, plus the walls' artificial-viscosity terms and the wall
    /// contact's springs when those options are on. Its negative is the reaction the
    /// wall carries.
    pub fn wall_forces(&self) -> Vec<VecD<D>> {
        let mut out = vec![VecD::<D>::zeros(); self.motions.len()];
        self.add_wall_forces(&mut out, 1.0);
        out
    }

    /// Adds `scale` times each wall group's force of the last accelerations to `out`
    /// (one entry a group), summed in particle order: independent of the thread count.
    fn add_wall_forces(&self, out: &mut [VecD<D>], scale: Real) {
        let groups = self.motions.len();
        if groups == 0 {
            return;
        }
        for forces in self.wall_force.chunks(groups) {
            for (o, f) in out.iter_mut().zip(forces) {
                *o += f * scale;
            }
        }
    }

    /// The impulse (N s; N s/m in plane strain) that each wall group has given the
    /// sediment over the steps taken: `sum_n dt F_n` of the forces of `wall_forces` that
    /// drove each step's velocity update, summed exactly as the step applies them. With
    /// gravity's `M g t` it is the whole change of the sediment's momentum, to round-off,
    /// in a scene without symmetry planes (a mirror's images exert forces of their own).
    pub fn wall_impulses(&self) -> Vec<VecD<D>> {
        let mut out = self.wall_impulse.clone();
        out.resize(self.motions.len(), VecD::<D>::zeros());
        out
    }

    /// Stored elastic (Hencky) energy `sum V_0 (K eps_v^2 / 2 + mu |dev eps|^2)` of the
    /// sediment, from the principal logarithmic elastic strains of `be` (J; J/m in 2D).
    pub fn elastic_energy(&self) -> Real {
        let s = &self.sediment;
        let plane_strain = D == 2;
        self.pool
            .install(|| {
                (0..s.len())
                    .into_par_iter()
                    .map(|i| {
                        let mat = &self.materials[s.material[i] as usize];
                        let be = &s.elastic_left_cauchy_green[i].to_mat3();
                        let spec = if plane_strain {
                            crate::material::eigen::plane_strain(be)
                        } else {
                            crate::material::eigen::general(be)
                        };
                        let eps = spec.values.map(|l| 0.5 * l.max(Real::MIN_POSITIVE).ln());
                        let ev = eps.sum();
                        let dev2: Real = eps.iter().map(|e| (e - ev / 3.0).powi(2)).sum();
                        let v0 = s.mass[i] / s.reference_density[i];
                        v0 * (0.5 * mat.bulk_modulus() * ev * ev + mat.shear_modulus() * dev2)
                    })
                    .collect::<Vec<Real>>()
            })
            .iter()
            .sum()
    }

    /// Gravitational potential energy `-sum m g . x` of the sediment (J; J/m in 2D),
    /// relative to the origin.
    pub fn potential_energy(&self) -> Real {
        let g = self.config.gravity;
        self.sediment
            .position
            .iter()
            .zip(&self.sediment.mass)
            .map(|(x, m)| -m * g.dot(x))
            .sum()
    }

    /// Shepard average `sum_j V_j W_ij p_j / sum_j V_j W_ij` of the mean stress
    /// `p = tr(sigma)/3` around each sediment particle, itself excluded (Pa): the
    /// neighbourhood value against which a checkerboard stress field shows. In insertion
    /// order.
    pub fn neighbor_mean_stress(&mut self) -> Result<Vec<Real>> {
        self.prepare()?;
        let s = &self.sediment;
        let p: Vec<Real> = (0..s.len())
            .map(|i| s.kirchhoff_stress[i].trace() / 3.0 * s.density[i] / s.reference_density[i])
            .collect();
        let stored: Vec<Real> = self.pool.install(|| {
            (0..s.len())
                .into_par_iter()
                .map(|i| {
                    let (mut num, mut den) = (0.0, 0.0);
                    self.for_each_kernel_weight(i, |j, w| {
                        num += w * p[j];
                        den += w;
                    });
                    if den > 0.0 {
                        num / den
                    } else {
                        p[i]
                    }
                })
                .collect()
        });
        Ok(self.in_insertion_order(&stored))
    }

    /// Kinetic energy `sum m |v|^2 / 2` of the sediment (J; J/m in plane strain).
    pub fn kinetic_energy(&self) -> Real {
        self.sediment
            .velocity
            .iter()
            .zip(&self.sediment.mass)
            .map(|(v, m)| 0.5 * m * v.norm_squared())
            .sum()
    }

    /// Cauchy stress `sigma = tau rho / rho_0` of each sediment particle (Pa), in
    /// insertion order.
    pub fn cauchy_stress(&self) -> Vec<Mat3> {
        let s = &self.sediment;
        self.slot
            .iter()
            .map(|&k| {
                let i = k as usize;
                s.kirchhoff_stress[i].to_mat3() * (s.density[i] / s.reference_density[i])
            })
            .collect()
    }

    /// Sediment kernel sum `sum_j V_j W_ij` (self included) at each sediment particle:
    /// 1 inside the mass, less near a free surface (the deposit criterion of physics.md).
    /// In insertion order.
    pub fn kernel_sum(&mut self) -> Result<Vec<Real>> {
        self.prepare()?;
        let stored = self.pool.install(|| self.stored_kernel_sums());
        Ok(self.in_insertion_order(&stored))
    }

    /// [`Self::kernel_sum`] in storage order, on the pool the caller runs in.
    fn stored_kernel_sums(&self) -> Vec<Real> {
        let s = &self.sediment;
        let w0 = self.kernel.value(0.0);
        (0..s.len())
            .into_par_iter()
            .map(|i| {
                let mut sum = s.volume(i) * w0;
                self.for_each_kernel_weight(i, |_, w| sum += w);
                sum
            })
            .collect()
    }

    /// Calls `visit(j, V_j W_ij)` for the sediment neighbours of `i` and their images
    /// (itself excluded), at the current positions and densities.
    fn for_each_kernel_weight(&self, i: usize, mut visit: impl FnMut(usize, Real)) {
        let s = &self.sediment;
        let k = &self.kernel;
        let xi = s.position[i];
        for &j in self.neighbors.sediment_sediment.of(i) {
            let j = j as usize;
            visit(j, s.volume(j) * k.value((s.position[j] - xi).norm()));
        }
        for (image, list) in self.images.iter().zip(&self.neighbors.sediment_image) {
            for &j in list.of(i) {
                let j = j as usize;
                visit(
                    j,
                    s.volume(j) * k.value((image.point(&s.position[j]) - xi).norm()),
                );
            }
        }
    }

    /// Total momentum `sum m v` of the sediment.
    pub fn momentum(&self) -> VecD<D> {
        self.sediment
            .velocity
            .iter()
            .zip(&self.sediment.mass)
            .map(|(v, m)| v * *m)
            .sum()
    }

    /// The time step in use (s); 0 before the first step.
    pub fn dt(&self) -> Real {
        self.dt
    }
}

/// A permutation `v[k] <- v[order[k]]` as its cycles, to apply in place to many arrays
/// without allocating a copy of each (a large transient copy per array would raise the
/// peak memory of every rebuild). Kept by the simulation and rebuilt into its own
/// buffers at each reordering, so that a rebuild allocates nothing.
#[derive(Debug, Clone, Default)]
struct Cycles {
    /// The cycles one after another, each as the slots it visits from its start.
    slots: Vec<u32>,
    /// `slots[starts[c]..starts[c + 1]]` is cycle `c`.
    starts: Vec<u32>,
    /// Scratch of [`Self::rebuild`]: the slots visited so far.
    seen: Vec<bool>,
}

impl Cycles {
    /// The cycles of `order`, into the buffers of the last call.
    fn rebuild(&mut self, order: &[u32]) {
        let Self {
            slots,
            starts,
            seen,
        } = self;
        seen.clear();
        seen.resize(order.len(), false);
        slots.clear();
        slots.reserve(order.len());
        starts.clear();
        starts.push(0);
        for first in 0..order.len() {
            if seen[first] || order[first] as usize == first {
                continue;
            }
            let mut k = first;
            while !seen[k] {
                seen[k] = true;
                slots.push(k as u32);
                k = order[k] as usize;
            }
            starts.push(slots.len() as u32);
        }
    }

    fn apply<T: Copy>(&self, v: &mut [T]) {
        for c in self.starts.windows(2) {
            let cycle = &self.slots[c[0] as usize..c[1] as usize];
            // Along a cycle each slot takes the value of the next one: v[k] <- v[order[k]].
            let first = v[cycle[0] as usize];
            for w in cycle.windows(2) {
                v[w[0] as usize] = v[w[1] as usize];
            }
            v[cycle[cycle.len() - 1] as usize] = first;
        }
    }
}

/// Shepard normalisation of each wall and its mirrored displacement
/// `du_w = 2 du_wall - sum_s V_s du_s W~_ws` (physics.md, "Walls"), from the sediment's
/// positions, volumes and displacements: the parts it reads and writes passed apart, so
/// that it can run beside loops over other parts of the state.
#[allow(clippy::too_many_arguments)]
fn shepard_and_displacement<const D: usize>(
    kernel: &WendlandC6,
    position: &[VecD<D>],
    volume: &[Real],
    du: &[VecD<D>],
    lists: &crate::neighbors::NeighborList,
    (images, image_lists): (&[Image<D>], &[crate::neighbors::NeighborList]),
    (wall_position, wall_group, group_du): (&[VecD<D>], &[u32], &[VecD<D>]),
    (shepard, mirrored): (&mut [Real], &mut [VecD<D>]),
) {
    shepard
        .par_iter_mut()
        .zip(mirrored.par_iter_mut())
        .enumerate()
        .with_min_len(crate::parallel::HEAVY)
        .for_each(|(k, (shepard, mirrored))| {
            let xw = wall_position[k];
            let mut sum_w = 0.0;
            let mut sum_du = VecD::<D>::zeros();
            for &s in lists.of(k) {
                let s = s as usize;
                let wk = kernel.value((position[s] - xw).norm());
                if wk > 0.0 {
                    let vw = volume[s] * wk;
                    sum_w += vw;
                    sum_du += du[s] * vw;
                }
            }
            for (image, list) in images.iter().zip(image_lists) {
                for &s in list.of(k) {
                    let s = s as usize;
                    let wk = kernel.value((image.point(&position[s]) - xw).norm());
                    if wk > 0.0 {
                        let vw = volume[s] * wk;
                        sum_w += vw;
                        sum_du += image.vector(&du[s]) * vw;
                    }
                }
            }
            let prescribed = group_du[wall_group[k] as usize];
            if sum_w > 0.0 {
                *shepard = 1.0 / sum_w;
                *mirrored = prescribed * 2.0 - sum_du / sum_w;
            } else {
                *shepard = 0.0;
                *mirrored = prescribed;
            }
        });
}

/// The cofactor matrix of `f` (`cof(f) = det(f) f^-T`) and the determinant, from it.
#[inline]
fn cofactors(f: &Mat3) -> (Mat3, Real) {
    let c = Mat3::from_fn(|r, k| {
        let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
        let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
        f[(r1, k1)] * f[(r2, k2)] - f[(r1, k2)] * f[(r2, k1)]
    });
    let det = f[(0, 0)] * c[(0, 0)] + f[(0, 1)] * c[(0, 1)] + f[(0, 2)] * c[(0, 2)];
    (c, det)
}

/// Whether the pair loops of the deformation-gradient and momentum passes take their
/// AVX2 copies ([`crate::neighbors::simd_level`] at AVX2 or above; the AVX2 copies at
/// the AVX-512 level too). The copies are the same source compiled for AVX2 without
/// fused multiply-adds: the same IEEE operations in the same order, so the results are
/// the same bit for bit at every level.
fn wide_pair_loops() -> bool {
    use crate::neighbors::{simd_level, SimdLevel};
    simd_level() >= SimdLevel::Avx2
}

/// The error a step returns after an earlier one went unstable: the same diagnosis,
/// said to be that of the earlier step.
fn stopped_earlier(e: &SphError) -> SphError {
    match e {
        SphError::NonFinite {
            step,
            particle,
            quantity,
            detail,
        } => SphError::NonFinite {
            step: *step,
            particle: *particle,
            quantity,
            detail: format!(
                "{detail}; the run stopped there, and its state (velocities and stresses \
                 partly updated) cannot be stepped on: set the scene up again"
            ),
        },
        other => other.clone(),
    }
}

fn check_positions<const D: usize>(name: &str, positions: &[VecD<D>]) -> Result<()> {
    if positions.is_empty() {
        return Err(SphError::InvalidInput(format!(
            "`{name}` holds no particle: add at least one"
        )));
    }
    if let Some(i) = positions
        .iter()
        .position(|x| !x.iter().all(|c| c.is_finite()))
    {
        return Err(SphError::InvalidInput(format!(
            "`{name}` row {i} has a non-finite coordinate"
        )));
    }
    Ok(())
}

/// `data[j]` without a bounds check, for the pair loops (one check a particle, not one
/// a pair: see `Simulation::check_gather_lengths`).
///
/// # Safety
/// `j` must be below `data.len()`.
#[inline(always)]
unsafe fn gather<T: Copy>(data: &[T], j: usize) -> T {
    debug_assert!(j < data.len());
    // SAFETY: guaranteed by the caller.
    unsafe { *data.get_unchecked(j) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::DruckerPragerMatch;

    /// The seed's sand (cases.md §1) with the plane-strain cone.
    fn sand() -> DruckerPrager {
        crate::material::drucker_prager::tests::sand(
            DruckerPragerMatch::PlaneStrain,
            37.0,
            0.0,
            0.0,
        )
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

    /// A small 3D block of 6 x 6 x 8 particles on a floor, collapsing.
    fn block_3d(threads: usize) -> Simulation<3> {
        block_3d_with(threads, Config::new(0.02))
    }

    /// [`block_3d`] with the settings `config` (spacing 0.02 m).
    fn block_3d_with(threads: usize, config: Config<3>) -> Simulation<3> {
        let dx = config.particle_spacing;
        let grid = |n: [usize; 3], z0: f64| -> Vec<VecD<3>> {
            (0..n[0] * n[1] * n[2])
                .map(|k| {
                    let (a, b, c) = (k % n[0], (k / n[0]) % n[1], k / (n[0] * n[1]));
                    VecD::<3>::new(a as f64 + 0.5, b as f64 + 0.5, c as f64 + 0.5) * dx
                        + VecD::<3>::new(0.0, 0.0, z0)
                })
                .collect()
        };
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
                        out.push(
                            VecD::<3>::new(a as f64 + 0.5, b as f64 + 0.5, c as f64 + 0.5) * dx,
                        );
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

    /// The mirror images' pair sums (the four-lane sums at the preimage of each particle,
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
            runs.push((state_bits(&sim), state_bits(&sim3)));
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
        }
    }

    /// The stored kernel-gradient factors of 3D (`store_kernel_gradients`) are the
    /// factors the pair sums would compute: the same bits with and without them, on
    /// the vector paths and the baseline, for a block on a floor (one wall group: the
    /// four-lane wall sums), the same block beside a second wall group (the pair-by-pair
    /// wall sums) and a quarter block between two mirror planes (image pairs, whose
    /// factors are always computed).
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
                                VecD::<3>::new(-(a as f64) - 0.5, b as f64 + 0.5, c as f64 + 0.5)
                                    * dx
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
        for level in [SimdLevel::Baseline, SimdLevel::Avx2] {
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
        let a = ordered.in_insertion_order(&ordered.sediment.position);
        let b = plain.in_insertion_order(&plain.sediment.position);
        // Sums in another order differ by round-off (1e-16 relative) that the collapse
        // amplifies; 1e-9 m is 5e-8 of the spacing.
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
}
