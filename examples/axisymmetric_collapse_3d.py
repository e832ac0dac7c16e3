"""Axisymmetric collapse of a sand cylinder (seed §4.2; Lube et al. 2004).

Runs a quarter cylinder between two mirror planes to rest and prints its cost, its
runout, the radius within which 99% of its mass lies, and its height against Lube's
law. ``--match mohr_coulomb`` replaces the seed's compression cone by the Mohr–Coulomb
surface, which the axisymmetric flow needs (docs/validation.md, section 2).

Run: python3 examples/axisymmetric_collapse_3d.py [--aspect 1] [--dx 0.02]
     [--match compression_cone|mohr_coulomb|...] [--store-kernel-gradients]
"""

import argparse

import granusph
from granusph import validation


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--aspect", type=float, default=1.0, help="a = h0/r0")
    parser.add_argument("--friction-angle", type=float, default=37.0, help="phi (degrees)")
    parser.add_argument("--dx", type=float, default=0.02,
                        help="particle spacing (m); the seed used 0.01")
    parser.add_argument("--match", default="compression_cone", choices=granusph.MATCHES,
                        help="yield surface: a Drucker–Prager cone or mohr_coulomb")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--until", type=float, default=None, help="end time (s)")
    parser.add_argument("--store-kernel-gradients", action="store_true",
                        help="store each pair's kernel-gradient factor for the step (about "
                        "1.1 KiB a particle more, the same result; a step about 1.1x faster "
                        "on AVX2-only processors, slower on AVX-512 ones)")
    args = parser.parse_args(argv)
    options = {"store_kernel_gradients": True} if args.store_kernel_gradients else {}
    try:
        r = validation.run_column_3d(args.aspect, args.friction_angle, particle_spacing=args.dx,
                                     match=args.match, threads=args.threads, until=args.until,
                                     **options)
    except granusph.ParameterError as e:
        parser.error(str(e))
    print(f"axisymmetric collapse: a = {args.aspect}, phi = {args.friction_angle} deg, "
          f"match = {r['match']}, dx = {args.dx} m (quarter cylinder)")
    print(f"{'particles':>10} {'steps':>8} {'wall (s)':>9} {'threads':>7} {'p-steps/s':>10}")
    print(f"{r['particles']:>10d} {r['steps']:>8d} {r['wall_time_s']:>9.2f} {r['threads']:>7d} "
          f"{r['particle_steps_per_s']:>10.3e}")
    print(f"r_inf/r0 = {r['runout']:.3f}  Lube {r['runout_law']:.3f}  relative error "
          f"{r['runout_error']:.1%}")
    print(f"99% of the mass within {r['mass_extent_99']:.3f} r0  relative error against "
          f"Lube {r['mass_extent_99_error']:.1%}")
    print(f"h_inf/r0 = {r['height']:.3f}  Lube {r['height_law']:.3f}  relative error "
          f"{r['height_error']:.1%}")
    print(f"stopped: {r['ended']} at t = {r['time_s']:.3f} s")
    return r


if __name__ == "__main__":
    main()
