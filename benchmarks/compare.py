"""Two builds of granusph timed against each other in one run, interleaved, so that a
speed ratio does not carry the machine's drift between hours.

Each build is a directory that holds an importable ``granusph`` package (for example a
copy of ``python/`` with its compiled ``_core`` module). Every case runs in a fresh
process per build and repeat, alternating the builds, and the table gives the median
of the per-repeat ratios.

    python3 benchmarks/compare.py BEFORE_DIR AFTER_DIR [--repeats 3] [--case 2 20000 2 ...]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys

DEFAULT_CASES = [(2, 2400, 2), (2, 20000, 2), (2, 100000, 2), (2, 100000, 1),
                 (3, 10000, 2), (3, 100000, 2)]


def measure(build: str, dim: int, n: int, threads: int, seconds: float) -> dict:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(build))
    done = subprocess.run(
        [sys.executable, "-m", "granusph.benchmark", "--case", str(dim), str(n), str(threads),
         "--seconds", str(seconds)],
        env=env, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--case", nargs=3, type=int, action="append",
                        metavar=("DIM", "N", "THREADS"))
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"argument --repeats: {args.repeats} must be >= 1")
    if not args.seconds > 0:
        parser.error(f"argument --seconds: {args.seconds} must be > 0")
    for dim, n, threads in args.case or []:
        if dim not in (2, 3) or n < 1 or threads < 1:
            parser.error(f"argument --case: {dim} {n} {threads} must be a dimension (2 or 3), "
                         "a particle count and a thread count (>= 1)")
    cases = [tuple(c) for c in args.case] if args.case else DEFAULT_CASES
    print(f"{'dim':>3} {'particles':>9} {'threads':>7} {'before p-steps/s':>16} "
          f"{'after p-steps/s':>15} {'after/before':>12} {'KiB/p before':>12} {'after':>6}")
    rows = []
    for dim, n, threads in cases:
        runs = {"before": [], "after": []}
        for _ in range(args.repeats):
            for name in ("before", "after"):
                runs[name].append(measure(getattr(args, name), dim, n, threads, args.seconds))
        rate = {k: [r["particle_steps_per_s"] for r in v] for k, v in runs.items()}
        ratio = statistics.median(a / b for a, b in zip(rate["after"], rate["before"]))
        row = dict(dim=dim, particles=runs["after"][0]["particles"], threads=threads,
                   before=statistics.median(rate["before"]),
                   after=statistics.median(rate["after"]), ratio=ratio,
                   memory_before_kib=runs["before"][0]["memory_per_particle_kib"],
                   memory_after_kib=runs["after"][0]["memory_per_particle_kib"])
        rows.append(row)
        print(f"{dim:>3} {row['particles']:>9} {threads:>7} {row['before']:>16.3e} "
              f"{row['after']:>15.3e} {ratio:>12.2f} {row['memory_before_kib']:>12.2f} "
              f"{row['memory_after_kib']:>6.2f}", flush=True)
    return rows


if __name__ == "__main__":
    main()
