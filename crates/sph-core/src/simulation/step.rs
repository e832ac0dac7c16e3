//! The time step: its passes in order, the move, and the stop of an unstable run.

use super::*;

impl<const D: usize> Simulation<D> {
    /// The error of the first failed particle of a pass (`first_bad`, its insertion
    /// index; [`NONE`] if none).
    pub(super) fn check_status(&self, first_bad: usize) -> Result<()> {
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

    /// Runs one pass of the step on the current state without advancing time, for
    /// benchmarks and profiling. The state stays a valid one: [`Pass::DeformationAndStress`]
    /// applies the last step's displacement increment to `be` once more (as a step
    /// would), the other passes only recompute.
    pub fn run_pass(&mut self, pass: Pass) -> Result<()> {
        self.prepare()?;
        let pool = self.pool();
        pool.install(|| match pass {
            Pass::Neighbors => {
                self.rebuild_neighbors()?;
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

    pub(super) fn step_once(&mut self) -> Result<()> {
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
        // A particle reflected across a plane jumps to its image: test it afresh. An
        // escaped one, left out of the lists, needs them again once back in the domain.
        let rebuild = rebuild || self.escaped_came_back();
        if rebuild
            || (crossed > 0
                && self
                    .neighbors
                    .needs_rebuild(&self.sediment.position, &self.walls.position))
        {
            self.rebuild_neighbors()?;
        }
        Ok(())
    }
}

/// The error a step returns after an earlier one went unstable: the same diagnosis,
/// said to be that of the earlier step.
pub(super) fn stopped_earlier(e: &SphError) -> SphError {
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
