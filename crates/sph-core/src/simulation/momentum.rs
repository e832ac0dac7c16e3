//! The accelerations: the momentum balance over sediment, wall and image pairs, and the
//! optional artificial viscosity.

use super::*;

impl<const D: usize> Simulation<D> {
    /// Accelerations (point 7, Eq. 25) at the start-of-step positions and densities:
    /// `a_i = sum_j V_j (P_i + P_j) . grad W_ij / rho_i + g` (`m_j / rho_j = V_j`).
    pub(super) fn accelerations(&mut self, t: Real) -> Result<()> {
        let g = self.gravity_at(t);
        let groups = self.motions.len().max(1);
        let mut acc = std::mem::take(&mut self.sediment.acceleration);
        let mut status = std::mem::take(&mut self.status);
        let mut wall_force = std::mem::take(&mut self.wall_force);
        wall_force.resize(acc.len() * groups, VecD::<D>::zeros());
        let this = &*self;
        let level = pair_level();
        let first_bad = acc
            .par_iter_mut()
            .zip(status.par_iter_mut())
            .zip(wall_force.par_chunks_mut(groups))
            .enumerate()
            .with_min_len(crate::parallel::HEAVY)
            .map(|(i, ((a, st), forces))| {
                *a = this.acceleration_of_dispatched(level, i, forces) + g;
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
    pub(super) fn acceleration_of<const STORED: bool>(
        &self,
        level: SimdLevel,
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
            // Eight pairs at a time, the kernel gradients in the same loop (`pair_sums`):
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
            // stored factors are one a pair; `level` the processor's at most.
            let part = unsafe {
                self.momentum_3d(
                    level,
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
                    self.momentum_3d(level, (xi, pi), wall_pairs, true, crate::math::flat(wall_p))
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
                        level,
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
            // checked above; one stored factor a pair; the AVX2 copy only with AVX2.
            let part = unsafe {
                crate::pair_sums_2d::momentum(
                    level >= SimdLevel::Avx2,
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

    /// [`Self::acceleration_of`], in its AVX2 copy at the AVX2 level and above
    /// ([`pair_level`]; the 3D pair sums then take the copy of `level`).
    #[inline(always)]
    pub(super) fn acceleration_of_dispatched(
        &self,
        level: SimdLevel,
        i: usize,
        wall_force: &mut [VecD<D>],
    ) -> VecD<D> {
        let stored = self.cache_gradients();
        debug_assert!(
            level <= crate::neighbors::simd::processor_level(),
            "{level:?} above the processor's"
        );
        #[cfg(target_arch = "x86_64")]
        if level >= SimdLevel::Avx2 {
            // SAFETY: `level` is `pair_level()`, the processor's at most, so it has AVX2.
            return unsafe {
                if stored {
                    self.acceleration_of_avx2::<true>(level, i, wall_force)
                } else {
                    self.acceleration_of_avx2::<false>(level, i, wall_force)
                }
            };
        }
        if stored {
            self.acceleration_of::<true>(level, i, wall_force)
        } else {
            self.acceleration_of::<false>(level, i, wall_force)
        }
    }

    /// [`Self::acceleration_of`] compiled for AVX2 (not FMA): the same result bit for bit.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn acceleration_of_avx2<const STORED: bool>(
        &self,
        level: SimdLevel,
        i: usize,
        wall_force: &mut [VecD<D>],
    ) -> VecD<D> {
        self.acceleration_of::<STORED>(level, i, wall_force)
    }

    /// Monaghan artificial viscosity `-sum_j m_j Pi_ij grad W_ij` (off by default). Walls
    /// take part with their mirrored velocity and the sediment's density; their viscous
    /// forces on particle i are added to `wall_force` by wall group, so that the wall
    /// force is the whole of what the walls exert.
    #[inline(always)]
    pub(super) fn viscous_acceleration(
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
}
