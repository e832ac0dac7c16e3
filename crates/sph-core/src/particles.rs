//! Particle storage as a struct of arrays, generic over the dimension.

use crate::material::ReturnBranch;
use crate::math::{MatD, Real, SymTensor, VecD};

/// Sediment particles: they carry the material. Every field has one entry per particle,
/// in the simulation's storage order (see `Simulation::insertion_indices`).
#[derive(Debug, Clone, Default)]
pub struct Sediment<const D: usize> {
    /// Position `x` (m).
    pub position: Vec<VecD<D>>,
    /// Velocity `v` (m/s).
    pub velocity: Vec<VecD<D>>,
    /// Acceleration `a` (m/s^2) of the last completed step, used by the next one.
    pub acceleration: Vec<VecD<D>>,
    /// Mass `m` (kg; kg/m in plane strain).
    pub mass: Vec<Real>,
    /// Reference density `rho_0` (kg/m^3).
    pub reference_density: Vec<Real>,
    /// Current density `rho` (kg/m^3).
    pub density: Vec<Real>,
    /// Elastic left Cauchy–Green tensor `be` (symmetric).
    pub elastic_left_cauchy_green: Vec<SymTensor>,
    /// Kirchhoff stress `tau` (Pa; symmetric).
    pub kirchhoff_stress: Vec<SymTensor>,
    /// First Piola–Kirchhoff stress with respect to the start of the step (in-plane
    /// block in 2D) (Pa).
    pub piola_stress: Vec<MatD<D>>,
    /// Index of the particle's material.
    pub material: Vec<u32>,
    /// Return-map branch of the last update.
    pub branch: Vec<ReturnBranch>,
}

impl<const D: usize> Sediment<D> {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }
    /// Whether there is no particle.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
    /// Makes room for exactly `additional` more particles (no growth slack: a scene's
    /// particles are added once).
    pub fn reserve_exact(&mut self, additional: usize) {
        self.position.reserve_exact(additional);
        self.velocity.reserve_exact(additional);
        self.acceleration.reserve_exact(additional);
        self.mass.reserve_exact(additional);
        self.reference_density.reserve_exact(additional);
        self.density.reserve_exact(additional);
        self.elastic_left_cauchy_green.reserve_exact(additional);
        self.kirchhoff_stress.reserve_exact(additional);
        self.piola_stress.reserve_exact(additional);
        self.material.reserve_exact(additional);
        self.branch.reserve_exact(additional);
    }
    /// Volume `m / rho` of particle `i` (m^D).
    #[inline]
    pub fn volume(&self, i: usize) -> Real {
        self.mass[i] / self.density[i]
    }
}

/// Wall (dummy) particles: prescribed motion, stress extrapolated from the sediment.
#[derive(Debug, Clone, Default)]
pub struct Walls<const D: usize> {
    /// Position (m).
    pub position: Vec<VecD<D>>,
    /// Position at `t = 0` (m).
    pub initial_position: Vec<VecD<D>>,
    /// Index of the wall group (one per `add_wall`), which owns the motion.
    pub group: Vec<u32>,
    /// Extrapolated first Piola–Kirchhoff stress `P_w` (Eqs. 28–29 corrected) (Pa).
    pub piola_stress: Vec<MatD<D>>,
    /// Mirrored displacement of the step used in the deformation gradient (m).
    pub mirrored_displacement: Vec<VecD<D>>,
    /// `1 / sum_s V_s W_ws` over sediment neighbours, 0 for a wall with none.
    pub shepard: Vec<Real>,
}

impl<const D: usize> Walls<D> {
    /// Makes room for exactly `additional` more wall particles.
    pub fn reserve_exact(&mut self, additional: usize) {
        self.position.reserve_exact(additional);
        self.initial_position.reserve_exact(additional);
        self.group.reserve_exact(additional);
        self.piola_stress.reserve_exact(additional);
        self.mirrored_displacement.reserve_exact(additional);
        self.shepard.reserve_exact(additional);
    }
    /// Number of wall particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }
    /// Whether there is no wall particle.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}
