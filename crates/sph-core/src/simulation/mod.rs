//! The simulation: scene set-up, the updated-Lagrangian time step, health checks.
//!
//! One step follows physics.md's eight points (Eqs. 20–29 of the seed paper, corrected):
//! semi-implicit Euler kinematics, the relative deformation gradient over sediment and
//! wall neighbours (walls carry the mirrored Shepard average of the sediment
//! displacement), the material update, the density, the first Piola–Kirchhoff stress,
//! the wall stress with the isotropic gravity correction, the accelerations, and the
//! neighbour update. Every pass is a per-particle gather over fixed neighbour lists, so
//! results are bit-identical for any number of threads.
//!
//! This file holds the configuration, the state, the set-up and the time step's size.
//! The step's parts are in the submodules: `step` (the passes in order, the move, the
//! stop of an unstable run), `pairs` (the start of the step and the pair iterators the
//! passes share), `stress` (deformation gradient, material update, density, Piola
//! stress), `walls`, `momentum` (the accelerations), `storage` (the neighbour rebuild
//! and the cell order), `prepare` (the checks and first accelerations before the first
//! step) and `measures`.

use crate::boundary::WallMotion;
use crate::error::{check, Result, SphError};
use crate::kernel::{Kernel, WendlandC6};
use crate::material::{planar, spatial, DruckerPrager, LaneInput, LaneOutput, ReturnBranch};
use crate::math::{Mat3, MatD, Real, SymTensor, Vec3, VecD};
use crate::neighbors::{ActivePairs, SceneNeighbors, SimdLevel};
use crate::pair_sums::Pairs;
use crate::particles::{Sediment, Walls};
use crate::symmetry::{self, Image, SymmetryPlane};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;

mod measures;
mod momentum;
mod pairs;
mod prepare;
mod step;
mod storage;
mod stress;
mod walls;

use pairs::gather;
use storage::Cycles;
use walls::shepard_and_displacement;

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

/// The most sediment (or wall) particles one cell of side `particle_spacing` may hold
/// at the start, per axis: `4^D` in all, where a lattice of that spacing puts one (a
/// hexagonal packing and a flow's positions two or three). Checked before the neighbour
/// lists are built, against positions in other units than the spacing.
pub const MAX_START_CELL_COUNT: usize = 4;

/// The factor `1 / sqrt(1 + alpha^2)` by which the artificial viscosity's `alpha` lowers
/// the safe time step. The viscosity lowers the stable one: the a = 2 half column and the
/// 45-degree flume at dx = 0.02 m, 400 steps from the start, stay stable up to CFL
/// numbers of 1.36 and 1.41 without it, 1.22 at `alpha = 0.5`, 1.06 at 1, 0.67 at 2,
/// 0.33 at 4 and 0.16 at 8 (the lower of the two cases; about `1.3 / alpha` for a strong
/// viscosity), and the factor keeps [`MAX_SAFE_CFL`] times it within half of those
/// (docs/stability.md). The quadratic `beta` term grows with the flow's velocity
/// differences and is not in the factor (at `alpha = 1`, `beta = 2` did not move the
/// limit from the start).
pub fn viscous_time_step_factor(alpha: Real) -> Real {
    1.0 / (1.0 + alpha * alpha).sqrt()
}

/// The largest coefficients of the artificial viscosity, `alpha` and `beta`: twelve
/// times the strongest measured (8, docs/stability.md). There the safe time step
/// (`1 / sqrt(1 + alpha^2)` of the plain one) is a hundredth of it.
pub const MAX_VISCOSITY: Real = 100.0;

/// The largest CFL number `alpha` a simulation accepts at all, with `allow_large_dt`.
pub const MAX_CFL: Real = 3.0;

/// The range of `particle_spacing` (m): a micrometre to ten kilometres. Far outside
/// it the masses `rho_0 dx^D` and the kernel's `1 / h^D` leave the floating-point range.
pub const MIN_PARTICLE_SPACING: Real = 1e-6;
/// See [`MIN_PARTICLE_SPACING`].
pub const MAX_PARTICLE_SPACING: Real = 1e4;
/// The largest coordinate accepted, in particle spacings: 2^40 (about 1.1e12), where a
/// position still resolves 1/4096 of a spacing (a double carries 52 bits of fraction).
/// Farther out, neighbours' distances lose their digits: a lattice at 1e15 spacings
/// reads as coinciding particles.
pub const MAX_COORDINATE_SPACINGS: Real = 1_099_511_627_776.0;
/// The largest gravity accepted (m/s^2): a centrifuge's is some 1e3.
pub const MAX_GRAVITY: Real = 1e6;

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
    /// A fixed time step (s) instead of the CFL rule; checked against the CFL limit
    /// (the safe one unless `allow_large_dt`, and [`MAX_CFL`] `h / c_v` always) before
    /// the first step.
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
    /// box of the scene grown on every side by its largest extent, and by at least four
    /// support radii.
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
    /// dx`, for a step about 1.1x faster where the processor has AVX2 only, and about
    /// 0.75x as fast where it has AVX-512, whose pair sums compute the factors eight at a
    /// time (docs/performance.md). The results are the same bit for bit either way. 2D
    /// always stores them. `false` (default) keeps a 3D scene within about 1.4 KiB a
    /// particle.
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
            (MIN_PARTICLE_SPACING..=MAX_PARTICLE_SPACING).contains(&self.particle_spacing),
            // The bounds, spelled out for the message.
            "in [1e-6, 1e4] (m): a micrometre to ten kilometres",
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
        let g = self.gravity.norm();
        check(
            "gravity",
            g,
            g <= MAX_GRAVITY,
            "a vector of length at most 1e6 (m/s^2)",
        )?;
        if let Some(dt) = self.dt {
            check("dt", dt, dt > 0.0, "> 0 (s)")?;
        }
        let (alpha, beta) = self.artificial_viscosity;
        // MAX_VISCOSITY, spelled out for the messages.
        check(
            "artificial_viscosity alpha",
            alpha,
            (0.0..=MAX_VISCOSITY).contains(&alpha),
            "in [0, 100] (the safe time step falls as 1 / sqrt(1 + alpha^2))",
        )?;
        check(
            "artificial_viscosity beta",
            beta,
            (0.0..=MAX_VISCOSITY).contains(&beta),
            "in [0, 100]",
        )?;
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
    /// The wall particles that list sediment (or its images) at the last neighbour
    /// rebuild, in order: only they can touch sediment until the next one, so the wall
    /// passes update only them ([`Self::mark_active_walls`]).
    active_walls: Vec<u32>,
    /// The walls the last rebuild took out of [`Self::active_walls`]: their stress, that
    /// of the step before the rebuild, is zeroed by the next wall-stress pass, as a pass
    /// over every wall did.
    retired_walls: Vec<u32>,
    /// The sediment particles outside the domain at the last neighbour rebuild (storage
    /// slots): they have no neighbours and are no one's, so they fly under gravity alone
    /// and their motion does not renew the lists, until one comes back into the domain.
    escaped_slots: Vec<u32>,
    /// Scratch of the rebuild: the sediment positions with those of escaped particles
    /// made NaN, which no distance test passes (empty while none has escaped).
    build_positions: Vec<VecD<D>>,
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
            active_walls: Vec::new(),
            retired_walls: Vec::new(),
            escaped_slots: Vec::new(),
            build_positions: Vec::new(),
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
    /// against 1.16 at 0.3; and by `1 / sqrt(1 + alpha^2)` for the artificial
    /// viscosity's `alpha` ([`viscous_time_step_factor`]). A requested `dt` above
    /// [`MAX_CFL`] `h / c_v` is an [`SphError::InvalidParameter`] even with
    /// `allow_large_dt`, as `cfl` above [`MAX_CFL`] is.
    pub fn time_step(&self) -> Result<Real> {
        let cv = self.max_wave_speed();
        if cv == 0.0 {
            return Err(SphError::InvalidInput(
                "the scene has no sediment particles".into(),
            ));
        }
        let h = self.config.smoothing_length;
        let dt = self.config.dt.unwrap_or(self.config.cfl * h / cv);
        // A requested dt has the bound of `cfl` (`Config::validate`): `MAX_CFL h / c_v`,
        // with allow_large_dt or not. It needs the materials' wave speed, so it is
        // checked here, before the first step, rather than with the configuration.
        if self.config.dt.is_some() && dt > MAX_CFL * h / cv * (1.0 + 1e-12) {
            return Err(SphError::InvalidParameter {
                name: "dt",
                value: dt,
                // MAX_CFL, spelled out for the message.
                allowed: "at most 3 h / c_v (s), the CFL rule's step at cfl = 3 with c_v = \
                          sqrt(E / rho_0) of the stiffest material: the largest step accepted \
                          at all, even with allow_large_dt",
            });
        }
        let reference = DruckerPrager::pressure_wave_ratio_at(SAFE_CFL_POISSON_RATIO);
        let limit = self
            .materials
            .iter()
            .map(|m| {
                MAX_SAFE_CFL * (reference / m.pressure_wave_ratio()).min(1.0) * h / m.wave_speed()
            })
            .fold(Real::INFINITY, Real::min)
            * viscous_time_step_factor(self.config.artificial_viscosity.0);
        if dt <= limit * (1.0 + 1e-12) || self.config.allow_large_dt {
            Ok(dt)
        } else {
            let alpha = limit * cv / h;
            Err(SphError::TimeStepTooLarge {
                parameter: if self.config.dt.is_some() {
                    "dt"
                } else {
                    "cfl"
                },
                requested: dt,
                limit,
                alpha,
                note: {
                    let viscosity = self.config.artificial_viscosity.0;
                    let faster =
                        alpha < MAX_SAFE_CFL * viscous_time_step_factor(viscosity) * (1.0 - 1e-12);
                    let mut why = Vec::new();
                    if viscosity > 0.0 {
                        why.push(format!(
                            "by 1 / sqrt(1 + a^2) for the artificial viscosity's a = \
                             {viscosity}"
                        ));
                    }
                    if faster {
                        why.push(
                            "for a material whose pressure waves travel faster, against \
                             sqrt(E / rho_0), than at a Poisson's ratio of 0.3 (a ratio above \
                             0.3, or below -3/7)"
                                .to_string(),
                        );
                    }
                    if why.is_empty() {
                        String::new()
                    } else {
                        format!("; the limit is lowered below 0.6 {}", why.join(", and "))
                    }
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
        self.check_coordinates("positions", positions.iter().copied())?;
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
        // The wall forces of earlier accelerations belong to the scene before this block.
        self.wall_force.clear();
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
        self.check_coordinates("positions", positions.iter().copied())?;
        // Where the motion takes the wall: the displacements at its knots, as far as
        // each axis reaches (the positions between knots lie between theirs).
        let (lo, hi) = bounding_box(positions.iter());
        self.check_coordinates(
            "motion displacements",
            motion.knots().flat_map(|u| [lo + u, hi + u]),
        )?;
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
        // The wall forces of earlier accelerations belong to the scene before this group.
        self.wall_force.clear();
        self.prepared = false;
        Ok(group)
    }

    /// Refuses points farther from the origin, along any axis, than
    /// [`MAX_COORDINATE_SPACINGS`] particle spacings.
    fn check_coordinates(&self, name: &str, points: impl Iterator<Item = VecD<D>>) -> Result<()> {
        let limit = MAX_COORDINATE_SPACINGS * self.config.particle_spacing;
        let far = points.map(|x| x.amax()).fold(0.0, Real::max);
        if far > limit {
            return Err(SphError::InvalidInput(format!(
                "`{name}` reach {far:.3e} m from the origin along an axis: coordinates must \
                 lie within 2^40 particle spacings of it ({limit:.3e} m at particle_spacing \
                 = {:e} m), where a position still resolves a 4096th of a spacing; measure \
                 them from an origin near the scene",
                self.config.particle_spacing
            )));
        }
        Ok(())
    }

    fn default_domain(&self) -> (VecD<D>, VecD<D>) {
        let (lo, hi) = bounding_box(self.sediment.position.iter().chain(&self.walls.position));
        let size = (hi - lo).max().max(4.0 * self.kernel.support_radius());
        (lo.add_scalar(-size), hi.add_scalar(size))
    }

    fn pool(&self) -> Arc<rayon::ThreadPool> {
        Arc::clone(&self.pool)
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

    /// Gravity at time `t`, with the optional linear ramp.
    fn gravity_at(&self, t: Real) -> VecD<D> {
        let ramp = self.config.gravity_ramp;
        if ramp > 0.0 && t < ramp {
            self.config.gravity * (t / ramp)
        } else {
            self.config.gravity
        }
    }

    /// Sets the sediment velocities (m/s), for example an initial perturbation.
    ///
    /// Before the first step the first accelerations are formed anew from them (with the
    /// artificial viscosity they depend on the velocities). After a step, the
    /// accelerations that the last step formed drive the next one as they are, their
    /// viscous terms from the velocities before: the new velocities enter the
    /// accelerations from the step after.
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
        if self.step_count == 0 {
            self.prepared = false;
        }
        Ok(())
    }

    /// The time step in use (s); 0 until [`Self::prepare`] or the first step.
    pub fn dt(&self) -> Real {
        self.dt
    }
}

/// The level of the pair loops of the deformation-gradient and momentum passes
/// ([`crate::neighbors::simd_level`], read once a pass). At AVX2 and above the
/// per-particle loops take their copies compiled for AVX2; the 3D pair sums
/// (`pair_sums`) take the copy of the level itself, AVX2 or AVX-512. Every copy performs
/// the same IEEE operations in the same order without fused multiply-adds, so the
/// results are the same bit for bit at every level.
fn pair_level() -> SimdLevel {
    crate::neighbors::simd_level()
}

/// The smallest box (lower, upper corner) holding `points`; inverted (+inf, -inf) for
/// none.
fn bounding_box<'a, const D: usize>(
    points: impl Iterator<Item = &'a VecD<D>>,
) -> (VecD<D>, VecD<D>) {
    points.fold(
        (
            VecD::<D>::repeat(Real::INFINITY),
            VecD::<D>::repeat(Real::NEG_INFINITY),
        ),
        |(lo, hi), x| (lo.inf(x), hi.sup(x)),
    )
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

#[cfg(test)]
mod tests;
