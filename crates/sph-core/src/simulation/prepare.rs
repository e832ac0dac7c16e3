//! The checks and first accelerations before the first step, and the health checks
//! they use.

use super::*;

/// Most bytes the per-particle, per-group wall forces ([`Simulation::wall_forces`]'s
/// sums, one vector a sediment particle and wall group) may take in any scene: 4 GiB,
/// or [`MAX_WALL_FORCE_BYTES_PER_PARTICLE`] a sediment particle where that is more.
pub const MAX_WALL_FORCE_BYTES: u64 = 1 << 32;

/// The wall forces' bound a sediment particle, 1 KiB: about what the rest of a 3D
/// particle's state takes, so that only a scene of hundreds of wall groups reaches it.
pub const MAX_WALL_FORCE_BYTES_PER_PARTICLE: u64 = 1 << 10;

impl<const D: usize> Simulation<D> {
    /// The per-particle wall-force buffer (a vector for each sediment particle and wall
    /// group) refused before it is allocated where it would pass its bound
    /// ([`MAX_WALL_FORCE_BYTES`], [`MAX_WALL_FORCE_BYTES_PER_PARTICLE`]): a scene of many wall groups (one `add_wall` a wall
    /// particle, say) would otherwise stop the process on a failed allocation.
    fn check_wall_force_size(&self) -> Result<()> {
        let groups = self.motions.len().max(1) as u64;
        let n = self.sediment.len() as u64;
        let bytes = n * groups * std::mem::size_of::<VecD<D>>() as u64;
        let bound = MAX_WALL_FORCE_BYTES.max(n * MAX_WALL_FORCE_BYTES_PER_PARTICLE);
        if bytes > bound {
            return Err(SphError::InvalidInput(format!(
                "{} sediment particles and {groups} wall groups: the wall forces kept for \
                 each particle and group would take {:.1} GiB, more than {:.1} GiB (the \
                 larger of 4 GiB and 1 KiB a sediment particle); add the walls that move \
                 together as one group (one add_wall call each)",
                self.sediment.len(),
                bytes as f64 / (1u64 << 30) as f64,
                bound as f64 / (1u64 << 30) as f64
            )));
        }
        Ok(())
    }

    /// Validates the scene and computes the initial stresses and accelerations. Called
    /// by the first step; safe to call again.
    pub fn prepare(&mut self) -> Result<()> {
        if self.prepared {
            return Ok(());
        }
        if self.sediment.is_empty() {
            return Err(SphError::InvalidInput(
                "the scene has no sediment particles: add some before stepping it or measuring its \
                 kernel sums, wall stress or forces"
                    .into(),
            ));
        }
        self.dt = self.time_step()?;
        self.check_wall_force_size()?;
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
        if self.step_count == 0 {
            self.check_cell_counts()?;
        }
        let pool = self.pool();
        pool.install(|| -> Result<()> {
            self.rebuild_neighbors()?;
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

    /// Outside the domain box, or across a symmetry plane.
    pub(super) fn outside(&self, x: &VecD<D>, lo: VecD<D>, hi: VecD<D>) -> bool {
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
    pub(super) fn wall_too_close(&self, i: usize) -> Option<(usize, Real)> {
        self.walls_within(i, 0.5 * self.config.particle_spacing)
            .next()
            .map(|(w, _, r)| (w, r))
    }

    /// The wall particles `w` closer than `radius` (at most the support) to sediment
    /// particle `i`, in list order, with `x_i - x_w` and the distance. The Verlet list
    /// holds every wall particle within the support at the current positions, start of
    /// step or end.
    #[inline]
    pub(super) fn walls_within(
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

    /// Refuses, before the neighbour lists are built, sediment or walls packed so far
    /// closer than `particle_spacing` that the lists would grow without bound (positions
    /// in millimetres against a spacing in metres put the whole scene in a few cells).
    /// The kernel-sum check after the build catches milder overpacking.
    fn check_cell_counts(&self) -> Result<()> {
        let dx = self.config.particle_spacing;
        let limit = MAX_START_CELL_COUNT.pow(D as u32);
        let groups = [
            ("sediment", &self.sediment.position),
            ("wall", &self.walls.position),
        ];
        for (kind, points) in groups {
            let (first, count) = fullest_cell(points, dx);
            if count > limit {
                let id = if kind == "sediment" {
                    self.insertion_index[first] as usize
                } else {
                    first
                };
                return Err(SphError::InvalidInput(format!(
                    "{kind} particle {id} shares a cell of side particle_spacing = {dx:e} m \
                     with {} others (a lattice of that spacing puts one particle in each \
                     cell; more than {limit} are refused): the positions are packed far \
                     closer than particle_spacing. Are they in other units than \
                     particle_spacing (millimetres against metres)?",
                    count - 1
                )));
            }
        }
        Ok(())
    }

    /// The sediment particle of the largest kernel sum `sum_j V_j W_ij` (itself, its
    /// sediment neighbours and their images; no walls) at the current positions, the
    /// lowest insertion index among equals, with that sum (storage index).
    pub(super) fn densest_particle(&self) -> (usize, Real) {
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
    pub(super) fn lattice_kernel_sum(&self) -> Real {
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
    pub(super) fn first_overlapping_pair(&self, limit: Real) -> Option<(usize, usize, Real)> {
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

    pub(super) fn first_inside_wall(&self) -> Option<(usize, usize, Real)> {
        (0..self.sediment.len()).find_map(|i| self.wall_too_close(i).map(|(w, r)| (i, w, r)))
    }
}

/// The fullest cell of side `dx` among `points`: the lowest index in it and its count
/// (the lowest such index among equally full cells; `(0, 0)` without points).
fn fullest_cell<const D: usize>(points: &[VecD<D>], dx: Real) -> (usize, usize) {
    let mut cells: HashMap<[i64; D], (usize, usize)> = HashMap::new();
    for (i, x) in points.iter().enumerate() {
        let key = std::array::from_fn(|k| (x[k] / dx).floor() as i64);
        let cell = cells.entry(key).or_insert((i, 0));
        cell.1 += 1;
    }
    cells
        .into_values()
        .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
        .unwrap_or((0, 0))
}
