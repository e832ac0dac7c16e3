//! Mirror symmetry planes: model half (or a quarter) of a symmetric scene.
//!
//! A plane normal to an axis at a coordinate reflects the sediment into image particles
//! that take part in every sum of the step (deformation gradient, momentum, wall
//! extrapolation, kernel sums). An image of particle j has the reflected position,
//! the reflected displacement `S du_j` and the reflected stress `S P_j S`, with `S` the
//! diagonal of signs. With two planes there are three images (each plane and both).
//!
//! Two planes may be normal to the same axis: the scene is then a slice between two
//! mirrors (a plane-strain slab run in 3D, or a channel with frictionless side walls).
//! Reflecting by both is a translation, not an image the sums need as long as the
//! planes lie at least a neighbour radius apart (checked by the simulation), so such
//! combinations are void: they have no neighbours.

use crate::error::{Result, SphError};
use crate::math::{MatD, Real, VecD};

/// A mirror plane `x[axis] = position` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymmetryPlane {
    /// The axis normal to the plane.
    pub axis: usize,
    /// The plane's coordinate along that axis (m).
    pub position: Real,
}

/// The reflection by a set of planes: `x -> S x + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Image<const D: usize> {
    sign: VecD<D>,
    offset: VecD<D>,
    /// The planes this image reflects by, as the bits of their indices.
    mask: u32,
    /// Reflects by two planes normal to one axis: never a neighbour (see the module).
    void: bool,
}

impl<const D: usize> Image<D> {
    /// Image position of `x`.
    #[inline]
    pub fn point(&self, x: &VecD<D>) -> VecD<D> {
        x.component_mul(&self.sign) + self.offset
    }
    /// The point from which every `y` lies as `x` lies from the image of `y`, with the
    /// image's signs: `preimage(x) - y = sign (x - image(y))` component by component (up
    /// to rounding), so `|x - image(y)| = |preimage(x) - y|`.
    #[inline]
    pub fn preimage(&self, x: &VecD<D>) -> VecD<D> {
        (x - self.offset).component_mul(&self.sign)
    }
    /// Image of a vector (displacement, velocity).
    #[inline]
    pub fn vector(&self, v: &VecD<D>) -> VecD<D> {
        v.component_mul(&self.sign)
    }
    /// Image of a tensor: `S P S`.
    #[inline]
    pub fn tensor(&self, p: &MatD<D>) -> MatD<D> {
        p.component_mul(&(self.sign * self.sign.transpose()))
    }
    /// Whether particle `x` can have image neighbours within `radius`: it lies within
    /// `radius` of every plane this image reflects by.
    #[inline]
    pub fn near(&self, x: &VecD<D>, planes: &[SymmetryPlane], radius: Real) -> bool {
        !self.void
            && planes
                .iter()
                .enumerate()
                .filter(|(k, _)| self.mask & (1 << k) != 0)
                .all(|(_, p)| (x[p.axis] - p.position).abs() < radius)
    }
}

/// Checks the planes (axes below `D`, at most two per axis, two on one axis at least
/// `min_gap` apart: the neighbour radius, so that no pair reaches across the slice they
/// bound to a twice-reflected neighbour) and returns every image, in the order of their
/// masks (image `2^k - 1` reflects by plane `k` alone).
pub fn images<const D: usize>(planes: &[SymmetryPlane], min_gap: Real) -> Result<Vec<Image<D>>> {
    for (k, p) in planes.iter().enumerate() {
        if p.axis >= D || !p.position.is_finite() {
            return Err(SphError::InvalidInput(format!(
                "symmetry plane {k}: the axis must be below {D} and the position finite"
            )));
        }
        let mut same_axis = planes[..k].iter().filter(|q| q.axis == p.axis);
        if let Some(q) = same_axis.next() {
            if same_axis.next().is_some() {
                return Err(SphError::InvalidInput(format!(
                    "symmetry plane {k}: more than two planes normal to axis {}",
                    p.axis
                )));
            }
            let gap = (p.position - q.position).abs();
            if gap == 0.0 {
                return Err(SphError::InvalidInput(format!(
                    "symmetry plane {k}: two planes normal to axis {} at the same position",
                    p.axis
                )));
            }
            if gap < min_gap {
                return Err(SphError::InvalidInput(format!(
                    "symmetry planes normal to axis {} lie {gap:.4e} m apart: two planes normal to one axis must be at least the neighbour radius 2 h (1 + skin) = {min_gap:.4e} m apart",
                    p.axis
                )));
            }
        }
    }
    Ok((1u32..(1 << planes.len()))
        .map(|mask| {
            let mut sign = VecD::<D>::repeat(1.0);
            let mut offset = VecD::<D>::zeros();
            let mut void = false;
            for (k, p) in planes.iter().enumerate() {
                if mask & (1 << k) != 0 {
                    void |= sign[p.axis] < 0.0;
                    sign[p.axis] = -1.0;
                    offset[p.axis] = 2.0 * p.position;
                }
            }
            Image {
                sign,
                offset,
                mask,
                void,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_planes_give_three_images() {
        let planes = [
            SymmetryPlane {
                axis: 0,
                position: 0.0,
            },
            SymmetryPlane {
                axis: 1,
                position: 1.0,
            },
        ];
        let im = images::<3>(&planes, 0.1).unwrap();
        assert_eq!(im.len(), 3);
        let x = VecD::<3>::new(0.2, 0.9, 0.5);
        assert_eq!(im[2].point(&x), VecD::<3>::new(-0.2, 1.1, 0.5));
        let p = MatD::<3>::from_fn(|a, b| (a * 3 + b) as f64 + 1.0);
        let q = im[0].tensor(&p);
        assert_eq!(q[(0, 1)], -p[(0, 1)]);
        assert_eq!(q[(0, 0)], p[(0, 0)]);
        assert_eq!(q[(1, 2)], p[(1, 2)]);
        assert!(im[2].near(&x, &planes, 0.25) && !im[2].near(&x, &planes, 0.15));
    }

    #[test]
    fn rejects_bad_planes() {
        let plane = |axis, position| SymmetryPlane { axis, position };
        assert!(images::<2>(&[plane(0, 0.0), plane(0, 0.0)], 0.0).is_err());
        assert!(images::<2>(&[plane(0, 0.0), plane(0, 0.05)], 0.1).is_err());
        assert!(images::<2>(&[plane(0, 0.0), plane(0, 1.0), plane(0, 2.0)], 0.1).is_err());
        assert!(images::<2>(
            &[SymmetryPlane {
                axis: 2,
                position: 0.0
            }],
            0.1
        )
        .is_err());
    }

    #[test]
    fn two_planes_on_one_axis_bound_a_slice() {
        let planes = [
            SymmetryPlane {
                axis: 1,
                position: 0.0,
            },
            SymmetryPlane {
                axis: 1,
                position: 0.5,
            },
            SymmetryPlane {
                axis: 0,
                position: 0.0,
            },
        ];
        let im = images::<3>(&planes, 0.1).unwrap();
        assert_eq!(im.len(), 7);
        let x = VecD::<3>::new(0.1, 0.45, 0.2);
        // Across y = 0.5 alone, and with x = 0.
        assert_eq!(im[1].point(&x), VecD::<3>::new(0.1, 0.55, 0.2));
        assert_eq!(im[5].point(&x), VecD::<3>::new(-0.1, 0.55, 0.2));
        assert!(im[1].near(&x, &planes, 0.1) && !im[0].near(&x, &planes, 0.1));
        // Both y planes: void, even for a point near both.
        let both = [im[2], im[6]];
        let mid = VecD::<3>::new(0.05, 0.25, 0.2);
        assert!(both.iter().all(|i| !i.near(&mid, &planes, 1.0)));
        assert!(im[4].near(&mid, &planes, 1.0));
    }
}
