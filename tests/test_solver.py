"""The SPH solver: walls, kinematics of the deformation gradient, equilibrium,
conservation, determinism and input checks (the solver issue's acceptance tests)."""

import threading
import time
import warnings

import numpy as np
import pytest

import granusph
from granusph import scenes
from granusph.errors import InputError, InstabilityError, TimeStepError

DX = 0.02
RHO = 2016.0
E = 20.16e6
NU = 0.3
G = 9.81


def sand(phi=37.0, match="plane_strain"):
    return granusph.DruckerPrager(density=RHO, youngs_modulus=E, poisson_ratio=NU,
                                  friction_angle=phi, match=match)


def layers(sim):
    return scenes.wall_layers(sim.smoothing_length, sim.particle_spacing)


# ---------------------------------------------------------------- walls


def closed_box(stress, *, perturbation=0.0, seed=1):
    """An elastic block filling a closed box of walls, g = 0 (phi = 60 deg: no yield)."""
    sim = granusph.Simulation(2, particle_spacing=DX, gravity=(0.0, 0.0))
    lo, hi = (0.0, 0.0), (0.2, 0.2)
    sim.add_wall(scenes.box(lo, hi, DX, layers(sim), open_top=False))
    pts = scenes.block(lo, hi, DX)
    sim.add_sediment(pts, sand(phi=60.0), initial_stress=stress)
    if perturbation:
        v = np.random.default_rng(seed).uniform(-1, 1, pts.shape) * perturbation
        sim.set_velocities(v)
    return sim


def test_precompressed_block_in_a_closed_box_stays_stable():
    """4 kPa pre-compression, 1e-4 m/s random perturbation, no artificial viscosity:
    over 2 s the kinetic energy never exceeds 10x its initial value."""
    sim = closed_box(-4e3 * np.eye(3), perturbation=1e-4)
    ke0 = sim.kinetic_energy()
    peak = ke0
    while sim.time < 2.0:
        sim.run(min(2.0, sim.time + 0.1), progress=False)
        peak = max(peak, sim.kinetic_energy())
    assert peak <= 10 * ke0, f"kinetic energy grew to {peak / ke0:.2f}x"
    d = sim.diagnostics()
    assert d["plastic_particles"] == 0 and d["inside_walls"] == 0 and d["escaped"] == 0
    # The pre-compression is kept (isotropic -4 kPa within 5%).
    s = sim.cauchy_stress
    np.testing.assert_allclose(s[:, 0, 0].mean(), -4e3, rtol=0.05)
    np.testing.assert_allclose(s[:, 1, 1].mean(), -4e3, rtol=0.05)


def test_stress_free_block_in_a_closed_box_stays_at_rest():
    sim = closed_box("none")
    sim.run(0.5, progress=False)
    assert np.abs(sim.velocities).max() == 0.0
    assert np.abs(sim.cauchy_stress).max() == 0.0


def confined_column(width=0.2, height=0.4):
    sim = granusph.Simulation(2, particle_spacing=DX)
    L = layers(sim)
    floor = sim.add_wall(scenes.floor(0.0, width, DX, L))
    left = sim.add_wall(scenes.block([-L * DX, 0.0], [0.0, height + 2 * DX], DX))
    right = sim.add_wall(scenes.block([width, 0.0], [width + L * DX, height + 2 * DX], DX))
    sim.add_sediment(scenes.block([0.0, 0.0], [width, height], DX), sand())
    return sim, (floor, left, right), height


@pytest.mark.parametrize("slope", [30.0, 45.0, 65.0])
def test_geostatic_start_on_a_slope_follows_gravity(slope):
    """The flume's block (built in the bed's frame, gravity inclined): each particle's
    vertical stress along gravity is rho g times its depth below the block's top face
    along gravity, to within half a spacing (the lattice's resolution), wherever the
    vertical through it leaves the block through that face (the particles whose
    vertical meets the back wall first take their depth below the highest sand on it).
    Rounding the horizontal offset a component at a time once put whole diagonals of
    particles into other columns' bins: depths off by 7 to 10 spacings."""
    dx = 0.02
    sim = scenes.flume_impact(particle_spacing=dx, slope=slope)
    th = np.radians(slope)
    down = np.array([np.sin(th), -np.cos(th), 0.0])
    x, stress = sim.positions, sim.cauchy_stress
    depth = -np.einsum("i,nij,j->n", down, stress, down) / (1379.0 * 9.81)
    t_top = (sim.scene["block_height"] - x[:, 1]) / np.cos(th)
    t_back = x[:, 0] / np.sin(th)
    through_top = t_top < t_back
    assert through_top.sum() > 100
    assert np.abs(depth - t_top)[through_top].max() <= 0.5 * dx


def test_confined_geostatic_column_stays_at_rest():
    """Walls on both sides and below, released from its geostatic state: after 0.5 s the
    vertical stress is rho g (h0 - y) within 3% in every row but the top one, the
    horizontal over the vertical stress is K0 within 5% (in every row but the top two:
    the second row from the free surface, at a vertical stress of 1.5 rho g dx, reads
    5.8% high), the floor carries the weight within 2%, and the largest speed is below
    1e-3 m/s."""
    sim, (floor, left, right), h0 = confined_column()
    sim.run(0.5, progress=False)
    y = sim.positions[:, 1]
    s = sim.cauchy_stress
    rows = np.round((y - DX / 2) / DX).astype(int)
    top = rows.max()
    k0 = NU / (1 - NU)
    for r in range(top):
        m = rows == r
        expected = -RHO * G * (h0 - (r + 0.5) * DX)
        syy = s[m, 1, 1].mean()
        assert syy == pytest.approx(expected, rel=0.03), f"row {r}: {syy} vs {expected}"
        if r < top - 1:
            assert s[m, 0, 0].mean() / syy == pytest.approx(k0, rel=0.05), f"row {r}"
    weight = sim.masses.sum() * G
    forces = sim.wall_forces()
    # The floor pushes the sediment up by its weight; the side walls carry (almost) none.
    assert forces[floor][1] == pytest.approx(weight, rel=0.02)
    assert abs(forces[left][1] + forces[right][1]) < 0.02 * weight
    assert np.linalg.norm(sim.velocities, axis=1).max() < 1e-3


def test_wall_impulses_account_for_the_momentum_change():
    """A block dropped onto a floor with a side wall, with the artificial viscosity (its
    wall terms included): the walls' impulses plus gravity's ``M g t`` equal the change of
    the sediment's momentum to round-off at every sample, through the impact, the
    rebound and a neighbour rebuild or more; the floor's vertical impulse is of the
    order of the weight's."""
    sim = granusph.Simulation(2, particle_spacing=DX, artificial_viscosity=(0.05, 0.0))
    floor = sim.add_wall(scenes.floor(-0.5, 0.8, DX, 3))
    side = sim.add_wall(scenes.block([0.32, 0.0], [0.38, 0.5], DX))
    sim.add_sediment(scenes.block([0.0, 0.1], [0.3, 0.3], DX), sand(), initial_stress="none")
    mass = sim.masses.sum()
    g = np.array(sim.gravity)
    p0 = np.array(sim.momentum())
    assert np.all(sim.wall_impulses() == 0.0) and sim.wall_impulses().shape == (2, 2)
    for t in (0.05, 0.15, 0.3, 0.5):
        sim.run(t, progress=False)
        change = np.array(sim.momentum()) - p0
        impulse = sim.wall_impulses()
        assert np.abs(impulse.sum(axis=0) + mass * g * sim.time - change).max() \
            < 1e-10 * mass * np.linalg.norm(g) * sim.time
    assert sim.diagnostics()["neighbor_builds"] > 1
    assert impulse[floor][1] > 0.5 * mass * np.linalg.norm(g) * sim.time
    assert impulse[side][0] < 0.0


def test_a_wall_that_comes_into_reach_of_the_sand_pushes_it_from_the_step_it_arrives():
    """The wall passes update only the walls that list sediment at the last rebuild. A
    piston that starts well out of reach (0.3 m, five supports, from a block at rest
    without gravity) and moves onto the block: its stress is zero while it is away; it
    pushes the block once in reach, and the piston's impulse is the block's momentum to
    round-off at every sample, before contact, through it and after."""
    sim = granusph.Simulation(2, particle_spacing=DX, gravity=(0.0, 0.0), threads=1)
    piston0 = scenes.block([-0.38, 0.0], [-0.3, 0.2], DX)
    speed = 1.0
    piston = sim.add_wall(piston0, motion=([0.0, 1.0], [[0.0, 0.0], [speed, 0.0]]))
    sim.add_sediment(scenes.block([0.0, 0.0], [0.2, 0.2], DX), sand(), initial_stress="none")
    reach = 2 * sim.smoothing_length
    gap0 = sim.positions[:, 0].min() - piston0[:, 0].max()
    assert gap0 > 4.5 * reach
    touched = None
    for t in np.arange(0.02, 0.40, 0.02):
        sim.run(t, progress=False)
        gap = sim.positions[:, 0].min() - sim.wall_positions[:, 0].max()
        stress = np.abs(sim.wall_stress).max()
        if gap > 1.1 * reach:
            assert stress == 0.0 and np.abs(sim.velocities).max() == 0.0
        elif touched is None and stress > 0.0:
            touched = sim.time
        impulse = sim.wall_impulses()[piston]
        p = np.array(sim.momentum())
        assert np.abs(impulse - p).max() <= 1e-10 * sim.masses.sum() * speed
    # The piston reaches the block's reach after gap0 - reach at 1 m/s; it has pushed it.
    assert touched is not None and touched <= (gap0 - reach) / speed + 0.03
    assert sim.momentum()[0] > 0.05 * sim.masses.sum() * speed
    assert sim.diagnostics()["neighbor_builds"] > 3


# ---------------------------------------------------------------- kinematics


def free_block(**options):
    sim = granusph.Simulation(2, particle_spacing=DX, gravity=(0.0, 0.0), **options)
    pts = scenes.block([0.0, 0.0], [0.3, 0.3], DX)
    sim.add_sediment(pts, sand(), initial_stress="none")
    return sim, pts


def interior(pts, margin):
    return np.all((pts > margin) & (pts < 0.3 - margin), axis=1)


def sliding_block_friction(dim, dx, match="plane_strain_psi0", width=0.3):
    """A 0.3 m long, 0.06 m high block of sand launched at 1 m/s along a no-slip floor
    (3D: a slab ``width`` wide against a mirror plane at y = 0, so that it stays near
    plane strain): its mean velocity falls at mu_b g, where mu_b is the basal friction
    the floor mobilises (the floor's shear force over the weight: no other horizontal
    force acts on the sand). Fitted over 10 ms to 80 ms while the block still slides."""
    if dim == 2:
        sim = granusph.Simulation(2, particle_spacing=dx, threads=2)
        sim.add_wall(scenes.floor(-0.1, 1.2, dx, layers(sim)))
        pts = scenes.block([0.0, 0.0], [0.3, 0.06], dx)
    else:
        sim = granusph.Simulation(3, particle_spacing=dx, threads=2, symmetry_planes=[(1, 0.0)])
        n = layers(sim)
        sim.add_wall(scenes.block([-0.1 - n * dx, -n * dx, -n * dx],
                                  [1.2 + n * dx, width + 0.1, 0.0], dx))
        pts = scenes.block([0.0, 0.0, 0.0], [0.3, width, 0.06], dx)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a plane-strain match in 3D, on purpose
        sim.add_sediment(pts, sand(match=match))
    v = np.zeros((sim.n_sediment, dim))
    v[:, 0] = 1.0
    sim.set_velocities(v)
    ts, vs = [], []
    while sim.time < 0.08:
        sim.run(sim.time + 0.005, progress=False)
        ts.append(sim.time)
        vs.append(sim.velocities[:, 0].mean())
    ts, vs = np.array(ts), np.array(vs)
    keep = ts > 0.01
    assert vs[-1] > 0.2  # still sliding over the whole fit
    return -np.polyfit(ts[keep], vs[keep], 1)[0] / G


def test_no_slip_floor_mobilises_the_sands_shear_strength():
    """A block sliding on the no-slip dummy floor is braked by the sand's own strength in
    the sheared layer above the floor. Rigid-plastic simple shear without dilation, with
    the principal stresses at 45 deg, gives tau / sigma_n = sin(phi) on the floor (the psi
    = 0 match is exact Mohr–Coulomb in plane strain): 0.602 at 37 deg. Measured 0.510 at
    dx = 0.01 m (0.461 at 0.02, 0.531 at 0.005: it grows towards sin(phi) as the sheared
    layer is resolved); bound: below sin(phi) and within 20% of it. The 3D floor gives
    the same friction as the 2D one within 6% (measured 4%) on a wide slab."""
    mu_2d = sliding_block_friction(2, 0.01)
    sin_phi = np.sin(np.radians(37.0))
    assert 0.8 * sin_phi < mu_2d < sin_phi, mu_2d
    mu_2d_coarse = sliding_block_friction(2, 0.02)
    mu_3d_coarse = sliding_block_friction(3, 0.02)
    assert mu_3d_coarse == pytest.approx(mu_2d_coarse, rel=0.06), (mu_2d_coarse, mu_3d_coarse)


def test_rigid_translation_produces_no_stress():
    sim, pts = free_block()
    f = sim.deformation_gradients(np.tile([1e-4, -3e-4], (len(pts), 1)))
    np.testing.assert_array_equal(f, np.broadcast_to(np.eye(3), f.shape))
    sim.set_velocities(np.tile([0.3, -0.1], (len(pts), 1)))
    sim.step(200)
    assert np.abs(sim.cauchy_stress).max() == 0.0
    np.testing.assert_allclose(sim.velocities, np.tile([0.3, -0.1], (len(pts), 1)), rtol=1e-14)


@pytest.mark.parametrize("kind", ["rotation", "stretch"])
def test_linear_displacement_gives_the_analytic_f(kind):
    """A rigid rotation or a uniform stretch: interior particles get the analytic f (to
    the lattice moment 0.991 of physics.md: 1.5% of |f - 1|); with the first-order
    correction every particle does, to 1e-10."""
    if kind == "rotation":
        c, s = np.cos(0.01), np.sin(0.01)
        grad = np.array([[c - 1, -s], [s, c - 1]])
    else:
        grad = np.array([[0.004, 0.0], [0.0, -0.002]])
    expected = np.eye(3)
    expected[:2, :2] += grad
    for correction in (False, True):
        sim, pts = free_block(gradient_correction=correction)
        du = (pts - 0.15) @ grad.T
        f = sim.deformation_gradients(du)
        err = np.linalg.norm(f - expected, axis=(1, 2)) / np.linalg.norm(grad)
        if correction:
            assert err.max() < 1e-10
        else:
            inner = interior(pts, 2 * sim.smoothing_length)
            assert err[inner].max() < 0.015
            # Surface particles, uncorrected, miss part of their support: a large error.
            assert err[~inner].max() > 0.1


def test_gradient_correction_leaves_a_sheet_one_particle_thick_alone():
    """Where the neighbourhood does not span the plane (a row of grains, one of them
    lifted by a hundredth of a spacing), the moment matrix is near singular; inverting it
    would blow a small displacement up into a huge f. The correction is then not
    applied: f equals the uncorrected sum, particle for particle."""
    pts = np.stack([(np.arange(15) + 0.5) * DX, np.full(15, 0.5 * DX)], axis=1)
    pts[7, 1] += 0.01 * DX
    rng = np.random.default_rng(5)
    du = rng.normal(0.0, 1e-6, pts.shape)
    fs = []
    for correction in (False, True):
        sim = granusph.Simulation(2, particle_spacing=DX, gravity=(0.0, 0.0),
                                  gradient_correction=correction)
        sim.add_sediment(pts, sand(), initial_stress="none")
        fs.append(sim.deformation_gradients(du))
    assert np.all(np.isfinite(fs[1]))
    np.testing.assert_array_equal(fs[1], fs[0])
    assert np.abs(fs[0] - np.eye(3)).max() < 1e-3


def test_momentum_is_conserved_without_gravity_or_walls():
    sim, pts = free_block()
    rng = np.random.default_rng(3)
    sim2 = granusph.Simulation(2, particle_spacing=DX, gravity=(0.0, 0.0))
    stress = np.diag([-3e3, -1e3, -2e3])
    sim2.add_sediment(pts, sand(), initial_stress=stress)
    sim2.set_velocities(rng.normal(0, 0.05, pts.shape))
    p0 = np.array(sim2.momentum())
    scale = sim2.masses.sum() * 0.05
    sim2.step(500)
    assert np.abs(np.array(sim2.momentum()) - p0).max() < 1e-12 * scale
    assert sim2.kinetic_energy() > 0


# ---------------------------------------------------------------- the column collapse


@pytest.fixture(scope="module")
def collapsed_column():
    """a = 1, phi = 37 deg at dx = d0/20 (0.01 m), run to rest."""
    sim = scenes.column_collapse(aspect=1.0, particle_spacing=0.01)
    peak = 0.0
    t_end = 3.5 * np.sqrt(0.2 / G) + 0.5
    while sim.time < t_end:
        sim.run(sim.time + 0.05, progress=False)
        peak = max(peak, sim.kinetic_energy())
    return sim, peak


def test_column_collapse_runs_to_rest_near_lube(collapsed_column):
    sim, peak = collapsed_column
    assert granusph.measure.at_rest(sim.kinetic_energy(), peak, fraction=1e-4)
    d = sim.diagnostics()
    assert d["escaped"] == 0 and d["inside_walls"] == 0
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.cauchy_stress))
    d0 = sim.scene["d0"]
    runout = granusph.measure.runout(sim) / d0
    law = float(scenes.lube_2005_runout(1.0))
    assert abs(runout - law) / law < 0.15, f"d_inf/d0 = {runout:.3f}, Lube {law:.3f}"
    height = granusph.measure.final_height(sim) / d0
    assert abs(height - 1.0) < 0.15, f"h_inf/d0 = {height:.3f}"


def test_results_do_not_depend_on_the_thread_count():
    runs = []
    for threads in (1, 2):
        sim = scenes.column_collapse(aspect=2.0, threads=threads)
        sim.step(1500)
        runs.append((sim.positions, sim.cauchy_stress, sim.velocities))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dim", [2, 3])
def test_results_do_not_depend_on_the_thread_count_where_every_loop_splits(dim):
    """Scenes above the step's largest piece (4,096 particles, crate::parallel), so
    that every parallel loop is shared out, the same bit for bit on 1, 2 and 3 threads."""
    dx = 0.01 if dim == 2 else 0.04
    upper = [1.0, 1.0] if dim == 2 else [1.2, 1.2, 0.4]
    runs = []
    for threads in (1, 2, 3):
        sim = granusph.Simulation(dim, particle_spacing=dx, threads=threads)
        sim.add_wall(scenes.box([0.0] * dim, upper, dx, 3))
        sim.add_sediment(scenes.block([0.0] * dim, upper, dx),
                         sand(match="plane_strain" if dim == 2 else "compression_cone"))
        assert sim.n_sediment > 2 * 4096
        sim.step(30)
        runs.append((sim.positions, sim.kirchhoff_stress, sim.velocities, sim.wall_forces()))
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            np.testing.assert_array_equal(a, b)


def test_results_do_not_depend_on_the_simd_path():
    """The vector paths chosen at run time (the plane-strain material update in AVX-512
    and AVX2, the kernel-gradient factor loop and the pair sums in AVX2, among them the
    3D sediment and wall pair sums four pairs at a time) and the scalar paths give the
    same 2D and 3D collapses bit for bit (the 3D one a quarter cylinder on a floor); `GRANUSPH_SIMD=0` selects the scalar paths
    for a process, `GRANUSPH_SIMD=avx2` at most the AVX2 ones. Where the processor lacks
    an instruction set, the runs that would use it take the next one down."""
    import os
    import subprocess
    import sys
    script = (
        "import hashlib, numpy as np\n"
        "from granusph import scenes\n"
        "h = hashlib.sha256()\n"
        "for sim, steps in ((scenes.column_collapse(aspect=2.0, threads=2), 1500),\n"
        "                   (scenes.axisymmetric_collapse(aspect=1.0, particle_spacing=0.04,\n"
        "                                                 threads=2), 600)):\n"
        "    sim.step(steps)\n"
        "    for a in (sim.positions, sim.cauchy_stress, sim.velocities):\n"
        "        h.update(np.ascontiguousarray(a).tobytes())\n"
        "print(h.hexdigest())\n"
    )
    digests = []
    for simd in ("0", "avx2", "1"):
        env = dict(os.environ, GRANUSPH_SIMD=simd)
        out = subprocess.run([sys.executable, "-c", script], env=env, check=True,
                             capture_output=True, text=True)
        digests.append(out.stdout.strip())
    assert digests[0] == digests[1] == digests[2] and len(digests[0]) == 64


def test_stored_kernel_gradients_change_no_bit():
    """``store_kernel_gradients=True`` (3D: each pair's kernel-gradient factor stored by
    the start-of-step partition instead of computed in both pair passes) gives the same
    3D collapses bit for bit: the quarter cylinder between two mirror planes (whose
    image pairs still compute theirs) and the whole cylinder, wall forces included. In
    2D, which always stores them, the option is accepted and changes nothing."""
    cases = [(lambda store: scenes.axisymmetric_collapse(
                  aspect=1.0, particle_spacing=0.05, quarter=quarter, threads=2,
                  store_kernel_gradients=store), 300) for quarter in (True, False)]
    cases.append((lambda store: scenes.column_collapse(
        aspect=2.0, particle_spacing=0.04, threads=2, store_kernel_gradients=store), 600))
    for make, steps in cases:
        runs = []
        for store in (False, True):
            sim = make(store)
            sim.step(steps)
            assert sim.kinetic_energy() > 0.0
            runs.append((sim.positions, sim.cauchy_stress, sim.velocities, sim.wall_forces()))
        for a, b in zip(*runs):
            np.testing.assert_array_equal(a, b)


def test_cell_order_storage_is_invisible_in_the_arrays():
    """Particles added in a shuffled order come back in that order, and the cell-order
    storage changes a collapse only by amplified round-off (1e-9 m, 5e-8 dx)."""
    runs = []
    for reorder in (True, False):
        sim = granusph.Simulation(2, particle_spacing=DX, reorder=reorder)
        sim.add_wall(scenes.floor(-0.5, 0.5, DX, layers(sim)))
        pts = scenes.block([0.0, 0.0], [0.2, 0.4], DX)
        pts = pts[np.random.default_rng(3).permutation(len(pts))]
        sim.add_sediment(pts, sand())
        sim.prepare()
        np.testing.assert_array_equal(sim.positions, pts)
        sim.step(1500)
        runs.append(sim)
    ordered, plain = runs
    assert ordered.diagnostics()["neighbor_builds"] > 1
    np.testing.assert_allclose(ordered.positions, plain.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ordered.cauchy_stress, plain.cauchy_stress, rtol=0,
                               atol=1e-6 * np.abs(plain.cauchy_stress).max())
    assert (ordered.plastic == plain.plastic).mean() > 0.99


# ---------------------------------------------------------------- input checks


def test_time_step_above_the_safe_limit_is_an_error():
    """The safe limit is alpha = 0.6 (half the largest stable value measured): a dt or a
    cfl above it is refused before any step unless allow_large_dt=True."""
    limit = granusph.MAX_SAFE_CFL * 1.5 * DX / np.sqrt(E / RHO)
    for kwargs in (dict(dt=1.01 * limit), dict(cfl=0.7)):
        sim = granusph.Simulation(2, particle_spacing=DX, **kwargs)
        sim.add_sediment(scenes.block([0, 0], [0.1, 0.1], DX), sand())
        with pytest.raises(TimeStepError) as info:
            sim.step()
        assert info.value.limit == pytest.approx(limit)
        assert info.value.parameter == next(iter(kwargs))
        assert sim.step_count == 0
    ok = granusph.Simulation(2, particle_spacing=DX, dt=2 * limit, allow_large_dt=True)
    ok.add_sediment(scenes.block([0, 0], [0.1, 0.1], DX), sand())
    assert ok.dt == 2 * limit
    # A dt has the bound of cfl, MAX_CFL h / c_v, even with allow_large_dt.
    bound = granusph.MAX_CFL * 1.5 * DX / np.sqrt(E / RHO)
    too_large = granusph.Simulation(2, particle_spacing=DX, dt=1.01 * bound,
                                    allow_large_dt=True)
    too_large.add_sediment(scenes.block([0, 0], [0.1, 0.1], DX), sand())
    with pytest.raises(granusph.ParameterError, match=r"at most 3 h / c_v") as info:
        too_large.step()
    assert not isinstance(info.value, TimeStepError)
    assert info.value.parameter == "dt"
    assert too_large.step_count == 0
    default = granusph.Simulation(2, particle_spacing=DX)
    default.add_sediment(scenes.block([0, 0], [0.1, 0.1], DX), sand())
    assert default.dt == pytest.approx(0.2 * 1.5 * DX / np.sqrt(E / RHO))


def test_empty_scene_is_an_error_before_stepping():
    sim = granusph.Simulation(2, particle_spacing=DX)
    sim.add_wall(scenes.floor(0, 1, DX, 3))
    with pytest.raises(InputError, match="no sediment"):
        sim.step()


def test_sediment_inside_a_wall_is_an_error_before_stepping():
    sim = granusph.Simulation(2, particle_spacing=DX)
    sim.add_wall(scenes.floor(0, 0.2, DX, 3))
    # A block reaching down into the floor's layers.
    sim.add_sediment(scenes.block([0.0, -0.04], [0.2, 0.1], DX), sand())
    with pytest.raises(InputError, match="inside a wall"):
        sim.step()


@pytest.mark.parametrize("kwargs,name", [
    (dict(particle_spacing=0.0), "particle_spacing"),
    (dict(particle_spacing=DX, cfl=0.0), "cfl"),
    (dict(particle_spacing=DX, cfl=3.5), "cfl"),
    (dict(particle_spacing=DX, smoothing_length=10 * DX), "smoothing_length"),
    (dict(particle_spacing=DX, threads=0), "threads"),
    (dict(particle_spacing=DX, dt=-1.0), "dt"),
])
def test_bad_simulation_parameters(kwargs, name):
    with pytest.raises(granusph.ParameterError) as info:
        granusph.Simulation(2, **kwargs)
    assert info.value.parameter == name


def test_bad_dimension_and_shapes():
    with pytest.raises(granusph.ParameterError, match="dim"):
        granusph.Simulation(4, particle_spacing=DX)
    sim = granusph.Simulation(2, particle_spacing=DX)
    with pytest.raises(InputError, match="positions"):
        sim.add_sediment(np.zeros((5, 3)), sand())
    with pytest.raises(InputError, match="gravity"):
        granusph.Simulation(2, particle_spacing=DX, gravity=(0, 0, -9.81))


def test_non_finite_state_stops_with_a_diagnosis():
    sim = granusph.Simulation(2, particle_spacing=DX, gravity=(0.0, 0.0))
    sim.add_sediment(scenes.block([0, 0], [0.1, 0.1], DX), sand())
    v = np.zeros((sim.n_sediment, 2))
    v[7] = [1e300, 1e300]  # overflows in the first kinematic update
    sim.set_velocities(v)
    with pytest.raises(InstabilityError) as info:
        sim.step(5)
    assert info.value.step == 0
    assert info.value.quantity
    assert isinstance(info.value.particle, int)
    assert f"at step 0, particle {info.value.particle}: {info.value.quantity}" in str(info.value)


def test_a_run_that_went_unstable_is_not_stepped_on():
    """The failed step leaves the velocities and stresses partly updated; a retry returns
    the same diagnosis and changes nothing (before, each retry applied the velocity
    update again without advancing the time)."""
    sim = granusph.Simulation(2, particle_spacing=0.05, cfl=2.9, allow_large_dt=True)
    sim.add_wall(scenes.floor(-0.5, 1.5, 0.05, 3))
    sim.add_sediment(scenes.block([0.0, 0.0], [1.0, 1.0], 0.05), sand())
    with pytest.raises(InstabilityError) as first:
        sim.step(200)
    state = (sim.step_count, sim.time, sim.kinetic_energy(), sim.velocities.copy())
    for _ in range(3):
        with pytest.raises(InstabilityError) as again:
            sim.step(1)
        assert (again.value.step, again.value.particle) == (first.value.step,
                                                            first.value.particle)
        assert "cannot be stepped on" in str(again.value)
    assert (sim.step_count, sim.time, sim.kinetic_energy()) == state[:3]
    np.testing.assert_array_equal(sim.velocities, state[3])


def test_the_diagnosis_names_the_same_particle_in_any_storage_order():
    """Where several particles fail in one step, the one named is the lowest in the
    order of add_sediment, with the cell-order storage on or off and at any thread
    count."""
    dx = 0.05
    pts = scenes.block([0.0, 0.0], [1.0, 1.0], dx)
    pts = pts[np.random.default_rng(3).permutation(len(pts))]
    material = granusph.DruckerPrager(density=2000.0, youngs_modulus=1e6, poisson_ratio=0.3,
                                      friction_angle=30.0)
    named = set()
    for reorder in (True, False):
        for threads in (1, 2):
            sim = granusph.Simulation(2, particle_spacing=dx, threads=threads, cfl=1.5,
                                      allow_large_dt=True, reorder=reorder)
            sim.add_sediment(pts, material)
            sim.add_wall(scenes.floor(-0.5, 1.5, dx, 3))
            with pytest.raises(InstabilityError) as info:
                sim.step(1000)
            named.add((info.value.step, info.value.particle))
    assert len(named) == 1, named


def test_the_safe_time_step_is_lowered_for_nearly_incompressible_sand():
    """Above Poisson's ratio 0.3 the safe limit falls with the pressure-wave speed
    ``c_p = c_v sqrt((1 - nu) / ((1 + nu) (1 - 2 nu)))``: at 0.49 the default cfl of 0.2
    is refused (the safe cfl is 0.168), and at 0.3 and below the limit is MAX_SAFE_CFL."""
    def ratio(nu):
        return np.sqrt((1 - nu) / ((1 + nu) * (1 - 2 * nu)))

    def scene(nu, **kwargs):
        sim = granusph.Simulation(2, particle_spacing=DX, **kwargs)
        sim.add_sediment(scenes.block([0, 0], [0.1, 0.1], DX),
                         granusph.DruckerPrager(density=RHO, youngs_modulus=E, poisson_ratio=nu,
                                                friction_angle=37.0))
        return sim

    h, cv = 1.5 * DX, np.sqrt(E / RHO)
    safe = granusph.MAX_SAFE_CFL * ratio(0.3) / ratio(0.49)
    with pytest.raises(TimeStepError, match="Poisson") as info:
        scene(0.49).step()
    assert info.value.limit == pytest.approx(safe * h / cv, rel=1e-12)
    assert info.value.cfl == pytest.approx(safe, rel=1e-12)
    scene(0.49, cfl=0.999 * safe).step()
    for nu in (0.0, 0.2, 0.3):
        scene(nu, cfl=granusph.MAX_SAFE_CFL).step()
        with pytest.raises(TimeStepError):
            scene(nu, cfl=1.001 * granusph.MAX_SAFE_CFL).step()


def test_a_vast_domain_box_does_not_exhaust_memory():
    """The cell grid coarsens its cells for a huge domain instead of allocating them."""
    sim = granusph.Simulation(2, particle_spacing=DX, domain=((-1e6, -1e6), (1e6, 1e6)))
    sim.add_wall(scenes.floor(-0.2, 0.2, DX, 3))
    sim.add_sediment(scenes.block([-0.1, 0.0], [0.1, 0.1], DX), sand())
    sim.step(20)
    assert np.all(np.isfinite(sim.positions))


def test_scene_errors_caught_before_stepping():
    sim = granusph.Simulation(2, particle_spacing=DX)
    with pytest.raises(InputError, match="no particle"):
        sim.add_wall(np.empty((0, 2)))
    with pytest.raises(InputError, match="not symmetric"):
        sim.add_sediment(scenes.block([0, 0], [0.1, 0.1], DX), sand(),
                         initial_stress=np.array([[-1e3, 10.0, 0], [0, -1e3, 0], [0, 0, -1e3]]))
    on_plane = granusph.Simulation(2, particle_spacing=DX, symmetry_planes=[(0, 0.01)])
    on_plane.add_sediment(scenes.block([0.0, 0.0], [0.1, 0.1], DX), sand())
    with pytest.raises(InputError, match="lies on symmetry plane"):
        on_plane.step()
    # Known at construction, refused there.
    with pytest.raises(InputError, match="gravity"):
        granusph.Simulation(2, particle_spacing=DX, symmetry_planes=[(0, 0.0)],
                            gravity=(1.0, -9.81))


def test_moving_wall_follows_its_prescribed_motion():
    """A gate lifted at 1 m/s from t = 0.01 s: its particles sit exactly at x0 + u(t)."""
    sim = granusph.Simulation(2, particle_spacing=DX)
    sim.add_wall(scenes.floor(-0.1, 0.6, DX, 3))
    gate0 = scenes.block([0.2, 0.0], [0.2 + 3 * DX, 0.3], DX)
    gate = sim.add_wall(gate0, motion=([0.0, 0.01, 1.0], [[0, 0], [0, 0], [0, 0.99]]))
    sim.add_sediment(scenes.block([0.0, 0.0], [0.2, 0.2], DX), sand())
    sim.run(0.2, progress=False)
    lift = np.interp(sim.time, [0.0, 0.01, 1.0], [0.0, 0.0, 0.99])
    moved = sim.wall_positions[sim.wall_groups == gate]
    np.testing.assert_allclose(moved, gate0 + [0.0, lift], atol=1e-12)
    assert np.all(np.isfinite(sim.positions))
    assert sim.diagnostics()["inside_walls"] == 0


@pytest.mark.parametrize("viscosity", [(0.0, 0.0), (0.5, 0.0)])
def test_a_block_sliding_with_its_floor_feels_what_it_feels_at_rest(viscosity):
    """Galilean invariance from the first step: a block moving at 0.1 m/s together with
    its floor (a wall group moving so since before t = 0) has the accelerations of the
    same scene at rest, to round-off, at the start and after 20 steps. The first
    accelerations see the walls' mirrored velocity as every step does (2 v_wall minus
    the sediment's); they had seen the walls at rest, which with the viscosity read
    16.6 m/s^2 apart at the start (the accelerations' scale 14) and 2.3 after a step."""
    dx, v = 0.02, 0.1

    def scene(speed):
        sim = granusph.Simulation(2, particle_spacing=dx, artificial_viscosity=viscosity,
                                  threads=1)
        sim.add_wall(scenes.floor(-0.5, 0.5, dx, 3),
                     motion=([-1.0, 10.0], [[-speed, 0.0], [10.0 * speed, 0.0]]))
        sim.add_sediment(scenes.block([-0.1, 0.0], [0.1, 0.1], dx), sand())
        sim.set_velocities(np.tile([speed, 0.0], (sim.n_sediment, 1)))
        sim.prepare()
        return sim

    moving, still = scene(v), scene(0.0)
    scale = np.abs(still.accelerations).max()
    np.testing.assert_allclose(moving.accelerations, still.accelerations, rtol=0,
                               atol=1e-9 * scale)
    moving.step(20)
    still.step(20)
    np.testing.assert_allclose(moving.accelerations, still.accelerations, rtol=0,
                               atol=1e-8 * scale)
    np.testing.assert_allclose(moving.velocities - [v, 0.0], still.velocities, rtol=0,
                               atol=1e-9)


def test_velocities_set_after_a_measure_start_the_run_as_before_it():
    """A measure prepares the scene (the first accelerations, with the viscosity's
    velocity terms); velocities set after it must start the same run as velocities set
    before it. They had kept the first accelerations of the scene at rest: 0.015 m/s
    apart after 5 steps, the wall impulse 20% apart."""
    def scene():
        return scenes.column_collapse(particle_spacing=DX, threads=1,
                                      artificial_viscosity=(1.0, 0.5), initial_stress="none")

    first = scene()
    v = np.zeros_like(first.positions)
    v[:, 0] = 0.5 * np.sign(first.positions[:, 0])
    first.set_velocities(v)
    first.step(5)
    measured = scene()
    measured.kernel_sum()
    measured.set_velocities(v)
    measured.step(5)
    assert np.array_equal(first.velocities, measured.velocities)
    assert np.array_equal(first.positions, measured.positions)
    assert np.array_equal(first.wall_impulses(), measured.wall_impulses())


def test_wall_forces_after_a_wall_is_added_are_those_of_the_new_scene():
    """A wall group added after the scene was prepared must not inherit the old groups'
    forces: until the next accelerations every group reads zero, and after them the new
    group, which touches no sediment, reads exactly zero and the old one what it did."""
    sim = granusph.Simulation(2, particle_spacing=DX, threads=1)
    sim.add_wall(scenes.floor(-0.3, 0.3, DX, layers=3))
    sim.add_sediment(scenes.block([-0.1, 0.0], [0.1, 0.1], DX), sand())
    sim.prepare()
    before = sim.wall_forces()
    assert before.shape == (1, 2) and before[0, 1] > 0.0
    sim.add_wall(scenes.block([1.0, 1.0], [1.1, 1.1], DX))
    assert np.array_equal(sim.wall_forces(), np.zeros((2, 2)))
    sim.prepare()
    after = sim.wall_forces()
    assert np.array_equal(after[1], [0.0, 0.0])
    assert np.array_equal(after[0], before[0])


def test_a_grain_that_leaves_the_domain_flies_alone_until_it_comes_back():
    """A particle outside the domain box at a neighbour rebuild is left out of the lists:
    it flies under gravity alone, exactly (semi-implicit Euler: v += g dt, x += v dt),
    two such grains side by side do not interact, their flight renews no list, and a
    grain that falls back into the domain is given neighbours again. (The grains that
    overtop the flume's wall had renewed the lists every four steps as they fell.)"""
    sim = granusph.Simulation(2, particle_spacing=DX, threads=1,
                              domain=((-1.0, -0.2), (1.0, 0.3)))
    # The block at rest in a box: its lists are renewed only by the grains' flight.
    sim.add_wall(scenes.box([-0.2, 0.0], [0.2, 0.1], DX, 3))
    sim.add_sediment(scenes.block([-0.2, 0.0], [0.2, 0.1], DX), sand())
    # Two grains side by side above the block, one spacing apart, thrown up and out of
    # the top of the domain; they come back down after about 0.4 s.
    grains = np.array([[-0.01, 0.25], [0.01, 0.25]])
    sim.add_sediment(grains, sand(), initial_stress="none")
    v = np.zeros_like(sim.positions)
    v[-2:] = [[0.0, 2.0], [0.0, 2.0]]
    sim.set_velocities(v)
    # Inside the domain (0.16 m above the block's top row, beyond the support) each grain
    # sees the other.
    paired = sim.kernel_sum()[-2:]
    g, dt = np.array(sim.gravity), None
    for _ in range(5000):  # out of the domain by 0.1 m, a rebuild taken since
        if sim.positions[-1, 1] > 0.3 + 0.1:
            break
        sim.step(1)
    sim.step(1)
    dt = sim.dt
    builds = sim.diagnostics()["neighbor_builds"]
    assert sim.diagnostics()["escaped"] == 2
    x, u = sim.positions[-2:].copy(), sim.velocities[-2:].copy()
    lone = sim.kernel_sum()[-2:]
    for _ in range(200):
        sim.step(1)
        u = u + g * dt
        x = x + u * dt
    np.testing.assert_allclose(sim.velocities[-2:], u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.positions[-2:], x, rtol=0, atol=1e-12)
    assert sim.diagnostics()["neighbor_builds"] == builds
    # Escaped, the two no longer see each other, one spacing apart: each kernel sum is
    # its own term alone, below the pair's, and stays so.
    np.testing.assert_array_equal(sim.kernel_sum()[-2:], lone)
    assert np.all(lone < paired)
    # Back in the domain they are listed again: near the block, closer to its top row
    # (y = 0.09 m) than the support, they see its particles.
    for _ in range(20000):
        if sim.positions[-1, 1] < 0.1 + 1.5 * DX:
            break
        sim.step(1)
    assert sim.positions[-1, 1] < 0.1 + 1.5 * DX
    assert sim.diagnostics()["escaped"] == 0
    assert sim.diagnostics()["neighbor_builds"] > builds
    assert np.all(sim.kernel_sum()[-2:] > paired)


def test_calls_from_other_threads_wait_for_a_step_in_progress():
    """A step runs with the GIL released. Another thread's calls meanwhile wait for it:
    a monitor reading the state sees whole steps only, and two threads stepping the
    same simulation take turns, ending where one thread's run of all their steps ends,
    bit for bit. (Such calls had raised PyO3's "Already mutably borrowed".)"""
    def scene():
        return scenes.column_collapse(particle_spacing=0.02, half=True, threads=1)

    reference = scene()
    reference.step(400)

    sim, errors, seen = scene(), [], []
    done = threading.Event()

    def monitor():
        try:
            while not done.is_set():
                seen.append((sim.step_count, sim.time, sim.positions))
                time.sleep(1e-4)  # lets the steppers have the GIL between their steps
        except Exception as e:  # noqa: BLE001 - any failure is the test's finding
            errors.append(e)

    def stepper(chunks):
        try:
            for _ in range(chunks):
                sim.step(10)
                # Between its steps a stepper lets the lock go for a while, so that
                # the monitor's reads fall between steps as well as during them (the
                # lock need not go to the thread it wakes).
                time.sleep(2e-3)
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    watcher = threading.Thread(target=monitor)
    watcher.start()
    steppers = [threading.Thread(target=stepper, args=(20,)) for _ in range(2)]
    for t in steppers:
        t.start()
    for t in steppers:
        t.join()
    done.set()
    watcher.join()

    assert errors == []
    counts = [c for c, _, _ in seen]
    assert counts == sorted(counts) and len(set(counts)) > 2
    assert all(c % 10 == 0 for c in counts)
    assert all(np.isfinite(x).all() for _, _, x in seen)
    assert sim.step_count == 400
    assert np.array_equal(sim.positions, reference.positions)
    assert np.array_equal(sim.cauchy_stress, reference.cauchy_stress)
