"""Measurements of a deposit (physics.md, "Measurements")."""

from __future__ import annotations

import numpy as np

from .errors import ParameterError

__all__ = ["DEFAULT_DEPOSIT_THRESHOLD", "deposit_mask", "runout", "final_height", "at_rest"]

#: Default deposit threshold on the kernel sum, as a fraction of the interior value.
#: A particle above 0.9 has (nearly) full kernel support: it lies inside the deposit,
#: so the runout measured on such particles under-reads the true edge by about one
#: support radius, a bias that vanishes as dx -> 0. Lower thresholds reach the
#: free-surface particles (0.5-0.7) but also isolated grains (0.39 with h = 1.5 dx) and
#: one-grain-thick sheets thrown ahead, which do not shrink with refinement. Measured on
#: the a = 2 column: 0.9 gives 2.47 d0 at dx = 0.02 m and 3.38 d0 at 0.01 m (Lube 3.40);
#: 0.5 gives 5.24 and 4.55.
DEFAULT_DEPOSIT_THRESHOLD = 0.9


def deposit_mask(sim, *, threshold: float = DEFAULT_DEPOSIT_THRESHOLD) -> np.ndarray:
    """Particles that belong to the deposit: sediment kernel sum ``sum_j V_j W_ij`` at
    least ``threshold`` times the interior value (the 95th percentile of the kernel
    sums), so that isolated grains thrown ahead do not count. See
    :data:`DEFAULT_DEPOSIT_THRESHOLD` for the default."""
    if not (0.0 < threshold <= 1.0):
        raise ParameterError(f"invalid parameter `threshold` = {threshold}: must be in (0, 1]")
    ks = np.asarray(sim.kernel_sum())
    return ks >= threshold * np.percentile(ks, 95)


def runout(sim, *, origin: float = 0.0, threshold: float = DEFAULT_DEPOSIT_THRESHOLD, side: str = "mean") -> float:
    """Runout ``d_inf`` (m): distance from the centreline (or back wall) at ``x = origin``
    to the farthest deposit particle, plus ``dx/2``.

    ``side`` is ``"right"`` or ``"left"`` (one side of a symmetric column), ``"mean"``
    (the mean of both, the default) or ``"max"``.
    """
    x = sim.positions[:, 0] - origin
    keep = deposit_mask(sim, threshold=threshold)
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


def final_height(sim, *, origin: float = 0.0) -> float:
    """Final height ``h_inf`` (m): the highest sediment particle within ``dx`` of the
    centreline (or back wall) at ``x = origin``, plus ``dx/2``. The vertical axis is
    the last one."""
    pos = sim.positions
    dx = sim.particle_spacing
    near = np.abs(pos[:, 0] - origin) <= dx
    if not near.any():
        return 0.0
    return float(pos[near, -1].max() + 0.5 * dx)


def at_rest(kinetic_energy: float, peak_kinetic_energy: float, *, fraction: float = 1e-4) -> bool:
    """Whether the deposit is at rest: kinetic energy below ``fraction`` of its peak."""
    if not (fraction > 0):
        raise ParameterError(f"invalid parameter `fraction` = {fraction}: must be > 0")
    return kinetic_energy <= fraction * peak_kinetic_energy
