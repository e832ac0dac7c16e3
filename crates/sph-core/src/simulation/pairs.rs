//! The start of a step (kinematics, volumes, the in-support pairs) and the iterators
//! over a particle's pairs that the passes share.

use super::*;

impl<const D: usize> Simulation<D> {
    /// Volumes, the in-support pairs and (in 2D) their kernel-gradient factors at the
    /// start-of-step positions: computed once, used by the deformation-gradient and
    /// momentum passes.
    pub(super) fn start_of_step_geometry(&mut self) {
        self.start_of_step(None);
    }

    /// [`Self::start_of_step_geometry`], and with `step = Some((dt, group_du))` point 1 of
    /// the step in the same loop as the volumes (`v_{n+1} = v_n + dt a_n`,
    /// `du = dt v_{n+1}`) followed by point 2a, the walls' Shepard sums and mirrored
    /// displacements (for the walls' prescribed displacements `group_du`). The partitions
    /// run beside them under one join, so that the pool synchronises twice a step here,
    /// not five times (what small scenes pay for most).
    pub(super) fn start_of_step(&mut self, step: Option<(Real, &[VecD<D>])>) {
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
        let (images, active_walls) = (&self.images, &self.active_walls);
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
                    active_walls,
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
    pub(super) fn cache_gradients(&self) -> bool {
        D == 2 || self.config.store_kernel_gradients
    }

    /// The in-support sediment pairs of particle `i` with their stored factors, and the
    /// data [`crate::pair_sums_2d`] gathers (2D only: 3D has no such layout).
    #[inline(always)]
    pub(super) fn planar_pairs(&self, i: usize) -> crate::pair_sums_2d::Planar<'_> {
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
    pub(super) fn for_each_sediment_pair(&self, i: usize, visit: impl FnMut(usize, VecD<D>)) {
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
    pub(super) fn for_each_wall_pair(&self, i: usize, visit: impl FnMut(usize, VecD<D>)) {
        self.for_each_active_pair(
            &self.wall_pairs,
            &self.neighbors.sediment_wall,
            &self.walls.position,
            i,
            visit,
        );
    }

    #[inline(always)]
    pub(super) fn for_each_active_pair(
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
    pub(super) fn gradient_factors<'s>(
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
    pub(super) fn pair_geometry(&self, walls: bool) -> crate::pair_sums::PairGeometry<'_> {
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
    pub(super) fn check_gather_lengths(&self, sediment: &[usize], walls: &[usize]) {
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
    pub(super) fn for_each_image_pair(
        &self,
        i: usize,
        mut visit: impl FnMut(&Image<D>, usize, VecD<D>),
    ) {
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
    pub(super) fn for_each_image_group(&self, i: usize, mut visit: impl FnMut(&Image<D>, &[u32])) {
        let lists = &self.neighbors.sediment_image;
        for ((image, list), pairs) in self.images.iter().zip(lists).zip(&self.image_pairs) {
            let index = pairs.of(list, i);
            if !index.is_empty() {
                visit(image, index);
            }
        }
    }

    /// [`crate::pair_sums::momentum`] of the particle at `xi` with stress `pi` over its
    /// sediment neighbours `pairs`, or with `walls` its wall ones (their stresses in
    /// `piola`).
    ///
    /// # Safety
    /// As [`crate::pair_sums::momentum`].
    #[inline(always)]
    pub(super) unsafe fn momentum_3d(
        &self,
        level: SimdLevel,
        (xi, pi): ([Real; 3], [Real; 9]),
        pairs: Pairs<'_>,
        walls: bool,
        piola: &[Real],
    ) -> [Real; 3] {
        // SAFETY: as the caller promised.
        unsafe {
            crate::pair_sums::momentum(level, xi, pi, pairs, self.pair_geometry(walls), piola)
        }
    }

    /// [`crate::pair_sums::deformation`] of the particle at `xi` with displacement `dui`
    /// over its sediment neighbours `pairs`, or with `walls` its wall ones (their
    /// displacements in `displacement`).
    ///
    /// # Safety
    /// As [`crate::pair_sums::deformation`].
    #[inline(always)]
    pub(super) unsafe fn deformation_3d(
        &self,
        level: SimdLevel,
        (xi, dui): ([Real; 3], [Real; 3]),
        pairs: Pairs<'_>,
        walls: bool,
        displacement: &[Real],
    ) -> [Real; 9] {
        // SAFETY: as the caller promised.
        unsafe {
            crate::pair_sums::deformation(
                level,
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
    pub(super) fn pairs_3d<'a, const STORED: bool>(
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
}

/// `data[j]` without a bounds check, for the pair loops (one check a particle, not one
/// a pair: see `Simulation::check_gather_lengths`).
///
/// # Safety
/// `j` must be below `data.len()`.
#[inline(always)]
pub(super) unsafe fn gather<T: Copy>(data: &[T], j: usize) -> T {
    debug_assert!(j < data.len());
    // SAFETY: guaranteed by the caller.
    unsafe { *data.get_unchecked(j) }
}
