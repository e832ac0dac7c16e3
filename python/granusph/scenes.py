"""Scene builders: particles on a lattice, walls, and the validation cases.

All builders place particles at cell centres of a lattice of spacing ``dx``, so that
sediment and walls share one lattice (physics.md, "Walls").
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from .errors import ParameterError
from .material import DruckerPrager
from .simulation import Simulation

__all__ = [
    "block",
    "cylinder",
    "wall_layers",
    "floor",
    "box",
    "column_collapse",
    "lube_2005_runout",
    "lube_2005_height",
]


def _positive(name, value, unit="m"):
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"invalid parameter `{name}` = {value}: must be > 0 ({unit})")


def _axis(lo: float, hi: float, dx: float) -> np.ndarray:
    n = int(round((hi - lo) / dx))
    return lo + (np.arange(n) + 0.5) * dx


def block(lower: Sequence[float], upper: Sequence[float], dx: float) -> np.ndarray:
    """Cell centres of the lattice filling the box ``[lower, upper]`` (m), shape (N, dim).

    The box sides should be multiples of ``dx``; the count per axis is rounded.
    """
    _positive("dx", dx)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower.shape != upper.shape or lower.ndim != 1 or np.any(upper <= lower):
        raise ParameterError("`lower` and `upper` must be corners with upper > lower")
    axes = [_axis(a, b, dx) for a, b in zip(lower, upper)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def cylinder(center: Sequence[float], radius: float, height: float, dx: float,
             base: float = 0.0) -> np.ndarray:
    """3D cell centres inside a vertical cylinder (axis along z) of ``radius`` and
    ``height`` (m) standing on ``z = base``, shape (N, 3)."""
    _positive("radius", radius)
    _positive("height", height)
    cx, cy = center
    pts = block([cx - radius, cy - radius, base], [cx + radius, cy + radius, base + height], dx)
    keep = (pts[:, 0] - cx) ** 2 + (pts[:, 1] - cy) ** 2 < radius**2
    return pts[keep]


def wall_layers(smoothing_length: float, dx: float) -> int:
    """Layers of wall particles that fill the kernel support: ``ceil(2h / dx)``."""
    return int(math.ceil(2.0 * smoothing_length / dx - 1e-9))


def box(lower: Sequence[float], upper: Sequence[float], dx: float, layers: int, *,
        open_top: bool = True, sides: Optional[Sequence[bool]] = None) -> np.ndarray:
    """Wall particles around the box ``[lower, upper]`` (m): ``layers`` lattice layers
    outside each face. The last axis is vertical; with ``open_top`` there is no lid.
    ``sides`` (one flag per horizontal axis) drops the side walls of an axis with False,
    leaving a floor that extends ``layers`` cells past the box."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    dim = lower.size
    pad = layers * dx
    sides = [True] * (dim - 1) if sides is None else list(sides)
    outer_lo = lower - pad
    outer_hi = upper + pad
    if open_top:
        outer_hi[-1] = upper[-1]
    pts = block(outer_lo, outer_hi, dx)
    inside = np.all((pts > lower) & (pts < upper), axis=1)
    keep = ~inside
    for axis, has_side in enumerate(sides):
        if not has_side:
            # Without side walls along this axis: keep only what lies below the floor.
            keep &= pts[:, -1] < lower[-1]
    return pts[keep]


def floor(x_min: float, x_max: float, dx: float, layers: int, *, top: float = 0.0) -> np.ndarray:
    """A 2D floor: ``layers`` rows of wall particles below ``y = top`` spanning
    ``[x_min, x_max]`` (m) and ``layers`` cells beyond each end."""
    return box([x_min, top], [x_max, top + dx], dx, layers, sides=[False])


def lube_2005_runout(aspect):
    """Lube et al. (2005) plane-strain runout ``d_inf/d0``: ``1 + 1.2 a`` for
    ``a <= 2.3``, ``1 + 1.9 a^(2/3)`` above (seed Eqs. 33)."""
    a = np.asarray(aspect, float)
    return np.where(a <= 2.3, 1 + 1.2 * a, 1 + 1.9 * a ** (2.0 / 3.0))


def lube_2005_height(aspect, theta: float = 1.0):
    """Lube et al. (2005) final height ``h_inf/d0``: ``a`` for ``a <= 1.15``,
    ``theta a^(2/5)`` above (seed Eq. 34)."""
    a = np.asarray(aspect, float)
    return np.where(a <= 1.15, a, theta * a**0.4)


def column_collapse(dim: int = 2, *, aspect: float = 2.0, d0: float = 0.2,
                    friction_angle: float = 37.0, particle_spacing: float = 0.02,
                    density: float = 2016.0, youngs_modulus: float = 20.16e6,
                    poisson_ratio: float = 0.3, dilation_angle: float = 0.0,
                    cohesion: float = 0.0, match: str = "plane_strain",
                    initial_stress: str = "geostatic", floor_length: Optional[float] = None,
                    **simulation_options) -> Simulation:
    """The seed's §4.1 plane-strain column collapse (Lube et al. 2005), ready to run.

    A symmetric column of full width ``2 d0`` and height ``aspect * d0`` centred on
    ``x = 0``, standing on a no-slip floor at ``y = 0``; the gate is removed at t = 0.
    Defaults are the seed's (cases.md §1): ``dx = 0.02 m``, ``h = 1.5 dx``,
    ``E = 20.16 MPa``, ``nu = 0.3``, ``c = 0``, ``psi = 0``, ``rho_0 = 2016 kg/m^3``
    (implied by its ``dt``), plane-strain Drucker–Prager match.

    Parameters
    ----------
    floor_length : float, optional
        Half-length of the floor (m); default 1.5 times Lube's runout plus 4 dx.
    **simulation_options
        Passed to :class:`Simulation` (``threads``, ``cfl``, ``smoothing_length``, ...).

    Returns
    -------
    Simulation
        With ``scene`` (a dict of the case's parameters) set.
    """
    if dim != 2:
        raise ParameterError(f"invalid parameter `dim` = {dim}: column_collapse is the "
                             "plane-strain case, must be 2")
    _positive("aspect", aspect, "dimensionless")
    _positive("d0", d0)
    _positive("particle_spacing", particle_spacing)
    dx = particle_spacing
    material = DruckerPrager(density=density, youngs_modulus=youngs_modulus,
                             poisson_ratio=poisson_ratio, friction_angle=friction_angle,
                             dilation_angle=dilation_angle, cohesion=cohesion, match=match)
    sim = Simulation(2, particle_spacing=dx, **simulation_options)
    h0 = aspect * d0
    sand = block([-d0, 0.0], [d0, h0], dx)
    if floor_length is None:
        floor_length = 1.5 * float(lube_2005_runout(aspect)) * d0 + 4 * dx
    half = math.ceil(floor_length / dx) * dx
    layers = wall_layers(sim.smoothing_length, dx)
    sim.add_wall(floor(-half, half, dx, layers))
    sim.add_sediment(sand, material, initial_stress=initial_stress)
    sim.scene = dict(case="column_collapse", dim=2, aspect=aspect, d0=d0, h0=h0,
                     friction_angle=friction_angle, match=match, particle_spacing=dx,
                     initial_stress=initial_stress, floor_half_length=half,
                     origin=0.0, material=material)
    return sim
