//! The neighbour lists' rebuild, the sediment's storage order (the cells' order,
//! renewed at each rebuild) and the particles that cross a symmetry plane.

use super::*;

impl<const D: usize> Simulation<D> {
    /// A particle that crossed a symmetry plane is replaced by its image, which is the
    /// twin that crossed from the other side in the full scene: position, velocity,
    /// acceleration and tensors are reflected.
    pub(super) fn reflect_across_planes(&mut self) -> u64 {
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

    /// Marks the sediment particles outside the domain ([`Self::escaped_slots`]) and, where
    /// there are any, fills [`Self::build_positions`] with the sediment positions, theirs
    /// made NaN. Built from those positions, the lists leave the escaped particles out:
    /// no distance test with a NaN passes, so they list no neighbour and no one lists
    /// them. The default domain box lies a scene's size beyond the scene
    /// (docs/method-notes.md), so a particle that has left it is far from everything; without
    /// this its flight (the grains that overtop the flume's wall fall without end) renewed
    /// the lists every few steps, and the grid clamped it into its border cells.
    fn mark_escaped(&mut self) {
        let (lo, hi) = self.domain;
        // A parallel test first: the common case, none escaped, costs one pass.
        let any = {
            let this = &*self;
            this.sediment
                .position
                .par_iter()
                .any(|x| this.outside(x, lo, hi))
        };
        let mut slots = std::mem::take(&mut self.escaped_slots);
        slots.clear();
        let pos = &self.sediment.position;
        if any {
            slots.extend((0..pos.len() as u32).filter(|&i| self.outside(&pos[i as usize], lo, hi)));
        }
        self.build_positions.clear();
        if !slots.is_empty() {
            self.build_positions.extend_from_slice(pos);
            for &i in &slots {
                self.build_positions[i as usize] = VecD::<D>::repeat(Real::NAN);
            }
        }
        self.escaped_slots = slots;
    }

    /// Whether a particle that had escaped at the last rebuild is back in the domain (it
    /// needs neighbour lists again).
    pub(super) fn escaped_came_back(&self) -> bool {
        let (lo, hi) = self.domain;
        self.escaped_slots
            .iter()
            .any(|&i| !self.outside(&self.sediment.position[i as usize], lo, hi))
    }

    pub(super) fn rebuild_neighbors(&mut self) -> Result<()> {
        self.mark_escaped();
        if self.config.reorder {
            self.reorder_by_cell();
            // The reordering moves the escaped particles' slots, not the particles.
            if !self.escaped_slots.is_empty() {
                self.mark_escaped();
            }
        }
        let support = self.kernel.support_radius();
        let positions = list_positions(&self.sediment.position, &self.build_positions);
        self.neighbors.build(
            positions,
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
            let pos = list_positions(&self.sediment.position, &self.build_positions);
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
        self.mark_active_walls();
        let d = &mut self.diagnostics;
        d.neighbor_builds = self.neighbors.builds;
        d.escaped = self.escaped_slots.len();
        let inside = {
            let this = &*self;
            (0..this.sediment.len())
                .into_par_iter()
                .filter(|&i| this.wall_too_close(i).is_some())
                .count()
        };
        self.diagnostics.inside_walls = inside;
        match self.neighbors.overflow() {
            None => Ok(()),
            Some(pairs) => Err(SphError::InvalidInput(format!(
                "the neighbour lists would hold {pairs} pairs, more than {} (their index \
                 range): {} sediment and {} wall particles within the list radius {:.4} m \
                 (2 h (1 + skin), h = {} m, skin {}) of each other; a smaller \
                 smoothing_length or skin, or fewer particles",
                crate::neighbors::MAX_PAIRS,
                self.sediment.len(),
                self.walls.len(),
                self.neighbors.radius(),
                self.config.smoothing_length,
                self.config.skin_fraction
            ))),
        }
    }

    /// The wall particles whose lists hold sediment or its images ([`Self::active_walls`]).
    /// No sediment particle lists any other wall (the sediment's and the walls' lists
    /// come from one distance test, so a wall lists a sediment particle where that
    /// particle lists the wall), and no pass updates one until the next rebuild. Their
    /// Shepard factor and mirrored displacement are set to zero; so is their stress,
    /// except for the walls that were active until now ([`Self::retired_walls`]), whose
    /// stress of the last step the measures may still read: the next wall-stress pass
    /// zeroes it. A wall that stays active keeps its values.
    fn mark_active_walls(&mut self) {
        let nb = &self.neighbors;
        let (_, images) = nb.image_lists();
        let listed = |k: usize| {
            !nb.wall_sediment.of(k).is_empty() || images.iter().any(|list| !list.of(k).is_empty())
        };
        let before = std::mem::take(&mut self.active_walls);
        let mut retired = std::mem::take(&mut self.retired_walls);
        retired.clear();
        retired.extend(before.iter().copied().filter(|&k| !listed(k as usize)));
        let mut active = before;
        active.clear();
        active.extend((0..self.walls.len() as u32).filter(|&k| listed(k as usize)));
        let w = &mut self.walls;
        w.shepard
            .par_iter_mut()
            .zip(w.mirrored_displacement.par_iter_mut())
            .zip(w.piola_stress.par_iter_mut())
            .enumerate()
            .with_min_len(crate::parallel::LIGHT)
            .filter(|(k, _)| !listed(*k))
            .for_each(|(k, ((shepard, mirrored), piola))| {
                *shepard = 0.0;
                *mirrored = VecD::<D>::zeros();
                if retired.binary_search(&(k as u32)).is_err() {
                    *piola = MatD::<D>::zeros();
                }
            });
        self.active_walls = active;
        self.retired_walls = retired;
    }

    /// Stores the sediment in the cell order of the neighbour grid (particles in their
    /// previous order within a cell; cells in row-major order in 2D, in columns across
    /// x and y in 3D: [`crate::neighbors::STORAGE_COLUMN_CELLS`]), so that the
    /// neighbours of a particle, and the particles of neighbouring cells, lie close in
    /// memory.
    pub(super) fn reorder_by_cell(&mut self) {
        let radius = self.kernel.support_radius() * (1.0 + self.config.skin_fraction);
        let positions = list_positions(&self.sediment.position, &self.build_positions);
        let order = self.neighbors.cell_order(positions, radius, self.domain);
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
}

/// A permutation `v[k] <- v[order[k]]` as its cycles, to apply in place to many arrays
/// without allocating a copy of each (a large transient copy per array would raise the
/// peak memory of every rebuild). Kept by the simulation and rebuilt into its own
/// buffers at each reordering, so that a rebuild allocates nothing.
#[derive(Debug, Clone, Default)]
pub(super) struct Cycles {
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

/// The positions the neighbour lists are built from: the sediment's, or, where some
/// particles have escaped, `build_positions` with theirs made NaN
/// ([`Simulation::mark_escaped`] fills it only then).
fn list_positions<'a, const D: usize>(
    sediment: &'a [VecD<D>],
    build_positions: &'a [VecD<D>],
) -> &'a [VecD<D>] {
    if build_positions.is_empty() {
        sediment
    } else {
        build_positions
    }
}
