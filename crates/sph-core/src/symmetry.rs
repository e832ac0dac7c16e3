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
//! Reflecting by both is a translation by twice the slice's width, one way or the
//! other by the order of the reflections, so such a combination of planes gives two
//! images. No sediment particle has a translated neighbour while the planes lie at
//! least a neighbour radius apart (checked by the simulation), but the walls built
//! across a plane do: a wall particle at depth `d` behind one plane lies `L + b - d`
//! along the axis from the translated image of a sediment particle at distance `b`
//! from the other plane (`L` the slice's width).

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
    /// For each axis the image reflects along, the plane a point must be near to have
    /// image neighbours: the plane itself, or for a translation the plane reflected by
    /// first (NaN along the other axes).
    near_plane: VecD<D>,
    /// How much nearer than the search radius to [`Self::near_plane`]: 0 for a
    /// reflection, the slice's width for a translation.
    near_less: VecD<D>,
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
    /// Whether particle `x` can have image neighbours within `radius`: along each axis
    /// the image reflects by one plane, `x` lies within `radius` of it; along an axis
    /// it translates by `2 L` (reflecting by plane `f`, then by the other), within
    /// `radius - L` of `f`.
    #[inline]
    pub fn near(&self, x: &VecD<D>, radius: Real) -> bool {
        (0..D).all(|a| {
            let plane = self.near_plane[a];
            plane.is_nan() || (x[a] - plane).abs() < radius - self.near_less[a]
        })
    }
}

/// Checks the planes (axes below `D`, at most two per axis, two on one axis at least
/// `min_gap` apart: the neighbour radius, so that no sediment pair reaches across the
/// slice they bound to a twice-reflected neighbour) and returns every image: one for
/// each set of planes, in the order of their masks (image `2^k - 1` reflects by plane
/// `k` alone; a set with both planes of an axis translates, reflecting by the one of
/// the lower index first), then, for the sets with both planes of some axes, the same
/// sets with the other orders of those reflections.
pub fn images<const D: usize>(planes: &[SymmetryPlane], min_gap: Real) -> Result<Vec<Image<D>>> {
    for (k, p) in planes.iter().enumerate() {
        if p.axis >= D {
            return Err(SphError::InvalidInput(format!(
                "symmetry plane {k}: the axis is {}, must be below {D}",
                p.axis
            )));
        }
        if !p.position.is_finite() {
            return Err(SphError::InvalidInput(format!(
                "symmetry plane {k}: the position is {}, must be finite (m)",
                p.position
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
    let masks = 1u32..(1 << planes.len());
    let first = masks.clone().map(|mask| image_of(planes, mask, &[]));
    let others = masks.flat_map(|mask| {
        // The axes along which the set holds both planes: the two orders of their
        // reflections are two translations.
        let axes: Vec<usize> = (0..D)
            .filter(|&a| positions_on_axis(planes, mask, a).len() == 2)
            .collect();
        // Every subset of those axes but the empty one takes the other order.
        (1u32..(1 << axes.len())).map(move |swap| {
            let swapped: Vec<usize> = (0..axes.len())
                .filter(|&b| swap & (1 << b) != 0)
                .map(|b| axes[b])
                .collect();
            image_of(planes, mask, &swapped)
        })
    });
    Ok(first.chain(others).collect())
}

/// The positions of the planes of `mask` normal to `axis`, in the order of their indices.
fn positions_on_axis(planes: &[SymmetryPlane], mask: u32, axis: usize) -> Vec<Real> {
    planes
        .iter()
        .enumerate()
        .filter(|(k, p)| p.axis == axis && mask & (1 << k) != 0)
        .map(|(_, p)| p.position)
        .collect()
}

/// The image by the planes of `mask`: along an axis with one of them a reflection;
/// along one with both a translation, reflecting first by the plane of the lower index,
/// or of the higher along the axes in `swapped`.
fn image_of<const D: usize>(planes: &[SymmetryPlane], mask: u32, swapped: &[usize]) -> Image<D> {
    let mut sign = VecD::<D>::repeat(1.0);
    let mut offset = VecD::<D>::zeros();
    let mut near_plane = VecD::<D>::repeat(Real::NAN);
    let mut near_less = VecD::<D>::zeros();
    for a in 0..D {
        match positions_on_axis(planes, mask, a)[..] {
            [c] => {
                sign[a] = -1.0;
                offset[a] = 2.0 * c;
                near_plane[a] = c;
            }
            [c0, c1] => {
                // x -> 2 s - (2 f - x) = x + 2 (s - f), reflecting by f first.
                let (f, s) = if swapped.contains(&a) {
                    (c1, c0)
                } else {
                    (c0, c1)
                };
                offset[a] = 2.0 * (s - f);
                near_plane[a] = f;
                near_less[a] = (s - f).abs();
            }
            _ => {}
        }
    }
    Image {
        sign,
        offset,
        near_plane,
        near_less,
    }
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
        assert!(im[2].near(&x, 0.25) && !im[2].near(&x, 0.15));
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
        // Seven sets of planes, and the two with both y planes once more, reflected by
        // them in the other order.
        assert_eq!(im.len(), 9);
        let x = VecD::<3>::new(0.1, 0.45, 0.2);
        // Across y = 0.5 alone, and with x = 0.
        assert_eq!(im[1].point(&x), VecD::<3>::new(0.1, 0.55, 0.2));
        assert_eq!(im[5].point(&x), VecD::<3>::new(-0.1, 0.55, 0.2));
        assert!(im[1].near(&x, 0.1) && !im[0].near(&x, 0.1));
        // Both y planes: translations by twice the width, 0.5, one way and the other,
        // their vectors and tensors unchanged along y; with x = 0 reflected across it.
        let (up, down) = (im[2], im[7]);
        assert_eq!(up.point(&x), VecD::<3>::new(0.1, 1.45, 0.2));
        assert_eq!(down.point(&x), VecD::<3>::new(0.1, -0.55, 0.2));
        assert_eq!(im[6].point(&x), VecD::<3>::new(-0.1, 1.45, 0.2));
        assert_eq!(im[8].point(&x), VecD::<3>::new(-0.1, -0.55, 0.2));
        let v = VecD::<3>::new(1.0, 2.0, 3.0);
        assert_eq!(up.vector(&v), v);
        assert_eq!(im[6].vector(&v), VecD::<3>::new(-1.0, 2.0, 3.0));
        // A translation by 2 L = 1 reaches a point within r - L of the plane it reflects
        // by first: up (y = 0 first) from near y = 0, down (y = 0.5 first) from near
        // y = 0.5; none within a radius below the width, as the sediment's search is.
        let low = VecD::<3>::new(0.05, 0.1, 0.2);
        assert!(up.near(&low, 0.7) && !up.near(&low, 0.55));
        assert!(!down.near(&low, 0.7) && down.near(&x, 0.6));
        let mid = VecD::<3>::new(0.05, 0.25, 0.2);
        assert!([up, down].iter().all(|i| !i.near(&mid, 0.5)));
        assert!(im[4].near(&mid, 1.0));
    }
}
