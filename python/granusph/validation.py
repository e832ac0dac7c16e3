"""The validation suite: the seed paper's three experiments (cases.md §1–3).

Each runner builds a scene, runs it, measures it against the experiment's law and
returns a plain dict (JSON-ready): parameters, Drucker–Prager match, particles, steps,
wall time, threads, particle-steps/s, the measured values, the law's values and the
relative errors. :func:`run_suite` runs a set of cases and writes ``results.json``, a
Markdown table ``results.md``, ``criteria.json`` (what cases.md says the cases must show:
:func:`column_criteria`, :func:`flume_criteria`) and the plots into an output folder.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import time
from typing import Dict, Iterable, List, Optional

import numpy as np

from . import _checks, measure, scenes
from ._core import MAX_CFL, MAX_SAFE_CFL
from .errors import InstabilityError, ParameterError

__all__ = [
    "TABLE_1",
    "TABLE_2",
    "FLUME_FRICTION_ANGLES",
    "runout_band_2d",
    "score_runout_2d",
    "run_column_2d",
    "run_column_3d",
    "run_flume",
    "flume_criteria",
    "column_criteria",
    "SEED_ERRORS",
    "FLUME_TARGETS",
    "run_ensemble",
    "time_step_ensemble",
    "run_suite",
    "ENSEMBLE_NOISE",
    "ENSEMBLE_FIELDS",
    "RERUN_OPTIONS",
    "quick_cases",
    "full_cases",
]

G = 9.81
#: The seed's Table 1: plane-strain columns (aspect, friction angle).
TABLE_1 = [(a, phi) for phi in (37.0, 33.0) for a in (0.5, 1.0, 1.5, 2.0, 4.0, 6.0, 8.0, 10.0)]
#: The seed's Table 2: axisymmetric columns (aspect, friction angle).
TABLE_2 = [(a, phi) for phi in (37.0, 33.0) for a in (0.5, 1.0, 2.0, 4.0)]
#: The friction angles of the seed's flume runs (§4.3).
FLUME_FRICTION_ANGLES = (33.0, 35.0, 44.0)


def runout_band_2d(aspect: float) -> Optional[tuple]:
    """The band ``(low, high)`` of ``d_inf/d0`` between Lube's (2005) two branches in
    the transition 1.8 < a < 2.8, where they do not meet (cases.md §1); None outside."""
    if not 1.8 < aspect < 2.8:
        return None
    low, high = 1 + 1.2 * aspect, 1 + 1.9 * aspect ** (2.0 / 3.0)
    return min(low, high), max(low, high)


def score_runout_2d(aspect: float, value: float) -> float:
    """Relative error of a plane-strain runout ``d_inf/d0`` against Lube (2005). In the
    transition band 1.8 < a < 2.8, where the two branches do not meet, a value between
    the branches scores 0 and one outside scores its distance to the nearer branch."""
    band = runout_band_2d(aspect)
    if band is not None:
        lo, hi = band
        if lo <= value <= hi:
            return 0.0
        ref = lo if value < lo else hi
        return abs(value - ref) / ref
    law = float(scenes.lube_2005_runout(aspect))
    return abs(value - law) / law


#: The flow sample of :class:`_FlowFriction`: particles on the cone (not the apex) and
#: faster than this (m/s).
FLOW_SPEED = 0.05


class _FlowFriction:
    """Samples, after each chunk of a run, the median Lode parameter and mobilised
    Mohr–Coulomb angle (:func:`measure.mobilised_friction`) of the flowing particles:
    on the cone and faster than :data:`FLOW_SPEED`, at least 10 of them. Tells which
    Drucker–Prager cone fits the flow (docs/validation.md, section 2)."""

    def __init__(self):
        self.lode, self.phi = [], []

    def __call__(self, sim):
        moving = np.linalg.norm(sim.velocities, axis=1) > FLOW_SPEED
        on_cone = sim.plastic & ~sim.apex & moving
        if on_cone.sum() < 10:
            return
        phi, b = measure.mobilised_friction(sim.cauchy_stress[on_cone])
        self.phi.append(float(np.nanmedian(phi)))
        self.lode.append(float(np.nanmedian(b)))

    def summary(self) -> Dict:
        """The medians over the samples (None without any)."""
        med = lambda v: float(np.median(v)) if v else None
        return dict(flow_samples=len(self.phi), flow_lode_parameter=med(self.lode),
                    flow_mobilised_friction=med(self.phi))


def _run_to_rest(sim, until: float, *, fraction: float = 1e-4, min_time: float = 0.2,
                 chunk: float = 0.05, observe=None):
    peak = 0.0
    start = time.perf_counter()
    ended = "end time"
    while sim.time < until - 0.5 * sim.dt:
        sim.run(min(until, sim.time + chunk), progress=False)
        if observe is not None:
            observe(sim)
        ke = sim.kinetic_energy()
        peak = max(peak, ke)
        if sim.time > min_time and peak > 0 and measure.at_rest(ke, peak, fraction=fraction):
            ended = f"at rest (kinetic energy below {fraction:g} of its peak)"
            break
    return time.perf_counter() - start, ended


def _scores(case: str, aspect: float, runout: float, height: float, ext99: float) -> Dict:
    """The laws of a column case (``column_2d``: Lube 2005, with the transition band;
    ``column_3d``: Lube 2004) and the relative errors of a runout, a height and a 99%
    mass extent against them."""
    if case == "column_2d":
        law_r, law_h = float(scenes.lube_2005_runout(aspect)), float(scenes.lube_2005_height(aspect))

        def reach(x):
            return score_runout_2d(aspect, x)
    else:
        law_r, law_h = float(scenes.lube_2004_runout(aspect)), float(scenes.lube_2004_height(aspect))

        def reach(x):
            return abs(x - law_r) / law_r
    return dict(runout_law=law_r, runout_error=reach(runout), height_law=law_h,
                height_error=abs(height - law_h) / law_h, mass_extent_99_error=reach(ext99))


def _cost(sim, wall: float) -> Dict:
    return dict(particles=int(sim.n_sediment), walls=int(sim.n_walls), steps=int(sim.step_count),
                wall_time_s=wall, threads=int(sim.threads), dt_s=float(sim.dt),
                particle_steps_per_s=sim.n_sediment * sim.step_count / max(wall, 1e-9))


def _check_until(until) -> None:
    """``until`` of the column runners: None (to rest, or the default end time) or a
    finite time >= 0 (s); checked before the scene is built."""
    if until is not None and not (_checks.is_finite(until) and until >= 0):
        raise _checks.error("until", until, "None or a finite time >= 0 (s)")


def _check_flume_times(duration, sample_interval, peak_window, snapshots) -> List[float]:
    """The times of :func:`run_flume`, checked before its scene is built; returns the
    snapshot times, sorted."""
    for name, value in [("duration", duration), ("sample_interval", sample_interval),
                        ("peak_window", peak_window)]:
        if not (_checks.is_finite(value) and value > 0):
            raise _checks.error(name, value, "a finite time > 0 (s)")
    if peak_window < sample_interval:
        raise _checks.error("peak_window", peak_window,
                            f"at least `sample_interval` = {sample_interval} (s)")
    if duration < peak_window:
        raise _checks.error("duration", duration, f"at least `peak_window` = {peak_window} "
                            "(s), the window of the peak force")
    must = f"a sequence of finite times in [0, duration = {duration}] (s)"
    try:
        wanted = list(snapshots)
    except TypeError:
        raise _checks.error("snapshots", snapshots, must) from None
    if not all(_checks.is_finite(t) and 0 <= t <= duration for t in wanted):
        raise _checks.error("snapshots", snapshots, must)
    return sorted(float(t) for t in wanted)


def run_column_2d(aspect: float, friction_angle: float = 37.0, *, particle_spacing: float = 0.02,
                  half: bool = True, match: str = "plane_strain", threads: Optional[int] = None,
                  until: Optional[float] = None, keep_positions: bool = False, **options) -> Dict:
    """One plane-strain column collapse (seed §4.1) run to rest and scored, against the
    column as built (``aspect_built``: whole spacings wide and high, the nearest to
    ``aspect`` where its height is not)."""
    _check_until(until)
    sim = scenes.column_collapse(aspect=aspect, d0=0.4 if aspect == 0.5 else 0.2,
                                 friction_angle=friction_angle,
                                 particle_spacing=particle_spacing, half=half, match=match,
                                 threads=threads, **options)
    d0, h0, built = sim.scene["d0"], sim.scene["h0"], sim.scene["aspect"]
    until = 3.5 * math.sqrt(h0 / G) + 0.5 if until is None else until
    flow = _FlowFriction()
    wall, ended = _run_to_rest(sim, until, observe=flow)
    runout = measure.runout(sim) / d0
    height = measure.final_height(sim) / d0
    # The deposit's reach by mass quantiles, which converge where the runout does so
    # slowly (docs/validation.md, section 1c).
    ext90, ext99 = (measure.mass_extent(sim, fraction=f) / d0 for f in (0.9, 0.99))
    out = dict(case="column_2d", aspect=aspect, aspect_built=built,
               friction_angle=friction_angle, match=match,
               particle_spacing=particle_spacing, d0=d0, half=half, ended=ended,
               time_s=float(sim.time), runout=runout, height=height,
               deposit_threshold=measure.DEFAULT_DEPOSIT_THRESHOLD,
               mass_extent_90=ext90, mass_extent_99=ext99,
               **_scores("column_2d", built, runout, height, ext99), **flow.summary(),
               diagnostics=sim.diagnostics(), **_cost(sim, wall))
    if keep_positions:
        out["positions"] = sim.positions.tolist()
    return out


def run_column_3d(aspect: float, friction_angle: float = 37.0, *, particle_spacing: float = 0.01,
                  quarter: bool = True, match: str = "compression_cone",
                  threads: Optional[int] = None, until: Optional[float] = None,
                  **options) -> Dict:
    """One axisymmetric collapse (seed §4.2) run to rest and scored, against the
    cylinder as built (``aspect_built``: whole spacings high, the nearest to ``aspect``
    where its height is not)."""
    _check_until(until)
    r0 = 0.2
    sim = scenes.axisymmetric_collapse(aspect=aspect, r0=r0, friction_angle=friction_angle,
                                       particle_spacing=particle_spacing, quarter=quarter,
                                       match=match, threads=threads, **options)
    built = sim.scene["aspect"]
    until = 3.5 * math.sqrt(sim.scene["h0"] / G) + 0.5 if until is None else until
    flow = _FlowFriction()
    wall, ended = _run_to_rest(sim, until, observe=flow)
    runout = measure.radial_runout(sim) / r0
    height = measure.final_height(sim) / r0
    ext90, ext99 = (measure.mass_extent(sim, fraction=f) / r0 for f in (0.9, 0.99))
    return dict(case="column_3d", aspect=aspect, aspect_built=built,
                friction_angle=friction_angle, match=match,
                particle_spacing=particle_spacing, r0=r0, quarter=quarter, ended=ended,
                time_s=float(sim.time), runout=runout, height=height,
                deposit_threshold=measure.DEFAULT_DEPOSIT_THRESHOLD,
                mass_extent_90=ext90, mass_extent_99=ext99,
                **_scores("column_3d", built, runout, height, ext99), **flow.summary(),
                diagnostics=sim.diagnostics(), **_cost(sim, wall))


#: Largest offset of the initial positions, as a fraction of the particle spacing, of the
#: members of an ensemble (:func:`run_ensemble`): a packing imperfect by 1% of the
#: spacing. It breaks the regularity of the lattice start, to which a collapse's runout
#: is sensitive: 1e-3 dx and more scatter it by a few percent, 1e-9 dx does not move it
#: (docs/stability.md).
ENSEMBLE_NOISE = 0.01

#: The column results an ensemble reports as a mean with a one-run standard deviation.
ENSEMBLE_FIELDS = ("runout", "height", "mass_extent_90", "mass_extent_99")


#: The runners an ensemble can repeat, by case kind.
_COLUMN_RUNNERS = dict(column_2d=run_column_2d, column_3d=run_column_3d)


def _ensemble_member(kind: str, seed: int, spec: Dict) -> Dict:
    """One member of an ensemble: the column runner of ``kind`` from the start perturbed
    with ``seed``, rerun with :data:`RERUN_OPTIONS` where it stops unstable without
    options, as a single run of the suite is (module level, so that a process pool can
    run it)."""
    return _run_case(_COLUMN_RUNNERS[kind], dict(spec, position_noise=ENSEMBLE_NOISE, seed=seed),
                     print)


def _check_processes(processes) -> int:
    return _checks.count("processes", processes, 1, "worker processes", maximum=1024)


def run_ensemble(kind: str, members: int, *, processes: int = 1, **spec) -> Dict:
    """One column case (``kind`` ``"column_2d"`` or ``"column_3d"``, ``spec`` the runner's
    keywords) run ``members`` times from starts perturbed by :data:`ENSEMBLE_NOISE`
    (seeds 1 to ``members``), and pooled: each of :data:`ENSEMBLE_FIELDS` becomes the
    members' mean, with ``<field>_sd`` the standard deviation of one run (ddof 1) and
    ``<field>_members`` the values; the errors are those of the means; steps and
    particle-steps/s are the members' means and the wall time their sum; the other
    fields (the flow's friction, the diagnostics, kept positions) are the first
    member's.

    ``processes`` > 1 runs the members in that many worker processes (each started
    afresh), in any order; the results do not depend on it. On a small scene, members
    side by side on one thread each use the cores better than one member on all of
    them: pass ``threads=1`` in ``spec`` then."""
    if kind not in _COLUMN_RUNNERS:
        raise ParameterError(f"invalid parameter `kind` = {kind!r}: an ensemble runs "
                             "column_2d or column_3d")
    members = _checks.count("members", members, 2, "runs")
    processes = _check_processes(processes)
    if "position_noise" in spec or "seed" in spec:
        raise ParameterError("`position_noise` and `seed` are set by the ensemble")
    seeds = range(1, members + 1)
    if processes == 1:
        runs = [_ensemble_member(kind, k, spec) for k in seeds]
    else:
        import concurrent.futures
        import multiprocessing

        # Spawned, not forked: a fork would copy this process's thread pools mid-state.
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(processes, mp_context=context) as pool:
            runs = list(pool.map(_ensemble_member, [kind] * members, seeds,
                                 [spec] * members))
    out = dict(runs[0])
    for field in ENSEMBLE_FIELDS:
        values = np.array([r[field] for r in runs])
        out[field] = float(values.mean())
        out[f"{field}_sd"] = float(values.std(ddof=1))
        out[f"{field}_members"] = values.tolist()
    out.update(_scores(kind, out["aspect_built"], out["runout"], out["height"],
                       out["mass_extent_99"]))
    reran = [k for k, r in zip(seeds, runs) if "rerun_with_options" in r]
    if reran:
        first = next(r for r in runs if "rerun_with_options" in r)["rerun_with_options"]
        out["rerun_with_options"] = dict(
            options=first["options"],
            reason=f"members (seeds) {reran} of {members} stopped unstable without them, "
                   f"the first: {first['reason']}")
    else:
        out.pop("rerun_with_options", None)
    out["steps"] = int(round(np.mean([r["steps"] for r in runs])))
    out["particle_steps_per_s"] = float(np.mean([r["particle_steps_per_s"] for r in runs]))
    out["wall_time_s"] = float(sum(r["wall_time_s"] for r in runs))
    out.update(ensemble=members, position_noise=ENSEMBLE_NOISE)
    return out


def time_step_ensemble(members: int, *, aspect: float = 2.0, particle_spacing: float = 0.02,
                       cfls=(0.2, 0.1), until: float = 2.0, processes: int = 1,
                       **options) -> Dict:
    """Whether a 2D column's deposit depends on the time step, tested on ensemble means.

    One run's runout is one draw from a spread of a few percent: moving the lattice
    start by 1% of the spacing scatters it (docs/stability.md). So the same case
    (the half column, phi = 37 deg, to rest or ``until`` s) runs as an ensemble of
    ``members`` (:func:`run_ensemble`, the same seeds) at each CFL number of ``cfls``
    (two: the time step and a smaller one), and the means are compared.

    Returns ``members``, ``cfls``, ``runs`` (the two pooled results) and ``change``: for
    each of :data:`ENSEMBLE_FIELDS`, ``relative`` (the second mean over the first, minus
    1), ``standard_error`` (of that change, from the two ensembles' spreads, treating
    them as independent) and ``paired_standard_error`` (from the members' differences,
    seed by seed; smaller where a seed's runs at the two time steps stay alike).
    """
    _check_until(until)
    cfls = tuple(cfls)
    # Checked here for both, so that a bad second one does not stop the study after the
    # first ensemble has run (the simulation refuses a CFL number above MAX_SAFE_CFL
    # without `allow_large_dt` only when it steps).
    limit = MAX_CFL if options.get("allow_large_dt") else MAX_SAFE_CFL
    if (len(cfls) != 2 or cfls[0] == cfls[1]
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool)
                       and 0.0 < c <= limit for c in cfls)):
        raise ParameterError(f"invalid parameter `cfls` = {cfls!r}: must be two different "
                             f"CFL numbers in (0, {limit:g}]")
    spec = dict(aspect=aspect, particle_spacing=particle_spacing, until=until, **options)
    runs = [run_ensemble("column_2d", members, processes=processes, cfl=c, **spec)
            for c in cfls]
    change = {}
    for field in ENSEMBLE_FIELDS:
        a, b = (np.array(r[f"{field}_members"]) for r in runs)
        mean = a.mean()
        change[field] = dict(
            relative=float(b.mean() / mean - 1.0),
            standard_error=float(np.sqrt((a.var(ddof=1) + b.var(ddof=1)) / members) / mean),
            paired_standard_error=float((b - a).std(ddof=1) / np.sqrt(members) / mean))
    return dict(members=members, cfls=list(cfls), runs=runs, change=change)


def run_flume(friction_angle: float = 35.0, *, particle_spacing: float = 0.01,
              duration: float = 3.0, sample_interval: float = 0.005,
              peak_window: float = 0.05, threads: Optional[int] = None,
              snapshots: Iterable[float] = (), **options) -> Dict:
    """The flume impact (seed §4.3): the wall force as a time series.

    Two force measures are recorded: ``force_eq41`` (seed Eq. 41, from the extrapolated
    stress of the wall's first layer) and ``force_contact`` (the wall's share of the
    momentum balance: Eq. 25's wall terms, with the walls' viscous terms and the wall
    contact's springs where those options are on), both in N for the flume width. The impulse
    check compares the time integral of all wall forces plus gravity with the sand's
    momentum change: ``impulse_error`` by the trapezoidal rule on the samples (what a
    load cell read every ``sample_interval`` would give), ``impulse_error_exact`` with
    the impulse the steps themselves applied (``Simulation.wall_impulses``), which must
    close to round-off.

    ``peak_force`` is the peak of the contact force averaged over ``peak_window``
    (50 ms, centred; a load cell's bandwidth), ``peak_force_instantaneous`` the peak of
    the raw samples. ``duration`` must hold the window: at least ``peak_window`` (s).
    """
    wanted = _check_flume_times(duration, sample_interval, peak_window, snapshots)
    sim = scenes.flume_impact(friction_angle=friction_angle, particle_spacing=particle_spacing,
                              threads=threads, **options)
    sc = sim.scene
    width = sc["width"]
    mass = float(sim.masses.sum())
    gravity = np.array(sim.gravity)
    p0 = np.array(sim.momentum())
    times, eq41, contact, total_force, momentum, wedges = [], [], [], [], [], []
    shots = {}
    start = time.perf_counter()
    while sim.time < duration - 0.5 * sim.dt:
        sim.run(min(duration, sim.time + sample_interval), progress=False)
        forces = sim.wall_forces()
        times.append(sim.time)
        eq41.append(measure.impact_force(sim, sc["sensor"], sc["sensor_normal"], width=width))
        contact.append(float(-forces[sc["impact_group"]][0] * width))
        total_force.append(forces.sum(axis=0) + mass * gravity)
        momentum.append(np.array(sim.momentum()))
        wedges.append(_wedge(sim))
        while wanted and sim.time >= wanted[0] - 0.5 * sim.dt:
            shots[f"{wanted.pop(0):g}"] = dict(positions=sim.positions.tolist(),
                                               speed=np.linalg.norm(sim.velocities, axis=1).tolist())
    wall = time.perf_counter() - start
    t = np.array([0.0] + times)
    f = np.array([total_force[0]] + total_force)
    impulse = np.trapezoid(f, t, axis=0) if hasattr(np, "trapezoid") else np.trapz(f, t, axis=0)
    dp = momentum[-1] - p0
    scale = max(np.abs(dp).max(), 1e-12)
    exact = sim.wall_impulses().sum(axis=0) + mass * gravity * sim.time
    contact_arr = np.array(contact)
    # The contact force is noisy at the particle scale; a load cell sees it through its
    # bandwidth. The peak is that of the 50 ms centred moving average.
    window = min(max(1, int(round(peak_window / sample_interval))), len(contact_arr))
    smooth = np.convolve(contact_arr, np.ones(window) / window, mode="valid")
    k = int(np.argmax(smooth)) + (window - 1) // 2
    return dict(case="flume", friction_angle=friction_angle, match=sc["match"],
                particle_spacing=particle_spacing, slope=sc["slope"], duration_s=duration,
                time=times, force_eq41=eq41, force_contact=contact,
                peak_force=float(smooth.max()), time_of_peak_s=float(times[k]),
                peak_window_s=window * sample_interval,
                peak_force_instantaneous=float(contact_arr.max()),
                peak_force_eq41=float(np.max(eq41)),
                impulse_error=float(np.abs(impulse - dp).max() / scale),
                impulse_error_exact=float(np.abs(exact - dp).max() / scale),
                wedge_particles=wedges[-1], wedge_particles_at_peak=wedges[k],
                wedge_particles_series=wedges, snapshots=shots,
                diagnostics=sim.diagnostics(), **_cost(sim, wall))


def _wedge(sim) -> int:
    """The static wedge of a flume scene: sediment particles within 0.1 m of the impact
    wall (along the flume) slower than 0.05 m/s."""
    near = sim.positions[:, 0] > sim.scene["flume_length"] - 0.1
    slow = np.linalg.norm(sim.velocities, axis=1) < 0.05
    return int(np.sum(near & slow))


#: The targets of cases.md §3 that :func:`flume_criteria` checks: the spread of the
#: peak force across friction angles (the seed's "changes little", taken as under 10%),
#: its change with four times the particles (under 5%, seed Fig. 15), and the sampled
#: impulse balance (under 5%).
FLUME_TARGETS = dict(friction_spread=0.10, resolution_change=0.05, impulse_error=0.05)


def flume_criteria(results: List[Dict]) -> List[Dict]:
    """What cases.md §3 says must hold, over the flume runs of ``results`` (failed runs
    left out): for each spacing and slope with two or more friction angles, the spread
    of the peak force ``(max - min) / max``; for each friction angle and slope at two
    spacings a factor 2 apart (four times the particles), the peak's relative change;
    for each run, whether the static wedge grows after the peak (more particles at rest
    against the wall at the end than at the time of the peak) and the impulse balance.
    The peak-force and wedge criteria leave out runs too short for the sand to reach the
    wall (a peak of 0).
    Each row: ``criterion``, ``runs`` (in words), ``value``, ``target`` (in words) and
    ``holds``."""
    fl = [r for r in results if r.get("case") == "flume" and "failed" not in r]
    # The peak-force criteria take the runs whose sand reached the wall.
    hit = [r for r in fl if r["peak_force"] > 0.0]
    rows = []
    groups: Dict = {}
    for r in hit:
        groups.setdefault((r["particle_spacing"], r["slope"]), []).append(r)
    for (dx, slope), runs in sorted(groups.items()):
        phis = sorted({r["friction_angle"] for r in runs})
        if len(phis) >= 2:
            peaks = [r["peak_force"] for r in runs]
            spread = (max(peaks) - min(peaks)) / max(peaks)
            limit = FLUME_TARGETS["friction_spread"]
            rows.append(dict(criterion="peak force across friction angles",
                             runs=f"dx = {dx:g} m, slope {slope:g}°, phi = "
                                  f"{', '.join(f'{p:g}' for p in phis)}",
                             value=spread, target=f"spread under {limit:.0%}",
                             holds=bool(spread < limit)))
    for coarse in hit:
        for fine in hit:
            if (fine["friction_angle"] == coarse["friction_angle"]
                    and fine["slope"] == coarse["slope"]
                    and math.isclose(2 * fine["particle_spacing"], coarse["particle_spacing"])):
                change = abs(fine["peak_force"] / coarse["peak_force"] - 1.0)
                limit = FLUME_TARGETS["resolution_change"]
                rows.append(dict(criterion="peak force with four times the particles",
                                 runs=f"phi = {coarse['friction_angle']:g}, dx = "
                                      f"{coarse['particle_spacing']:g} -> "
                                      f"{fine['particle_spacing']:g} m",
                                 value=change, target=f"change under {limit:.0%}",
                                 holds=bool(change < limit)))
    for r in fl:
        what = f"phi = {r['friction_angle']:g}, dx = {r['particle_spacing']:g} m"
        at_peak, end = r.get("wedge_particles_at_peak"), r["wedge_particles"]
        if at_peak is not None and r["peak_force"] > 0.0:
            rows.append(dict(criterion="static wedge grows after the peak", runs=what,
                             value=float(end),
                             target=f"more than at the peak ({at_peak})",
                             holds=bool(end > at_peak)))
        limit = FLUME_TARGETS["impulse_error"]
        rows.append(dict(criterion="impulse balance (sampled)", runs=what,
                         value=r["impulse_error"], target=f"under {limit:.0%}",
                         holds=bool(r["impulse_error"] < limit)))
    return rows


#: The seed's own errors against Lube's laws, the bar cases.md sets for the columns:
#: (case, measure, range of a as (low, high, whether low belongs to it: a range holds
#: low < a <= high, or low <= a <= high), friction angle or None for any) -> median
#: relative error. 2D (§1, the seed's fit at phi = 37 deg): the runout's median
#: 1.45%, the height about 8% where it is linear (a <= 1.15) and under 7% above. 3D (§2): the runout
#: under 1.3% where it is nonlinear (a >= 1.7) and 10.5% where it is linear, the height
#: 13% where it is linear (a <= 1) and a median of 5.25% for 2 <= a <= 4.
SEED_ERRORS = {
    ("column_2d", "runout", (0.0, math.inf, False), 37.0): 0.0145,
    ("column_2d", "height", (0.0, 1.15, False), 37.0): 0.08,
    ("column_2d", "height", (1.15, math.inf, False), 37.0): 0.07,
    ("column_3d", "runout", (1.7, math.inf, False), None): 0.013,
    ("column_3d", "runout", (0.0, 1.7, False), None): 0.105,
    ("column_3d", "height", (0.0, 1.0, False), None): 0.13,
    ("column_3d", "height", (2.0, 4.0, True), None): 0.0525,
}


def column_criteria(results: List[Dict]) -> List[Dict]:
    """What cases.md §1 and §2 set for the columns, over the column runs of ``results``
    (failed runs left out), at each friction angle, match and spacing: the median
    runout and height errors over the aspects in each range of :data:`SEED_ERRORS`
    (two aspects or more), against the seed's; and for each column run at three
    spacings or more, how far the deposit moves between the two finest (the runout, the
    height and the distance within which 90% of the mass lies), which cases.md asks to
    be "nearly the same" without a number (``holds`` None). Rows as
    :func:`flume_criteria`'s."""
    cols = [r for r in results if r.get("case") in ("column_2d", "column_3d")
            and "failed" not in r]
    rows = []
    groups: Dict = {}
    for r in cols:
        key = (r["case"], r["friction_angle"], r["match"], r["particle_spacing"])
        groups.setdefault(key, []).append(r)
    for (case, phi, match, dx), runs in sorted(groups.items()):
        for (kind, measure_, (lo, hi, closed), angle), bar in SEED_ERRORS.items():
            if kind != case or (angle is not None and angle != phi):
                continue
            inside = [r for r in runs if (lo <= r["aspect_built"] if closed
                                          else lo < r["aspect_built"]) and r["aspect_built"] <= hi]
            if len({r["aspect_built"] for r in inside}) < 2:
                continue
            median = float(np.median([r[f"{measure_}_error"] for r in inside]))
            low = f"{lo:g} <=" if closed else f"{lo:g} <"
            span = ("every a" if lo == 0.0 and not math.isfinite(hi) else
                    f"a > {lo:g}" if not math.isfinite(hi) else
                    f"a <= {hi:g}" if lo == 0.0 else f"{low} a <= {hi:g}")
            rows.append(dict(criterion=f"median {measure_} error, {case}",
                             runs=f"phi = {phi:g}, {match}, dx = {dx:g} m, {span} "
                                  f"({len(inside)} runs)",
                             value=median, target=f"the seed's {bar:.2%} or less",
                             holds=bool(median <= bar)))
    studies: Dict = {}
    for r in cols:
        key = (r["case"], r["friction_angle"], r["match"], r["aspect_built"])
        studies.setdefault(key, {})[r["particle_spacing"]] = r
    for (case, phi, match, a), by_dx in sorted(studies.items()):
        if len(by_dx) < 3:
            continue
        finest_dx, finer_dx = sorted(by_dx)[:2]
        finer, finest = by_dx[finer_dx], by_dx[finest_dx]
        for field in ("runout", "height", "mass_extent_90"):
            change = abs(finest[field] / finer[field] - 1.0)
            rows.append(dict(criterion=f"{field} between the two finest spacings, {case}",
                             runs=f"a = {a:g}, phi = {phi:g}, {match}, dx = "
                                  f"{finer['particle_spacing']:g} -> "
                                  f"{finest['particle_spacing']:g} m",
                             value=change, target="nearly the same (no number given)",
                             holds=None))
    return rows


def _flow(r: Dict) -> str:
    """The flow's Lode parameter and mobilised friction for the table ("-" if none)."""
    b, phi = r.get("flow_lode_parameter"), r.get("flow_mobilised_friction")
    return "-" if b is None or phi is None else f"{b:.2f}, {phi:.1f}"


def _sd(r: Dict, field: str) -> str:
    """The ' ± sd' of an ensemble's field for the table (empty for a single run)."""
    sd = r.get(f"{field}_sd")
    return "" if sd is None else f" ± {sd:.3f}"


def _law(r: Dict) -> str:
    """The runout law of a column row: Lube's band between the branches where the case
    is scored against it (2D, 1.8 < a < 2.8), the law's value otherwise."""
    band = runout_band_2d(r["aspect_built"]) if r["case"] == "column_2d" else None
    return f"{r['runout_law']:.3f}" if band is None else f"{band[0]:.3f}–{band[1]:.3f}"


def _aspect(r: Dict) -> str:
    """The aspect ratio built, with the one asked for where they differ."""
    built, asked = r["aspect_built"], r["aspect"]
    return f"{built:g}" if built == asked else f"{built:g} (asked {asked:g})"


def _health(r: Dict) -> str:
    """How the run ended: at rest or at its end time, and the grains that left the domain
    or ended inside a wall, if any."""
    d = r.get("diagnostics", {})
    notes = ["at rest" if str(r.get("ended", "")).startswith("at rest") else "end time"]
    if d.get("escaped"):
        notes.append(f"{d['escaped']} escaped")
    if d.get("inside_walls"):
        notes.append(f"{d['inside_walls']} inside walls")
    return ", ".join(notes)


def _markdown(results: List[Dict]) -> str:
    lines = []
    done = [r for r in results if "failed" not in r]
    cols = [r for r in done if r["case"] in ("column_2d", "column_3d")]
    if cols:
        lines += ["Columns: runouts, heights and mass extents in units of d0 (2D) or r0 (3D); "
                  "the laws are Lube et al. 2005 (2D) and 2004 (3D) at the aspect as built; "
                  "in the 2D transition band a runout between the branches scores 0. An "
                  "ensemble's wall time is its members' sum, its particle-steps/s their mean.",
                  "",
                  "| case | a | phi | match | dx (m) | particles | steps | wall (s) | threads | "
                  "p-steps/s | ended | runout | law | error | height | law | error | "
                  "90% / 99% of mass within | flow: Lode b, mobilised phi |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in cols:
            lines.append(
                f"| {r['case']} | {_aspect(r)} | {r['friction_angle']:g} | {r['match']} | "
                f"{r['particle_spacing']:g} | {r['particles']} | {r['steps']} | "
                f"{r['wall_time_s']:.1f} | {r['threads']} | {r['particle_steps_per_s']:.2e} | "
                f"{_health(r)} | "
                f"{r['runout']:.3f}{_sd(r, 'runout')} | {_law(r)} | "
                f"{r['runout_error']:.1%} | "
                f"{r['height']:.3f}{_sd(r, 'height')} | {r['height_law']:.3f} | "
                f"{r['height_error']:.1%} | "
                f"{r.get('mass_extent_90', float('nan')):.3f} / "
                f"{r.get('mass_extent_99', float('nan')):.3f} | "
                f"{_flow(r)} |")
        thresholds = sorted({r["deposit_threshold"] for r in cols if "deposit_threshold" in r})
        if thresholds:
            lines += ["", "Deposit threshold of the runout (a fraction of the interior kernel "
                      f"sum): {', '.join(f'{x:g}' for x in thresholds)}."]
    fl = [r for r in done if r["case"] == "flume"]
    if fl:
        lines += ["", "| flume phi | dx (m) | particles | steps | wall (s) | p-steps/s | ended | "
                  "peak force, 50 ms (N) | time of peak (s) | raw peak (N) | "
                  "raw peak of Eq. 41 (N) | impulse error, sampled | impulse error, steps | "
                  "wedge particles |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in fl:
            lines.append(
                f"| {r['friction_angle']:g} | {r['particle_spacing']:g} | {r['particles']} | "
                f"{r['steps']} | {r['wall_time_s']:.1f} | {r['particle_steps_per_s']:.2e} | "
                f"{_health(dict(r, ended='end time'))} | "
                f"{r['peak_force']:.1f} | {r['time_of_peak_s']:.3f} | "
                f"{r['peak_force_instantaneous']:.1f} | "
                f"{r['peak_force_eq41']:.1f} | {r['impulse_error']:.2%} | "
                f"{r.get('impulse_error_exact', float('nan')):.1e} | {r['wedge_particles']} |")
    criteria = column_criteria(results) + flume_criteria(results)
    if criteria:
        lines += ["", "What cases.md says must hold (`validation.column_criteria`, "
                  "`validation.flume_criteria`):", "",
                  "| criterion | runs | value | target | holds |", "|---|---|---|---|---|"]
        for c in criteria:
            value = (f"{c['value']:.0f} particles" if c["criterion"].startswith("static")
                     else f"{c['value']:.1%}")
            holds = "—" if c["holds"] is None else ("yes" if c["holds"] else "no")
            lines.append(f"| {c['criterion']} | {c['runs']} | {value} | {c['target']} | "
                         f"{holds} |")
    failed = [r for r in results if "failed" in r]
    if failed:
        lines += ["", "Failed (stopped unstable, also with the rerun's options):"]
        lines += [f"- {r['case']} "
                  f"{format_options({k: v for k, v in r.items() if k not in ('case', 'failed')})}"
                  f": {r['failed']}" for r in failed]
    reruns = [r for r in done if "rerun_with_options" in r]
    if reruns:
        lines += ["", "Rerun with options, after stopping unstable without them:"]
        for r in reruns:
            what = (f"flume phi = {r['friction_angle']:g}" if r["case"] == "flume" else
                    f"{r['case']} a = {r['aspect']:g}, phi = {r['friction_angle']:g}")
            rerun = r["rerun_with_options"]
            lines.append(f"- {what}, dx = {r['particle_spacing']:g} m: "
                         f"{format_options(rerun['options'])}; "
                         f"without them: {rerun['reason']}")
    return "\n".join(lines) + "\n"


def _plots(results: List[Dict], out: pathlib.Path) -> List[str]:
    written = []
    for case, law_r, law_h, fit, name in [
        ("column_2d", scenes.lube_2005_runout, scenes.lube_2005_height,
         lambda a: np.where(a <= 2.3, np.nan, 1 + 1.83 * a**0.69), "runout_height_2d.png"),
        ("column_3d", scenes.lube_2004_runout, scenes.lube_2004_height, None,
         "runout_height_3d.png"),
    ]:
        rs = [r for r in results if r["case"] == case]
        if not rs:
            continue
        a = np.linspace(0.3, 11 if case == "column_2d" else 4.5, 200)
        fig = _figure(figsize=(11, 4))
        ax = fig.subplots(1, 2)
        ax[0].plot(a, law_r(a), "k-", label="Lube's law")
        if fit is not None:
            ax[0].plot(a, fit(a), "k:", label="seed fit (phi = 37)")
        ax[1].plot(a, law_h(a), "k-", label="Lube's law")
        default_match = "plane_strain" if case == "column_2d" else "compression_cone"
        for phi, marker in ((37.0, "o"), (33.0, "s")):
            for match, fill in ((default_match, "full"), ("other", "none")):
                sel = [r for r in rs if r["friction_angle"] == phi and "study" not in r
                       and ((r["match"] == match) if match != "other" else
                            (r["match"] != default_match))]
                if not sel:
                    continue
                label = f"phi = {phi:g}, " + (match if match != "other" else sel[0]["match"])
                style = dict(marker=marker, linestyle="none", fillstyle=fill, label=label)
                ax[0].plot([r["aspect"] for r in sel], [r["runout"] for r in sel], **style)
                ax[1].plot([r["aspect"] for r in sel], [r["height"] for r in sel], **style)
        # The finer sweeps (study "fine", with the resolution runs at the same spacing),
        # default match, as small markers joined by a line.
        fine_dx = sorted({r["particle_spacing"] for r in rs if r.get("study") == "fine"},
                         reverse=True)
        for dx in fine_dx:
            for phi, marker in ((37.0, "o"), (33.0, "s")):
                sel = sorted((r for r in rs if r.get("study") in ("fine", "resolution")
                              and r["particle_spacing"] == dx and r["friction_angle"] == phi
                              and r["match"] == default_match), key=lambda r: r["aspect"])
                if not sel:
                    continue
                style = dict(marker=marker, markersize=4, linestyle="-", linewidth=0.8,
                             label=f"phi = {phi:g}, dx = {dx:g} m")
                ax[0].plot([r["aspect"] for r in sel], [r["runout"] for r in sel], **style)
                ax[1].plot([r["aspect"] for r in sel], [r["height"] for r in sel], **style)
        ax[0].set_xlabel("a = h0 / d0")
        ax[0].set_ylabel("runout / d0")
        ax[1].set_xlabel("a")
        ax[1].set_ylabel("final height / d0")
        for x in ax:
            x.legend()
        written.append(_save(fig, out, name))
    written += _resolution_plot_2d(results, out)
    written += _mass_extent_plot_2d(results, out)
    fl = [r for r in results if r["case"] == "flume"]
    # Fig. 14 (force against time for the friction angles) and Fig. 15 (one friction
    # angle at several resolutions).
    for name, sel in (("flume_force.png", [r for r in fl if r.get("study") != "resolution"]),
                      ("flume_resolution.png", _flume_resolution_set(fl))):
        if not sel:
            continue
        fig = _figure(figsize=(7, 4))
        ax = fig.subplots()
        for r in sorted(sel, key=lambda r: (r["friction_angle"], -r["particle_spacing"])):
            ax.plot(r["time"], r["force_contact"],
                    label=f"phi = {r['friction_angle']:g}, dx = {r['particle_spacing']:g} m, "
                          f"{r['particles']} particles")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("impact force (N)")
        ax.legend()
        written.append(_save(fig, out, name))
    shots = [(r, t, s) for r in fl for t, s in r["snapshots"].items()]
    if shots:
        fig = _figure(figsize=(8, 2.2 * len(shots)))
        axes = fig.subplots(len(shots), 1, squeeze=False)
        for (r, t, s), ax in zip(shots, axes[:, 0]):
            p = np.array(s["positions"])
            sc = ax.scatter(p[:, 0], p[:, 1], c=s["speed"], s=2, cmap="viridis")
            ax.set_title(f"phi = {r['friction_angle']:g}, t = {t} s (flume frame)")
            ax.set_aspect("equal")
            fig.colorbar(sc, ax=ax, label="speed (m/s)")
        written.append(_save(fig, out, "flume_snapshots.png"))
    return written


def _flume_resolution_set(flumes: List[Dict]) -> List[Dict]:
    """The flume runs of the resolution study and the runs at other spacings of the same
    friction angle (the study's base resolution comes from the friction-angle sweep)."""
    phis = {r["friction_angle"] for r in flumes if r.get("study") == "resolution"}
    sel = [r for r in flumes if r["friction_angle"] in phis]
    return sel if len({r["particle_spacing"] for r in sel}) > 1 else []


def _figure(figsize):
    """A figure without pyplot: written to a file, and the caller's matplotlib backend
    left alone."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def _save(fig, out: pathlib.Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    return name


def _mass_extent_plot_2d(results: List[Dict], out: pathlib.Path) -> List[str]:
    """The 99% mass extent and the final height of the plane-strain columns against a,
    with Lube's laws: one line per match and spacing that has three or more aspect
    ratios (docs/validation.md, section 1c)."""
    series: Dict = {}
    for r in results:
        if r["case"] == "column_2d" and "mass_extent_99" in r:
            series.setdefault((r["match"], r["particle_spacing"], r["friction_angle"]),
                              {})[r["aspect"]] = r
    series = {k: v for k, v in series.items() if len(v) >= 3}
    if not series:
        return []
    a = np.linspace(0.3, 10.5, 300)
    fig = _figure(figsize=(11, 4))
    ax = fig.subplots(1, 2)
    ax[0].plot(a, scenes.lube_2005_runout(a), "k-", label="Lube's runout")
    ax[1].plot(a, scenes.lube_2005_height(a), "k-", label="Lube's height")
    for (match, dx, phi), rows in sorted(series.items()):
        aspects = sorted(rows)
        label = f"{match}, phi = {phi:g}, dx = {dx:g} m"
        ax[0].plot(aspects, [rows[k]["mass_extent_99"] for k in aspects], "o-", markersize=4,
                   linewidth=0.8, label=label)
        ax[1].plot(aspects, [rows[k]["height"] for k in aspects], "o-", markersize=4,
                   linewidth=0.8, label=label)
    ax[0].set_ylabel("99% of the mass within / d0")
    ax[1].set_ylabel("final height / d0")
    for x in ax:
        x.set_xlabel("a = h0 / d0")
        x.legend(fontsize=6)
    return [_save(fig, out, "mass_extent_2d.png")]


def _resolution_plot_2d(results: List[Dict], out: pathlib.Path) -> List[str]:
    """Seed Fig. 3: the final deposits of a plane-strain column at several resolutions
    (the runs that kept their positions), one panel per aspect ratio and friction angle,
    with the runouts against the particle spacing."""
    groups: Dict = {}
    for r in results:
        if r["case"] == "column_2d" and "positions" in r:
            groups.setdefault((r["aspect"], r["friction_angle"], r["match"]), []).append(r)
    groups = {k: v for k, v in groups.items() if len({r["particle_spacing"] for r in v}) > 1}
    if not groups:
        return []
    fig = _figure(figsize=(12, 3.2 * len(groups)))
    axes = fig.subplots(len(groups), 2, squeeze=False, gridspec_kw=dict(width_ratios=[3, 1]))
    for (key, runs), (ax, ax_r) in zip(sorted(groups.items()), axes):
        aspect, phi, match = key
        runs = sorted(runs, key=lambda r: -r["particle_spacing"])
        for r in runs:
            p = np.array(r["positions"]) / r["d0"]
            ax.scatter(p[:, 0], p[:, 1], s=max(0.3, 40 * r["particle_spacing"] / r["d0"]),
                       label=f"dx = {r['particle_spacing']:g} m ({r['particles']} particles)")
        ax.axvline(float(scenes.lube_2005_runout(aspect)), color="k", linestyle=":",
                   label="Lube's runout")
        ax.set_title(f"a = {aspect:g}, phi = {phi:g}, {match}: final deposit")
        ax.set_xlabel("x / d0")
        ax.set_ylabel("y / d0")
        ax.set_aspect("equal")
        ax.legend(fontsize=7, markerscale=4)
        dxs = [r["particle_spacing"] for r in runs]
        ax_r.plot(dxs, [r["runout"] for r in runs], "o-", label="runout")
        ax_r.plot(dxs, [r["height"] for r in runs], "s-", label="height")
        if all("mass_extent_90" in r for r in runs):
            ax_r.plot(dxs, [r["mass_extent_90"] for r in runs], "^-",
                      label="90% of the mass within")
        ax_r.axhline(float(scenes.lube_2005_runout(aspect)), color="k", linestyle=":")
        ax_r.axhline(float(scenes.lube_2005_height(aspect)), color="k", linestyle="--")
        ax_r.set_xscale("log")
        ax_r.set_xlabel("dx (m)")
        ax_r.set_ylabel("/ d0")
        ax_r.legend(fontsize=7)
    return [_save(fig, out, "resolution_2d.png")]


def quick_cases() -> List[Dict]:
    """The quick subset (minutes): 2D a = 1 and 4 (half columns, dx = 0.01 m), 3D a = 1
    (quarter, dx = 0.02 m), and the flume at phi = 35 deg (dx = 0.02 m, 1.5 s)."""
    return [
        dict(kind="column_2d", aspect=1.0, friction_angle=37.0, particle_spacing=0.01),
        dict(kind="column_2d", aspect=4.0, friction_angle=37.0, particle_spacing=0.01),
        dict(kind="column_3d", aspect=1.0, friction_angle=37.0, particle_spacing=0.02),
        dict(kind="flume", friction_angle=35.0, particle_spacing=0.02, duration=1.5,
             snapshots=(0.5, 1.0, 1.5)),
    ]


def full_cases() -> List[Dict]:
    """Every case at the paper's resolution, both plane-strain matches in 2D, and the
    resolution studies: 2D a = 2 and a = 8 at dx = 0.04, 0.02, 0.01, 0.005 m (the
    deposits kept for the plot of seed Fig. 3), Table 1 again at dx = 0.01 m (phi = 37
    and 33 deg) and at 0.005 m (phi = 37 deg), to show how the runout and the height
    move with the spacing (docs/validation.md, section 1b), the psi = 0 match at phi =
    37 deg at dx = 0.01 and 0.005 m (section 1c), Table 2 with the Mohr–Coulomb surface
    as well as the compression cone (section 2), and the flume at dx = 0.02, 0.01,
    0.005 m."""
    cases = []
    studied = ((2.0, 37.0), (8.0, 37.0))
    for match in ("plane_strain", "plane_strain_psi0"):
        # The studied columns keep their deposits: their dx = 0.02 m run is the
        # resolution study's base (as the flume's friction-angle sweep is the flume's).
        cases += [dict(kind="column_2d", aspect=a, friction_angle=phi, match=match,
                       keep_positions=match == "plane_strain" and (a, phi) in studied)
                  for a, phi in TABLE_1]
    cases += [dict(kind="column_3d", aspect=a, friction_angle=phi) for a, phi in TABLE_2]
    # The Mohr–Coulomb surface in 3D, where the compression cone is too strong for the
    # flow (docs/validation.md, section 2).
    cases += [dict(kind="column_3d", aspect=a, friction_angle=phi, match="mohr_coulomb")
              for a, phi in TABLE_2]
    cases += [dict(kind="flume", friction_angle=phi, snapshots=(0.5, 1.0, 2.0, 3.0))
              for phi in FLUME_FRICTION_ANGLES]
    cases += [dict(kind="column_2d", aspect=a, friction_angle=phi, particle_spacing=dx,
                   study="resolution", keep_positions=True)
              for a, phi in studied for dx in (0.04, 0.01, 0.005)]
    cases += [dict(kind="column_2d", aspect=a, friction_angle=phi, particle_spacing=0.01,
                   study="fine") for a, phi in TABLE_1 if (a, phi) not in studied]
    cases += [dict(kind="column_2d", aspect=a, friction_angle=37.0, particle_spacing=0.005,
                   study="fine") for a, phi in TABLE_1 if phi == 37.0 and (a, phi) not in studied]
    # The psi = 0 match at phi = 37 deg, both fine spacings (section 1c).
    cases += [dict(kind="column_2d", aspect=a, friction_angle=37.0, particle_spacing=dx,
                   match="plane_strain_psi0", study="fine")
              for dx in (0.01, 0.005) for a, phi in TABLE_1 if phi == 37.0]
    cases += [dict(kind="flume", friction_angle=35.0, particle_spacing=dx, study="resolution")
              for dx in (0.02, 0.005)]
    return cases


#: The options with which the suite reruns a case that stopped unstable without
#: options: the density floor and the wall contact, which change nothing where no
#: particle dilates below a quarter of rho_0 or comes within 0.646 dx of a wall (the
#: columns and cylinders of the suite, bit for bit), and with which the 45° flume runs
#: at every friction angle and at both of its resolutions (docs/stability.md). The
#: artificial viscosity also steadies it but shortens the columns' runouts.
RERUN_OPTIONS = dict(min_density_ratio=0.25, wall_contact=0.1)


def format_options(options: Dict) -> str:
    """Simulation keywords as they would be passed: ``"min_density_ratio=0.25, ..."``."""
    return ", ".join(f"{k}={v}" for k, v in options.items())


def _run_case(runner, spec: Dict, echo) -> Dict:
    """``runner(**spec)``; a run without options that stops unstable is rerun with
    :data:`RERUN_OPTIONS`, and the result says so (``rerun_with_options``: the options
    and the diagnosis of the stop). A run that had any of those options, or the
    viscosity, is not retried."""
    try:
        return runner(**spec)
    except InstabilityError as stop:
        if any(k in spec for k in (*RERUN_OPTIONS, "artificial_viscosity")):
            raise
        echo(f"{runner.__name__}({spec}) stopped: {stop}; rerunning it with "
             f"{format_options(RERUN_OPTIONS)}")
        result = runner(**RERUN_OPTIONS, **spec)
        result["rerun_with_options"] = dict(options=dict(RERUN_OPTIONS), reason=str(stop))
        return result


def _output_folder(output) -> pathlib.Path:
    """The suite's output folder, created if needed; a :class:`ParameterError` naming
    ``output`` where it cannot be, before any case runs."""
    if not str(output).strip():
        raise ParameterError(f"invalid parameter `output` = {str(output)!r}: must name a "
                             "folder")
    out = pathlib.Path(output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        reason = "it is a file" if out.is_file() else (e.strerror or str(e)).lower()
        raise ParameterError(f"invalid parameter `output` = {str(output)!r}: cannot create "
                             f"the folder ({reason})") from None
    if not os.access(out, os.W_OK):
        raise ParameterError(f"invalid parameter `output` = {str(output)!r}: the folder is "
                             "not writable")
    return out


def run_suite(cases: List[Dict], output, *, threads: Optional[int] = None,
              ensemble: int = 1, processes: int = 1, echo=print) -> List[Dict]:
    """Runs ``cases`` (dicts with ``kind`` and the runner's keywords) and writes
    ``results.json``, ``results.md``, ``criteria.json`` (:func:`column_criteria` and
    :func:`flume_criteria` over the runs, where there is anything to check) and the
    plots into ``output``. With ``ensemble``
    N >= 2 each column case is an ensemble of N perturbed runs (:func:`run_ensemble`,
    its members in ``processes`` worker processes) and reports means with their one-run
    standard deviations; the flume runs once. A run that stops unstable is run again
    with :data:`RERUN_OPTIONS` and marked (``rerun_with_options``, and a note under the
    tables of ``results.md``). A case that still stops unstable is recorded with
    ``failed`` (the diagnosis) in place of its results, and the suite goes on; ``results.json`` and ``results.md`` are written after every case, so
    a suite stopped part way keeps what it ran."""
    ensemble = _checks.count("ensemble", ensemble, 1, "runs")
    processes = _check_processes(processes)
    runners = dict(_COLUMN_RUNNERS, flume=run_flume)
    cases = _check_cases(cases, echo, ensemble)
    out = _output_folder(output)
    results = []
    for spec in cases:
        spec = dict(spec)
        kind = spec.pop("kind")
        study = spec.pop("study", None)
        try:
            if ensemble > 1 and kind != "flume":
                result = run_ensemble(kind, ensemble, processes=processes, threads=threads,
                                      **spec)
            else:
                result = _run_case(runners[kind], dict(spec, threads=threads), echo)
        except InstabilityError as e:
            result = dict(case=kind, **spec, failed=f"{type(e).__name__}: {e}")
        if study:
            result["study"] = study
        results.append(result)
        _write_results(out, results)
        if "failed" in result:
            echo(f"{kind} {format_options(spec)}: FAILED, {result['failed']}")
        elif kind == "flume":
            echo(f"flume phi={result['friction_angle']:g} dx={result['particle_spacing']:g}: "
                 f"peak {result['peak_force']:.1f} N at {result['time_of_peak_s']:.3f} s, "
                 f"impulse error {result['impulse_error']:.2%}, {result['wall_time_s']:.1f} s")
        else:
            spread = (f" +- {result['runout_sd']:.3f} ({ensemble} runs)"
                      if "runout_sd" in result else "")
            echo(f"{kind} a={result['aspect']:g} phi={result['friction_angle']:g} "
                 f"dx={result['particle_spacing']:g}: runout {result['runout']:.3f}{spread} "
                 f"(law {result['runout_law']:.3f}, {result['runout_error']:.1%}), height "
                 f"{result['height']:.3f} (law {result['height_law']:.3f}, "
                 f"{result['height_error']:.1%}), {result['wall_time_s']:.1f} s")
    for name in _plots([r for r in results if "failed" not in r], out):
        echo(f"wrote {out / name}")
    echo(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return results


#: The runners as defined here, whose signatures :func:`_check_cases` reads (not the
#: module attributes at call time, which a test may replace).
_RUNNERS = dict(_COLUMN_RUNNERS, flume=run_flume)

#: The scene builder each runner passes its other keywords to.
_SCENES = dict(column_2d=scenes.column_collapse, column_3d=scenes.axisymmetric_collapse,
               flume=scenes.flume_impact)


def _check_cases(cases, echo, ensemble: int = 1) -> List[Dict]:
    """The whole of :func:`run_suite`'s input, before its first case runs: each case a
    mapping with a known ``kind``, its keywords those of its runner, of the scene
    builder the runner passes the rest to, or of :class:`Simulation`, and the runners'
    own times (``until``; the flume's ``duration``, ``sample_interval``,
    ``peak_window`` and ``snapshots``) in range, the runner's required arguments given,
    and no start perturbation where ``ensemble`` > 1 sets it. The values of the scene's
    and the simulation's parameters are checked when each case builds its scene.
    Returns the cases as a list (a generator is read once, here)."""
    import inspect
    from collections.abc import Mapping

    from .simulation import Simulation

    if not callable(echo):
        raise _checks.error("echo", echo, "a callable taking one string (print, or a logger)")
    if isinstance(cases, (str, bytes, Mapping)) or not hasattr(cases, "__iter__"):
        raise _checks.error("cases", cases, "a list of dicts, each with `kind`")
    cases = list(cases)

    def names(f):
        return {n for n, p in inspect.signature(f).parameters.items()
                if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}

    runners = _RUNNERS
    kinds = ", ".join(sorted(runners))
    for i, spec in enumerate(cases):
        where = f"cases[{i}]"
        if not isinstance(spec, Mapping):
            raise _checks.error(where, spec, "a dict with `kind` and the runner's keywords")
        if spec.get("kind") not in runners:
            raise _checks.error("kind", spec.get("kind"), f"one of {kinds} (in {where})")
        kind = spec["kind"]
        known = (names(runners[kind]) | names(_SCENES[kind]) | names(Simulation.__new__)
                 | {"kind", "study"}) - {"cls", "dim", "d0", "r0"}
        unknown = sorted(set(spec) - known)
        if unknown:
            raise _checks.error(unknown[0], spec[unknown[0]], f"a keyword of the {kind} "
                                f"runner, its scene or Simulation (in {where}, which has no "
                                f"such parameter)")
        own = {k: v for k, v in spec.items() if k not in ("kind", "study")}
        try:
            inspect.signature(runners[kind]).bind(**own)
        except TypeError as e:
            raise _checks.error(where, dict(spec), f"the {kind} runner's arguments ({e})") \
                from None
        if ensemble > 1 and kind != "flume":
            for k in ("position_noise", "seed"):
                if k in spec:
                    raise _checks.error(k, spec[k], f"left out where `ensemble` > 1, which "
                                        f"sets the start's perturbation (in {where})")
        try:
            if kind == "flume":
                defaults = inspect.signature(runners["flume"]).parameters
                _check_flume_times(*(spec.get(n, defaults[n].default) for n in
                                     ("duration", "sample_interval", "peak_window",
                                      "snapshots")))
            else:
                _check_until(spec.get("until"))
        except ParameterError as e:
            raise _checks.error(e.parameter, e.value, f"{e.allowed} (in {where})") from None
    return cases


def _write_results(out: pathlib.Path, results: List[Dict]) -> None:
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    (out / "results.md").write_text(_markdown(results))
    criteria = column_criteria(results) + flume_criteria(results)
    if criteria:
        (out / "criteria.json").write_text(json.dumps(criteria, indent=1))
