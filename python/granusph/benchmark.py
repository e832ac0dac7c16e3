"""Throughput benchmark: particle-steps per second against particle count, dimension and
thread count, with the peak memory of each case (each case runs in a fresh process),
and a speed-against-error table: the 2D a = 2 column (seed §4.1) run to rest at several
particle spacings, with its wall time, particle-steps/s and errors against Lube.

A third table gives the scaling of the large cases (two threads against one), each
round of it bracketed by a compute probe (:func:`compute_ceiling`) and a memory
probe (:func:`memory_ceiling`): on a shared or virtual machine two threads need not
get two cores, nor twice one thread's memory bandwidth, and the probes say, round by
round, how much of either the machine gave.

A fourth table, on request (``--flatness-rounds``), compares the sizes' costs per
particle-step fairly (:func:`flatness_case`): the same early steps of fresh scenes at
every size, each timing bracketed by compute probes.

Run: ``granusph bench`` or ``python3 benchmarks/throughput.py [--quick]``. Prints the
tables and writes them as JSON (``{"throughput": [...], "scaling": [...], "flatness":
[...], "accuracy": [...]}``). Timings are medians of repeated runs; the machine's other
load shows in them, so compare ratios measured in one run.

``--seed-case quarter`` (or ``whole``) instead times the seed's largest case over its
50,000 steps against the issue's targets (:func:`seed_case`), written as
``{"seed_case": {...}}`` to ``granusph-seed-case.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from typing import Optional

from . import _checks

__all__ = ["measure_case", "compute_ceiling", "memory_ceiling", "scaling_case",
           "flatness_case", "accuracy_case", "seed_case", "main"]

#: Particle spacings (m) of the speed-against-error table (d0 = 0.2 m: 5 to 40 spacings).
ACCURACY_SPACINGS = (0.04, 0.02, 0.01, 0.005)
ACCURACY_SPACINGS_QUICK = (0.04, 0.02)

#: The cases (dimension, particles) of the scaling table: the large ones of the targets.
SCALING_CASES = ((2, 100_000), (3, 100_000))
SCALING_CASES_QUICK = ((2, 1_000),)

#: A scaling round counts as one on the whole machine where the probe, before and after
#: it, read at least this fraction of the thread count (1.9x for two threads).
WHOLE_MACHINE = 0.95

#: A flatness timing: steps FLATNESS_WARM to FLATNESS_WARM + FLATNESS_STEPS of a fresh
#: scene's collapse, the same steps at every size (:func:`flatness_case`).
FLATNESS_WARM = 10
FLATNESS_STEPS = 20
#: The least wall time (s) of a flatness timing's warm-up: its first steps, then work on
#: the scene's thread pool that does not step it.
FLATNESS_WARM_SECONDS = 0.1

_probe_sizes: dict = {}

#: The longest wall time of one timed repeat (s).
MAX_SECONDS = 3600.0

#: The seed's largest case (Table 2, cases 7 and 8): the a = 4 cylinder of radius 0.2 m
#: with 177,484 particles whole. At this spacing (m) the lattice of
#: :func:`granusph.scenes.axisymmetric_collapse` holds 177,316 sediment particles whole
#: (0.1% fewer) and 44,329 as a quarter; the cases.md spacing, 0.01 m, gives 101,120.
SEED_CASE_SPACING = 0.00829
#: The seed case's step count, and the issue's wall-time targets for it (s).
SEED_CASE_STEPS = 50_000
#: The most steps :func:`seed_case` takes.
MAX_SEED_CASE_STEPS = 10**7
SEED_CASE_TARGET_S = {"whole": 3600.0, "quarter": 900.0}


def _whole(name: str, value, minimum: int, maximum: int = _checks.MAX_COUNT) -> int:
    """An integer (not a bool, nor a float with no fraction, which
    :func:`_checks.count` alone takes) in ``[minimum, maximum]``, or a
    :class:`ParameterError` naming ``name``."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise _checks.error(name, value, f"an integer in [{minimum}, {maximum}]")
    return _checks.count(name, value, minimum, "a count", maximum)


def _seconds(name: str, value, high: float = 60.0, *, zero: bool = False) -> float:
    """A time in ``(0, high]`` s (``[0, high]`` with ``zero``), or a
    :class:`ParameterError` naming ``name``."""
    return _checks.in_range(name, value, f"in {'[' if zero else '('}0, {high:g}] (s)",
                            lambda t: (t >= 0 if zero else t > 0) and t <= high)


def _case(dim, particles) -> None:
    """The dimension and particle count of a benchmark scene."""
    if isinstance(dim, bool) or dim not in (2, 3):
        raise _checks.error("dim", dim, "2 or 3")
    _whole("particles", particles, 1, 10**9)


def _ceiling(threads: int, seconds: float, key: tuple, probe, first: int, least: int,
             most: int) -> float:
    """``threads * t(1) / t(threads)``, with ``probe(k, size)`` the wall time of a probe
    of ``size`` (iterations or passes) on ``k`` threads at once. ``size`` is calibrated
    once for each ``key`` from a one-thread run of ``first``, so that a run takes about
    ``seconds`` (s), and kept within ``least`` to ``most``."""
    _whole("threads", threads, 1, 1024)
    _seconds("seconds", seconds)
    size = _probe_sizes.get(key)
    if size is None:
        t = probe(1, first)
        size = min(most, max(least, int(first * seconds / max(t, 1e-9))))
        _probe_sizes[key] = size
    return threads * probe(1, size) / probe(threads, size)


def compute_ceiling(threads: int = 2, *, seconds: float = 0.2) -> float:
    """The parallel ceiling of the moment: ``threads * t(1) / t(threads)``, where
    ``t(k)`` is the wall time of the same arithmetic-bound work (no memory traffic, no
    synchronisation; ``granusph._core.compute_probe``) run on each of ``k`` threads at
    once, about ``seconds`` (s) a run. A machine that gives every thread a core of its
    own reads ``threads``; one whose host runs the threads on the hardware threads of
    one core, or preempts one, reads less (the project's two-core virtual machine reads
    anything from 0.8 to 2.0 within minutes)."""
    from . import _core

    return _ceiling(threads, seconds, ("compute", seconds), _core.compute_probe,
                    first=1_000_000, least=1_000, most=10**12)


def memory_ceiling(threads: int = 2, *, megabytes: int = 256, seconds: float = 0.2) -> float:
    """The bandwidth ceiling of the moment: ``threads * t(1) / t(threads)``, where
    ``t(k)`` is the wall time of the same streaming update ``y += s x`` over arrays of
    ``megabytes`` MB in all (far beyond the caches) run on each of ``k`` threads at once,
    each over arrays of its own (``granusph._core.memory_probe``), about ``seconds`` (s)
    a run. A memory system that serves every thread as it serves one reads
    ``threads``; one that one thread already saturates reads 1 (the project's two-core
    virtual machine reads about 1.0 to 1.9)."""
    from . import _core

    _whole("megabytes", megabytes, 1, 4096)
    _whole("threads", threads, 1, 1024)
    if threads * megabytes > 16_384:
        raise _checks.error("megabytes", megabytes, f"at most 16384 / threads = "
                            f"{16_384 // threads} (MB a thread, {threads} threads)")
    return _ceiling(threads, seconds, ("memory", megabytes, seconds),
                    lambda k, passes: _core.memory_probe(k, megabytes, passes),
                    first=2, least=1, most=1_000_000)


def scaling_case(dim: int, particles: int, *, threads: int = 2, rounds: int = 5,
                 seconds: float = 1.0, probe_seconds: float = 0.2,
                 probe_megabytes: int = 256) -> dict:
    """The scaling of one case, ``threads`` threads against one, in this process: two
    copies of the scene (one with a pool of one thread, one with ``threads``) stepped
    alike, ``rounds`` times about ``seconds`` (s) of steps each, the two copies' order
    alternating, every round bracketed by :func:`compute_ceiling` and
    :func:`memory_ceiling`. Per round: the scaling ``t(1) / t(threads)`` and the lower
    of each probe's two readings. Summary: the median scaling over all rounds, over the
    rounds on the whole machine (both compute probes at least ``WHOLE_MACHINE *
    threads``), and the best-of ratio (the fastest one-thread round over the fastest
    ``threads`` round: the machine's noise only ever slows a run down); the medians of
    the probes. The two copies must end the same bit for bit (results do not depend on
    the thread count); ``identical`` records it. ``probe_seconds`` (s) and
    ``probe_megabytes`` (MB a thread) size the probes."""
    import numpy as np

    _case(dim, particles)
    _whole("rounds", rounds, 1)
    _whole("threads", threads, 2, 1024)
    _seconds("seconds", seconds, MAX_SECONDS)
    _seconds("probe_seconds", probe_seconds)
    _whole("probe_megabytes", probe_megabytes, 1, 4096)
    one, many = _scene(dim, particles, 1), _scene(dim, particles, threads)
    for sim in (one, many):
        sim.step(5)
    t0 = time.perf_counter()
    one.step(3)
    many.step(3)
    per_step = (time.perf_counter() - t0) / 3
    # One thread takes the larger share of that per step: about seconds on one thread.
    steps = max(3, int(seconds / max(per_step, 1e-9) * 1.5))

    def probes():
        return (compute_ceiling(threads, seconds=probe_seconds),
                memory_ceiling(threads, megabytes=probe_megabytes, seconds=probe_seconds))

    table = []
    for k in range(rounds):
        before = probes()
        wall = {}
        for sim in ((one, many) if k % 2 == 0 else (many, one)):
            t0 = time.perf_counter()
            sim.step(steps)
            wall[sim.threads] = time.perf_counter() - t0
        after = probes()
        n = one.n_sediment * steps
        table.append(dict(ns_one_thread=1e9 * wall[1] / n, ns_threads=1e9 * wall[threads] / n,
                          scaling=wall[1] / wall[threads], probe=min(before[0], after[0]),
                          memory_probe=min(before[1], after[1])))
    whole = [r["scaling"] for r in table if r["probe"] >= WHOLE_MACHINE * threads]
    identical = bool(np.array_equal(one.positions, many.positions)
                     and np.array_equal(one.velocities, many.velocities))
    return dict(dim=dim, particles=int(one.n_sediment), threads=threads, steps=steps,
                rounds=table,
                scaling=statistics.median(r["scaling"] for r in table),
                best_of=(min(r["ns_one_thread"] for r in table)
                         / min(r["ns_threads"] for r in table)),
                probe=statistics.median(r["probe"] for r in table),
                memory_probe=statistics.median(r["memory_probe"] for r in table),
                whole_machine_rounds=len(whole),
                scaling_whole_machine=statistics.median(whole) if whole else None,
                identical=identical)


def _scaling_table(cases, threads, rounds, seconds) -> list:
    print(f"\n{'dim':>3} {'particles':>10} {'rounds':>6} {'scaling':>8} {'best-of':>8} "
          f"{'compute probe':>13} {'memory probe':>12} {'whole-machine rounds':>20} "
          f"{'their scaling':>13} {'identical':>9}")
    rows = []
    for dim, n in cases:
        r = scaling_case(dim, n, threads=threads, rounds=rounds, seconds=seconds,
                         probe_seconds=min(0.2, seconds))
        rows.append(r)
        whole = r["scaling_whole_machine"]
        print(f"{dim:>3} {r['particles']:>10} {rounds:>6} {r['scaling']:>7.2f}x "
              f"{r['best_of']:>7.2f}x {r['probe']:>12.2f}x {r['memory_probe']:>11.2f}x "
              f"{r['whole_machine_rounds']:>20} "
              f"{'-' if whole is None else f'{whole:.2f}x':>13} {str(r['identical']):>9}",
              flush=True)
        if not r["identical"]:
            raise RuntimeError(f"{dim}D {n}: the one- and {threads}-thread runs differ; "
                               "results must not depend on the thread count")
    return rows


def flatness_case(dim: int, sizes, *, threads: int = 2, rounds: int = 3,
                  steps: int = FLATNESS_STEPS, warm: int = FLATNESS_WARM,
                  min_seconds: float = 0.05, probe_seconds: float = 0.2) -> dict:
    """The cost per particle-step against the scene's size, measured so that sizes
    compare. The throughput table times each case for a fixed wall time, which is
    thousands of steps of a small scene's flow and a few steps of a large scene's
    start; here every timing is of the same steps of a fresh scene's collapse, steps
    ``warm`` to ``warm + steps`` from its geostatic start, after a warm-up of the
    scene's thread pool that does not step it (its kernel sums, until
    ``FLATNESS_WARM_SECONDS`` have passed since the first step), repeated on fresh
    scenes until ``min_seconds`` (s) of steps are timed or ten scenes have been (their
    median is the round's value), and bracketed by two compute probes
    (:func:`compute_ceiling`). ``rounds`` rounds,
    the sizes in reversed order every other round, so that every size has one value a
    round. Per size: the median over all rounds; the best of them (the machine's noise
    only ever slows a step down, and on the project's virtual machine it does so also
    where the compute probe reads two whole cores: a fresh scene's 2D step at 10,000
    particles reads 140 or 225 ns on two threads by the minute); and the median over
    the rounds in which both probes read at least ``WHOLE_MACHINE * threads``. The
    flatness is the largest of the sizes' values over the smallest, for each of the
    three."""
    try:
        sizes = list(sizes)
    except TypeError:
        raise _checks.error("sizes", sizes, "a non-empty list of particle counts") from None
    if not sizes:
        raise _checks.error("sizes", sizes, "a non-empty list of particle counts")
    _case(dim, 1)
    for n in sizes:
        _whole("sizes", n, 1, 10**9)
    _whole("rounds", rounds, 1)
    _whole("steps", steps, 1)
    _whole("threads", threads, 1, 1024)
    _whole("warm", warm, 0)
    _seconds("min_seconds", min_seconds, zero=True)
    _seconds("probe_seconds", probe_seconds)

    def timing(n):
        walls, particles, spent = [], 0, 0.0
        while not walls or (spent < min_seconds and len(walls) < 10):
            sim = _scene(dim, n, threads)
            t0 = time.perf_counter()
            sim.step(warm)
            # Then at least FLATNESS_WARM_SECONDS in all of work on the scene's pool
            # that does not step it (its kernel sums), so that every size is timed
            # over the same steps: a fresh pool's first steps on two threads ran at one
            # thread's speed on the project's machine (the 2D scene of 10,000
            # particles: 250-290 ns per particle-step over steps 5 to 20, 140 after,
            # with no page faults past the fifth).
            while time.perf_counter() - t0 < FLATNESS_WARM_SECONDS:
                sim.kernel_sum()
            t0 = time.perf_counter()
            sim.step(steps)
            wall = time.perf_counter() - t0
            walls.append(wall)
            spent += wall
            particles = int(sim.n_sediment)
        return particles, 1e9 * statistics.median(walls) / (particles * steps), len(walls)

    found = {n: dict(particles=None, rounds=[]) for n in sizes}
    for k in range(rounds):
        for n in (sizes if k % 2 == 0 else sizes[::-1]):
            before = compute_ceiling(threads, seconds=probe_seconds)
            particles, ns, repeats = timing(n)
            after = compute_ceiling(threads, seconds=probe_seconds)
            found[n]["particles"] = particles
            found[n]["rounds"].append(dict(ns_per_particle_step=ns, repeats=repeats,
                                           probe=min(before, after)))
    rows = []
    for n in sizes:
        got = found[n]["rounds"]
        whole = [r["ns_per_particle_step"] for r in got
                 if r["probe"] >= WHOLE_MACHINE * threads]
        rows.append(dict(particles=found[n]["particles"], rounds=got,
                         ns_per_particle_step=statistics.median(
                             r["ns_per_particle_step"] for r in got),
                         ns_best_of=min(r["ns_per_particle_step"] for r in got),
                         whole_machine_rounds=len(whole),
                         ns_whole_machine=statistics.median(whole) if whole else None))

    def ratio(field):
        values = [r[field] for r in rows]
        return None if None in values else max(values) / min(values)

    return dict(dim=dim, threads=threads, steps=steps, warm=warm, rows=rows,
                flatness=ratio("ns_per_particle_step"), flatness_best_of=ratio("ns_best_of"),
                flatness_whole_machine=ratio("ns_whole_machine"))


def _flatness_table(sizes, threads, rounds) -> list:
    print(f"\nsteps {FLATNESS_WARM} to {FLATNESS_WARM + FLATNESS_STEPS} of fresh scenes at every "
          f"size (their pools warmed for {FLATNESS_WARM_SECONDS} s), {rounds} rounds, each "
          "timing bracketed by compute probes")
    print(f"{'dim':>3} {'threads':>7} {'particles':>10} {'ns/p-step':>10} {'best-of':>8} "
          f"{'whole-machine rounds':>20} {'their ns/p-step':>15}")
    out = []
    for dim in (2, 3):
        ns = [n for d, n in sizes if d == dim]
        for t in threads:
            if not ns:
                continue
            r = flatness_case(dim, ns, threads=t, rounds=rounds)
            out.append(r)
            for row in r["rows"]:
                whole = row["ns_whole_machine"]
                print(f"{dim:>3} {t:>7} {row['particles']:>10} "
                      f"{row['ns_per_particle_step']:>10.1f} {row['ns_best_of']:>8.1f} "
                      f"{row['whole_machine_rounds']:>20} "
                      f"{'-' if whole is None else f'{whole:.1f}':>15}", flush=True)
            flat_whole = r["flatness_whole_machine"]
            print(f"{dim:>3} {t:>7} {'flatness':>10} {r['flatness']:>9.2f}x "
                  f"{r['flatness_best_of']:>7.2f}x {'':>20} "
                  f"{'-' if flat_whole is None else f'{flat_whole:.2f}x':>15}", flush=True)
    return out


def _scene(dim: int, particles: int, threads: int, store_kernel_gradients: bool = False):
    from . import scenes
    from .material import DruckerPrager
    from .simulation import Simulation

    if dim == 2:
        # A half column of aspect 4 (w cells wide, 4 w high) on a floor.
        w = max(2, int(round(math.sqrt(particles / 4.0))))
        return scenes.column_collapse(aspect=4.0, d0=0.2, particle_spacing=0.2 / w, half=True,
                                      threads=threads)
    # A cylinder of aspect 1 (quarter) with about `particles` particles.
    r_cells = max(3, int(round((4 * particles / math.pi) ** (1.0 / 3.0))))
    dx = 0.2 / r_cells
    return scenes.axisymmetric_collapse(aspect=1.0, r0=0.2, particle_spacing=dx, quarter=True,
                                        threads=threads,
                                        store_kernel_gradients=store_kernel_gradients)


def measure_case(dim: int, particles: int, threads: int, *, seconds: float = 1.0,
                 repeats: int = 3, store_kernel_gradients: bool = False) -> dict:
    """Times one case in this process: median particle-steps/s over ``repeats`` runs of
    about ``seconds`` each, after the set-up and a first step. The memory per particle
    is the growth of the peak resident set over the interpreter's, per sediment particle
    (walls, neighbour lists and scratch included). ``store_kernel_gradients``: the
    :class:`Simulation` option, for the 3D cases (2D always stores them)."""
    _case(dim, particles)
    _whole("threads", threads, 1, 1024)
    _seconds("seconds", seconds, MAX_SECONDS)
    _whole("repeats", repeats, 1)
    _checks.flag("store_kernel_gradients", store_kernel_gradients)
    baseline_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sim = _scene(dim, particles, threads, store_kernel_gradients)
    sim.step(5)
    t0 = time.perf_counter()
    sim.step(5)
    per_step = (time.perf_counter() - t0) / 5
    steps = max(5, int(seconds / max(per_step, 1e-9)))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.step(steps)
        rates.append(sim.n_sediment * steps / (time.perf_counter() - t0))
    rate = statistics.median(rates)
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return dict(dim=dim, particles=int(sim.n_sediment), walls=int(sim.n_walls),
                threads=int(sim.threads), steps=steps * repeats,
                stored_kernel_gradients=dim == 2 or store_kernel_gradients,
                particle_steps_per_s=rate, ns_per_particle_step=1e9 / rate,
                peak_memory_mib=peak_kib / 1024.0,
                memory_per_particle_kib=(peak_kib - baseline_kib) / sim.n_sediment)


def accuracy_case(particle_spacing: float, *, aspect: float = 2.0,
                  threads: Optional[int] = None) -> dict:
    """One row of the speed-against-error table: the half column of ``aspect`` (phi =
    37 deg, the seed's plane-strain match) at ``particle_spacing`` (m), run to rest by
    :func:`granusph.validation.run_column_2d`; runout and height over d0 with their
    errors against Lube (2005), and the distances within which 90% and 99% of the mass
    lie (:func:`granusph.measure.mass_extent`), which converge where the runout does so
    slowly (docs/validation.md)."""
    from . import validation

    r = validation.run_column_2d(aspect, 37.0, particle_spacing=particle_spacing,
                                 threads=threads)
    keys = ("aspect", "particle_spacing", "particles", "steps", "wall_time_s", "threads",
            "particle_steps_per_s", "runout", "runout_law", "runout_error", "height",
            "height_law", "height_error", "mass_extent_90", "mass_extent_99", "ended")
    return {k: r[k] for k in keys}


def seed_case(form: str = "quarter", *, steps: int = SEED_CASE_STEPS, threads: int = 2,
              chunks: Optional[int] = None, particle_spacing: float = SEED_CASE_SPACING,
              store_kernel_gradients: bool = False, echo: bool = False) -> dict:
    """Times the seed's largest case directly: the a = 4 cylinder (phi = 37 deg, the
    compression cone, the geostatic start) with as many particles as the seed's
    (:data:`SEED_CASE_SPACING`), ``form`` ``"whole"`` or ``"quarter"`` (between two
    mirror planes), stepped ``steps`` times (the seed's 50,000 by default) in
    ``chunks`` equal pieces (default ``min(10, steps)``), without stopping at rest: at
    the seed's spacing and this code's time step (Eq. 22, alpha = 0.2) 50,000 steps are
    1.24 s, and the column comes to rest after about 0.75 s, so the last two fifths time
    a deposit at rest.

    Returns the particle and wall counts, the cylinder's aspect as built (whole
    spacings high), the set-up and stepping wall times (s), each piece's
    particle-steps/s (the flow's cost changes as the column spreads over the floor),
    the mean rate, ``projected_s``: the wall time of :data:`SEED_CASE_STEPS` steps at
    the mean rate (the measured time where ``steps`` is that, and ``projected`` false),
    its target (:data:`SEED_CASE_TARGET_S`), the runout ``r/r0`` at the end, and the
    compute probe (:func:`compute_ceiling`) before and after, which says how much of
    ``threads`` cores the machine gave. The first piece includes the first step's
    one-off costs (the pool's start, the lists' allocation), so a projection from few
    steps reads high; with fewer steps it also assumes the later flow costs what the
    measured start did. ``echo`` prints each piece as it ends."""
    from . import measure, scenes

    if not isinstance(form, str) or form not in SEED_CASE_TARGET_S:
        raise _checks.error("form", form, "'whole' or 'quarter'")
    steps = _whole("steps", steps, 1, MAX_SEED_CASE_STEPS)
    _whole("threads", threads, 1, 1024)
    chunks = min(10, steps) if chunks is None else _whole("chunks", chunks, 1, steps)
    dx = _checks.in_range("particle_spacing", particle_spacing, "in [0.004, 0.2] (m)",
                          lambda d: 0.004 <= d <= 0.2)
    stored = _checks.flag("store_kernel_gradients", store_kernel_gradients)
    echo = _checks.flag("echo", echo)
    probe_before = compute_ceiling(threads)
    t0 = time.perf_counter()
    sim = scenes.axisymmetric_collapse(aspect=4.0, friction_angle=37.0, particle_spacing=dx,
                                       quarter=form == "quarter", threads=threads,
                                       store_kernel_gradients=stored)
    setup = time.perf_counter() - t0
    n = int(sim.n_sediment)
    pieces, stepping = [], 0.0
    for k in range(chunks):
        m = steps * (k + 1) // chunks - steps * k // chunks
        t0 = time.perf_counter()
        # Stepped a hundred steps a call, so that an interrupt lands within seconds.
        for done in range(0, m, 100):
            sim.step(min(100, m - done))
        dt = time.perf_counter() - t0
        stepping += dt
        pieces.append(dict(steps=m, time_s=float(sim.time), wall_time_s=dt,
                           particle_steps_per_s=n * m / dt))
        if echo:
            print(f"  steps to {int(sim.step_count):>6}, t = {sim.time:.3f} s: "
                  f"{n * m / dt:.3e} particle-steps/s", flush=True)
    rate = n * steps / stepping
    projected = n * SEED_CASE_STEPS / rate
    target = SEED_CASE_TARGET_S[form]
    return dict(form=form, particle_spacing=dx, aspect=float(sim.scene["aspect"]),
                particles=n, walls=int(sim.n_walls), threads=int(sim.threads),
                stored_kernel_gradients=stored, steps=steps, time_s=float(sim.time),
                setup_s=setup, wall_time_s=stepping, particle_steps_per_s=rate,
                pieces=pieces, projected_s=projected, projected=steps != SEED_CASE_STEPS,
                target_s=target, meets_target=projected <= target,
                runout=measure.radial_runout(sim) / sim.scene["r0"],
                compute_probe=(probe_before, compute_ceiling(threads)))


def _seed_case_table(form: str, steps: int, threads: int, stored: bool) -> dict:
    print(f"the seed's largest case (a = 4, {form}), {steps} steps on {threads} threads:",
          flush=True)
    r = seed_case(form, steps=steps, threads=threads, store_kernel_gradients=stored,
                  echo=True)
    rates = [p["particle_steps_per_s"] for p in r["pieces"]]
    how = f"projected from {steps} steps" if r["projected"] else "measured"
    print(f"{r['particles']} particles, {r['walls']} wall particles: {r['wall_time_s']:.1f} s "
          f"stepping ({r['setup_s']:.1f} s set-up), {r['particle_steps_per_s']:.3e} "
          f"particle-steps/s (pieces {min(rates):.3e} to {max(rates):.3e}); compute probe "
          f"{r['compute_probe'][0]:.2f} before, {r['compute_probe'][1]:.2f} after")
    print(f"{SEED_CASE_STEPS} steps: {r['projected_s'] / 60:.1f} min ({how}); target "
          f"{r['target_s'] / 60:.0f} min: {'met' if r['meets_target'] else 'not met'}; "
          f"runout {r['runout']:.3f} r0 at t = {r['time_s']:.3f} s")
    return r


def _accuracy_table(spacings, threads) -> list:
    print(f"\n{'a':>3} {'dx (m)':>7} {'particles':>9} {'steps':>7} {'wall (s)':>9} "
          f"{'p-steps/s':>10} {'runout/d0':>9} {'error':>7} {'height/d0':>9} {'error':>7} "
          f"{'90% mass/d0':>11} {'99% mass/d0':>11}")
    rows = []
    for dx in spacings:
        r = accuracy_case(dx, threads=threads)
        rows.append(r)
        print(f"{r['aspect']:>3g} {dx:>7g} {r['particles']:>9} {r['steps']:>7} "
              f"{r['wall_time_s']:>9.1f} {r['particle_steps_per_s']:>10.2e} "
              f"{r['runout']:>9.3f} {r['runout_error']:>7.1%} {r['height']:>9.3f} "
              f"{r['height_error']:>7.1%} {r['mass_extent_90']:>11.3f} "
              f"{r['mass_extent_99']:>11.3f}", flush=True)
    return rows


def _sizes(quick: bool):
    two = [1_000, 10_000] if quick else [1_000, 10_000, 100_000, 1_000_000]
    three = [1_000, 10_000] if quick else [1_000, 10_000, 100_000, 500_000]
    return [(2, n) for n in two] + [(3, n) for n in three]


def add_seed_case_arguments(parser) -> None:
    """The command line's ``--seed-case`` and ``--seed-steps`` (here and in ``granusph
    bench``)."""
    parser.add_argument("--seed-case", choices=sorted(SEED_CASE_TARGET_S),
                        help="instead of the tables, time the seed's largest case (a = 4, "
                        "about 177,000 particles whole, 50,000 steps) whole or as a quarter "
                        "against its target (an hour; 15 minutes as a quarter), on the "
                        "largest of --threads, written to --output as {\"seed_case\": "
                        "{...}}; the tables' options do not apply, --store-kernel-gradients "
                        "does")
    parser.add_argument("--seed-steps", type=int, default=None, metavar="S",
                        help=f"steps of --seed-case (default {SEED_CASE_STEPS}, the "
                        "seed's; fewer project the rest from them)")


def main(argv=None, prog=None) -> list:
    parser = argparse.ArgumentParser(prog=prog, description="granusph throughput benchmark")
    parser.add_argument("--quick", action="store_true", help="small sizes only")
    parser.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--seconds", type=float, default=1.0, help="wall time per repeat")
    parser.add_argument("--output", default=None,
                        help="JSON output (default granusph-bench.json; "
                        "granusph-seed-case.json with --seed-case)")
    parser.add_argument("--no-accuracy", action="store_true",
                        help="skip the speed-against-error table")
    parser.add_argument("--sizes", type=int, nargs="+", metavar="N",
                        help="only these of the table's particle counts (1000, 10000, ...)")
    parser.add_argument("--scaling-rounds", type=int, default=5, metavar="R",
                        help="rounds of the scaling table (two threads against one, each "
                        "round bracketed by the compute and memory probes; default 5, 0 "
                        "skips it)")
    parser.add_argument("--flatness-rounds", type=int, default=0, metavar="R",
                        help="rounds of the flatness table (the cost per particle-step "
                        "against size over the same early steps of fresh scenes, each "
                        "timing bracketed by compute probes; default 0, which skips it)")
    parser.add_argument("--store-kernel-gradients", action="store_true",
                        help="3D cases with Simulation(store_kernel_gradients=True): about "
                        "1.1 KiB a particle more, for a step 1.1x faster on AVX2-only "
                        "processors and slower on AVX-512 ones (2D always stores them)")
    add_seed_case_arguments(parser)
    parser.add_argument("--case", nargs=3, type=int, metavar=("DIM", "N", "THREADS"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.scaling_rounds < 0:
        parser.error(f"argument --scaling-rounds: {args.scaling_rounds} must be >= 0")
    if args.flatness_rounds < 0:
        parser.error(f"argument --flatness-rounds: {args.flatness_rounds} must be >= 0")
    if not args.threads:
        parser.error("argument --threads: give at least one thread count")
    bad = [t for t in args.threads + ([args.case[2]] if args.case else []) if not 1 <= t <= 1024]
    if bad:
        parser.error(f"argument --threads: {bad[0]} is not a thread count, must be in [1, 1024]")
    if not (math.isfinite(args.seconds) and 0 < args.seconds <= MAX_SECONDS):
        parser.error(f"argument --seconds: {args.seconds} must lie in (0, {MAX_SECONDS:g}] "
                     "(wall time per repeat)")
    if args.sizes is not None:
        known = sorted({n for _, n in _sizes(args.quick)})
        unknown = [n for n in args.sizes if n not in known]
        if unknown:
            parser.error(f"argument --sizes: {unknown[0]} is not one of the table's particle "
                         f"counts {known}")
    if args.case:
        dim, n, _ = args.case
        if dim not in (2, 3):
            parser.error(f"argument --case: dimension {dim} must be 2 or 3")
        if n < 1:
            parser.error(f"argument --case: {n} is not a particle count, must be >= 1")
    if args.seed_steps is not None and not args.seed_case:
        parser.error("argument --seed-steps: only with --seed-case")
    if args.seed_steps is not None and not 1 <= args.seed_steps <= MAX_SEED_CASE_STEPS:
        parser.error(f"argument --seed-steps: {args.seed_steps} is not a step count, must be "
                     f"in [1, {MAX_SEED_CASE_STEPS}]")
    if args.seed_case and args.case:
        parser.error("argument --seed-case: not with --case")
    if args.output is None:
        args.output = "granusph-seed-case.json" if args.seed_case else "granusph-bench.json"
    if not args.case:
        if not args.output.strip():
            parser.error("argument --output: must name a file")
        folder = os.path.dirname(os.path.abspath(args.output))
        if os.path.isdir(args.output):
            parser.error(f"argument --output: {args.output!r} is a folder; give a file name "
                         "for the JSON table")
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            parser.error(f"argument --output: cannot write {args.output!r} (the folder "
                         f"{folder!r} does not exist or is not writable)")
        if os.path.exists(args.output) and not os.access(args.output, os.W_OK):
            parser.error(f"argument --output: cannot write {args.output!r} (the file is not "
                         "writable)")
    if args.seed_case:
        r = _seed_case_table(args.seed_case, args.seed_steps or SEED_CASE_STEPS,
                             max(args.threads), args.store_kernel_gradients)
        with open(args.output, "w") as f:
            json.dump(dict(seed_case=r), f, indent=1)
        print(f"wrote {args.output}")
        return [r]
    if args.case:
        dim, n, threads = args.case
        print(json.dumps(measure_case(dim, n, threads, seconds=args.seconds,
                                      store_kernel_gradients=args.store_kernel_gradients)))
        return []
    rows = []
    print(f"{'dim':>3} {'particles':>10} {'threads':>7} {'p-steps/s':>11} {'ns/p-step':>10} "
          f"{'peak MiB':>9} {'KiB/particle':>12}")
    sizes = _sizes(args.quick)
    if args.sizes is not None:
        sizes = [(d, n) for d, n in sizes if n in args.sizes]
    for dim, n in sizes:
        for threads in args.threads:
            # A fresh process per case, so that the peak memory is the case's own.
            done = subprocess.run(
                [sys.executable, "-m", "granusph.benchmark", "--case", str(dim), str(n),
                 str(threads), "--seconds", str(args.seconds)]
                + (["--store-kernel-gradients"] if args.store_kernel_gradients else []),
                capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"the benchmark case dim={dim}, N={n}, threads={threads} "
                                   f"failed:\n{done.stderr.strip()}")
            row = json.loads(done.stdout.strip().splitlines()[-1])
            rows.append(row)
            print(f"{row['dim']:>3} {row['particles']:>10} {row['threads']:>7} "
                  f"{row['particle_steps_per_s']:>11.3e} {row['ns_per_particle_step']:>10.1f} "
                  f"{row['peak_memory_mib']:>9.1f} {row['memory_per_particle_kib']:>12.2f}",
                  flush=True)
    scaling = []
    if args.scaling_rounds > 0:
        candidates = SCALING_CASES_QUICK if args.quick else SCALING_CASES
        cases = [(d, n) for d, n in candidates if args.sizes is None or n in args.sizes]
        if cases:
            scaling = _scaling_table(cases, 2, args.scaling_rounds, args.seconds)
        else:
            counts = sorted({n for _, n in candidates})
            print(f"\nno scaling table: its sizes ({', '.join(map(str, counts))} particles) "
                  "are not among --sizes")
    flatness = []
    if args.flatness_rounds > 0:
        flatness = _flatness_table(sizes, args.threads, args.flatness_rounds)
    accuracy = []
    if not args.no_accuracy:
        spacings = ACCURACY_SPACINGS_QUICK if args.quick else ACCURACY_SPACINGS
        accuracy = _accuracy_table(spacings, max(args.threads, default=None))
    with open(args.output, "w") as f:
        json.dump(dict(throughput=rows, scaling=scaling, flatness=flatness, accuracy=accuracy),
                  f, indent=1)
    print(f"wrote {args.output}")
    return rows


if __name__ == "__main__":
    main()
