"""Does a plane-strain collapse's deposit depend on the time step? (docs/stability.md)

One run's runout is one draw from a spread of a few percent: a start moved by 1% of the
spacing gives another runout. So the a = 2 half column (phi = 37 deg, dx = 0.02 m) runs
as an ensemble of seeded starts at CFL 0.2 and again at 0.1 (half the time step), and
the means are compared: the change of each measure with its standard error.

200 members a time step (the half time step costing twice the steps) took about 45
minutes on two cores, one member per core.

Run: python3 examples/time_step_ensemble.py [--members 200] [--dx 0.02] [--processes N]
"""

import argparse
import os

from granusph import ParameterError, validation

LABELS = dict(runout="runout (d0)", height="height (d0)",
              mass_extent_90="90% of the mass within (d0)",
              mass_extent_99="99% of the mass within (d0)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=200, help="runs per time step (>= 2)")
    parser.add_argument("--aspect", type=float, default=2.0, help="a = h0/d0")
    parser.add_argument("--dx", type=float, default=0.02, help="particle spacing (m)")
    parser.add_argument("--cfl", type=float, nargs=2, default=(0.2, 0.1),
                        help="the two CFL numbers (default 0.2 0.1)")
    parser.add_argument("--until", type=float, default=2.0,
                        help="end time (s) of a run that has not come to rest")
    parser.add_argument("--processes", type=int, default=os.cpu_count() or 1,
                        help="members run side by side, one thread each")
    args = parser.parse_args(argv)
    try:
        r = validation.time_step_ensemble(args.members, aspect=args.aspect,
                                          particle_spacing=args.dx, cfls=args.cfl,
                                          until=args.until, processes=args.processes,
                                          threads=1)
    except ParameterError as e:
        parser.error(str(e))
    a, b = r["cfls"]
    print(f"a = {args.aspect:g} half column, dx = {args.dx:g} m, {args.members} members "
          f"a time step (starts moved by up to {validation.ENSEMBLE_NOISE:g} dx)")
    print(f"| measure | mean at cfl {a:g} | one-run sd | mean at cfl {b:g} | one-run sd | "
          "change of the mean | standard error | paired standard error |")
    print("|---|---|---|---|---|---|---|---|")
    for field, label in LABELS.items():
        ra, rb = (run[field] for run in r["runs"])
        sa, sb = (run[f"{field}_sd"] for run in r["runs"])
        c = r["change"][field]
        print(f"| {label} | {ra:.4f} | {100 * sa / ra:.2f}% | {rb:.4f} | {100 * sb / rb:.2f}% | "
              f"{100 * c['relative']:+.2f}% | {100 * c['standard_error']:.2f}% | "
              f"{100 * c['paired_standard_error']:.2f}% |")
    wall = sum(run["wall_time_s"] for run in r["runs"])
    print(f"{wall:.0f} s of run time in all")
    return r


if __name__ == "__main__":
    main()
