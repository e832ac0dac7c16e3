"""Throughput benchmark: particle-steps per second against particle count, dimension and
thread count, with the peak memory of each case (each case runs in a fresh process),
and a speed-against-error table: the 2D a = 2 column (seed §4.1) run to rest at several
particle spacings, with its wall time, particle-steps/s and errors against Lube.

Run: ``granusph bench`` or ``python3 benchmarks/throughput.py [--quick]``. Prints both
tables and writes them as JSON (``{"throughput": [...], "accuracy": [...]}``). Timings
are medians of repeated runs; the machine's other load shows in them, so compare ratios
measured in one run.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import time
from typing import Optional

__all__ = ["measure_case", "accuracy_case", "main"]

#: Particle spacings (m) of the speed-against-error table (d0 = 0.2 m: 5 to 40 spacings).
ACCURACY_SPACINGS = (0.04, 0.02, 0.01, 0.005)
ACCURACY_SPACINGS_QUICK = (0.04, 0.02)


def _scene(dim: int, particles: int, threads: int):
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
                                        threads=threads)


def measure_case(dim: int, particles: int, threads: int, *, seconds: float = 1.0,
                 repeats: int = 3) -> dict:
    """Times one case in this process: median particle-steps/s over ``repeats`` runs of
    about ``seconds`` each, after the set-up and a first step. The memory per particle
    is the growth of the peak resident set over the interpreter's, per sediment particle
    (walls, neighbour lists and scratch included)."""
    baseline_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sim = _scene(dim, particles, threads)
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
    three = [1_000, 10_000] if quick else [1_000, 10_000, 100_000]
    return [(2, n) for n in two] + [(3, n) for n in three]


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description="granusph throughput benchmark")
    parser.add_argument("--quick", action="store_true", help="small sizes only")
    parser.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--seconds", type=float, default=1.0, help="wall time per repeat")
    parser.add_argument("--output", default="granusph-bench.json")
    parser.add_argument("--no-accuracy", action="store_true",
                        help="skip the speed-against-error table")
    parser.add_argument("--sizes", type=int, nargs="+", metavar="N",
                        help="only these of the table's particle counts (1000, 10000, ...)")
    parser.add_argument("--case", nargs=3, type=int, metavar=("DIM", "N", "THREADS"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.case:
        dim, n, threads = args.case
        print(json.dumps(measure_case(dim, n, threads, seconds=args.seconds)))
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
                 str(threads), "--seconds", str(args.seconds)],
                check=True, capture_output=True, text=True)
            row = json.loads(done.stdout.strip().splitlines()[-1])
            rows.append(row)
            print(f"{row['dim']:>3} {row['particles']:>10} {row['threads']:>7} "
                  f"{row['particle_steps_per_s']:>11.3e} {row['ns_per_particle_step']:>10.1f} "
                  f"{row['peak_memory_mib']:>9.1f} {row['memory_per_particle_kib']:>12.2f}",
                  flush=True)
    accuracy = []
    if not args.no_accuracy:
        spacings = ACCURACY_SPACINGS_QUICK if args.quick else ACCURACY_SPACINGS
        accuracy = _accuracy_table(spacings, max(args.threads, default=None))
    with open(args.output, "w") as f:
        json.dump(dict(throughput=rows, accuracy=accuracy), f, indent=1)
    print(f"wrote {args.output}")
    return rows


if __name__ == "__main__":
    main()
