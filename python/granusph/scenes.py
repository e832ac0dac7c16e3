"""Scene builders: particles on a lattice, walls, and the validation cases.

All builders place particles at cell centres of a lattice of spacing ``dx``, so that
sediment and walls share one lattice (physics.md, "Walls").
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from . import _checks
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
    "axisymmetric_collapse",
    "flume_impact",
    "lube_2005_runout",
    "lube_2005_height",
    "lube_2004_runout",
    "lube_2004_height",
]


def _positive(name, value, unit="m"):
    _checks.positive(name, value, unit)


#: Most lattice points a builder makes (about 2.4 GB of 3D coordinates): a spacing far
#: too small for the box is refused before anything is allocated.
MAX_LATTICE_POINTS = 10**8


class LatticeTooLargeError(ParameterError):
    """A lattice beyond :data:`MAX_LATTICE_POINTS`, raised by :func:`block` naming its
    spacing; a builder whose argument sized the box names that instead
    (:func:`_sized_by`)."""

    def __init__(self, message, count, dx):
        super().__init__(message)
        self.count, self.dx = count, dx


def _sized_by(name: str, value, what: str):
    """Re-raises a lattice too large from the block inside as an error of the argument
    ``name`` that sized it (``what``: the walls it sets, in words)."""
    return _checks.blamed_on(
        name, value, LatticeTooLargeError,
        lambda e: f"small enough that {what} hold at most {MAX_LATTICE_POINTS:.0e} lattice "
                  f"points at the spacing {e.dx} m (these would hold {e.count:.3g})")


def _layers(layers) -> int:
    if isinstance(layers, (bool, np.bool_)) or not isinstance(layers, (int, np.integer)) \
            or layers < 1:
        raise ParameterError(f"invalid parameter `layers` = {layers!r}: must be a whole "
                             "number >= 1")
    return int(layers)


def _at_least_two(name, length, dx_name, dx):
    """A scene dimension must span at least two particle spacings."""
    if length < 2 * dx:
        raise ParameterError(f"invalid parameter `{dx_name}` = {dx}: must be at most half of "
                             f"`{name}` ({length} m), so that the scene spans two particles")


def _check_footprint(dx, half_width, height, floor):
    """A column's (name, value) half-width and height span two spacings each; its floor's
    (name, value) half-length, unless None (the default), is at least the half-width."""
    _at_least_two(*half_width, "particle_spacing", dx)
    _at_least_two(*height, "particle_spacing", dx)
    (width_name, width), (floor_name, length) = half_width, floor
    if length is not None:
        _positive(floor_name, length)
        if length < width:
            raise ParameterError(f"invalid parameter `{floor_name}` = {length}: must be at "
                                 f"least `{width_name}` = {width} (m)")


def _axis(lo: float, hi: float, dx: float) -> np.ndarray:
    n = int(round((hi - lo) / dx))
    return lo + (np.arange(n) + 0.5) * dx


def _whole(value: float, dx: float) -> float:
    """``value`` (m) as a whole number of spacings ``dx``: itself where it is one already
    (to 1e-9 of a spacing), else the nearest multiple (at least one)."""
    cells = value / dx
    if abs(cells - round(cells)) <= 1e-9 * max(1.0, cells):
        return value
    return max(1, round(cells)) * dx


def block(lower: Sequence[float], upper: Sequence[float], dx: float, *,
          name: str = "dx") -> np.ndarray:
    """Cell centres of the lattice filling the box ``[lower, upper]`` (m), shape (N, dim).

    The box sides should be multiples of ``dx``; the count per axis is rounded. ``name``
    is the spacing's name in the caller's terms, for the errors.
    """
    _positive(name, dx)
    lower = _checks.real_array("lower", lower, objects=True)
    upper = _checks.real_array("upper", upper, objects=True)
    if lower.shape != upper.shape or lower.ndim != 1 or lower.size not in (2, 3):
        raise ParameterError(f"`lower` and `upper` must be corners of 2 or 3 coordinates (m), "
                             f"got shapes {lower.shape} and {upper.shape}")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ParameterError("`lower` and `upper` must be finite (m)")
    if np.any(upper <= lower):
        raise ParameterError("`lower` and `upper` must be corners with upper > lower")
    count = float(np.prod(np.round((upper - lower) / dx)))
    if count > MAX_LATTICE_POINTS:
        raise LatticeTooLargeError(
            f"invalid parameter `{name}` = {dx}: the box from {lower.tolist()} to "
            f"{upper.tolist()} m would hold {count:.3g} lattice points, more than "
            f"{MAX_LATTICE_POINTS:.0e}", count, dx)
    axes = [_axis(a, b, dx) for a, b in zip(lower, upper)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def cylinder(center: Sequence[float], radius: float, height: float, dx: float,
             base: float = 0.0, *, name: str = "dx") -> np.ndarray:
    """3D cell centres inside a vertical cylinder (axis along z) of ``radius`` and
    ``height`` (m) standing on ``z = base``, shape (N, 3).

    The lattice is aligned with the axis: its points lie at ``dx/2, 3 dx/2, ...`` from
    the planes ``x = cx`` and ``y = cy``, so that a quarter of it sits on the lattice of
    its mirror images across those planes (whether or not ``radius`` is a multiple of
    ``dx``). The height is rounded to whole spacings.
    """
    _positive("radius", radius)
    _positive("height", height)
    _positive(name, dx)
    if np.shape(center) != (2,):
        raise ParameterError(f"invalid parameter `center` = {center!r}: must be the axis's "
                             "(x, y) (m)")
    cx, cy = _checks.vector("center", center, 2, "m")
    if not _checks.is_finite(base):
        raise _checks.error("base", base, "a finite height (m)")
    if radius <= dx / math.sqrt(2.0):
        raise _checks.error("radius", radius, f"greater than dx / sqrt(2) = "
                            f"{dx / math.sqrt(2.0):.6g} (m), the distance from the axis to "
                            "the lattice's nearest points, so that the cylinder holds one")
    # Whole spacings from the axis to the lattice's edge (the radius itself if it is one).
    reach = radius if _whole(radius, dx) == radius else math.ceil(radius / dx) * dx
    pts = block([cx - reach, cy - reach, base], [cx + reach, cy + reach, base + height], dx,
                name=name)
    keep = (pts[:, 0] - cx) ** 2 + (pts[:, 1] - cy) ** 2 < radius**2
    return pts[keep]


def _check_noise(position_noise: float, seed: int) -> None:
    _checks.in_range("position_noise", position_noise,
                     "in [0, 0.1] (a fraction of the particle spacing)",
                     lambda p: 0.0 <= p <= 0.1)
    _checks.count("seed", seed, 0, "a random seed")


def _add_sand(sim: Simulation, lattice: np.ndarray, material, initial_stress,
              position_noise: float, seed: int) -> None:
    """Adds the sediment on ``lattice``, each particle moved by a uniform random offset of
    at most ``position_noise`` dx per axis (seeded, so the same arguments give the same
    scene). A geostatic stress is that of the unperturbed lattice: computed on the offset
    points, the offsets would move particles between the vertical columns it is taken
    over (their centres sit on the boundaries of its column bins) and change their depth
    by a spacing or more. (Its returns onto the cone then happen on the lattice, so the
    scene's ``geostatic_returned`` count reads 0.) The callers check ``position_noise``
    before they build anything."""
    if position_noise == 0.0:
        sim.add_sediment(lattice, material, initial_stress=initial_stress)
        return
    if isinstance(initial_stress, str) and initial_stress == "geostatic":
        reference = Simulation(sim.dim, particle_spacing=sim.particle_spacing,
                               gravity=tuple(sim.gravity))
        reference.add_sediment(lattice, material, initial_stress="geostatic")
        initial_stress = reference.cauchy_stress
    offsets = np.random.default_rng(seed).uniform(-1.0, 1.0, lattice.shape)
    sim.add_sediment(lattice + position_noise * sim.particle_spacing * offsets, material,
                     initial_stress=initial_stress)


def wall_layers(smoothing_length: float, dx: float) -> int:
    """Layers of wall particles that fill the kernel support: ``ceil(2h / dx)``."""
    _positive("smoothing_length", smoothing_length)
    _positive("dx", dx)
    return int(math.ceil(2.0 * smoothing_length / dx - 1e-9))


def box(lower: Sequence[float], upper: Sequence[float], dx: float, layers: int, *,
        open_top: bool = True, sides: Optional[Sequence[bool]] = None) -> np.ndarray:
    """Wall particles around the box ``[lower, upper]`` (m): ``layers`` lattice layers
    outside each face. The last axis is vertical; with ``open_top`` there is no lid.
    ``sides`` (one flag per horizontal axis) drops the side walls normal to an axis with
    False, leaving the floor (and the lid, if any) extending ``layers`` cells past the
    box along that axis; the side walls of the other axes stay."""
    _positive("dx", dx)
    layers = _layers(layers)
    lower = _checks.real_array("lower", lower, objects=True)
    upper = _checks.real_array("upper", upper, objects=True)
    if lower.ndim != 1:
        raise ParameterError(f"`lower` and `upper` must be corners of 2 or 3 coordinates (m), "
                             f"got shapes {lower.shape} and {upper.shape}")
    dim = lower.size
    pad = layers * dx
    sides = [True] * (dim - 1) if sides is None else list(sides)
    if len(sides) != dim - 1:
        raise ParameterError(f"invalid parameter `sides` = {sides!r}: must have one flag per "
                             f"horizontal axis ({dim - 1})")
    outer_lo = lower - pad
    outer_hi = upper + pad
    if open_top:
        outer_hi[-1] = upper[-1]
    pts = block(outer_lo, outer_hi, dx)
    inside = np.all((pts > lower) & (pts < upper), axis=1)
    keep = ~inside
    # The side walls' band: neither below the floor nor above the lid.
    band = (pts[:, -1] > lower[-1]) & (pts[:, -1] < upper[-1])
    for axis, has_side in enumerate(sides):
        if not has_side:
            # The side walls normal to this axis: the band's points beyond the box along it.
            beyond = (pts[:, axis] < lower[axis]) | (pts[:, axis] > upper[axis])
            keep &= ~(band & beyond)
    return pts[keep]


def floor(x_min: float, x_max: float, dx: float, layers: int, *, top: float = 0.0) -> np.ndarray:
    """A 2D floor: ``layers`` rows of wall particles below ``y = top`` spanning
    ``[x_min, x_max]`` (m) and ``layers`` cells beyond each end."""
    for name, value in (("x_min", x_min), ("x_max", x_max), ("top", top)):
        if not _checks.is_finite(value):
            raise _checks.error(name, value, "a finite coordinate (m)")
    if not x_min < x_max:
        raise ParameterError(f"invalid parameters `x_min` = {x_min}, `x_max` = {x_max}: must "
                             "be finite with x_min < x_max (m)")
    return box([x_min, top], [x_max, top + dx], dx, layers, sides=[False])


def _aspects(aspect) -> np.ndarray:
    """The aspect ratio(s) of a reference law, finite and > 0."""
    a = _checks.real_array("aspect", aspect, objects=True).reshape(np.shape(aspect))
    if not (np.all(np.isfinite(a)) and np.all(a > 0)):
        raise _checks.error("aspect", aspect, "finite and > 0 (a number or an array)")
    return a


def lube_2005_runout(aspect):
    """Lube et al. (2005) plane-strain runout ``d_inf/d0``: ``1 + 1.2 a`` for
    ``a <= 2.3``, ``1 + 1.9 a^(2/3)`` above (seed Eqs. 33)."""
    a = _aspects(aspect)
    return np.where(a <= 2.3, 1 + 1.2 * a, 1 + 1.9 * a ** (2.0 / 3.0))


def lube_2005_height(aspect, theta: float = 1.0):
    """Lube et al. (2005) final height ``h_inf/d0``: ``a`` for ``a <= 1.15``,
    ``theta a^(2/5)`` above (seed Eq. 34)."""
    a = _aspects(aspect)
    return np.where(a <= 1.15, a, theta * a**0.4)


def lube_2004_runout(aspect):
    """Lube et al. (2004) axisymmetric runout ``r_inf/r0``: ``1 + 1.24 a`` for
    ``a <= 1.7``, ``1 + 1.6 a^(1/2)`` above (seed Eq. 37)."""
    a = _aspects(aspect)
    return np.where(a <= 1.7, 1 + 1.24 * a, 1 + 1.6 * np.sqrt(a))


def lube_2004_height(aspect):
    """Lube et al. (2004) final height ``h_inf/r0``: ``a`` for ``a <= 1``,
    ``0.88 a^(1/6)`` above (seed Eq. 38)."""
    a = _aspects(aspect)
    return np.where(a <= 1.0, a, 0.88 * a ** (1.0 / 6.0))


def _sand(density, youngs_modulus, poisson_ratio, friction_angle, dilation_angle, cohesion,
          match):
    return DruckerPrager(density=density, youngs_modulus=youngs_modulus,
                         poisson_ratio=poisson_ratio, friction_angle=friction_angle,
                         dilation_angle=dilation_angle, cohesion=cohesion, match=match)


def column_collapse(dim: int = 2, *, aspect: float = 2.0, d0: float = 0.2,
                    friction_angle: float = 37.0, particle_spacing: float = 0.02,
                    density: float = 2016.0, youngs_modulus: float = 20.16e6,
                    poisson_ratio: float = 0.3, dilation_angle: float = 0.0,
                    cohesion: float = 0.0, match: str = "plane_strain",
                    initial_stress: str = "geostatic", half: bool = False,
                    floor_length: Optional[float] = None, position_noise: float = 0.0,
                    seed: int = 0, **simulation_options) -> Simulation:
    """The seed's §4.1 plane-strain column collapse (Lube et al. 2005), ready to run.

    A symmetric column of full width ``2 d0`` and height ``aspect * d0`` centred on
    ``x = 0``, standing on a no-slip floor at ``y = 0``; the gate is removed at t = 0.
    With ``half=True`` only the half ``x > 0`` is modelled, against a mirror plane at
    ``x = 0`` (the same problem at half the cost). Defaults are the seed's (cases.md §1):
    ``dx = 0.02 m``, ``h = 1.5 dx``, ``E = 20.16 MPa``, ``nu = 0.3``, ``c = 0``,
    ``psi = 0``, ``rho_0 = 2016 kg/m^3`` (implied by its ``dt``), plane-strain
    Drucker–Prager match.

    Parameters
    ----------
    floor_length : float, optional
        Half-length of the floor (m); default 1.5 times Lube's runout plus 4 dx.
    position_noise : float, optional
        Moves each sediment particle's initial position by a uniform random offset of at
        most this fraction of the particle spacing per axis (default 0; at most 0.1),
        drawn with ``seed`` (default 0, so a run stays reproducible); a geostatic
        stress is that of the unperturbed lattice. A collapse's runout is sensitive to
        the regularity of its start: offsets of 1e-3 dx and more scatter it by a few
        percent, 1e-9 dx does not move it (docs/stability.md), so an ensemble over seeds
        gives the spread of a result.
    **simulation_options
        Passed to :class:`Simulation` (``threads``, ``cfl``, ``smoothing_length``, ...).

    Returns
    -------
    Simulation
        With ``scene`` (a dict of the case's parameters) set. It records the column as
        built: ``d0`` and ``h0`` are whole numbers of spacings, rounded to the nearest
        where the arguments are not (``aspect`` is then ``h0 / d0``), and
        ``scene["requested"]`` holds the arguments.
    """
    if dim != 2:
        raise ParameterError(f"invalid parameter `dim` = {dim!r}: column_collapse is the "
                             "plane-strain case, must be 2 (see axisymmetric_collapse)")
    _positive("aspect", aspect, "dimensionless")
    _positive("d0", d0)
    _positive("particle_spacing", particle_spacing)
    dx = particle_spacing
    _check_footprint(dx, ("d0", d0), ("aspect * d0", aspect * d0),
                     ("floor_length", floor_length))
    material = _sand(density, youngs_modulus, poisson_ratio, friction_angle, dilation_angle,
                     cohesion, match)
    half = _checks.flag("half", half)
    if half:
        if "symmetry_planes" in simulation_options:
            raise ParameterError("`symmetry_planes` is set by `half=True` (the plane x = 0): "
                                 "pass half=False to give planes of your own")
        simulation_options["symmetry_planes"] = [(0, 0.0)]
    sim = Simulation(2, particle_spacing=dx, **simulation_options)
    _check_noise(position_noise, seed)
    # The column as built: whole spacings wide and high (the floor's lattice too).
    requested = dict(d0=d0, h0=aspect * d0, aspect=aspect)
    d0, h0 = _whole(d0, dx), _whole(aspect * d0, dx)
    if (d0, h0) != (requested["d0"], requested["h0"]):
        aspect = h0 / d0
    sand = block([0.0 if half else -d0, 0.0], [d0, h0], dx, name="particle_spacing")
    # The argument that sizes the floor: its length, or the column's aspect (through
    # the default length, 1.5 times Lube's runout).
    sized_floor = ("aspect", requested["aspect"]) if floor_length is None else \
        ("floor_length", floor_length)
    if floor_length is None:
        floor_length = 1.5 * float(lube_2005_runout(aspect)) * d0 + 4 * dx
    length = math.ceil(floor_length / dx) * dx
    layers = wall_layers(sim.smoothing_length, dx)
    start = -layers * dx if half else -length
    with _sized_by(*sized_floor, "the floor's layers"):
        sim.add_wall(floor(start, length, dx, layers))
    _add_sand(sim, sand, material, initial_stress, position_noise, seed)
    sim.scene = dict(case="column_collapse", dim=2, aspect=aspect, d0=d0, h0=h0,
                     friction_angle=friction_angle, match=match, particle_spacing=dx,
                     initial_stress=initial_stress, floor_half_length=length, half=half,
                     position_noise=position_noise, seed=seed,
                     origin=0.0, runout_side="right" if half else "mean",
                     material=material, requested=requested)
    return sim


def axisymmetric_collapse(*, aspect: float = 1.0, r0: float = 0.2,
                          friction_angle: float = 37.0, particle_spacing: float = 0.01,
                          density: float = 2016.0, youngs_modulus: float = 20.16e6,
                          poisson_ratio: float = 0.3, dilation_angle: float = 0.0,
                          cohesion: float = 0.0, match: str = "compression_cone",
                          initial_stress: str = "geostatic", quarter: bool = True,
                          floor_radius: Optional[float] = None, position_noise: float = 0.0,
                          seed: int = 0, **simulation_options) -> Simulation:
    """The seed's §4.2 axisymmetric collapse of a sand cylinder (Lube et al. 2004).

    A cylinder of radius ``r0`` and height ``aspect * r0`` on a no-slip floor at
    ``z = 0``, axis at ``x = y = 0``. With ``quarter=True`` (default) only ``x, y > 0``
    is modelled between two mirror planes. Defaults as the seed (cases.md §2):
    ``dx = 0.01 m``, ``h = 1.5 dx``, the elastic constants of §4.1, compression-cone
    Drucker–Prager match. ``position_noise`` and ``seed`` as in :func:`column_collapse`.
    The lattice is aligned with the axis, so that the quarter's mirror images continue
    it; ``sim.scene`` records the height as built, a whole number of spacings (``aspect``
    is then ``h0 / r0``), and ``scene["requested"]`` the arguments.
    """
    _positive("aspect", aspect, "dimensionless")
    _positive("r0", r0)
    _positive("particle_spacing", particle_spacing)
    dx = particle_spacing
    _check_footprint(dx, ("r0", r0), ("aspect * r0", aspect * r0),
                     ("floor_radius", floor_radius))
    # The scene records the material the sediment gets (match=None: the 3D default).
    material = _sand(density, youngs_modulus, poisson_ratio, friction_angle, dilation_angle,
                     cohesion, match).for_dimension(3)
    quarter = _checks.flag("quarter", quarter)
    if quarter:
        if "symmetry_planes" in simulation_options:
            raise ParameterError("`symmetry_planes` is set by `quarter=True` (the planes x = 0 "
                                 "and y = 0): pass quarter=False to give planes of your own")
        simulation_options["symmetry_planes"] = [(0, 0.0), (1, 0.0)]
    sim = Simulation(3, particle_spacing=dx, **simulation_options)
    # The cylinder as built: whole spacings high, on a lattice aligned with the axis.
    requested = dict(r0=r0, h0=aspect * r0, aspect=aspect)
    h0 = _whole(aspect * r0, dx)
    if h0 != requested["h0"]:
        aspect = h0 / r0
    pts = cylinder((0.0, 0.0), r0, h0, dx, name="particle_spacing")
    if quarter:
        pts = pts[(pts[:, 0] > 0) & (pts[:, 1] > 0)]
    _check_noise(position_noise, seed)
    sized_floor = ("aspect", requested["aspect"]) if floor_radius is None else \
        ("floor_radius", floor_radius)
    if floor_radius is None:
        floor_radius = 1.4 * float(lube_2004_runout(aspect)) * r0 + 4 * dx
    extent = math.ceil(floor_radius / dx) * dx
    layers = wall_layers(sim.smoothing_length, dx)
    lo = -layers * dx if quarter else -extent
    with _sized_by(*sized_floor, "the floor plate's layers"):
        plate = block([lo, lo, -layers * dx], [extent, extent, 0.0], dx)
    sim.add_wall(plate)
    _add_sand(sim, pts, material, initial_stress, position_noise, seed)
    sim.scene = dict(case="axisymmetric_collapse", dim=3, aspect=aspect, r0=r0, h0=h0,
                     friction_angle=friction_angle, match=match, particle_spacing=dx,
                     initial_stress=initial_stress, quarter=quarter, origin=(0.0, 0.0),
                     position_noise=position_noise, seed=seed,
                     material=material, requested=requested)
    return sim


def flume_impact(*, friction_angle: float = 35.0, slope: float = 45.0,
                 particle_spacing: float = 0.01, flume_length: float = 2.4,
                 block_length: float = 0.5, block_height: float = 0.3,
                 wall_height: float = 0.3, width: float = 0.3, density: float = 1379.0,
                 youngs_modulus: float = 21.6e6, poisson_ratio: float = 0.3,
                 dilation_angle: float = 0.0, cohesion: float = 0.0,
                 match: str = "plane_strain", initial_stress: str = "geostatic",
                 position_noise: float = 0.0, seed: int = 0,
                 **simulation_options) -> Simulation:
    """The seed's §4.3 case: dry sand down an inclined flume onto a rigid wall
    (Moriguchi et al. 2009), in plane strain.

    The seed's text does not give the apparatus; this is the reconstruction of
    cases.md §3, every number a keyword: a flume of ``flume_length`` (2.4 m) inclined
    at ``slope`` (45 deg), a sand block ``block_length`` (0.5 m) along the flume by
    ``block_height`` (0.3 m) held at its upper end by a back wall and released at
    t = 0, and a rigid wall ``wall_height`` (0.3 m) high, normal to the bed, at its lower
    end. Toyoura sand: ``rho = 1379 kg/m^3``, ``E = 21.6 MPa``, ``nu = 0.3``,
    ``psi = 0``. The scene is built in flume coordinates: x runs down the bed, y is
    normal to it, and gravity is ``g (sin(slope), -cos(slope))`` (so a ``gravity``
    keyword is refused: set ``slope``).

    ``sim.scene["sensor"]`` marks the wall particles of the impact wall's first layer
    (in contact with the sand) and ``sim.scene["sensor_normal"]`` its normal, for
    :func:`granusph.measure.impact_force` with the flume ``width`` (0.3 m).
    ``position_noise`` and ``seed`` as in :func:`column_collapse`. ``sim.scene``
    records the block as built, whole spacings long and high (rounded to the nearest
    where the arguments are not), and ``scene["requested"]`` the arguments.
    """
    for name, value in [("particle_spacing", particle_spacing), ("flume_length", flume_length),
                        ("block_length", block_length), ("block_height", block_height),
                        ("wall_height", wall_height), ("width", width)]:
        _positive(name, value)
    slope = _checks.in_range("slope", slope, "in [0, 90) (degrees)", lambda s: 0.0 <= s < 90.0)
    _check_noise(position_noise, seed)
    dx = particle_spacing
    _at_least_two("block_length", block_length, "particle_spacing", dx)
    _at_least_two("block_height", block_height, "particle_spacing", dx)
    if block_length >= flume_length:
        raise ParameterError(f"invalid parameter `block_length` = {block_length}: must be "
                             f"shorter than `flume_length` = {flume_length} (m), which ends "
                             "at the impact wall")
    if "gravity" in simulation_options:
        raise ParameterError("invalid parameter `gravity`: the flume's gravity follows from "
                             "`slope`, g (sin(slope), -cos(slope)); set `slope` instead")
    theta = math.radians(slope)
    g = 9.81
    simulation_options["gravity"] = (g * math.sin(theta), -g * math.cos(theta))
    material = _sand(density, youngs_modulus, poisson_ratio, friction_angle, dilation_angle,
                     cohesion, match)
    sim = Simulation(2, particle_spacing=dx, **simulation_options)
    layers = wall_layers(sim.smoothing_length, dx)
    pad = layers * dx
    L = math.ceil(flume_length / dx) * dx
    with _sized_by("flume_length", flume_length, "the bed's layers"):
        bed = block([-pad, -pad], [L + pad, 0.0], dx)
    with _sized_by("block_height", block_height, "the back wall's layers"):
        back = block([-pad, 0.0], [0.0, block_height + 4 * pad], dx)
    with _sized_by("wall_height", wall_height, "the impact wall's layers"):
        wall = block([L, 0.0], [L + pad, math.ceil(wall_height / dx) * dx], dx)
    sim.add_wall(bed)
    sim.add_wall(back)
    impact_group = sim.add_wall(wall)
    # The block as built: whole spacings long and high.
    requested = dict(block_length=block_length, block_height=block_height)
    block_length, block_height = _whole(block_length, dx), _whole(block_height, dx)
    _add_sand(sim, block([0.0, 0.0], [block_length, block_height], dx, name="particle_spacing"),
              material, initial_stress, position_noise, seed)
    groups = sim.wall_groups
    wpos = sim.wall_positions
    sensor = (groups == impact_group) & (np.abs(wpos[:, 0] - (L + 0.5 * dx)) < 0.25 * dx)
    sim.scene = dict(case="flume_impact", dim=2, friction_angle=friction_angle, slope=slope,
                     particle_spacing=dx, flume_length=L, block_length=block_length,
                     block_height=block_height, wall_height=wall_height, width=width,
                     match=match, initial_stress=initial_stress, impact_group=impact_group,
                     position_noise=position_noise, seed=seed,
                     sensor=sensor, sensor_normal=np.array([-1.0, 0.0]), material=material,
                     requested=requested)
    return sim
