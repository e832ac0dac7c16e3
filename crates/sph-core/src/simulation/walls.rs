//! The walls: their prescribed motion, the mirrored displacement and the stress
//! extrapolated from the sediment (physics.md, "Walls"), the optional contact spring,
//! and the forces and impulses they receive.

use super::*;
use crate::neighbors::DisjointWriter;
use crate::wall_sums;

impl<const D: usize> Simulation<D> {
    /// Per wall group: prescribed displacement over `[t, t + dt]`, into `out` (cleared
    /// first; its buffer reused).
    pub(super) fn wall_displacements(&self, t: Real, dt: Real, out: &mut Vec<VecD<D>>) {
        out.clear();
        out.extend(
            self.motions
                .iter()
                .map(|m| m.displacement(t + dt) - m.displacement(t)),
        );
    }

    /// Per wall group: acceleration at `t`, into `out` (cleared first; its buffer
    /// reused).
    pub(super) fn wall_accelerations(&self, t: Real, out: &mut Vec<VecD<D>>) {
        let dt = if self.dt > 0.0 { self.dt } else { 1e-6 };
        out.clear();
        out.extend(self.motions.iter().map(|m| m.acceleration(t, dt)));
    }

    /// Shepard normalisation of each wall and its mirrored displacement
    /// `du_w = 2 du_wall - sum_s V_s du_s W~_ws` (physics.md, "Walls").
    pub(super) fn wall_shepard_and_displacement(&mut self, group_du: &[VecD<D>]) {
        let w = &mut self.walls;
        shepard_and_displacement(
            &self.kernel,
            &self.sediment.position,
            &self.volume,
            &self.displacement,
            &self.neighbors.wall_sediment,
            (&self.images, &self.neighbors.wall_image),
            (&w.position, &w.group, group_du),
            &self.active_walls,
            (&mut w.shepard, &mut w.mirrored_displacement),
        );
    }

    /// Wall stress (point 6): `P_w = sum_s V_s [P_s + rho_s ((g - a_w).(x_s - x_w)) 1] W~_ws`.
    pub(super) fn wall_stress(&mut self, group_acc: &[VecD<D>], t: Real) {
        let kernel = self.kernel;
        let g = self.gravity_at(t);
        let sed = &self.sediment;
        let volume = &self.volume;
        let lists = &self.neighbors.wall_sediment;
        let (images, image_lists) = (&self.images, &self.neighbors.wall_image);
        let w = &mut self.walls;
        let (pos, shep, group) = (&w.position, &w.shepard, &w.group);
        // Only the walls that list sediment: the others' stress is zero since the last
        // rebuild ([`Self::mark_active_walls`]), or, for those it took out, from now.
        for k in self.retired_walls.drain(..) {
            w.piola_stress[k as usize] = MatD::<D>::zeros();
        }
        assert!(self
            .active_walls
            .iter()
            .all(|&k| (k as usize) < w.piola_stress.len()));
        let level = pair_level();
        let geometry = wall_sums::WallGeometry::<D> {
            kernel: &kernel,
            position: crate::math::flat(&sed.position),
            volume,
        };
        check_wall_gather_lengths(
            lists,
            image_lists,
            &[
                sed.position.len(),
                volume.len(),
                sed.piola_stress.len(),
                sed.density.len(),
            ],
        );
        let data = (crate::math::flat(&sed.piola_stress), &sed.density[..]);
        // Eight pairs at a time (`wall_sums`); an image list's at the wall's preimage with
        // the body force reflected, its stress sum reflected back.
        let stress_at = |k: usize| {
            if shep[k] == 0.0 {
                return MatD::<D>::zeros();
            }
            let xw = pos[k];
            let body = g - group_acc[group[k] as usize];
            // SAFETY (each call): every index is below its list's targets, and so below
            // the lengths checked above; `level` is the processor's at most.
            let at = (arr3(&xw), arr3(&body));
            let (p, mut hydro) =
                unsafe { wall_sums::stress(level, &geometry, at, lists.of(k), data) };
            let mut sum = mat_of(p);
            for (image, list) in images.iter().zip(image_lists) {
                let at = (arr3(&image.preimage(&xw)), arr3(&image.vector(&body)));
                let (p, h) = unsafe { wall_sums::stress(level, &geometry, at, list.of(k), data) };
                sum += image.tensor(&mat_of(p));
                hydro += h;
            }
            (sum + MatD::<D>::identity() * hydro) * shep[k]
        };
        let piola = DisjointWriter::new(&mut w.piola_stress);
        self.active_walls
            .par_iter()
            .with_min_len(crate::parallel::HEAVY)
            // SAFETY: k lies inside the buffer (the assertion above), and the active walls
            // are distinct indices, each written by the one task that visits it.
            .for_each(|&k| unsafe { piola.write(k as usize, stress_at(k as usize)) });
    }

    /// The wall contact's spring constant for sediment particle `i` (N/m; N/m per m
    /// in plane strain): `kappa E dx^(D-2)` ([`Config::wall_contact`]).
    #[inline]
    pub(super) fn wall_contact_stiffness(&self, i: usize) -> Real {
        let material = &self.materials[self.sediment.material[i] as usize];
        self.config.wall_contact
            * material.params().youngs_modulus
            * self.config.particle_spacing.powi(D as i32 - 2)
    }

    /// The wall particles inside the wall contact's range `r_c` of sediment particle `i`,
    /// as [`Self::walls_within`] gives them, with the overlap `r_c - r`.
    #[inline]
    pub(super) fn wall_contacts(
        &self,
        i: usize,
    ) -> impl Iterator<Item = (usize, VecD<D>, Real, Real)> + '_ {
        let range = WALL_CONTACT_FRACTION * self.kernel.support_radius();
        self.walls_within(i, range)
            .map(move |(w, xiw, r)| (w, xiw, r, range - r))
    }

    /// The wall contact's acceleration of sediment particle `i` ([`Config::wall_contact`]);
    /// its forces are added to `wall_force` by wall group.
    #[inline(never)]
    pub(super) fn wall_contact_acceleration(
        &self,
        i: usize,
        wall_force: &mut [VecD<D>],
    ) -> VecD<D> {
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

    /// Adds the wall terms of [`Self::acceleration_of`] to `sum`, pair by pair, and each
    /// to its wall group's entry of `wall_force` (zeroed by the caller).
    #[inline(always)]
    pub(super) fn add_wall_momentum(
        &self,
        i: usize,
        sum: &mut VecD<D>,
        wall_force: &mut [VecD<D>],
    ) {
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
    pub(super) fn add_wall_forces(&self, out: &mut [VecD<D>], scale: Real) {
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
}

/// Shepard normalisation of each wall and its mirrored displacement
/// `du_w = 2 du_wall - sum_s V_s du_s W~_ws` (physics.md, "Walls"), from the sediment's
/// positions, volumes and displacements: the parts it reads and writes passed apart, so
/// that it can run beside loops over other parts of the state.
#[allow(clippy::too_many_arguments)]
pub(super) fn shepard_and_displacement<const D: usize>(
    kernel: &WendlandC6,
    position: &[VecD<D>],
    volume: &[Real],
    du: &[VecD<D>],
    lists: &crate::neighbors::NeighborList,
    (images, image_lists): (&[Image<D>], &[crate::neighbors::NeighborList]),
    (wall_position, wall_group, group_du): (&[VecD<D>], &[u32], &[VecD<D>]),
    active: &[u32],
    (shepard, mirrored): (&mut [Real], &mut [VecD<D>]),
) {
    // Only the `active` walls, those that list sediment: the others keep the zeros of
    // the last rebuild ([`Simulation::mark_active_walls`]); no sediment lists them.
    assert!(active
        .iter()
        .all(|&k| (k as usize) < shepard.len().min(mirrored.len())));
    let level = pair_level();
    let geometry = wall_sums::WallGeometry::<D> {
        kernel,
        position: crate::math::flat(position),
        volume,
    };
    check_wall_gather_lengths(
        lists,
        image_lists,
        &[position.len(), volume.len(), du.len()],
    );
    let du = crate::math::flat(du);
    // The Shepard factor and the mirrored displacement of wall `k`, from its sums eight
    // pairs at a time (`wall_sums`); an image list's at the wall's preimage, its
    // displacement sum reflected back.
    let at = |k: usize| {
        let xw = wall_position[k];
        // SAFETY (each call): every index is below its list's targets, and so below the
        // lengths checked above; `level` is the processor's at most.
        let (mut sum_w, d) =
            unsafe { wall_sums::shepard(level, &geometry, arr3(&xw), lists.of(k), du) };
        let mut sum_du = vec_of(d);
        for (image, list) in images.iter().zip(image_lists) {
            let y = arr3(&image.preimage(&xw));
            let (w, d) = unsafe { wall_sums::shepard(level, &geometry, y, list.of(k), du) };
            sum_w += w;
            sum_du += image.vector(&vec_of(d));
        }
        let prescribed = group_du[wall_group[k] as usize];
        if sum_w > 0.0 {
            (1.0 / sum_w, prescribed * 2.0 - sum_du / sum_w)
        } else {
            (0.0, prescribed)
        }
    };
    let (shepards, mirrors) = (DisjointWriter::new(shepard), DisjointWriter::new(mirrored));
    active
        .par_iter()
        .with_min_len(crate::parallel::HEAVY)
        .for_each(|&k| {
            let k = k as usize;
            let (factor, displacement) = at(k);
            // SAFETY: k lies inside both buffers (the assertion above), and the active
            // walls are distinct indices, each written by the one task that visits it.
            unsafe {
                shepards.write(k, factor);
                mirrors.write(k, displacement);
            }
        });
}

/// The coordinates of `x` as the wall sums take them: the first `D` of three, the
/// rest zeros.
#[inline(always)]
fn arr3<const D: usize>(x: &VecD<D>) -> [Real; 3] {
    std::array::from_fn(|a| if a < D { x[a] } else { 0.0 })
}

/// The vector of the wall sums' `v` (its first `D` entries).
#[inline(always)]
fn vec_of<const D: usize>(v: [Real; 3]) -> VecD<D> {
    VecD::<D>::from_fn(|a, _| v[a])
}

/// The tensor of the wall sums' `p` (its first `D * D` entries, column-major).
#[inline(always)]
fn mat_of<const D: usize>(p: [Real; 9]) -> MatD<D> {
    MatD::<D>::from_fn(|a, b| p[a + D * b])
}

/// Panics unless every per-sediment array in `lengths` covers the targets of the walls'
/// sediment and image lists, which the wall sums index unchecked.
fn check_wall_gather_lengths(
    lists: &crate::neighbors::NeighborList,
    image_lists: &[crate::neighbors::NeighborList],
    lengths: &[usize],
) {
    let n = image_lists
        .iter()
        .map(|l| l.targets())
        .fold(lists.targets(), usize::max);
    assert!(
        lengths.iter().all(|&len| len >= n),
        "per-particle data shorter than the wall lists"
    );
}
