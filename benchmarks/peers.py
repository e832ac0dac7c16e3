"""granusph against peers on the same machine, in one run: sediment particle-steps/s of
the 2D column-collapse family.

Peers (installed by this script into a scratch virtual environment, never by the
project's own install):

- a Taichi MLS-MPM Drucker-Prager sand column (Klar et al. 2016: APIC transfer, return
  mapping in principal Hencky strains), written here, double precision, 4 particles per
  grid cell, on the CPU backend with the same thread count;
- PySPH's closest solid example, the 2D elastic-plastic Taylor bar
  (``pysph.examples.solid_mech.taylor_bar``), with OpenMP on the same thread count.

Each code is timed by the difference of two runs of different length, so that set-up
and compilation cancel. The whole set runs ``--rounds`` times, granusph and Taichi in
alternating order and PySPH (which has no case of the family) first in every other
round, and the table gives each code's median rate, the rounds it ran, and the median
(and range) of the rounds' ratios, each ratio taken within one round: on a shared
machine one round's rates move by 2x or more. The JSON is written after every round.
Run:

    python3 benchmarks/peers.py [--env DIR] [--threads 2] [--sizes 2400 20000] [--rounds 5]

A peer that cannot be installed or run is reported as such and skipped.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import textwrap
import time

PEER_PACKAGES = ["numpy", "taichi", "cython", "mako", "pytools", "compyle", "pysph"]

TAICHI_SAND = textwrap.dedent(r'''
    import json, math, sys, time
    import taichi as ti

    n_target, threads, steps = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    ti.init(arch=ti.cpu, cpu_max_num_threads=threads, default_fp=ti.f64,
            offline_cache=True, log_level=ti.ERROR)
    # The granusph column family: a = 2, full width 2 d0 = 0.4 m, height 0.4 m.
    side = max(4, int(round(n_target ** 0.5)))
    dxp = 0.4 / side
    dxg = 2.0 * dxp
    nx, ny = int(2.4 / dxg) + 1, int(0.6 / dxg) + 1
    n = side * side
    E, nu, rho, phi = 20.16e6, 0.3, 2016.0, 37.0
    mu, lam = E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))
    sin_phi = math.sin(math.radians(phi))
    alpha = (2.0 / 3.0) ** 0.5 * 2 * sin_phi / (3 - sin_phi)
    dt = 0.2 * dxg / (E / rho) ** 0.5
    vol = dxp * dxp
    mass = rho * vol
    x = ti.Vector.field(2, float, n)
    v = ti.Vector.field(2, float, n)
    C = ti.Matrix.field(2, 2, float, n)
    F = ti.Matrix.field(2, 2, float, n)
    gv = ti.Vector.field(2, float, (nx, ny))
    gm = ti.field(float, (nx, ny))

    @ti.kernel
    def init():
        for p in range(n):
            i, j = p % side, p // side
            x[p] = [1.2 - 0.2 + (i + 0.5) * dxp, 3 * dxg + (j + 0.5) * dxp]
            v[p] = [0.0, 0.0]
            C[p] = ti.Matrix.zero(float, 2, 2)
            F[p] = ti.Matrix.identity(float, 2)

    @ti.func
    def project(Fp):
        U, sig, V = ti.svd(Fp)
        e = ti.Vector([ti.log(ti.max(sig[0, 0], 1e-12)), ti.log(ti.max(sig[1, 1], 1e-12))])
        tr = e.sum()
        eh = e - tr / 2.0
        norm = eh.norm() + 1e-30
        if tr >= 0:
            e = ti.Vector([0.0, 0.0])
        else:
            dg = norm + (2 * lam + 2 * mu) / (2 * mu) * tr * alpha
            if dg > 0:
                e = e - dg / norm * eh
        sig_new = ti.Matrix([[ti.exp(e[0]), 0.0], [0.0, ti.exp(e[1])]])
        Fn = U @ sig_new @ V.transpose()
        tau = U @ ti.Matrix([[2 * mu * e[0] + lam * e.sum(), 0.0],
                             [0.0, 2 * mu * e[1] + lam * e.sum()]]) @ U.transpose()
        return Fn, tau

    @ti.kernel
    def step():
        for i, j in gm:
            gv[i, j] = [0.0, 0.0]
            gm[i, j] = 0.0
        for p in range(n):
            base = (x[p] / dxg - 0.5).cast(int)
            fx = x[p] / dxg - base.cast(float)
            w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1) ** 2, 0.5 * (fx - 0.5) ** 2]
            F[p] = (ti.Matrix.identity(float, 2) + dt * C[p]) @ F[p]
            Fn, tau = project(F[p])
            F[p] = Fn
            affine = -dt * vol * 4 / (dxg * dxg) * tau + mass * C[p]
            for a, b in ti.static(ti.ndrange(3, 3)):
                off = ti.Vector([a, b])
                dpos = (off.cast(float) - fx) * dxg
                wt = w[a][0] * w[b][1]
                gv[base + off] += wt * (mass * v[p] + affine @ dpos)
                gm[base + off] += wt * mass
        for i, j in gm:
            if gm[i, j] > 0:
                gv[i, j] = gv[i, j] / gm[i, j] + dt * ti.Vector([0.0, -9.81])
                if j < 3 or i < 3 or i > nx - 4:
                    gv[i, j] = [0.0, 0.0]
        for p in range(n):
            base = (x[p] / dxg - 0.5).cast(int)
            fx = x[p] / dxg - base.cast(float)
            w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1) ** 2, 0.5 * (fx - 0.5) ** 2]
            nv = ti.Vector.zero(float, 2)
            nC = ti.Matrix.zero(float, 2, 2)
            for a, b in ti.static(ti.ndrange(3, 3)):
                off = ti.Vector([a, b])
                dpos = off.cast(float) - fx
                g = gv[base + off]
                wt = w[a][0] * w[b][1]
                nv += wt * g
                nC += 4 * wt * g.outer_product(dpos) / dxg
            v[p], C[p] = nv, nC
            x[p] += dt * nv

    def run(k):
        init()
        step()
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(k):
            step()
        ti.sync()
        return time.perf_counter() - t0

    t1, t2 = run(steps), run(2 * steps)
    print(json.dumps(dict(particles=n, steps=steps, seconds=t2 - t1)))
''')

PYSPH_TAYLOR_BAR = textwrap.dedent(r'''
    import json, os, sys, tempfile, time
    from pysph.examples.solid_mech.taylor_bar import TaylorBar

    threads, steps = int(sys.argv[1]), int(sys.argv[2])
    os.environ["OMP_NUM_THREADS"] = str(threads)

    def run(k):
        out = tempfile.mkdtemp()
        app = TaylorBar(fname="taylor_bar")
        t0 = time.perf_counter()
        app.run(["--openmp", "--disable-output", "-q", "--max-steps", str(k), "-d", out])
        wall = time.perf_counter() - t0
        # The deformable bar only, as granusph counts its sediment and not its walls (the
        # rigid plate it strikes is the example's other array).
        solid = [pa for pa in app.particles if pa.name == "bar"] or app.particles
        n = sum(pa.get_number_of_particles() for pa in solid)
        return n, wall

    run(2)  # compiles the generated extension once
    n, t1 = run(steps)
    _, t2 = run(2 * steps)
    print(json.dumps(dict(particles=n, steps=steps, seconds=t2 - t1)))
''')


def ensure_env(env: pathlib.Path) -> pathlib.Path:
    """The scratch environment's interpreter, created and filled on first use."""
    python = env / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(env)], check=True)
    for package in PEER_PACKAGES:
        found = subprocess.run([str(python), "-m", "pip", "show", package],
                               capture_output=True, text=True)
        if found.returncode != 0:
            print(f"installing {package} into {env} ...", flush=True)
            subprocess.run([str(python), "-m", "pip", "install", "-q", package],
                           check=False)
    return python


def run_peer(python, script: str, args, threads: int, timeout: float, workdir: pathlib.Path):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    # A file, not `python -c`: Taichi reads its kernels' source back.
    path = workdir / f"peer_{abs(hash(script))}.py"
    path.write_text(script)
    try:
        done = subprocess.run([str(python), str(path), *map(str, args)], env=env,
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, f"timed out after {timeout:.0f} s"
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        return None, tail[0][:200]
    try:
        row = json.loads(done.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return None, f"no timing in its output ({done.stdout.strip()[-200:]!r})"
    if not row["seconds"] > 0:
        return None, (f"the run of {2 * row['steps']} steps took no longer than that of "
                      f"{row['steps']} ({row['seconds']:.3g} s): raise --steps")
    row["particle_steps_per_s"] = row["particles"] * row["steps"] / row["seconds"]
    return row, None


def run_granusph(n_target: int, threads: int, steps: int) -> dict:
    from granusph import scenes

    def run(k):
        side = max(2, int(round((n_target / 4) ** 0.5)))  # full column: 2 side x 2 side
        sim = scenes.column_collapse(aspect=2.0, d0=0.2, particle_spacing=0.2 / side,
                                     threads=threads)
        sim.step(2)
        t0 = time.perf_counter()
        sim.step(k)
        return sim.n_sediment, time.perf_counter() - t0

    n, t1 = run(steps)
    _, t2 = run(2 * steps)
    if not t2 > t1:
        return dict(error=f"the run of {2 * steps} steps took no longer than that of "
                          f"{steps}: raise --steps")
    return dict(particles=n, steps=steps, seconds=t2 - t1,
                particle_steps_per_s=n * steps / (t2 - t1))


def summarise(rounds):
    """The table's rows from the rows of each round (dicts with ``code``, ``case``,
    ``particles`` and ``particle_steps_per_s``, or ``error``): per code and case, the
    median rate over the rounds it ran, and for a peer the median, lowest and highest
    of its rounds' ratios (granusph's rate over the peer's), each against granusph's
    row of the same case in the same round, or else the one nearest in particle count."""
    keys = []
    for rows in rounds:
        for r in rows:
            if (r["code"], r["case"]) not in keys:
                keys.append((r["code"], r["case"]))
    table = []
    for code, case in keys:
        mine = [r for rows in rounds for r in rows
                if (r["code"], r["case"]) == (code, case) and not r.get("error")]
        errors = [r["error"] for rows in rounds for r in rows
                  if (r["code"], r["case"]) == (code, case) and r.get("error")]
        row = dict(code=code, case=case, rounds=len(mine), failed=len(errors))
        if errors:
            row["errors"] = sorted(set(errors))
        if not mine:
            row["error"] = errors[0] if errors else "not run"
            table.append(row)
            continue
        rates = [r["particle_steps_per_s"] for r in mine]
        row.update(particles=mine[0]["particles"], particle_steps_per_s=median(rates),
                   rates=rates)
        if not code.startswith("granusph"):
            ratios = []
            for rows in rounds:
                peer = [r for r in rows if (r["code"], r["case"]) == (code, case)
                        and not r.get("error")]
                ours = [r for r in rows if r["code"].startswith("granusph")
                        and not r.get("error")]
                if not peer or not ours:
                    continue
                same = [o for o in ours if o["case"] == case]
                o = same[0] if same else min(
                    ours, key=lambda o: abs(o["particles"] - peer[0]["particles"]))
                ratios.append(o["particle_steps_per_s"] / peer[0]["particle_steps_per_s"])
            if ratios:
                row.update(ratio=median(ratios), ratio_low=min(ratios),
                           ratio_high=max(ratios))
        table.append(row)
    return table


def median(values):
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=".peers-env", help="scratch virtual environment")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--sizes", type=int, nargs="+", default=[2400, 20000],
                        help="particle counts of the column family")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=5,
                        help="repetitions of the whole set, in alternating order")
    parser.add_argument("--timeout", type=float, default=1800.0, help="per peer run (s)")
    parser.add_argument("--output", default="granusph-peers.json")
    args = parser.parse_args(argv)
    if (args.threads < 1 or args.steps < 1 or args.rounds < 1 or not args.timeout > 0
            or min(args.sizes) < 4):
        parser.error("--threads, --steps and --rounds must be >= 1, --timeout > 0 and "
                     "--sizes >= 4")
    try:
        with open(args.output, "a"):
            pass
    except OSError as e:
        parser.error(f"argument --output: cannot write {args.output!r} ({e.strerror})")
    env = pathlib.Path(args.env).resolve()
    python = ensure_env(env)
    rounds = []

    def write(table):
        with open(args.output, "w") as f:
            json.dump(dict(threads=args.threads, steps=args.steps, table=table,
                           rounds=rounds), f, indent=1)

    for k in range(args.rounds):
        rows = []

        def pysph():
            row, why = run_peer(python, PYSPH_TAYLOR_BAR, [args.threads, args.steps],
                                args.threads, args.timeout, env)
            rows.append(dict(code="PySPH solid_mech.taylor_bar", case="example as shipped",
                             **(row or {}), error=why))

        if k % 2 == 1:
            pysph()
        for n in args.sizes:
            case = f"column a=2, ~{n}"

            def ours():
                rows.append(dict(code="granusph (SPH, this project)", case=case,
                                 **run_granusph(n, args.threads, args.steps)))

            def taichi():
                row, why = run_peer(python, TAICHI_SAND, [n, args.threads, args.steps],
                                    args.threads, args.timeout, env)
                rows.append(dict(code="Taichi MLS-MPM sand", case=case, **(row or {}),
                                 error=why))

            for run in ((ours, taichi) if k % 2 == 0 else (taichi, ours)):
                run()
        if k % 2 == 0:
            pysph()
        rounds.append(rows)
        write(summarise(rounds))
        print(f"round {k + 1} of {args.rounds} done", flush=True)
    table = summarise(rounds)
    print(f"threads: {args.threads}, {args.rounds} rounds; medians over the rounds")
    print(f"{'code':<32} {'case':<22} {'particles':>9} {'p-steps/s':>11} "
          f"{'granusph / peer':>16} {'rounds: lowest-highest':>23} {'ran':>7}")
    for r in table:
        ran = f"{r['rounds']}/{r['rounds'] + r['failed']}"
        if r.get("error"):
            print(f"{r['code']:<32} {r['case']:<22} {'—':>9} {'not run':>11}  ({r['error']})")
            continue
        ratio = f"{r['ratio']:>16.2f} {r['ratio_low']:>11.2f}-{r['ratio_high']:<11.2f}" \
            if "ratio" in r else f"{'—':>16} {'':>23}"
        print(f"{r['code']:<32} {r['case']:<22} {r['particles']:>9} "
              f"{r['particle_steps_per_s']:>11.3e} {ratio} {ran:>7}")
        for e in r.get("errors", []):
            print(f"{'':<32} failed in some rounds: {e}")
    write(table)
    print(f"wrote {args.output}")
    return table


if __name__ == "__main__":
    main()
