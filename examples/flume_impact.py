"""Dry sand down a 45-degree flume onto a rigid wall (seed §4.3; Moriguchi et al. 2009).

Runs the reconstructed flume (cases.md §3), prints the impact force (peak of the 50 ms
average, its time, the raw and the Eq. 41 peaks), the impulse balance and the cost, and
writes a PNG of the force against time and of snapshots.

Run: python3 examples/flume_impact.py [--friction-angle 35] [--dx 0.01] [--duration 3]
"""

import argparse
import pathlib
import sys

from granusph import ParameterError, validation


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--friction-angle", type=float, default=35.0, help="phi (degrees)")
    parser.add_argument("--dx", type=float, default=0.01, help="particle spacing (m)")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated time (s)")
    parser.add_argument("--slope", type=float, default=45.0, help="flume angle (degrees)")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--output", default="examples/output", help="folder for the PNGs")
    args = parser.parse_args(argv)
    shots = [t for t in (0.5, 1.0, 2.0, 3.0) if t <= args.duration]
    try:
        results = validation.run_suite(
            [dict(kind="flume", friction_angle=args.friction_angle, particle_spacing=args.dx,
                  duration=args.duration, slope=args.slope, snapshots=shots)],
            pathlib.Path(args.output) / "flume", threads=args.threads, echo=lambda *_: None)
    except ParameterError as e:
        parser.error(str(e))
    r = results[0]
    if "failed" in r:
        sys.exit(f"flume: the run failed, also with the rerun's options: {r['failed']}")
    print(f"flume: phi = {args.friction_angle} deg, slope = {args.slope} deg, dx = {args.dx} m, "
          f"{r['particles']} particles, {r['steps']} steps, {r['wall_time_s']:.1f} s, "
          f"{r['particle_steps_per_s']:.3e} particle-steps/s")
    print(f"peak force (50 ms) = {r['peak_force']:.1f} N at t = {r['time_of_peak_s']:.3f} s; "
          f"raw peak {r['peak_force_instantaneous']:.1f} N; Eq. 41 peak "
          f"{r['peak_force_eq41']:.1f} N")
    print(f"impulse balance error {r['impulse_error']:.2%}; static wedge: "
          f"{r['wedge_particles_at_peak']} particles at rest against the wall at the peak, "
          f"{r['wedge_particles']} at the end")
    if "rerun_with_options" in r:
        rerun = r["rerun_with_options"]
        print(f"run with {validation.format_options(rerun['options'])}: without them the "
              f"run stopped ({rerun['reason']}; "
              f"docs/validation.md, section 3)")
    print(f"wrote {pathlib.Path(args.output) / 'flume'}")
    return r


if __name__ == "__main__":
    main()
