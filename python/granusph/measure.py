"""Measurements of a deposit (physics.md, "Measurements")."""

from __future__ import annotations

import numpy as np

from . import _checks
from .errors import ParameterError


def _origin(name, origin, dim):
    """A 2D origin (a number, x) or a 3D one (a number for both, or (x, y)), in m."""
    allowed = "a finite number (x, m)" if dim == 2 else "a finite number or (x, y) (m)"
    try:
        o = np.asarray(origin, dtype=float)
    except (TypeError, ValueError):
        raise _checks.error(name, origin, f"{allowed} in a {dim}D scene") from None
    if isinstance(origin, (bool, np.bool_, str, bytes)):
        raise _checks.error(name, origin, f"{allowed} in a {dim}D scene")
    if dim == 3 and o.ndim == 0:
        o = np.array([o, o])
    want = () if dim == 2 else (2,)
    if o.shape != want or not np.all(np.isfinite(o)):
        raise ParameterError(f"invalid parameter `{name}` = {origin!r}: must be {allowed} "
                             f"in a {dim}D scene")
    return o

__all__ = [
    "DEFAULT_DEPOSIT_THRESHOLD",
    "deposit_mask",
    "clusters",
    "main_body",
    "runout",
    "radial_runout",
    "final_height",
    "mass_extent",
    "at_rest",
    "impact_force",
    "checkerboard_index",
    "total_energy",
    "mobilised_friction",
]

#: Default deposit threshold on the kernel sum, as a fraction of the interior value.
#: A particle above 0.9 has (nearly) full kernel support, which a layer on the floor
#: gives only where it is about 6 dx thick, so the runout measured on such particles
#: under-reads the deposit's edge by the length of toe thinner than that (tens of
#: spacings on a shallow toe), a bias that vanishes slowly as dx -> 0
#: (docs/validation.md, section 1b). Lower thresholds reach the free-surface particles
#: (0.5-0.7) but also isolated grains (0.39 with h = 1.5 dx) and one-grain-thick sheets
#: thrown ahead, which do not shrink with refinement. Measured on the a = 2 column: 0.9
#: gives 2.47 d0 at dx = 0.02 m and 3.38 d0 at 0.01 m (Lube 3.40); 0.5 gives 5.24 and
#: 4.55.
DEFAULT_DEPOSIT_THRESHOLD = 0.9


def deposit_mask(sim, *, threshold: float = DEFAULT_DEPOSIT_THRESHOLD) -> np.ndarray:
    """Particles that belong to the deposit: sediment kernel sum ``sum_j V_j W_ij`` at
    least ``threshold`` times the interior value (the 95th percentile of the kernel
    sums), so that isolated grains thrown ahead do not count. See
    :data:`DEFAULT_DEPOSIT_THRESHOLD` for the default."""
    threshold = _checks.in_range("threshold", threshold, "in (0, 1]", lambda t: 0.0 < t <= 1.0)
    ks = np.asarray(sim.kernel_sum())
    return ks >= threshold * np.percentile(ks, 95)


def _pairs_within(points: np.ndarray, radius: float):
    """Index pairs ``(i, j)``, ``i < j``, of points closer than ``radius``: a uniform grid
    of cells of that size, each point against the points of its own and adjacent cells."""
    n, dim = points.shape
    cell = np.floor((points - points.min(axis=0)) / radius).astype(np.int64) + 1
    extent = cell.max(axis=0) + 2
    strides = np.cumprod(np.concatenate(([1], extent[:-1])))
    key = cell @ strides
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    first, second = [], []
    for offset in np.ndindex(*(3,) * dim):
        other = key + (np.asarray(offset) - 1) @ strides
        start = np.searchsorted(sorted_key, other, side="left")
        count = np.searchsorted(sorted_key, other, side="right") - start
        total = int(count.sum())
        if total == 0:
            continue
        i = np.repeat(np.arange(n), count)
        within = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
        j = order[np.repeat(start, count) + within]
        near = (i < j) & (np.sum((points[i] - points[j]) ** 2, axis=1) < radius * radius)
        first.append(i[near])
        second.append(j[near])
    if not first:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(first), np.concatenate(second)


def clusters(positions, link: float) -> np.ndarray:
    """Cluster label of each point: points closer than ``link`` (m) belong to one
    cluster, and so, transitively, do their chains. Labels are ``0 .. n_clusters - 1``,
    numbered by each cluster's lowest point index."""
    pos = _checks.real_array("positions", positions)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ParameterError(f"invalid parameter `positions`: shape {pos.shape}, must be (N, 2) or (N, 3)")
    if not np.all(np.isfinite(pos)):
        raise _checks.error("positions", positions,
                            "an (N, 2) or (N, 3) array of finite coordinates (m)")
    link = _checks.positive("link", link, "m")
    n = pos.shape[0]
    label = np.arange(n)
    if n == 0:
        return label
    i, j = _pairs_within(pos, float(link))
    while True:
        lowest = np.minimum(label[i], label[j])
        before = label.copy()
        np.minimum.at(label, i, lowest)
        np.minimum.at(label, j, lowest)
        while True:
            jumped = label[label]
            if np.array_equal(jumped, label):
                break
            label = jumped
        if np.array_equal(before, label):
            break
    return np.unique(label, return_inverse=True)[1].reshape(n)


def main_body(sim, *, link: float = 1.5) -> np.ndarray:
    """Particles of the deposit's main body: the largest cluster of sediment particles
    linked by spacings below ``link`` times the particle spacing (default 1.5, beyond a
    lattice diagonal). The grains and small clumps thrown ahead of the deposit, which
    physics.md's measures leave out, are the particles outside it. Unlike
    :func:`deposit_mask` it keeps the free surface and the floor row."""
    link = _checks.in_range("link", link, ">= 1 (particle spacings)", lambda x: x >= 1.0)
    label = clusters(sim.positions, link * sim.particle_spacing)
    if label.size == 0:
        return np.zeros(0, dtype=bool)
    return label == np.bincount(label).argmax()


def runout(sim, *, origin: float = 0.0, threshold: float = DEFAULT_DEPOSIT_THRESHOLD,
           side: str = "auto") -> float:
    """Runout ``d_inf`` (m): distance from the centreline (or back wall) at ``x = origin``
    to the farthest deposit particle, plus ``dx/2``.

    ``side`` is ``"right"`` or ``"left"`` (one side of a symmetric column), ``"mean"``
    (the mean of both) or ``"max"``; ``"auto"`` (default) takes ``"right"`` against a
    symmetry plane normal to x, the deposit's side where it lies on one side of
    ``origin`` only (a column against a back wall), and ``"mean"`` otherwise. The
    distance is along x, in 2D and in a 3D slab alike (for an axisymmetric deposit see
    :func:`radial_runout`).
    """
    if not _checks.is_finite(origin):
        raise _checks.error("origin", origin, "a finite number: the x of the centreline or "
                            "back wall (m)")
    origin = float(origin)
    x = sim.positions[:, 0] - origin
    keep = deposit_mask(sim, threshold=threshold)
    if side == "auto":
        if any(axis == 0 for axis, _ in sim.symmetry_planes) or not np.any(x[keep] < 0.0):
            side = "right"
        elif not np.any(x[keep] > 0.0):
            side = "left"
        else:
            side = "mean"
    half = 0.5 * sim.particle_spacing
    right = x[keep].max(initial=0.0) + half
    left = -x[keep].min(initial=0.0) + half
    if side == "right":
        return float(right)
    if side == "left":
        return float(left)
    if side == "mean":
        return float(0.5 * (left + right))
    if side == "max":
        return float(max(left, right))
    raise ParameterError(f"invalid parameter `side` = {side!r}: must be right, left, mean or max")


def radial_runout(sim, *, center=(0.0, 0.0), threshold: float = DEFAULT_DEPOSIT_THRESHOLD) -> float:
    """Runout ``r_inf`` (m) of a 3D axisymmetric deposit: the largest horizontal distance
    from the axis at ``center`` to a deposit particle, plus ``dx/2``."""
    if sim.dim != 3:
        raise ParameterError("radial_runout measures a 3D axisymmetric deposit; this scene is "
                             f"{sim.dim}D (use runout)")
    center = _origin("center", center, 3)
    pos = sim.positions
    r = np.hypot(pos[:, 0] - center[0], pos[:, 1] - center[1])
    keep = deposit_mask(sim, threshold=threshold)
    return float(r[keep].max(initial=0.0) + 0.5 * sim.particle_spacing)


def final_height(sim, *, origin=0.0) -> float:
    """Final height ``h_inf`` (m): the highest sediment particle within ``dx`` of the
    centreline (2D: ``x = origin``) or the axis (3D: ``(x, y) = origin``), plus ``dx/2``.
    The vertical axis is the last one."""
    pos = sim.positions
    dx = sim.particle_spacing
    origin = _origin("origin", origin, pos.shape[1])
    if pos.shape[1] == 3:
        cx, cy = origin
        near = np.hypot(pos[:, 0] - cx, pos[:, 1] - cy) <= dx
    else:
        near = np.abs(pos[:, 0] - origin) <= dx
    if not near.any():
        return 0.0
    return float(pos[near, -1].max() + 0.5 * dx)


def mass_extent(sim, *, fraction: float = 0.9, origin=0.0) -> float:
    """Distance (m) from the centreline (2D: ``x = origin``) or the axis (3D: ``(x, y) =
    origin``) within which ``fraction`` of the sediment's mass lies.

    How far a deposit reaches, in a form that converges with the particle spacing and
    the time step. The runout of :func:`runout` converges slowly: it lies where the
    deposit's shallow toe is a few spacings thick, so a change of a fraction of a
    spacing in thickness moves it by many spacings. A mass quantile depends only on
    where the sand is, and an isolated grain carries ``1/N`` of it. It is not Lube's
    runout, which is the deposit's edge (``fraction -> 1``). Both sides of a full column
    are pooled.
    """
    fraction = _checks.in_range("fraction", fraction, "in (0, 1)", lambda f: 0.0 < f < 1.0)
    pos = sim.positions
    origin = _origin("origin", origin, pos.shape[1])
    if pos.shape[1] == 3:
        cx, cy = origin
        d = np.hypot(pos[:, 0] - cx, pos[:, 1] - cy)
    else:
        d = np.abs(pos[:, 0] - origin)
    if d.size == 0:
        return 0.0
    order = np.argsort(d, kind="stable")
    cum = np.cumsum(np.asarray(sim.masses)[order])
    k = int(np.searchsorted(cum, fraction * cum[-1], side="left"))
    return float(d[order[min(k, d.size - 1)]])


def _wall_selection(name: str, selection, walls: int) -> np.ndarray:
    """A mask of ``walls`` wall particles from a mask (bool, one flag a particle) or from
    indices (integers in ``[0, walls)``, each at most once): never an index array read as
    flags."""
    sel = np.asarray(selection)
    if sel.dtype == bool:
        if sel.shape != (walls,):
            raise ParameterError(f"invalid parameter `{name}`: a mask of shape {sel.shape}, "
                                 f"must have one flag per wall particle ({walls})")
        return sel
    if sel.ndim == 1 and (sel.size == 0 or np.issubdtype(sel.dtype, np.integer)):
        index = sel.astype(np.int64)
        if index.size and (index.min() < 0 or index.max() >= walls):
            raise ParameterError(f"invalid parameter `{name}`: wall indices must be in "
                                 f"[0, {walls}), got {index.min()} to {index.max()}")
        if np.unique(index).size != index.size:
            raise ParameterError(f"invalid parameter `{name}`: a wall index appears twice")
        mask = np.zeros(walls, dtype=bool)
        mask[index] = True
        return mask
    raise ParameterError(f"invalid parameter `{name}`: must be an array of bool (one flag per "
                         f"wall particle, {walls}) or of wall indices (integers), got dtype "
                         f"{sel.dtype} and shape {sel.shape}")


def impact_force(sim, sensor, normal, *, width: float = 1.0) -> float:
    """Normal force (N) on a wall from its extrapolated stress (seed Eq. 41):
    ``R = -sum_b P_b : (n (x) n) B dx`` over the ``sensor`` wall particles (those in
    contact with the sand), compression counted positive. In 2D ``B`` is the
    out-of-plane ``width`` (m); in 3D each particle's wall area is ``dx^2``.

    Parameters
    ----------
    sensor : array of bool, shape (walls,), or array of int
        Which wall particles form the sensor: a flag per wall particle (for example
        ``sim.scene["sensor"]``) or their indices.
    normal : array_like, shape (dim,)
        The wall's normal (either orientation).
    """
    stress = sim.wall_stress
    sensor = _wall_selection("sensor", sensor, stress.shape[0])
    dim = stress.shape[1]
    n = _checks.real_array("normal", normal)
    length = np.linalg.norm(n) if n.shape == (dim,) else 0.0
    if not (np.isfinite(length) and length > 0.0):
        raise ParameterError(f"invalid parameter `normal` = {normal!r}: must be a finite, "
                             f"non-zero vector of {dim} components")
    width = _checks.positive("width", width, "m")
    n = n / length
    dx = sim.particle_spacing
    area = width * dx if dim == 2 else dx * dx
    normal_stress = np.einsum("bij,i,j->b", stress[sensor], n, n)
    return float(-normal_stress.sum() * area)


def at_rest(kinetic_energy: float, peak_kinetic_energy: float, *, fraction: float = 1e-4) -> bool:
    """Whether the deposit is at rest: kinetic energy below ``fraction`` of its peak."""
    fraction = _checks.positive("fraction", fraction, "of the peak")
    kinetic_energy = _checks.in_range("kinetic_energy", kinetic_energy, "a finite number >= 0 (J)",
                                      lambda e: e >= 0.0)
    peak_kinetic_energy = _checks.in_range("peak_kinetic_energy", peak_kinetic_energy,
                                           "a finite number >= 0 (J)", lambda e: e >= 0.0)
    return kinetic_energy <= fraction * peak_kinetic_energy


def checkerboard_index(sim, *, threshold: float = DEFAULT_DEPOSIT_THRESHOLD) -> float:
    """How much each particle's mean stress departs from its neighbours' (a checkerboard
    or zig-zag stress field shows as a large value): the RMS over interior particles
    (kernel sum at least ``threshold`` of the interior value) of ``p_i - pbar_i``, over
    the RMS of ``pbar_i``, where ``pbar_i`` is the Shepard average of the neighbours'
    ``p``. A smooth field gives a few hundredths; a checkerboard gives order one."""
    p = np.trace(sim.cauchy_stress, axis1=1, axis2=2) / 3.0
    pbar = np.asarray(sim.neighbor_mean_stress())
    keep = deposit_mask(sim, threshold=threshold)
    if not keep.any():
        return 0.0
    scale = np.sqrt(np.mean(pbar[keep] ** 2))
    if scale == 0.0:
        return 0.0
    return float(np.sqrt(np.mean((p[keep] - pbar[keep]) ** 2)) / scale)


def total_energy(sim) -> float:
    """Kinetic plus gravitational plus stored elastic energy of the sediment, with the
    wall contact's springs where ``wall_contact`` is on (J; J/m in 2D). Plastic flow
    dissipates it; it must never grow by more than round-off."""
    return float(sim.kinetic_energy() + sim.potential_energy() + sim.elastic_energy()
                 + sim.contact_energy())


def mobilised_friction(stress) -> tuple:
    """The Mohr–Coulomb friction angle that a stress mobilises, and its Lode parameter.

    ``stress``: Cauchy stresses (Pa, tension positive), shape (N, 3, 3), for example
    ``sim.cauchy_stress`` (plane strain included: the out-of-plane stress is the third
    principal value). With the principal stresses ``s1 >= s2 >= s3``, returns two arrays:
    ``phi = arcsin((s1 - s3) / -(s1 + s3))`` in degrees (the friction angle at which
    the stress lies on a cohesionless Mohr–Coulomb surface; nan where ``s1 + s3 >= 0``,
    no compression) and the Lode parameter ``b = (s2 - s3) / (s1 - s3)``: 1 in
    triaxial compression (the two smaller compressions equal), 0 in triaxial extension,
    0.5 midway (the plane-strain flow of a non-dilatant cone); nan for an isotropic stress.

    A Drucker–Prager cone equals Mohr–Coulomb at one ``b`` only (the compression cone
    at 1, the extension cone at 0, ``plane_strain_psi0`` at 0.5); elsewhere it mobilises
    another angle, which this measures on a running simulation (docs/validation.md,
    section 2).
    """
    s = _checks.real_array("stress", stress)
    if s.ndim != 3 or s.shape[1:] != (3, 3):
        raise ParameterError(f"invalid parameter `stress`: shape {s.shape}, must be (N, 3, 3)")
    if not np.all(np.isfinite(s)):
        raise ParameterError("invalid parameter `stress`: has a non-finite entry")
    ev = np.linalg.eigvalsh(0.5 * (s + np.swapaxes(s, 1, 2)))
    s3, s2, s1 = ev[:, 0], ev[:, 1], ev[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        sin_phi = np.where(s1 + s3 < 0.0, (s1 - s3) / -(s1 + s3), np.nan)
        b = np.where(s1 > s3, (s2 - s3) / (s1 - s3), np.nan)
    return np.degrees(np.arcsin(np.clip(sin_phi, 0.0, 1.0))), b
