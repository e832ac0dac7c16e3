"""Material-point demo: drained triaxial compression of a dense sand.

Prints the stress path (p', q, axial strain) of one Hencky–Drucker–Prager material point
at 100 kPa confining pressure and checks the peak against the Drucker–Prager strength
of the compression cone, q/p' = 6 sin(phi) / (3 - sin(phi)). Writes a PNG of the path.

Run: python3 examples/material_point.py [--output DIR]
"""

import argparse
import pathlib

import numpy as np

import granusph


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="examples/output", help="folder for the PNG")
    parser.add_argument("--increments", type=int, default=100)
    args = parser.parse_args(argv)
    out = pathlib.Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        parser.error(f"argument --output: cannot create the folder {str(out)!r} ({e.strerror})")
    if args.increments < 1:
        parser.error(f"argument --increments: {args.increments} must be >= 1")

    phi = 37.0
    sand = granusph.DruckerPrager(
        density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3,
        friction_angle=phi, match="compression_cone",
    )
    path = granusph.triaxial_compression(
        sand, confining_pressure=100e3, axial_strain=0.05, increments=args.increments
    )
    print(f"drained triaxial compression, phi = {phi} deg, match = {sand.match}")
    print(f"{'axial strain':>12} {'p (kPa)':>10} {'q (kPa)':>10} {'q/p':>8} {'plastic':>8}")
    for n in np.linspace(0, len(path.p) - 1, 11).astype(int):
        print(f"{path.axial_strain[n]:12.4f} {path.p[n] / 1e3:10.2f} {path.q[n] / 1e3:10.2f} "
              f"{path.stress_ratio[n]:8.4f} {str(bool(path.plastic[n])):>8}")
    s = np.sin(np.radians(phi))
    law = 6 * s / (3 - s)
    peak = path.stress_ratio.max()
    print(f"peak q/p' = {peak:.6f}, Drucker–Prager strength 6 sin(phi)/(3 - sin(phi)) = "
          f"{law:.6f}, relative error {abs(peak - law) / law:.2e}")
    fig = path.plot()
    fig.savefig(out / "triaxial_stress_path.png", dpi=120)
    print(f"wrote {out / 'triaxial_stress_path.png'}")
    return path


if __name__ == "__main__":
    main()
