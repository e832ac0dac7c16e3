"""Throughput benchmark: particle-steps per second against particle count, dimension and
thread count, with the peak memory of each case (each case runs in a fresh process).

Run: ``granusph bench`` or ``python3 benchmarks/throughput.py [--quick]``. Prints a table
and writes JSON. Timings are medians of repeated runs; the machine's other load shows
in them, so compare ratios measured in one run.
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

__all__ = ["measure_case", "main"]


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
    for dim, n in _sizes(args.quick):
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
    with open(args.output, "w") as f:
        json.dump(rows, f, indent=1)
    print(f"wrote {args.output}")
    return rows


if __name__ == "__main__":
    main()
