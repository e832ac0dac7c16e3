//! The deformation gradient over the step, the material update, the density and the
//! first Piola–Kirchhoff stress.

use super::*;

impl<const D: usize> Simulation<D> {
    /// Relative deformation gradients `f_i = 1 + sum_j V_j (du_j - du_i) (x) grad W_ij`
    /// (Eq. 24) for the sediment displacements in `self.displacement` and the walls'
    /// mirrored displacements, at the current positions.
    /// `STORED` as in [`Self::acceleration_of`].
    #[inline(always)]
    pub(super) fn deformation_gradient_of<const STORED: bool>(
        &self,
        level: SimdLevel,
        i: usize,
    ) -> Mat3 {
        // The correction's test is taken out of the pair loops (as a constant of two
        // copies of them), which the compiler does not do on its own.
        if self.config.gradient_correction {
            let (grad, moment) = self.deformation_sums::<true, STORED>(level, i);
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
            padded(&self.deformation_sums::<false, STORED>(level, i).0)
        }
    }

    /// [`Self::deformation_gradient_of`], in its AVX2 copy at the AVX2 level and above
    /// ([`pair_level`]; the 3D pair sums then take the copy of `level`).
    #[inline(always)]
    pub(super) fn deformation_gradient_dispatched(&self, level: SimdLevel, i: usize) -> Mat3 {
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
                    self.deformation_gradient_avx2::<true>(level, i)
                } else {
                    self.deformation_gradient_avx2::<false>(level, i)
                }
            };
        }
        if stored {
            self.deformation_gradient_of::<true>(level, i)
        } else {
            self.deformation_gradient_of::<false>(level, i)
        }
    }

    /// [`Self::deformation_gradient_of`] compiled for AVX2 (not FMA): the same result bit
    /// for bit.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn deformation_gradient_avx2<const STORED: bool>(
        &self,
        level: SimdLevel,
        i: usize,
    ) -> Mat3 {
        self.deformation_gradient_of::<STORED>(level, i)
    }

    /// `sum_j V_j (du_j - du_i) (x) grad W_ij` and, with `CORRECT`, the moment
    /// `sum_j V_j (x_j - x_i) (x) grad W_ij`, over sediment, wall and image neighbours.
    /// `STORED` as in [`Self::acceleration_of`].
    #[inline(always)]
    pub(super) fn deformation_sums<const CORRECT: bool, const STORED: bool>(
        &self,
        level: SimdLevel,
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
            // Eight pairs at a time, the kernel gradients in the same loop (`pair_sums`):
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
            // image); the stored factors are one a pair; `level` the processor's at most.
            let sediment = unsafe {
                self.deformation_3d(
                    level,
                    (x3, du3),
                    sediment_pairs,
                    false,
                    crate::math::flat(du),
                )
            };
            let wall = unsafe {
                self.deformation_3d(
                    level,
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
                        level,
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
                    // lengths checked above; one stored factor a pair; the AVX2 copy
                    // only with AVX2.
                    crate::pair_sums_2d::deformation(
                        level >= SimdLevel::Avx2,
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
        let level = pair_level();
        let out = pool.install(|| {
            self.start_of_step_geometry();
            self.wall_shepard_and_displacement(&zeros);
            (0..self.sediment.len())
                .into_par_iter()
                .map(|i| self.deformation_gradient_dispatched(level, i))
                .collect::<Vec<_>>()
        });
        self.displacement = saved;
        Ok(self.in_insertion_order(&out))
    }

    /// Points 2b–5 of the step: deformation gradient, material update, density and
    /// Piola stress of every sediment particle. `be`, `tau` and the return branch are
    /// updated in place (a particle's update reads only its own `be_n`); the density
    /// goes into the next-state buffer, since the accelerations use the start-of-step
    /// value. After a failed pass the state is that of the failed step.
    pub(super) fn stress_pass(&mut self) -> Result<BranchTally> {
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
    pub(super) fn general_updates(&self, out: &mut StressBuffers<D>) -> BranchTally {
        let level = pair_level();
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
                let f = self.deformation_gradient_dispatched(level, i);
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
    pub(super) fn next_density(&self, i: usize, det: Real) -> Real {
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
    pub(super) fn lane_updates<I: LaneInput, O: LaneOutput>(
        &self,
        out: &mut StressBuffers<D>,
        update: fn(&I, &mut O),
    ) -> BranchTally {
        const L: usize = planar::LANES;
        let level = pair_level();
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
                    let f = self.deformation_gradient_dispatched(level, i);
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
}

/// The cofactor matrix of `f` (`cof(f) = det(f) f^-T`) and the determinant, from it.
#[inline]
pub(super) fn cofactors(f: &Mat3) -> (Mat3, Real) {
    let c = Mat3::from_fn(|r, k| {
        let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
        let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
        f[(r1, k1)] * f[(r2, k2)] - f[(r1, k2)] * f[(r2, k1)]
    });
    let det = f[(0, 0)] * c[(0, 0)] + f[(0, 1)] * c[(0, 1)] + f[(0, 2)] * c[(0, 2)];
    (c, det)
}
