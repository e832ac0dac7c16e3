"""The :class:`Simulation` object: set up a scene, step it, inspect it."""

from __future__ import annotations

import math
import sys
import time as _time
from typing import Optional

import numpy as np

from . import _checks, _core
from .errors import InputError, ParameterError
from .material import DruckerPrager

__all__ = ["Simulation"]


def _points(name: str, a, dim: int) -> np.ndarray:
    arr = _checks.real_array(name, a)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InputError(f"`{name}` must have shape (N, {dim}), got {arr.shape}")
    return arr


class Simulation(_core.Simulation):
    """An SPH simulation of dry granular flow (updated Lagrangian, Hencky–Drucker–Prager).

    Parameters
    ----------
    dim : {2, 3}, default 2
        Spatial dimension; 2 is plane strain (x horizontal, y vertical).
    particle_spacing : float
        Initial particle spacing ``dx`` (m), in [1e-6, 1e4]; sediment mass is
        ``rho_0 dx^dim``, wall particles have volume ``dx^dim``.
    smoothing_length : float, optional
        Smoothing length ``h`` (m), default ``1.5 dx``, in [0.5, 5] dx; the kernel
        support is ``2h``.
    gravity : sequence of float, optional
        Gravity (m/s^2), default ``-9.81`` along the last axis; of length at most 1e6.
    cfl : float, default 0.2
        CFL number ``alpha`` of ``dt = alpha h / c_v``, ``c_v = sqrt(E / rho_0)``, in
        (0, 3]; above the safe limit (below) only with ``allow_large_dt``.
    dt : float, optional
        A fixed time step (s) instead of the CFL rule; at most ``MAX_CFL h / c_v``
        (``MAX_CFL = 3``, ``c_v`` of the stiffest material) even with
        ``allow_large_dt``, as ``cfl`` is (checked before the first step).
    allow_large_dt : bool, default False
        Accept a ``dt`` (or ``cfl``) above the safe limit ``MAX_SAFE_CFL h / c_v``
        (``MAX_SAFE_CFL = 0.6``, half the largest stable value measured, at Poisson's
        ratio 0.3), lowered for a material whose pressure waves are faster against
        ``c_v`` than at 0.3 (a ratio above 0.3, or below -3/7) by that ratio of
        speeds (0.168 h / c_v at 0.49), and by ``1 / sqrt(1 + alpha^2)`` for the
        artificial viscosity's ``alpha`` (0.42 h / c_v at ``alpha = 1``;
        docs/stability.md); otherwise the first step raises :class:`TimeStepError`.
        A ``dt`` above ``MAX_CFL h / c_v`` raises :class:`ParameterError` (naming
        ``dt``) with or without this flag.
    gradient_correction : bool, default False
        First-order kernel-gradient correction in the deformation gradient.
    skin : float, default 0.1
        Verlet-list skin as a fraction of the kernel support, in [0, 1].
    reorder : bool, default True
        Store the particles in the order of the neighbour grid's cells, renewed at each
        neighbour rebuild, so that neighbours lie close in memory (faster once particles
        mix). Every per-particle array in and out stays in the order the particles were
        added; results are deterministic either way, but sums run in another order, so
        the two settings agree to round-off, not bitwise.
    domain : (lower, upper), optional
        Box (m) outside which sediment counts as escaped, two corners of finite
        coordinates; default the scene's bounding box grown on every side by its
        largest extent, and by at least four support radii (``8 h``).
    symmetry_planes : sequence of (axis, position), optional
        Mirror planes ``x[axis] = position`` (m): the scene is the half (quarter) of a
        symmetric one on one side of them; a particle that crosses a plane is replaced
        by its image (the twin that crosses from the other side). Walls should extend
        across a plane by their thickness. At most two planes per axis: two normal to
        one axis bound a slice of sediment between them (a plane-strain slab run in 3D,
        or frictionless side walls) and must lie at least ``2 h (1 + skin)`` apart.
    artificial_viscosity : (alpha, beta), default (0, 0)
        Monaghan artificial viscosity ``Pi_ij = (-alpha c mu + beta mu^2) / rho`` for
        approaching pairs, ``mu = h v_ij.x_ij / (r_ij^2 + 0.01 h^2)``, ``rho`` the
        pair's mean density (the particle's own against a wall), ``c = sqrt(E /
        rho_0)`` (the largest of the scene's materials); off by default (the seed used
        none). ``alpha`` also lowers the safe time step (see ``allow_large_dt``). Each
        in [0, 100].
    gravity_ramp : float, default 0
        Seconds over which gravity ramps up from zero (equilibration); 0: none. Meant
        for sediment added with ``initial_stress="none"``: a geostatic start already
        balances full gravity, so under a ramp it is out of balance at first.
    store_kernel_gradients : bool, default False
        3D: store each listed neighbour pair's kernel-gradient factor at the start of a
        step (8 bytes a pair, about 1.1 KiB a particle more at ``h = 1.5 dx``) instead of
        computing it in both the deformation-gradient and the momentum pass: a 3D step
        about 1.1x faster on processors with AVX2 only, but about 0.75x as fast on
        processors with AVX-512, whose pair sums compute the factors eight at a time
        (docs/performance.md). Results are the same bit for bit either way. Off by
        default, which also keeps 3D at about 1.4 KiB a particle; 2D always stores them
        (its pairs cost 8 bytes, which it repays in every pass).
    wall_contact : float, default 0
        Contact stiffness ``kappa`` in [0, 1] between sediment and wall particles, a
        fraction of the sediment's Young's modulus; 0 (default) is none, as in the seed.
        A sediment particle closer to a wall particle than ``r_c = 0.2153 H`` (the
        distance at which the kernel gradient peaks, 0.646 dx at ``h = 1.5 dx``; closer
        than that the kernel's own repulsion weakens as the pair closes) is pushed away by
        a spring ``F = kappa E dx^(dim-2) (r_c - r)`` (N; N/m in 2D). The springs' pushes
        are part of the walls' force on the sediment (``wall_forces``,
        ``wall_impulses``); their energy is ``contact_energy()``. Nothing changes where no particle comes that close to a
        wall. What it changes is measured in docs/stability.md.
    min_density_ratio : float, default 0
        The lowest density a sediment particle may take, as a fraction in [0, 1) of its
        reference density ``rho_0``; 0 (default) is none, as in the seed (Eq. 26,
        ``rho_{n+1} = rho_n / det f``, alone). A particle that Eq. 26 would take below
        it keeps ``min_density_ratio rho_0``, so its volume ``m / rho`` in every sum stays
        within ``1 / min_density_ratio`` of its reference volume. Particles that pass
        through the apex again and again otherwise dilate without bound (to 2% of
        ``rho_0`` in the 45° flume). What it changes is measured in docs/stability.md.
    threads : int, optional
        Worker threads of this simulation (its own pool); default
        ``GRANUSPH_NUM_THREADS`` or all cores. Results do not depend on it.

    Notes
    -----
    Arrays returned by the properties are copies in insertion order. Stresses are
    tension-positive (Pa).

    A simulation may be shared between Python threads. A call made while another
    thread's call is in progress (a step runs with the GIL released) waits for it, so
    each call sees whole steps (two calls in a row may see different ones), and a
    thread waiting so is not interrupted by Ctrl-C until the call it waits for ends.
    :meth:`run` is a series of such calls, one a chunk, that takes the steps ``until``
    asked for when it began: steps another thread takes in between come on top of them.

    ``GRANUSPH_SIMD=0`` in the environment turns off the vector paths chosen at run
    time (AVX-512 where the processor has AVX-512F, AVX2 where it has AVX2);
    ``GRANUSPH_SIMD=avx2`` uses at most the AVX2 ones (read once per process; ``1``,
    ``avx512`` or unset: no cap; any other value is refused). Results are the same bit
    for bit at every setting; the switch is for comparisons.
    """

    def __new__(cls, dim=2, *, particle_spacing, smoothing_length=None, gravity=None,
                cfl=0.2, dt=None, allow_large_dt=False, gradient_correction=False, skin=0.1,
                reorder=True, domain=None, symmetry_planes=None,
                artificial_viscosity=(0.0, 0.0), gravity_ramp=0.0,
                store_kernel_gradients=False, wall_contact=0.0, min_density_ratio=0.0,
                threads=None):
        # The types here, each named on a mismatch; the ranges in the engine.
        if dim not in (2, 3) or isinstance(dim, (bool, np.bool_)):
            raise ParameterError(f"invalid parameter `dim` = {dim!r}: must be 2 (plane "
                                 "strain) or 3")
        dim = int(dim)
        if gravity is not None:
            gravity = _checks.vector("gravity", gravity, dim, "m/s^2")
        if domain is not None:
            lower, upper = _checks.pair("domain", domain,
                                        "(lower, upper), two corners of the box (m)")
            domain = (_checks.vector("domain lower", lower, dim, "m"),
                      _checks.vector("domain upper", upper, dim, "m"))
        if symmetry_planes is not None:
            try:
                given = list(symmetry_planes)
            except TypeError:
                raise _checks.error("symmetry_planes", symmetry_planes,
                                    "a sequence of (axis, position) pairs") from None
            planes = []
            for plane in given:
                axis, position = _checks.pair("symmetry_planes", plane,
                                              "a sequence of (axis, position) pairs")
                planes.append((_checks.count("symmetry_planes axis", axis, 0, "an axis",
                                             maximum=dim - 1),
                               _checks.real("symmetry_planes position", position, "m")))
            symmetry_planes = planes
        alpha, beta = _checks.pair("artificial_viscosity", artificial_viscosity,
                                   "a pair (alpha, beta) of numbers >= 0")
        if threads is not None:
            threads = _checks.count("threads", threads, 1, "worker threads, or None for "
                                    "all cores", maximum=_core.MAX_THREADS)
        return super().__new__(
            cls, dim,
            particle_spacing=_checks.real("particle_spacing", particle_spacing, "m"),
            smoothing_length=_checks.real("smoothing_length", smoothing_length, "m",
                                          optional=True),
            gravity=gravity,
            cfl=_checks.real("cfl", cfl, "CFL number"),
            dt=_checks.real("dt", dt, "s", optional=True),
            allow_large_dt=_checks.flag("allow_large_dt", allow_large_dt),
            gradient_correction=_checks.flag("gradient_correction", gradient_correction),
            skin=_checks.real("skin", skin, "a fraction of the kernel support"),
            reorder=_checks.flag("reorder", reorder),
            domain=domain,
            symmetry_planes=symmetry_planes,
            artificial_viscosity=(_checks.real("artificial_viscosity alpha", alpha, "-"),
                                  _checks.real("artificial_viscosity beta", beta, "-")),
            gravity_ramp=_checks.real("gravity_ramp", gravity_ramp, "s"),
            store_kernel_gradients=_checks.flag("store_kernel_gradients",
                                                store_kernel_gradients),
            wall_contact=_checks.real("wall_contact", wall_contact, "a fraction of E"),
            min_density_ratio=_checks.real("min_density_ratio", min_density_ratio,
                                           "a fraction of rho_0"),
            threads=threads)

    def add_sediment(self, positions, material, *, initial_stress="geostatic") -> int:
        """Add sediment particles of one material; returns the index of the first.

        Parameters
        ----------
        positions : array_like, shape (N, dim)
            Particle centres (m), on the lattice of spacing ``particle_spacing``, within
            2^40 particle spacings of the origin along every axis (where a position still
            resolves a 4096th of a spacing).
        material : DruckerPrager
            A material whose ``match`` was left at ``None`` takes the seed's match for
            the scene's dimension (``DruckerPrager.for_dimension``): plane strain in 2D,
            the compression cone in 3D.
        initial_stress : {"geostatic", "none"} or array_like
            Geostatic: ``sigma_v = -rho_0 g (h_top - z)`` in each vertical column of
            particles and ``K0 sigma_v`` laterally, returned onto the cone where it
            violates it (counted in ``diagnostics()["geostatic_returned"]``). ``"none"``:
            stress-free. An array: Cauchy stress (Pa), one (3, 3) for all particles or
            (N, 3, 3), returned onto the cone where it violates it.
        """
        if not isinstance(material, _core.DruckerPrager):
            raise InputError("`material` must be a granusph.DruckerPrager")
        if isinstance(material, DruckerPrager):
            material = material.for_dimension(self.dim)
        if self.dim == 3 and material.match == "plane_strain":
            import warnings

            warnings.warn(
                "a plane-strain Drucker–Prager match in a 3D scene; the seed used "
                "match='compression_cone' in 3D",
                UserWarning,
                stacklevel=2,
            )
        pos = _points("positions", positions, self.dim)
        if isinstance(initial_stress, str):
            return self._add_sediment(pos, material, initial_stress)
        stress = _checks.real_array("initial_stress", initial_stress)
        if stress.shape == (3, 3):
            stress = np.broadcast_to(stress, (len(pos), 3, 3))
        if stress.shape != (len(pos), 3, 3):
            raise InputError(f"`initial_stress` must have shape (3, 3) or ({len(pos)}, 3, 3), "
                             f"got {stress.shape}")
        return self._add_sediment(pos, material, "prescribed", np.ascontiguousarray(stress))

    def deformation_gradients(self, displacements) -> np.ndarray:
        """The deformation gradients, shape (N, 3, 3), that a sediment displacement field
        ``displacements`` (N, dim) (m, in insertion order) would produce at the current
        positions, walls held still: a diagnostic of the discrete operator, not a step."""
        return super().deformation_gradients(_points("displacements", displacements, self.dim))

    def set_velocities(self, velocities) -> None:
        """Set the sediment velocities, shape (N, dim) (m/s)."""
        self._set_velocities(_points("velocities", velocities, self.dim))

    def add_wall(self, positions, motion=None) -> int:
        """Add a group of wall (dummy) particles; returns the group index.

        Parameters
        ----------
        positions : array_like, shape (M, dim)
            Wall particle centres (m) at ``t = 0``, on the sediment lattice, with enough
            layers to fill the kernel support (``ceil(2h / dx)``), within 2^40 particle
            spacings of the origin, as everywhere the motion takes them.
        motion : (times, displacements), optional
            A rigid, piecewise-linear prescribed displacement: ``times`` (K,) in s,
            strictly increasing, and ``displacements`` (K, dim) in m from the initial
            positions, held constant outside the knots. ``None``: a fixed wall.
        """
        pos = _points("positions", positions, self.dim)
        if motion is None:
            return self._add_wall(pos)
        try:
            times, disp = motion
        except (TypeError, ValueError):
            raise InputError("`motion` must be None or a (times, displacements) pair") from None
        times = _checks.real_array("motion times", times)
        disp = _checks.real_array("motion displacements", disp)
        if times.ndim != 1 or disp.shape != (times.size, self.dim):
            raise InputError(
                f"`motion` must be (times of shape (K,), displacements of shape (K, "
                f"{self.dim})), got times of shape {times.shape} and displacements of "
                f"shape {disp.shape}")
        return self._add_wall(pos, times, disp)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps (GIL released). Raises :class:`InstabilityError` at the
        first non-finite value, naming the particle, the step and the quantity. The
        state is then that of the failed step, partly updated (velocities, stresses and
        the wall impulses, not the positions or the time), and every later call raises
        the same error."""
        self._step(_checks.count("n", n))

    def run(self, until: float, *, progress: bool = True, chunk_seconds: float = 0.5,
            callback=None) -> None:
        """Advance to the simulated time ``until`` (s, absolute).

        Steps in chunks of about ``chunk_seconds`` of wall time with the GIL released;
        Ctrl-C is honoured between chunks. ``progress`` prints a line per chunk to
        stderr; ``callback(sim)`` is called after each chunk.
        """
        if not _checks.is_finite(until):
            raise ParameterError(f"invalid parameter `until` = {until!r}: must be a finite "
                                 "number (s)")
        if not (_checks.is_finite(chunk_seconds) and chunk_seconds > 0):
            raise ParameterError(f"invalid parameter `chunk_seconds` = {chunk_seconds!r}: "
                                 "must be > 0 (s of wall time)")
        if callback is not None and not callable(callback):
            raise ParameterError(f"invalid parameter `callback` = {callback!r}: must be None "
                                 "or a function of the simulation")
        dt = self.dt
        ahead = (until - self.time) / dt - 1e-9
        if ahead > _checks.MAX_COUNT:  # +inf included
            raise _checks.error("until", until, f"at most 2**53 steps of dt = {dt:g} s past "
                                f"the current time, {self.time:g} s")
        remaining = int(math.ceil(ahead)) if ahead > 0 else 0
        chunk = 16
        start = _time.perf_counter()
        while remaining > 0:
            n = min(chunk, remaining)
            t0 = _time.perf_counter()
            self._step(n)
            elapsed = _time.perf_counter() - t0
            remaining -= n
            chunk = max(1, min(100_000, int(n * chunk_seconds / max(elapsed, 1e-6))))
            if callback is not None:
                callback(self)
            if progress:
                wall = _time.perf_counter() - start
                print(f"\rt = {self.time:8.4f} s  step {self.step_count:9d}  "
                      f"KE = {self.kinetic_energy():.3e}  wall {wall:7.1f} s",
                      end="", file=sys.stderr, flush=True)
        if progress:
            print(file=sys.stderr)

    def __repr__(self) -> str:
        return (f"Simulation(dim={self.dim}, particle_spacing={self.particle_spacing}, "
                f"sediment={self.n_sediment}, walls={self.n_walls}, t={self.time:.4g} s, "
                f"steps={self.step_count})")
