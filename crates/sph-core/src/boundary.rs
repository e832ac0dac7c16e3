//! Wall particles: dummy particles with prescribed motion (physics.md, "Walls").

use crate::error::{Result, SphError};
use crate::math::{Real, VecD};

/// The prescribed motion of a group of wall particles: a rigid translation given as a
/// piecewise-linear displacement `u(t)` through `(time, displacement)` knots, held at
/// the first (last) knot before (after) them. A fixed wall has no knots.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WallMotion<const D: usize> {
    times: Vec<Real>,
    displacements: Vec<VecD<D>>,
}

impl<const D: usize> WallMotion<D> {
    /// A wall that does not move.
    pub fn fixed() -> Self {
        Self::default()
    }

    /// A piecewise-linear displacement through the knots; times strictly increasing.
    pub fn piecewise_linear(times: Vec<Real>, displacements: Vec<VecD<D>>) -> Result<Self> {
        if times.len() != displacements.len() || times.is_empty() {
            return Err(SphError::InvalidInput(format!(
                "wall motion needs as many displacements as times (at least one), got {} and {}",
                times.len(),
                displacements.len()
            )));
        }
        if !times.iter().all(|t| t.is_finite()) || times.windows(2).any(|w| w[1] <= w[0]) {
            return Err(SphError::InvalidInput(
                "wall motion times must be finite and strictly increasing".into(),
            ));
        }
        if !displacements
            .iter()
            .all(|u| u.iter().all(|x| x.is_finite()))
        {
            return Err(SphError::InvalidInput(
                "wall motion displacements must be finite".into(),
            ));
        }
        Ok(Self {
            times,
            displacements,
        })
    }

    /// Whether the wall never moves.
    pub fn is_fixed(&self) -> bool {
        self.times.is_empty()
            || self
                .displacements
                .iter()
                .all(|u| *u == self.displacements[0])
    }

    /// The displacements (m) at the knots; none for a fixed wall.
    pub fn knots(&self) -> impl Iterator<Item = VecD<D>> + '_ {
        self.displacements.iter().copied()
    }

    /// Displacement (m) from the wall's initial position at time `t` (s).
    pub fn displacement(&self, t: Real) -> VecD<D> {
        let n = self.times.len();
        if n == 0 {
            return VecD::<D>::zeros();
        }
        if t <= self.times[0] {
            return self.displacements[0];
        }
        if t >= self.times[n - 1] {
            return self.displacements[n - 1];
        }
        let k = self.times.partition_point(|&s| s <= t) - 1;
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let w = (t - t0) / (t1 - t0);
        self.displacements[k] * (1.0 - w) + self.displacements[k + 1] * w
    }

    /// Acceleration (m/s^2) at `t` by the central difference over `dt` (what the time
    /// integration sees of the prescribed motion).
    pub fn acceleration(&self, t: Real, dt: Real) -> VecD<D> {
        if self.is_fixed() {
            return VecD::<D>::zeros();
        }
        (self.displacement(t + dt) - self.displacement(t) * 2.0 + self.displacement(t - dt))
            / (dt * dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_and_holds() {
        let m = WallMotion::<2>::piecewise_linear(
            vec![0.0, 1.0, 2.0],
            vec![
                VecD::<2>::zeros(),
                VecD::<2>::new(0.0, 1.0),
                VecD::<2>::new(0.0, 1.0),
            ],
        )
        .unwrap();
        assert_eq!(m.displacement(-1.0), VecD::<2>::zeros());
        assert!((m.displacement(0.25) - VecD::<2>::new(0.0, 0.25)).norm() < 1e-15);
        assert_eq!(m.displacement(5.0), VecD::<2>::new(0.0, 1.0));
        assert!(m.acceleration(0.5, 1e-3).norm() < 1e-6);
        assert!(!m.is_fixed());
        assert!(WallMotion::<2>::fixed().is_fixed());
    }

    #[test]
    fn rejects_bad_knots() {
        let z = VecD::<3>::zeros();
        assert!(WallMotion::<3>::piecewise_linear(vec![0.0, 0.0], vec![z, z]).is_err());
        assert!(WallMotion::<3>::piecewise_linear(vec![0.0], vec![z, z]).is_err());
        assert!(WallMotion::<3>::piecewise_linear(vec![], vec![]).is_err());
    }
}
