"""Numerical stability on the hard cases (cases.md §4). Each test fails on a
non-finite value, a particle that escaped through a wall or out of the domain, an
energy rise beyond its bound, or a checkerboard stress field."""

import numpy as np
import pytest

import granusph
from granusph import measure, scenes, validation

DX = 0.02
#: Bound on the checkerboard index (RMS departure of a particle's mean stress from its
#: neighbours', over the RMS neighbourhood stress) of a deposit at rest.
CHECKERBOARD_BOUND = 0.25


def sand(phi=37.0):
    return granusph.DruckerPrager(density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3,
                                  friction_angle=phi)


def assert_healthy(sim):
    d = sim.diagnostics()
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.cauchy_stress))
    assert d["escaped"] == 0, d
    assert d["inside_walls"] == 0, d
    return d


def run_to_rest(sim, until):
    peak = 0.0
    while sim.time < until:
        sim.run(min(until, sim.time + 0.05), progress=False)
        peak = max(peak, sim.kinetic_energy())
        if sim.time > 0.3 and measure.at_rest(sim.kinetic_energy(), peak, fraction=1e-4):
            break
    return peak


#: Monaghan viscosity used where a hard case fails without it (measured, stability.md).
VISCOSITY = (0.05, 0.0)


@pytest.fixture(scope="module")
def tallest_column():
    """a = 10 (the tallest of the seed's Table 1), half column at dx = 0.02 m, to rest."""
    sim = scenes.column_collapse(aspect=10.0, particle_spacing=DX, half=True)
    peak = run_to_rest(sim, 3.5 * np.sqrt(2.0 / 9.81) + 1.0)
    return sim, peak


def test_tallest_column_runs_to_rest(tallest_column):
    sim, peak = tallest_column
    assert measure.at_rest(sim.kinetic_energy(), peak, fraction=1e-4)
    assert_healthy(sim)


def test_confined_column_stress_field_is_smooth():
    """The checkerboard index of a smooth field: the confined geostatic column."""
    from test_solver import confined_column

    sim, _, _ = confined_column()
    sim.run(0.5, progress=False)
    assert measure.checkerboard_index(sim) < 0.02


def test_checkerboard_index_reads_a_smooth_3d_field_as_smooth():
    """The measure in 3D: the quarter cylinder's geostatic start, one step in, reads
    0.005 (so the settled 3D deposit's 0.50 below is the zig-zag, not the measure)."""
    sim = scenes.axisymmetric_collapse(aspect=2.0, particle_spacing=0.04)
    sim.step(1)
    assert measure.checkerboard_index(sim) < 0.02


@pytest.mark.xfail(strict=True, reason="measured: the settled deposit's mean stress departs "
                   "from its neighbours' by 0.6 of the RMS stress (a zig-zag field), with "
                   "or without artificial viscosity, 0.44-0.48 at dx = 0.01 to 0.0025 m: "
                   "the stress that balances gravity on the disordered arrangement the "
                   "flow leaves (smoothing it leaves 28-57% of gravity unbalanced; particle "
                   "shifting, with or without a remap of the state, left 0.30-0.45 in deposits "
                   "that kept their shape); see "
                   "docs/stability.md")
def test_deposit_stress_field_has_no_checkerboard(tallest_column):
    sim, _ = tallest_column
    assert measure.checkerboard_index(sim) < CHECKERBOARD_BOUND


@pytest.fixture(scope="module")
def deposit_after_rest():
    """The a = 2 half column settled, then 5 s more: the largest speed seen (sampled
    every 0.25 s) and each particle's displacement over the 5 s."""
    sim = scenes.column_collapse(aspect=2.0, particle_spacing=DX, half=True)
    run_to_rest(sim, 2.0)
    worst_speed, moved = watch_at_rest(sim, every=0.25)
    return sim, worst_speed, moved


def watch_at_rest(sim, *, every, particles=slice(None), seconds=5.0):
    """Runs ``seconds`` more, sampling every ``every`` s: the largest speed of
    ``particles`` seen, and each particle's displacement over the whole time."""
    settled = sim.positions
    worst = 0.0
    end = sim.time + seconds
    while sim.time < end:
        sim.run(min(end, sim.time + every), progress=False)
        worst = max(worst, np.linalg.norm(sim.velocities[particles], axis=1).max())
    return worst, np.linalg.norm(sim.positions - settled, axis=1)


def test_deposit_at_rest_does_not_creep(deposit_after_rest):
    """After settling, 5 s more: no particle moves more than a tenth of the spacing."""
    sim, _, moved = deposit_after_rest
    assert moved.max() < 0.1 * DX, moved.max()
    assert_healthy(sim)


@pytest.fixture(scope="module")
def viscous_deposit_after_rest():
    """The a = 2 half column with the artificial viscosity, settled until its main body
    (measure.main_body: the grains thrown ahead left out) is at rest, its largest speed
    below 0.1 mm/s; then 5 s more, the largest speed sampled every 0.05 s."""
    sim = scenes.column_collapse(aspect=2.0, particle_spacing=DX, half=True,
                                 artificial_viscosity=VISCOSITY)
    peak = run_to_rest(sim, 2.0)
    assert measure.at_rest(sim.kinetic_energy(), peak, fraction=1e-4)
    body = measure.main_body(sim)

    def body_speed():
        return np.linalg.norm(sim.velocities[body], axis=1).max()

    settle_by = sim.time + 4.0
    while body_speed() >= 1e-4:
        assert sim.time < settle_by, f"main body still at {body_speed():.2e} m/s"
        sim.run(sim.time + 0.05, progress=False)
    worst, moved = watch_at_rest(sim, every=0.05, particles=body)
    return sim, body, worst, moved


def test_deposit_at_rest_stays_at_rest(viscous_deposit_after_rest):
    """A deposit at rest stays at rest for 5 s: its largest speed below 1 mm/s and no
    particle, the grains thrown ahead included, moving more than a tenth of the spacing.
    Needs the artificial viscosity: without it the collapse's elastic waves never die
    out, and the main body keeps jittering at 1 to 3 mm/s (measured; docs/stability.md).
    The grains thrown ahead (8 of 200) are left out of the speed: a grain alone on the
    no-slip floor rings on its wall contact for seconds, with an amplitude of
    micrometres."""
    sim, body, worst, moved = viscous_deposit_after_rest
    assert body.sum() > 0.9 * sim.n_sediment, body.sum()
    assert worst < 1e-3, worst
    assert moved.max() < 0.1 * DX, moved.max()
    assert_healthy(sim)


def min_spacing(pos):
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return d.min()


def test_column_dropped_onto_the_floor():
    """A 0.2 m x 0.2 m column released 0.4 m above the floor, stress-free: it lands at
    about 2.8 m/s, and the rebound and spreading pass many particles through the apex
    branch. Nothing blows up, leaks or collapses onto itself (no two particles closer
    than a quarter of the spacing). Needs the artificial viscosity: without it the two
    tips of the splash slide along the floor at 3.6 m/s (a lone grain at zero stress has
    no frictional strength), off its ends and out of the domain (measured)."""
    sim = granusph.Simulation(2, particle_spacing=DX, artificial_viscosity=VISCOSITY)
    sim.add_wall(scenes.floor(-1.5, 1.5, DX, 3))
    sim.add_sediment(scenes.block([-0.1, 0.4], [0.1, 0.6], DX), sand(), initial_stress="none")
    run_to_rest(sim, 1.5)
    d = assert_healthy(sim)
    assert d["apex_returns_total"] > 10 * sim.n_sediment
    assert min_spacing(sim.positions) > 0.25 * DX


def test_block_pulled_apart_over_an_edge():
    """A block half on a ledge, half over a drop: the overhang tears off under gravity
    (tension, apex returns) and falls to a lower floor."""
    sim = granusph.Simulation(2, particle_spacing=DX)
    sim.add_wall(scenes.box([-0.2, 0.3], [0.0, 0.32], DX, 3, sides=[False]))  # ledge
    sim.add_wall(scenes.floor(-0.6, 1.5, DX, 3))  # lower floor
    sim.add_sediment(scenes.block([-0.2, 0.32], [0.2, 0.42], DX), sand(), initial_stress="none")
    sim.run(0.8, progress=False)
    d = assert_healthy(sim)
    assert d["apex_returns_total"] > sim.n_sediment
    fallen = sim.positions[:, 1] < 0.3
    assert fallen.sum() > 0.25 * sim.n_sediment
    assert min_spacing(sim.positions) > 0.25 * DX


def test_density_floor_holds_torn_sand_at_its_floor():
    """The block torn over the ledge (above) with ``min_density_ratio=0.5``: the sand
    that passes through the apex dilates to 0.35 rho_0 by t = 0.8 s without the floor
    (measured); with it no particle is below 0.5 rho_0 and some sit within 1% of it."""
    rho0 = 2016.0
    sim = granusph.Simulation(2, particle_spacing=DX, min_density_ratio=0.5)
    sim.add_wall(scenes.box([-0.2, 0.3], [0.0, 0.32], DX, 3, sides=[False]))
    sim.add_wall(scenes.floor(-0.6, 1.5, DX, 3))
    sim.add_sediment(scenes.block([-0.2, 0.32], [0.2, 0.42], DX), sand(), initial_stress="none")
    sim.run(0.8, progress=False)
    assert_healthy(sim)
    rho = sim.density
    assert rho.min() >= 0.5 * rho0
    assert np.sum(rho < 0.505 * rho0) >= 1


def test_seed_flume_at_its_resolution_runs_with_the_rerun_options():
    """The seed's 45 deg flume at its own resolution (dx = 0.01 m, phi = 35 deg) stops
    at t = 1.65 s without options, after particles torn to the apex dilate to 2-8% of
    rho_0 (measured; docs/stability.md, "The density floor"). With the options the
    validation suite reruns such a case with (the density floor and the wall contact)
    it runs past that point, clean, and the impulse balance closes."""
    r = validation.run_flume(35.0, particle_spacing=0.01, duration=2.0,
                             **validation.RERUN_OPTIONS)
    assert r["diagnostics"]["inside_walls"] == 0
    assert r["peak_force"] > 0 and r["wedge_particles"] > 0
    assert r["impulse_error"] < 0.05
    assert r["impulse_error_exact"] < 1e-9, r["impulse_error_exact"]


def test_steep_flume_high_speed_impact():
    """The flume at 65 deg (dx = 0.02 m, 1.2 s): a faster impact than the seed's 45.
    Needs the artificial viscosity (or half the time step): without it, at cfl 0.2, the
    run is marginal, and whether a particle at the impact reaches det f <= 0 (near step
    22,000) depends on the round-off of the summation order (measured: it failed for two
    of four orders). The impulse balance counts the walls' viscous forces too: within 5%
    with the force sampled every 5 ms, to round-off with the steps' own impulse."""
    r = validation.run_flume(35.0, particle_spacing=DX, duration=1.2, slope=65.0,
                             artificial_viscosity=VISCOSITY)
    assert r["peak_force"] > 0
    assert r["diagnostics"]["escaped"] == 0
    assert r["diagnostics"]["inside_walls"] == 0
    assert r["impulse_error"] < 0.05
    assert r["impulse_error_exact"] < 1e-9, r["impulse_error_exact"]


#: Wall contact stiffness (a fraction of Young's modulus) where a case needs the walls to
#: hold thin, stress-free sand (measured, stability.md).
WALL_CONTACT = 0.1


@pytest.mark.parametrize("dim", [2, 3])
def test_wall_contact_pushes_with_its_spring_and_the_touched_wall_group_feels_it(dim):
    """Without gravity, a stress-free particle 0.56 dx from a wall particle of the second
    of two wall groups, and one far from both: the contact adds exactly its spring
    (kappa E dx^(dim-2) (r_c - r) along the pair) to the first particle's acceleration
    times its mass, the same force to the second group's wall force and nothing to the
    first group's, and stores the spring's energy; the far particle is untouched."""
    dx, kappa, youngs = DX, WALL_CONTACT, 20.16e6
    across = [[-0.1, 0.1]] if dim == 3 else []
    lo = lambda x0: [x0, -3 * dx] + [c[0] for c in across]
    hi = lambda x1: [x1, 0.0] + [c[1] for c in across]
    near = np.array([0.5 * dx + 0.1 * dx, 0.05 * dx] + [0.5 * dx] * (dim - 2))
    far = np.array([0.5 * dx, 5.0 * dx] + [0.5 * dx] * (dim - 2))

    def scene(contact):
        sim = granusph.Simulation(dim, particle_spacing=dx, gravity=[0.0] * dim,
                                  wall_contact=contact)
        sim.add_wall(scenes.block(lo(-0.2), hi(0.0), dx))
        sim.add_wall(scenes.block(lo(0.0), hi(0.2), dx))
        sim.add_sediment(np.array([near, far]), sand(), initial_stress="none")
        sim.prepare()
        return sim

    off, on = scene(0.0), scene(kappa)
    wall = np.array([0.5 * dx, -0.5 * dx] + [0.5 * dx] * (dim - 2))
    r = np.linalg.norm(near - wall)
    r_c = 0.21528603787469913 * 3.0 * dx
    assert abs(r / dx - 0.559) < 1e-3 and r < r_c
    spring = kappa * youngs * dx ** (dim - 2) * (r_c - r) * (near - wall) / r
    mass = off.masses[0]
    da = on.accelerations - off.accelerations
    tol = 1e-9 * np.linalg.norm(spring)  # the lattice's coordinates carry round-off
    assert np.allclose(da[0] * mass, spring, rtol=0, atol=tol)
    assert np.array_equal(on.accelerations[1], off.accelerations[1])
    df = on.wall_forces() - off.wall_forces()
    assert np.array_equal(df[0], np.zeros(dim))
    assert np.allclose(df[1], spring, rtol=0, atol=tol)
    assert on.contact_energy() == pytest.approx(0.5 * kappa * youngs * dx ** (dim - 2) * (r_c - r) ** 2,
                                                rel=1e-12)
    assert off.contact_energy() == 0.0


def test_steep_flume_with_wall_contact_keeps_the_sand_out_of_the_walls():
    """The 65 deg flume without viscosity: one particle ends inside the bed (measured
    with the storage order on and off); with the wall contact none does, and the walls'
    impulse, the contact forces included, still closes the momentum balance to
    round-off. (The contact moved the peak force by under 0.1% when measured, 1,160.8 ->
    1,161.1 N; not asserted, since the run without it is another test's.)"""
    r = validation.run_flume(35.0, particle_spacing=DX, duration=1.2, slope=65.0,
                             wall_contact=WALL_CONTACT)
    assert r["diagnostics"]["escaped"] == 0
    assert r["diagnostics"]["inside_walls"] == 0
    assert r["impulse_error"] < 0.05
    assert r["impulse_error_exact"] < 1e-9, r["impulse_error_exact"]


@pytest.mark.parametrize("option", [dict(artificial_viscosity=VISCOSITY),
                                    dict(wall_contact=WALL_CONTACT)],
                         ids=["viscosity", "wall_contact"])
def test_long_flume_run_without_energy_drift(option):
    """100,000 steps of the flume (dx = 0.02 m): the total energy (kinetic, potential,
    elastic, and the wall contact's springs) never grows by more than 1% of what has
    been dissipated so far, and no particle ends inside a wall (the sand that spills
    over the impact wall leaves the reconstructed flume's end, by design). Needs an
    option: without one a particle ends inside a wall (the largest energy rise then
    0.05%; 1.27% with the geostatic start before its correction, measured). Either the
    artificial viscosity or the wall contact does (largest rise 0.16% with the latter)."""
    sim = scenes.flume_impact(friction_angle=35.0, particle_spacing=DX, **option)
    e0 = measure.total_energy(sim)
    lowest = e0
    worst = 0.0
    while sim.step_count < 100_000:
        sim.step(500)
        e = measure.total_energy(sim)
        lowest = min(lowest, e)
        dissipated = e0 - lowest
        if dissipated > 0:
            worst = max(worst, (e - lowest) / dissipated)
    assert np.all(np.isfinite(sim.positions))
    assert sim.diagnostics()["inside_walls"] == 0
    assert worst <= 0.01, worst
    assert e0 - lowest > 0


@pytest.fixture(scope="module")
def coarse_3d_column():
    """3D, a = 2, quarter cylinder at dx = 0.04 m (r0 = 5 dx), run to rest, without
    options."""
    sim = scenes.axisymmetric_collapse(aspect=2.0, particle_spacing=0.04)
    peak = run_to_rest(sim, 3.5 * np.sqrt(0.4 / 9.81) + 1.0)
    return sim, peak


def test_coarse_3d_column_runs_to_rest(coarse_3d_column):
    """Runs clean without options (re-measured 2026-12-18: at rest by 1e-4 of the peak
    kinetic energy at t = 0.90 s, nothing inside the floor or escaped, with the storage
    order on and off). When first measured, 2026-12-12, 4 particles ended inside the
    floor without the viscosity, which this test then used."""
    sim, peak = coarse_3d_column
    assert measure.at_rest(sim.kinetic_energy(), peak, fraction=1e-4)
    assert sim.time < 3.5 * np.sqrt(0.4 / 9.81) + 1.0
    assert_healthy(sim)


@pytest.mark.xfail(strict=True, reason="measured: the settled 3D deposit reads 0.60, the "
                   "zig-zag of every deposit that has flowed (the a = 10 column above); "
                   "see docs/stability.md")
def test_coarse_3d_deposit_stress_field_has_no_checkerboard(coarse_3d_column):
    sim, _ = coarse_3d_column
    assert measure.checkerboard_index(sim) < CHECKERBOARD_BOUND


@pytest.fixture(scope="module")
def deposits_at_two_time_steps():
    """The a = 2 half column at dx = 0.02 m run to rest at cfl 0.2 and 0.1."""
    sims = []
    for cfl in (0.2, 0.1):
        sim = scenes.column_collapse(aspect=2.0, particle_spacing=DX, half=True, cfl=cfl)
        run_to_rest(sim, 2.0)
        sims.append(sim)
    return sims


@pytest.mark.xfail(strict=True, reason="measured: halving dt moves the runout by 2.9% "
                   "(a = 2, dx = 0.02 m: 0.494 -> 0.508 m; a = 4, dx = 0.01 m: 5.80 -> "
                   "5.96 d0), the mass within which 90% lies by 0.04%; one run's runout "
                   "scatters by 4.4% (sd) when its start moves by 0.01 dx, and the mean "
                   "of 200 such runs a time step moves by -0.09 +- 0.44% "
                   "(examples/time_step_ensemble.py); see docs/stability.md")
def test_halving_the_time_step_changes_the_runout_by_under_1_percent(deposits_at_two_time_steps):
    got = [measure.runout(sim) for sim in deposits_at_two_time_steps]
    assert got[1] == pytest.approx(got[0], rel=0.01)


def test_halving_the_time_step_leaves_the_deposit_unchanged(deposits_at_two_time_steps):
    """The deposit itself does not depend on the time step: the distance within which
    90% of its mass lies moves by under 1% (measured 0.04%: 0.4936 -> 0.4934 m). (The
    runout above samples the deposit's thin toe, where a particle's kernel sum passing
    the threshold moves the runout by many spacings; the final height, the highest
    particle near the centreline, moves by 1.0%; see docs/stability.md.)"""
    ext = [measure.mass_extent(sim, fraction=0.9) for sim in deposits_at_two_time_steps]
    assert ext[1] == pytest.approx(ext[0], rel=0.01)


@pytest.mark.parametrize("options", [{}, validation.RERUN_OPTIONS],
                         ids=["no_options", "floor_and_contact"])
@pytest.mark.parametrize("case", ["column", "flume"])
def test_safe_time_step_limit_is_half_the_stable_one(case, options):
    """The largest stable CFL number is between 1.2 and 1.5 for the 2D column and the
    flume (dx = 0.02 m), without options and with the density floor and the wall
    contact: 1.2 runs 400 steps of the violent start, 1.5 blows up within them and is
    caught with a diagnosis. The safe limit MAX_SAFE_CFL is half of 1.2."""
    assert granusph.MAX_SAFE_CFL <= 0.5 * 1.2

    def build(alpha):
        cv = np.sqrt(20.16e6 / 2016.0) if case == "column" else np.sqrt(21.6e6 / 1379.0)
        dt = alpha * 1.5 * DX / cv
        if case == "column":
            return scenes.column_collapse(aspect=2.0, particle_spacing=DX, half=True, dt=dt,
                                          allow_large_dt=True, **options)
        return scenes.flume_impact(particle_spacing=DX, dt=dt, allow_large_dt=True,
                                   **options)

    stable = build(1.2)
    stable.step(400)
    assert np.all(np.isfinite(stable.positions))
    unstable = build(1.5)
    with pytest.raises(granusph.InstabilityError) as info:
        unstable.step(400)
    assert info.value.step < 400 and "deformation gradient" in str(info.value)


@pytest.mark.parametrize("case", ["column", "flume"])
@pytest.mark.parametrize("viscosity", [1.0, 4.0])
def test_the_safe_time_step_falls_with_the_artificial_viscosity(case, viscosity):
    """The viscosity lowers the stable time step: 400 steps from the start at dx = 0.02 m
    stay stable up to CFL numbers (bisected to 0.02) of 1.36 (column) and 1.41 (flume)
    without it, 1.06 and 1.08 at alpha = 1, 0.34 and 0.33 at 4, 0.17 and 0.16 at 8
    (docs/stability.md). The safe limit MAX_SAFE_CFL / sqrt(1 + alpha^2) is refused
    above, runs at twice itself and blows up at three times itself."""
    safe = granusph.MAX_SAFE_CFL / np.sqrt(1.0 + viscosity**2)
    cv = np.sqrt(20.16e6 / 2016.0) if case == "column" else np.sqrt(21.6e6 / 1379.0)

    def build(alpha, **kw):
        dt = alpha * 1.5 * DX / cv
        options = dict(artificial_viscosity=(viscosity, 0.0), dt=dt, **kw)
        if case == "column":
            return scenes.column_collapse(aspect=2.0, particle_spacing=DX, half=True,
                                          **options)
        return scenes.flume_impact(particle_spacing=DX, **options)

    with pytest.raises(granusph.TimeStepError, match="viscosity's a =") as info:
        build(1.01 * safe).step()
    assert info.value.cfl == pytest.approx(safe, rel=1e-12)
    build(0.99 * safe).step()
    stable = build(2.0 * safe, allow_large_dt=True)
    stable.step(400)
    assert np.all(np.isfinite(stable.positions))
    with pytest.raises(granusph.InstabilityError):
        build(3.0 * safe, allow_large_dt=True).step(400)


def test_the_stable_time_step_follows_the_pressure_wave_speed():
    """The stable limit is set by the pressure-wave speed ``c_p``, not by the rule's
    ``c_v = sqrt(E / rho_0)``: in the CFL number of ``c_p`` the a = 2 column is stable at
    1.4 and blows up at 1.8 both at Poisson's ratio 0.3 (the validation cases') and at
    0.49, where ``c_p / c_v`` is 4.1 against 1.16 (measured: 1.2, 1.4 stable and 1.6 to
    2.0 unstable at 0.3; up to 1.6 stable and 1.8, 2.0 unstable at 0.4, 0.45, 0.49 and
    0.499). So the safe limit, MAX_SAFE_CFL at 0.3, is lowered by c_p's ratio above 0.3."""
    def run(nu, alpha_p):
        ratio = np.sqrt((1 - nu) / ((1 + nu) * (1 - 2 * nu)))
        dt = alpha_p / ratio * 1.5 * DX / np.sqrt(20.16e6 / 2016.0)
        sim = scenes.column_collapse(aspect=2.0, particle_spacing=DX, half=True, dt=dt,
                                     allow_large_dt=True, poisson_ratio=nu)
        sim.step(400)
        return sim

    for nu in (0.3, 0.49):
        assert np.all(np.isfinite(run(nu, 1.4).positions))
        with pytest.raises(granusph.InstabilityError):
            run(nu, 1.8)
