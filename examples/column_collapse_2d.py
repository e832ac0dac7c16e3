"""Plane-strain collapse of a dry sand column (seed §4.1; Lube et al. 2005).

Runs the a = 2, phi = 37 deg column at the paper's resolution (dx = 0.02 m) until the
deposit is at rest, prints the cost and the runout and height against Lube's law, and
writes a PNG of the initial and final particles.

Run: python3 examples/column_collapse_2d.py [--aspect 2] [--dx 0.02] [--output DIR]
"""

import argparse
import pathlib
import time

import numpy as np

import granusph
from granusph import measure, scenes, validation


def plot(initial, sim, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    walls = sim.wall_positions
    for a in ax:
        a.scatter(walls[:, 0], walls[:, 1], s=2, c="0.6", marker="s")
        a.set_aspect("equal")
        a.set_ylabel("y (m)")
    ax[0].scatter(initial[:, 0], initial[:, 1], s=4, c="tab:orange")
    ax[0].set_title("t = 0")
    pos = sim.positions
    plastic = sim.plastic
    ax[1].scatter(pos[~plastic, 0], pos[~plastic, 1], s=4, c="tab:orange", label="elastic")
    ax[1].scatter(pos[plastic, 0], pos[plastic, 1], s=4, c="tab:red", label="plastic")
    ax[1].legend(loc="upper right")
    ax[1].set_title(f"t = {sim.time:.2f} s (deposit)")
    ax[1].set_xlabel("x (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--aspect", type=float, default=2.0, help="a = h0/d0")
    parser.add_argument("--friction-angle", type=float, default=37.0, help="phi (degrees)")
    parser.add_argument("--dx", type=float, default=0.02, help="particle spacing (m)")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--until", type=float, default=None,
                        help="end time (s); default 3.5 sqrt(h0/g) + 0.5 s")
    parser.add_argument("--output", default="examples/output", help="folder for the PNG")
    args = parser.parse_args(argv)

    # The seed's d0 (cases.md §1): 0.2 m, 0.4 m for a = 0.5.
    try:
        sim = scenes.column_collapse(aspect=args.aspect, friction_angle=args.friction_angle,
                                     d0=0.4 if args.aspect == 0.5 else 0.2,
                                     particle_spacing=args.dx, threads=args.threads)
    except granusph.ParameterError as e:
        parser.error(str(e))
    # The folder before the run, so that a bad one is refused before any step.
    out = pathlib.Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        parser.error(f"argument --output: cannot create the folder {str(out)!r} ({e.strerror})")
    d0, h0, aspect = sim.scene["d0"], sim.scene["h0"], sim.scene["aspect"]
    initial = sim.positions
    until = args.until if args.until is not None else 3.5 * np.sqrt(h0 / 9.81) + 0.5
    print(f"column collapse: a = {args.aspect}, phi = {args.friction_angle} deg, "
          f"match = {sim.scene['match']}, dx = {args.dx} m, {sim.n_sediment} sediment + "
          f"{sim.n_walls} wall particles, dt = {sim.dt:.3e} s, {sim.threads} threads")
    peak = 0.0
    start = time.perf_counter()
    ended = "end time"
    while sim.time < until - 0.5 * sim.dt:
        sim.run(min(until, sim.time + 0.05), progress=False)
        ke = sim.kinetic_energy()
        peak = max(peak, ke)
        if sim.time > 0.2 and measure.at_rest(ke, peak, fraction=1e-4):
            ended = "at rest (kinetic energy below 1e-4 of its peak)"
            break
    wall = time.perf_counter() - start
    d = sim.diagnostics()
    runout = measure.runout(sim) / d0
    height = measure.final_height(sim) / d0
    law_d = float(scenes.lube_2005_runout(aspect))
    law_h = float(scenes.lube_2005_height(aspect))
    # In the band 1.8 < a < 2.8 the two branches of the law do not meet: a runout is
    # scored against the band between them (cases.md §1).
    band = validation.runout_band_2d(aspect)
    band = "" if band is None else f" (scored against the band {band[0]:.3f} to {band[1]:.3f})"
    print(f"stopped: {ended} at t = {sim.time:.3f} s")
    print(f"{'particles':>10} {'steps':>8} {'wall (s)':>9} {'threads':>7} {'p-steps/s':>10}")
    print(f"{sim.n_sediment:>10d} {sim.step_count:>8d} {wall:>9.2f} {sim.threads:>7d} "
          f"{sim.n_sediment * sim.step_count / wall:>10.3e}")
    print(f"d_inf/d0 = {runout:.3f}  Lube {law_d:.3f}  relative error "
          f"{validation.score_runout_2d(aspect, runout):.1%}{band}  (deposit threshold "
          f"{measure.DEFAULT_DEPOSIT_THRESHOLD} of the interior kernel sum)")
    print(f"h_inf/d0 = {height:.3f}  Lube {law_h:.3f}  relative error "
          f"{abs(height - law_h) / law_h:.1%}")
    print(f"health: escaped {d['escaped']}, inside walls {d['inside_walls']}, "
          f"apex returns {d['apex_returns_total']}, geostatic returns {d['geostatic_returned']}")
    png = out / f"column_collapse_a{args.aspect:g}.png"
    plot(initial, sim, png)
    print(f"wrote {png}")
    return dict(runout=runout, height=height, law_runout=law_d, law_height=law_h, sim=sim)


if __name__ == "__main__":
    main()
