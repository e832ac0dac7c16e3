"""Bad arguments to the scene builders, the measurements, the stepping calls and the
command line raise a clear error naming the parameter, before any work starts."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest

import granusph
from granusph import ConvergenceError, InputError, ParameterError, measure, scenes

SAND = dict(density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3, friction_angle=37.0)


def small_scene(dim=2):
    sim = granusph.Simulation(dim, particle_spacing=0.1)
    lower, upper = [0.0] * dim, [0.3] * dim
    sim.add_wall(scenes.box(lower, upper, 0.1, 3))
    sim.add_sediment(scenes.block(lower, upper, 0.1), granusph.DruckerPrager(**SAND))
    return sim


# ---- Simulation: stepping and its arguments ----------------------------------------

@pytest.mark.parametrize("kwargs,name", [
    (dict(callback=5), "callback"),
    (dict(chunk_seconds=float("nan")), "chunk_seconds"),
    (dict(chunk_seconds=0.0), "chunk_seconds"),
    (dict(chunk_seconds=-1.0), "chunk_seconds"),
])
def test_run_checks_its_arguments_before_stepping(kwargs, name):
    sim = small_scene()
    with pytest.raises(ParameterError, match=f"`{name}`"):
        sim.run(0.01, progress=False, **kwargs)
    assert sim.step_count == 0


@pytest.mark.parametrize("until", ["0.01", None, float("inf"), True])
def test_run_until_must_be_a_finite_number(until):
    sim = small_scene()
    with pytest.raises(ParameterError, match="`until`"):
        sim.run(until, progress=False)
    assert sim.step_count == 0


@pytest.mark.parametrize("n", [2.7, "3", float("nan"), -1, True])
def test_step_takes_a_whole_number(n):
    sim = small_scene()
    with pytest.raises(ParameterError, match="`n`"):
        sim.step(n)
    assert sim.step_count == 0


def test_step_accepts_integral_floats_and_numpy_integers():
    sim = small_scene()
    sim.step(2.0)
    sim.step(np.int64(3))
    assert sim.step_count == 5


@pytest.mark.parametrize("motion", [
    ([0.0, 1.0, 2.0], [[0.0, 1.0, 2.0], [0.0, 0.0, 0.0]]),  # displacements transposed
    ([0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),  # 3 components in 2D
    (5.0, 6.0),  # scalars
    ([[0.0, 1.0]], [[0.0, 0.0], [1.0, 0.0]]),  # times not one-dimensional
])
def test_wall_motion_shapes_are_checked_not_reshaped(motion):
    sim = granusph.Simulation(2, particle_spacing=0.1)
    with pytest.raises(InputError, match="`motion`"):
        sim.add_wall([[0.0, 0.0]], motion=motion)


def test_wall_motion_of_the_right_shape_is_taken():
    sim = granusph.Simulation(2, particle_spacing=0.1)
    assert sim.add_wall([[0.0, 0.0]], motion=([0.0, 1.0], [[0.0, 0.0], [1.0, 0.0]])) == 0


def test_coordinates_beyond_what_a_double_resolves_are_refused_by_name():
    """Positions, and the places a wall's motion takes it, must lie within 2^40
    particle spacings of the origin (1/4096 of a spacing resolved). Farther out a
    lattice read as coinciding particles (1e15 spacings), or a wall moved by 1e300 m
    stopped the run at its first step as unstable; at 1e12 m, within the bound for
    dx = 1 m, a scene runs."""
    sand = granusph.DruckerPrager(density=2000.0, youngs_modulus=2e7, poisson_ratio=0.3,
                                  friction_angle=30.0)
    dx = 0.02
    block = scenes.block([0.0, 0.0], [0.2, 0.2], dx)
    floor = scenes.floor(-0.1, 0.3, dx, 3)
    for far in (0.03 * 2.0**40, 1e300):
        sim = granusph.Simulation(2, particle_spacing=dx)
        with pytest.raises(InputError, match="`positions` reach .* 2\\^40 particle spacings"):
            sim.add_sediment(block + [far, 0.0], sand)
        with pytest.raises(InputError, match="`positions` reach"):
            sim.add_wall(floor + [0.0, -far])
        with pytest.raises(InputError, match="`motion displacements` reach"):
            sim.add_wall(floor, motion=([0.0, 1e-300], [[0.0, 0.0], [far, 0.0]]))
        # Nothing was added by the refused calls.
        assert sim.n_sediment == 0 and sim.n_walls == 0
    sim = granusph.Simulation(2, particle_spacing=1.0, threads=1)
    sim.add_wall(scenes.floor(-5.0, 15.0, 1.0, 3) + [1e12, 0.0])
    sim.add_sediment(scenes.block([0.0, 0.0], [10.0, 10.0], 1.0) + [1e12, 0.0], sand)
    sim.step(5)
    assert np.isfinite(sim.positions).all() and sim.diagnostics()["inside_walls"] == 0


def test_deformation_gradients_take_lists_and_check_their_shape():
    sim = small_scene()
    n = len(sim.positions)
    f = sim.deformation_gradients([[0.0, 0.0]] * n)
    assert f.shape == (n, 3, 3)
    np.testing.assert_allclose(f, np.broadcast_to(np.eye(3), (n, 3, 3)), atol=1e-12)
    with pytest.raises(InputError, match="`displacements`"):
        sim.deformation_gradients(np.zeros((n, 3)))


@pytest.mark.parametrize("threads", [1025, 5000])
def test_thread_count_is_capped(threads):
    with pytest.raises(ParameterError, match="`threads`") as info:
        granusph.Simulation(2, particle_spacing=0.1, threads=threads)
    assert "1024" in str(info.value)


def test_bad_thread_count_in_the_environment_is_an_error():
    code = ("import granusph\n"
            "try:\n"
            "    granusph.Simulation(2, particle_spacing=0.1)\n"
            "except granusph.GranusphError as e:\n"
            "    print('error:', e)\n")
    for value in ["5000", "0", "many"]:
        env = {**os.environ, "GRANUSPH_NUM_THREADS": value}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, timeout=60).stdout
        assert "error:" in out and "GRANUSPH_NUM_THREADS" in out, (value, out)
    # Set but empty reads as unset.
    env = {**os.environ, "GRANUSPH_NUM_THREADS": ""}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and "error:" not in out.stdout, out


@pytest.mark.parametrize("name, value, allowed", [
    ("wall_contact", -0.1, "[0, 1]"), ("wall_contact", 1.5, "[0, 1]"),
    ("wall_contact", float("nan"), "[0, 1]"), ("min_density_ratio", -0.1, "[0, 1)"),
    ("min_density_ratio", 1.0, "[0, 1)"), ("min_density_ratio", float("nan"), "[0, 1)")])
def test_hard_case_options_out_of_range_are_refused(name, value, allowed):
    with pytest.raises(ParameterError, match=name) as info:
        granusph.Simulation(2, particle_spacing=0.1, **{name: value})
    assert info.value.parameter == name
    assert allowed in str(info.value)


def test_skin_is_named_as_passed():
    with pytest.raises(ParameterError, match="`skin`") as info:
        granusph.Simulation(2, particle_spacing=0.1, skin=2.0)
    assert info.value.parameter == "skin"


def test_negative_symmetry_axis_is_a_parameter_error():
    with pytest.raises(ParameterError, match="symmetry_planes"):
        granusph.Simulation(2, particle_spacing=0.1, symmetry_planes=[(-1, 0.0)])


# ---- Initial stress ------------------------------------------------------------------

@pytest.mark.parametrize("scale", [1e12, -1e11])
def test_an_initial_stress_beyond_the_elastic_range_is_refused(scale):
    material = granusph.DruckerPrager(**SAND)
    with pytest.raises(InputError, match="initial stress"):
        material.elastic_state_from_stress(scale * np.eye(3))
    sim = granusph.Simulation(2, particle_spacing=0.1)
    with pytest.raises(InputError, match="initial stress"):
        sim.add_sediment(scenes.block([0, 0], [0.3, 0.3], 0.1), material,
                         initial_stress=scale * np.eye(3))


def test_an_asymmetric_initial_stress_is_refused():
    tau = -1e4 * np.eye(3)
    tau[0, 1] = 500.0
    with pytest.raises(InputError, match="symmetric"):
        granusph.DruckerPrager(**SAND).elastic_state_from_stress(tau)


@pytest.mark.parametrize("plane_strain", [False, True])
def test_an_ordinary_initial_stress_round_trips(plane_strain):
    """The elastic state of a stress inside the cone, with shear, gives the stress back
    through the Hencky law (an update with f = 1, elastic branch)."""
    tau = np.diag([-2e4, -1e4, -1.5e4])
    tau[0, 1] = tau[1, 0] = 300.0
    if not plane_strain:
        tau[0, 2] = tau[2, 0] = -200.0
        tau[1, 2] = tau[2, 1] = 150.0
    material = granusph.DruckerPrager(**SAND)
    be = material.elastic_state_from_stress(tau, plane_strain=plane_strain)
    assert np.all(np.linalg.eigvalsh(be) > 0)
    back, be_back, branch = material.update_with_branch(np.eye(3), be, plane_strain=plane_strain)
    assert branch == 0
    np.testing.assert_allclose(back, tau, rtol=0, atol=1e-10 * np.abs(tau).max())
    np.testing.assert_allclose(be_back, be, rtol=0, atol=1e-14)


# ---- Scene builders ------------------------------------------------------------------

@pytest.mark.parametrize("call,name", [
    (lambda: scenes.column_collapse(particle_spacing=0.3), "particle_spacing"),
    (lambda: scenes.column_collapse(aspect=0.1, particle_spacing=0.02), "particle_spacing"),
    (lambda: scenes.column_collapse(floor_length=0.01), "floor_length"),
    (lambda: scenes.column_collapse(floor_length=-1.0), "floor_length"),
    (lambda: scenes.column_collapse(floor_length=float("nan")), "floor_length"),
    (lambda: scenes.axisymmetric_collapse(particle_spacing=0.2), "particle_spacing"),
    (lambda: scenes.axisymmetric_collapse(floor_radius=0.05), "floor_radius"),
    (lambda: scenes.flume_impact(particle_spacing=0.05, block_length=3.0), "block_length"),
    (lambda: scenes.flume_impact(particle_spacing=0.5), "particle_spacing"),
])
def test_scene_geometry_is_checked(call, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        call()


@pytest.mark.parametrize("call,name", [
    (lambda: scenes.floor(0, 1, 0.1, 0), "layers"),
    (lambda: scenes.floor(0, 1, 0.1, -2), "layers"),
    (lambda: scenes.floor(0, 1, 0.1, 2.5), "layers"),
    (lambda: scenes.floor(1, 0, 0.1, 2), "x_min"),
    (lambda: scenes.box([0, 0], [1, 1], 0.1, -1), "layers"),
    (lambda: scenes.box(0, 1, 0.1, 2), "lower"),
    (lambda: scenes.box([0, 0, 0], [1, 1, 1], 0.1, 2, sides=[True]), "sides"),
    (lambda: scenes.wall_layers(0.15, 0), "dx"),
    (lambda: scenes.wall_layers(-1, 0.1), "smoothing_length"),
    (lambda: scenes.block([0, float("nan")], [1, 1], 0.1), "lower"),
    (lambda: scenes.block([0, 0], [1, float("inf")], 0.1), "lower"),
    (lambda: scenes.block([0, 0], [1, 1], 1e-9), "dx"),
    (lambda: scenes.cylinder((0, 0, 0), 0.2, 0.2, 0.05), "center"),
])
def test_lattice_builders_check_their_arguments(call, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        call()


def test_the_seed_scenes_still_build():
    assert len(scenes.column_collapse(aspect=0.5, particle_spacing=0.05).positions) > 0
    assert len(scenes.axisymmetric_collapse(particle_spacing=0.05).positions) > 0
    assert len(scenes.flume_impact(particle_spacing=0.05).positions) > 0


# ---- Measurements --------------------------------------------------------------------

def test_radial_runout_refuses_a_2d_scene():
    with pytest.raises(ParameterError, match="3D"):
        measure.radial_runout(small_scene())


@pytest.mark.parametrize("call,name", [
    (lambda s: measure.final_height(s, origin=(0.0, 0.0)), "origin"),
    (lambda s: measure.mass_extent(s, origin=(1.0, 2.0)), "origin"),
    (lambda s: measure.runout(s, origin=float("nan")), "origin"),
    (lambda s: measure.impact_force(s, np.ones(len(s.wall_positions), bool), [0.0, 0.0]),
     "normal"),
    (lambda s: measure.impact_force(s, np.ones(len(s.wall_positions), bool), [1.0]),
     "normal"),
    (lambda s: measure.impact_force(s, np.ones(len(s.wall_positions), bool), [1.0, 0.0],
                                    width=-1.0), "width"),
])
def test_measurements_check_their_arguments(call, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        call(small_scene())


def test_3d_origins_take_a_number_or_a_pair():
    sim = small_scene(3)
    assert measure.final_height(sim, origin=0.15) == measure.final_height(sim, origin=(0.15, 0.15))
    with pytest.raises(ParameterError, match="`origin`"):
        measure.mass_extent(sim, origin=(0.0, 0.0, 0.0))


# ---- Element tests -------------------------------------------------------------------

@pytest.mark.parametrize("increments", [float("nan"), 2.9, 0])
def test_element_test_increments_are_a_whole_number(increments):
    with pytest.raises(ParameterError, match="`increments`"):
        granusph.triaxial_compression(granusph.DruckerPrager(**SAND), confining_pressure=1e5,
                                      increments=increments)


def test_element_test_driver_failure_is_a_granusph_error():
    """Where Newton on the free stretch cannot hold the prescribed stress (a residual that
    does not depend on the stretch: a zero slope, or one that never falls within the
    tolerance), the drivers' solve raises ConvergenceError, a granusph error and a
    RuntimeError, which triaxial_compression and simple_shear pass on."""
    from granusph import element_tests

    for residual in (lambda x: 1.0, lambda x: 1.0 + 1e-3 * np.sin(1e3 * x)):
        with pytest.raises(ConvergenceError, match="did not converge") as info:
            element_tests._solve_stretch(residual, 1.0, 1.0)
        assert isinstance(info.value, RuntimeError)
        assert isinstance(info.value, granusph.GranusphError)


# ---- Command line --------------------------------------------------------------------

def run_module(*args):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=120)


def test_python_dash_m_granusph_runs_the_command_line():
    done = run_module("granusph", "--help")
    assert done.returncode == 0 and "validate" in done.stdout and "bench" in done.stdout


@pytest.mark.parametrize("args,text", [
    (["granusph", "validate", "--threads", "0"], "--threads"),
    (["granusph", "bench", "--threads", "0"], "--threads"),
    (["granusph", "bench", "--output", "/nonexistent/folder/x.json"], "--output"),
    (["granusph", "bench", "--quick", "--output", os.path.dirname(__file__)], "is a folder"),
    (["granusph", "validate", "--output", __file__], "`output`"),
    (["granusph", "validate", "--output", "/proc/no-such-folder"], "`output`"),
    (["granusph.benchmark", "--threads"], "--threads"),
    (["granusph.benchmark", "--seconds", "0"], "--seconds"),
    (["granusph", "validate", "--output", ""], "`output`"),
    (["granusph", "bench", "--output", ""], "--output"),
    (["granusph", "bench", "--sizes", "5000"], "granusph bench: error: argument --sizes"),
    (["granusph", "bench", "--flatness-rounds", "-1"], "argument --flatness-rounds"),
    (["granusph.benchmark", "--flatness-rounds", "-2"], "argument --flatness-rounds"),
    (["granusph.benchmark", "--case", "7", "100", "1"], "dimension 7"),
    (["granusph.benchmark", "--case", "2", "-5", "1"], "particle count"),
    (["granusph", "bench", "--seed-case", "half"], "argument --seed-case"),
    (["granusph", "bench", "--seed-case", "quarter", "--seed-steps", "0"],
     "argument --seed-steps"),
    (["granusph.benchmark", "--seed-case", "whole", "--case", "2", "100", "1"],
     "not with --case"),
    (["granusph", "bench", "--seed-steps", "100"], "granusph bench: error: argument --seed-steps"),
])
def test_command_line_refuses_bad_arguments_before_any_work(args, text):
    done = run_module(*args)
    assert done.returncode == 2, done
    assert text in done.stderr and "Traceback" not in done.stderr



def test_a_scene_records_the_material_its_sediment_got():
    sim = scenes.axisymmetric_collapse(particle_spacing=0.05, match=None)
    assert sim.scene["material"].match == "compression_cone"


@pytest.mark.parametrize("call,name", [
    (lambda m: granusph.triaxial_compression(m, confining_pressure=1e12), "confining_pressure"),
    (lambda m: granusph.simple_shear(m, normal_stress=1e12), "normal_stress"),
])
def test_an_element_test_start_out_of_the_elastic_range_names_its_parameter(call, name):
    with pytest.raises(ParameterError, match=f"`{name}`.*elastic range"):
        call(granusph.DruckerPrager(**SAND))


@pytest.mark.parametrize("driver", [
    lambda m: granusph.triaxial_compression(m, confining_pressure=1e5),
    lambda m: granusph.simple_shear(m, normal_stress=1e4),
])
def test_element_tests_take_a_material(driver):
    with pytest.raises(InputError, match="`material`"):
        driver("sand")


def test_mobilised_friction_refuses_non_finite_stresses():
    stress = np.full((2, 3, 3), np.nan)
    with pytest.raises(ParameterError, match="`stress`"):
        measure.mobilised_friction(stress)


# ---- A failed call leaves the scene as it was ----------------------------------------

def test_a_refused_add_sediment_leaves_the_scene_unchanged():
    """The material and the particles are committed only once every particle's input is
    checked: a refused block adds neither, and the next block's time step is its own."""
    soft = granusph.DruckerPrager(**SAND)
    stiff = granusph.DruckerPrager(**{**SAND, "youngs_modulus": 1e12})
    block = scenes.block([0, 0], [0.3, 0.3], 0.1)
    sim = granusph.Simulation(2, particle_spacing=0.1)
    asymmetric = np.array([[-1e3, 1e2, 0], [0, -1e3, 0], [0, 0, -1e3]])
    with pytest.raises(InputError, match="not symmetric"):
        sim.add_sediment(block, stiff, initial_stress=asymmetric)
    # One particle of the block out of the elastic range, the others fine.
    stress = np.tile(-1e3 * np.eye(3), (len(block), 1, 1))
    stress[5] = -1e12 * np.eye(3)
    with pytest.raises(InputError, match="particle 5:"):
        sim.add_sediment(block, soft, initial_stress=stress)
    assert sim.n_sediment == 0
    sim.add_sediment(block, soft)
    assert sim.n_sediment == len(block)
    assert sim.dt == pytest.approx(0.2 * sim.smoothing_length / soft.wave_speed, rel=1e-12)
    # In a second block the particle is named by its index in the scene.
    above = block + [0.0, 0.3]
    with pytest.raises(InputError, match=f"particle {len(block) + 5}:"):
        sim.add_sediment(above, soft, initial_stress=stress)
    assert sim.n_sediment == len(block)


def test_a_non_finite_initial_stress_is_named_as_such():
    sim = granusph.Simulation(2, particle_spacing=0.1)
    with pytest.raises(InputError, match="non-finite") as info:
        sim.add_sediment(scenes.block([0, 0], [0.3, 0.3], 0.1), granusph.DruckerPrager(**SAND),
                         initial_stress=np.full((3, 3), np.nan))
    assert "plane strain" not in str(info.value)


def test_a_plane_strain_initial_stress_with_out_of_plane_shear_is_refused():
    sim = granusph.Simulation(2, particle_spacing=0.1)
    block = scenes.block([0, 0], [0.3, 0.3], 0.1)
    stress = np.tile(-1e3 * np.eye(3), (len(block), 1, 1))
    stress[4, 0, 2] = stress[4, 2, 0] = 5.0
    with pytest.raises(InputError, match="particle 4: in plane strain .* tau_13 = tau_23 = 0"):
        sim.add_sediment(block, granusph.DruckerPrager(**SAND), initial_stress=stress)
    assert sim.n_sediment == 0


def test_overlapping_sediment_is_refused_before_stepping():
    """Each particle carries one lattice cell's mass: a block added twice, or a lattice
    finer than the spacing, is refused at the first step with the particles named."""
    material = granusph.DruckerPrager(**SAND)
    twice = small_scene()
    twice.add_sediment(scenes.block([0.0, 0.0], [0.3, 0.3], 0.1), material)
    with pytest.raises(InputError, match="sediment particles [0-9]+ and [0-9]+ coincide "
                       "\\(0.000e0 m apart"):
        twice.step()
    assert twice.step_count == 0
    # Lattices finer than the spacing, and blocks that overlap without coinciding, are
    # refused by their largest kernel sum: about 4 times a lattice's at half the
    # spacing, 1.38 at 0.85 of it, 1.5 where two blocks overlap by a fifth of a spacing,
    # 1.96 where they overlap on lattices offset by half a cell.
    block = scenes.block([0.0, 0.0], [1.0, 1.0], 0.1)
    for points in (scenes.block([0.0, 0.0], [1.0, 1.0], 0.05),
                   scenes.block([0.0, 0.0], [1.0, 1.0], 0.085),
                   np.vstack([block, scenes.block([0.92, 0.0], [2.0, 1.0], 0.1)]),
                   np.vstack([block, scenes.block([0.75, 0.05], [2.0, 1.05], 0.1)])):
        dense = granusph.Simulation(2, particle_spacing=0.1)
        dense.add_sediment(points, material)
        with pytest.raises(InputError, match="has a kernel sum [0-9.]+ times that of a lattice"):
            dense.step()
    # A lattice perturbed by a few percent of the spacing (the ensembles' starts) is
    # fine, and so is a hexagonal packing of the spacing (kernel sums 1.155 times).
    perturbed = scenes.column_collapse(aspect=1.0, particle_spacing=0.02, half=True,
                                       position_noise=0.05, seed=1)
    perturbed.step()
    # So is a restart from a flow's positions, whose pairs come far closer than a
    # lattice's (0.46 of the spacing here).
    flow = scenes.column_collapse(aspect=2.0, particle_spacing=0.02, half=True)
    flow.run(0.3, progress=False)
    restart = granusph.Simulation(2, particle_spacing=0.02, symmetry_planes=flow.symmetry_planes)
    restart.add_wall(flow.wall_positions)
    restart.add_sediment(flow.positions, flow.scene["material"],
                         initial_stress=flow.cauchy_stress)
    restart.step()
    rows = [[(i + 0.5 * (k % 2)) * 0.1, k * 0.1 * np.sqrt(3) / 2]
            for k in range(12) for i in range(12)]
    hexagonal = granusph.Simulation(2, particle_spacing=0.1)
    hexagonal.add_sediment(np.array(rows), material)
    hexagonal.step()


# ---- Argument types, named ---------------------------------------------------------

@pytest.mark.parametrize("kwargs,error,name", [
    (dict(artificial_viscosity=0.1), ParameterError, "artificial_viscosity"),
    (dict(gravity=-9.81), InputError, "gravity"),
    (dict(gravity=(0.0, float("inf"))), ParameterError, "gravity"),
    (dict(threads=2**70), ParameterError, "threads"),
    (dict(particle_spacing=True), ParameterError, "particle_spacing"),
    (dict(cfl="0.2"), ParameterError, "cfl"),
    (dict(dt=[1e-4]), ParameterError, "dt"),
    (dict(reorder=1), ParameterError, "reorder"),
    (dict(domain=[0.0, 1.0, 2.0]), ParameterError, "domain"),
    (dict(domain=([-np.inf, -np.inf], [np.inf, np.inf])), ParameterError, "domain lower"),
    (dict(symmetry_planes=[0.0]), ParameterError, "symmetry_planes"),
])
def test_simulation_arguments_of_the_wrong_type_are_named(kwargs, error, name):
    args = dict(particle_spacing=0.1)
    args.update(kwargs)
    with pytest.raises(error, match=f"`{name}`"):
        granusph.Simulation(2, **args)


def test_numbers_of_any_real_type_are_taken():
    from decimal import Decimal
    from fractions import Fraction

    for dx in (np.array(0.1), np.float32(0.1), Fraction(1, 10), Decimal("0.1")):
        sim = granusph.Simulation(2, particle_spacing=dx, cfl=np.array(0.2))
        assert sim.particle_spacing == pytest.approx(0.1, rel=1e-6)
    material = granusph.DruckerPrager(**{**SAND, "density": np.int64(2016)})
    assert material.density == 2016.0


def test_simulation_takes_lists_where_it_documents_pairs():
    sim = granusph.Simulation(2, particle_spacing=0.1, domain=[[-1, -1], [2, 2]],
                              symmetry_planes=[[0, 0.0]], artificial_viscosity=[0.05, 0.0])
    assert sim.symmetry_planes == [(0, 0.0)]


@pytest.mark.parametrize("name,value", [("density", "2000"), ("density", True),
                                        ("friction_angle", None), ("cohesion", [0.0])])
def test_material_parameters_of_the_wrong_type_are_named(name, value):
    with pytest.raises(ParameterError, match=f"`{name}`") as info:
        granusph.DruckerPrager(**{**SAND, name: value})
    assert info.value.parameter == name


def test_step_counts_beyond_any_run_are_refused():
    sim = small_scene()
    with pytest.raises(ParameterError, match="`n`"):
        sim.step(10**20)
    assert sim.step_count == 0


def test_a_non_finite_displacement_field_is_refused():
    sim = small_scene()
    du = np.zeros((sim.n_sediment, 2))
    du[3, 1] = np.nan
    with pytest.raises(InputError, match="`displacements` row 3"):
        sim.deformation_gradients(du)


def test_material_calls_refuse_what_they_would_silently_change():
    material = granusph.DruckerPrager(**SAND)
    with pytest.raises(InputError, match="`tau` entry 0"):
        material.yield_function(np.full((3, 3), np.nan))
    coupled = -1e4 * np.eye(3)
    coupled[0, 2] = coupled[2, 0] = 3e3
    with pytest.raises(InputError, match="tau_13"):
        material.elastic_state_from_stress(coupled, plane_strain=True)
    material.elastic_state_from_stress(coupled)  # a 3D state may have it
    skew = np.eye(3)
    skew[0, 1] = 0.1
    with pytest.raises(granusph.DeformationError, match="`be` must be symmetric"):
        material.update(np.eye(3), skew)
    with pytest.raises(granusph.DeformationError, match="det\\(f\\)"):
        material.update(1e200 * np.eye(3), np.eye(3))


def test_a_bad_simd_setting_in_the_environment_is_an_error():
    code = ("import numpy as np, granusph\n"
            "try:\n"
            "    granusph.Simulation(2, particle_spacing=0.1)\n"
            "except granusph.GranusphError as e:\n"
            "    print('error:', e)\n"
            "m = granusph.DruckerPrager(density=2000.0, youngs_modulus=1e7, poisson_ratio=0.3,"
            " friction_angle=30.0)\n"
            "try:\n"
            "    m.update(np.eye(3), np.eye(3))\n"
            "except granusph.GranusphError as e:\n"
            "    print('material error:', e)\n")
    for value, refused in [("off", True), ("avx3", True), ("0", False), ("avx2", False),
                           ("1", False), ("", False)]:
        env = {**os.environ, "GRANUSPH_SIMD": value}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 0, out
        simulation_refused = "error: invalid input: the environment variable GRANUSPH_SIMD"
        assert (simulation_refused in out.stdout) == refused, (value, out.stdout)
        assert ("material error:" in out.stdout) == refused, (value, out.stdout)


def test_the_flume_refuses_a_gravity_that_contradicts_its_slope():
    with pytest.raises(ParameterError, match="`gravity`"):
        scenes.flume_impact(particle_spacing=0.05, gravity=(0.0, -9.81))


# ---- Measurements: a wall selection is a mask or indices, never one read as the other -

def test_impact_force_takes_a_mask_or_indices_alike():
    sim = scenes.flume_impact(particle_spacing=0.05)
    sim.step(20)
    # The bed under the block, which carries its weight from the first step.
    mask = np.any(sim.wall_stress != 0.0, axis=(1, 2))
    normal = [0.0, 1.0]
    by_mask = measure.impact_force(sim, mask, normal)
    assert by_mask != 0.0
    assert measure.impact_force(sim, np.flatnonzero(mask), normal) == by_mask
    n = len(sim.wall_positions)
    with pytest.raises(ParameterError, match="`sensor`"):
        measure.impact_force(sim, [n], normal)
    with pytest.raises(ParameterError, match="`sensor`"):
        measure.impact_force(sim, [1, 1], normal)
    with pytest.raises(ParameterError, match="`sensor`"):
        measure.impact_force(sim, np.ones(n), normal)


# ---- Materials can be copied, pickled and compared ----------------------------------

@pytest.mark.parametrize("match", [None, "compression_cone", "mohr_coulomb"])
def test_a_material_pickles_copies_and_compares_by_its_parameters(match):
    import copy
    import pickle

    material = granusph.DruckerPrager(**SAND, dilation_angle=5.0, cohesion=100.0,
                                      match=match)
    for clone in (pickle.loads(pickle.dumps(material)), copy.copy(material),
                  copy.deepcopy(material)):
        assert type(clone) is type(material) and clone == material
        assert hash(clone) == hash(material)
        assert clone.match == material.match
        assert clone.match_is_default == material.match_is_default
        f = np.diag([0.99, 1.0, 1.0])
        np.testing.assert_array_equal(clone.update(f, np.eye(3))[0],
                                      material.update(f, np.eye(3))[0])
    assert material != granusph.DruckerPrager(**SAND)


def test_plotting_a_stress_path_leaves_the_backend_alone():
    code = ("import matplotlib, granusph\n"
            "m = granusph.DruckerPrager(density=2000.0, youngs_modulus=1e7, poisson_ratio=0.3,"
            " friction_angle=30.0)\n"
            "path = granusph.triaxial_compression(m, confining_pressure=1e4, axial_strain=0.01,"
            " increments=20)\n"
            "granusph.plot_stress_path(path)\n"
            "print(matplotlib.get_backend())\n")
    env = {**os.environ, "MPLBACKEND": "svg"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().lower() == "svg"


# ---- Arrays and scalars of the wrong kind ------------------------------------------

@pytest.mark.parametrize("bad", [
    np.ones((3, 2), dtype=bool),
    np.ones((3, 2)) + 1j,
    np.array([["2026-01-01", "2026-01-02"]] * 3, dtype="datetime64[D]"),
    np.array([[object(), object()]] * 3, dtype=object),
    [["a", "b"]] * 3,
    [[0.0, 0.0], [0.1]],
])
def test_arrays_of_anything_but_real_numbers_are_refused(bad):
    sim = granusph.Simulation(2, particle_spacing=0.1)
    with pytest.raises(InputError, match="`positions`"):
        sim.add_sediment(bad, granusph.DruckerPrager(**SAND))
    with pytest.raises(InputError, match="`positions`"):
        sim.add_wall(bad)
    material = granusph.DruckerPrager(**SAND)
    with pytest.raises(InputError, match="`tau`"):
        material.yield_function(np.ones((3, 3), dtype=bool))
    # Integers are real numbers: a lattice of whole metres is accepted.
    sim.add_sediment(np.array([[0, 0], [1, 0]]), material, initial_stress="none")
    assert sim.n_sediment == 2 and sim.positions.dtype == np.float64
    assert np.array_equal(sim.positions, [[0.0, 0.0], [1.0, 0.0]])


def test_wall_motion_arrays_must_hold_real_numbers():
    sim = granusph.Simulation(2, particle_spacing=0.1)
    wall = scenes.block([0.0, 0.0], [0.3, 0.3], 0.1)
    with pytest.raises(InputError, match="`motion times`"):
        sim.add_wall(wall, motion=(np.array([0.0, 1.0]) + 0j, np.zeros((2, 2))))
    with pytest.raises(InputError, match="`motion displacements`"):
        sim.add_wall(wall, motion=([0.0, 1.0], np.zeros((2, 2), dtype=bool)))


@pytest.mark.parametrize("call,name", [
    (lambda: scenes.column_collapse(aspect="2"), "aspect"),
    (lambda: scenes.column_collapse(aspect=None), "aspect"),
    (lambda: scenes.column_collapse(d0=True), "d0"),
    (lambda: scenes.column_collapse(half="yes"), "half"),
    (lambda: scenes.column_collapse(position_noise="0.01"), "position_noise"),
    (lambda: scenes.column_collapse(position_noise=0.01, seed=2.5), "seed"),
    (lambda: scenes.axisymmetric_collapse(r0="a"), "r0"),
    (lambda: scenes.axisymmetric_collapse(quarter=1), "quarter"),
    (lambda: scenes.flume_impact(slope="45"), "slope"),
    (lambda: granusph.triaxial_compression(granusph.DruckerPrager(**SAND),
                                           confining_pressure="1e5"), "confining_pressure"),
    (lambda: granusph.triaxial_compression(granusph.DruckerPrager(**SAND),
                                           confining_pressure=[1e5]), "confining_pressure"),
    (lambda: granusph.simple_shear(granusph.DruckerPrager(**SAND), normal_stress=None),
     "normal_stress"),
    (lambda: granusph.DruckerPrager(**SAND).update(np.eye(3), np.eye(3), plane_strain="no"),
     "plane_strain"),
    (lambda: granusph.Simulation(2, particle_spacing=0.1, symmetry_planes=5),
     "symmetry_planes"),
    (lambda: measure.at_rest("a", 2.0), "kinetic_energy"),
    (lambda: measure.clusters(np.zeros((2, 2)), link="2"), "link"),
])
def test_scalars_of_the_wrong_type_name_their_parameter(call, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        call()


@pytest.mark.parametrize("call,name", [
    (lambda sim: measure.runout(sim, threshold="0.5"), "threshold"),
    (lambda sim: measure.mass_extent(sim, fraction="0.5"), "fraction"),
    (lambda sim: measure.main_body(sim, link="2"), "link"),
    (lambda sim: measure.final_height(sim, origin="a"), "origin"),
    (lambda sim: measure.impact_force(sim, [0], (1.0, 0.0), width="1"), "width"),
])
def test_measures_name_a_parameter_of_the_wrong_type(call, name):
    sim = small_scene()
    with pytest.raises(ParameterError, match=f"`{name}`"):
        call(sim)


def test_a_scene_builder_refuses_planes_it_sets_itself():
    """``half=True`` and ``quarter=True`` set the mirror planes their lattice is cut for;
    planes of the caller's own would leave a free face where the cut is."""
    with pytest.raises(ParameterError, match="`symmetry_planes`.*half=False"):
        scenes.column_collapse(half=True, symmetry_planes=[(0, 0.0)])
    with pytest.raises(ParameterError, match="`symmetry_planes`.*quarter=False"):
        scenes.axisymmetric_collapse(particle_spacing=0.05, symmetry_planes=[(0, 0.0)])
    whole = scenes.axisymmetric_collapse(particle_spacing=0.05, quarter=False,
                                         symmetry_planes=[(0, 0.0)])
    assert whole.symmetry_planes == [(0, 0.0)]


def test_element_tests_take_the_package_material_only():
    bare = granusph._core.DruckerPrager(**SAND)
    for driver, kwargs in ((granusph.triaxial_compression, dict(confining_pressure=1e5)),
                           (granusph.simple_shear, dict(normal_stress=1e5))):
        with pytest.raises(InputError, match="`material`"):
            driver(bare, **kwargs)


def test_element_test_strains_are_bounded_and_the_bounds_run():
    """At most ln 20 of axial strain (5% of the height left) and a shear of ten heights;
    at the bounds, in one increment, the drivers still reach the cone (q/p = alpha_phi:
    6 sin(phi) / (3 - sin(phi)) with the compression cone)."""
    material = granusph.DruckerPrager(**SAND, match="compression_cone")
    for axial in (3.0000001, 1e300):
        with pytest.raises(ParameterError, match="`axial_strain`.*at most 3 "):
            granusph.triaxial_compression(material, confining_pressure=1e5, axial_strain=axial)
    for shear in (10.000001, 1e10):
        with pytest.raises(ParameterError, match="`shear_strain`.*at most 10 "):
            granusph.simple_shear(material, normal_stress=1e5, shear_strain=shear)
    s = np.sin(np.radians(SAND["friction_angle"]))
    path = granusph.triaxial_compression(material, confining_pressure=1e5, axial_strain=3.0,
                                         increments=1)
    assert path.stress_ratio[-1] == pytest.approx(6 * s / (3 - s), rel=1e-9)
    sheared = granusph.simple_shear(material, normal_stress=1e5, shear_strain=10.0,
                                    increments=1)
    assert sheared.plastic[-1]


def test_a_stress_given_to_the_material_is_named_tau():
    material = granusph.DruckerPrager(**SAND)
    with pytest.raises(InputError, match="`tau`"):
        material.elastic_state_from_stress(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="`tau`"):
        material.elastic_state_from_stress(np.array([[0.0, 1.0, 0.0], [0.0] * 3, [0.0] * 3]))
    for match in ("plane_strain", "mohr_coulomb"):
        with pytest.raises(InputError, match="`tau` must be symmetric"):
            granusph.DruckerPrager(**SAND, match=match).yield_function(
                np.array([[-1e5, 1e3, 0.0], [0.0, -1e5, 0.0], [0.0, 0.0, -1e5]]))


# ---- Magnitudes outside any physical range -------------------------------------------

@pytest.mark.parametrize("spacing", [1e-200, 1e-7, 1e5, 1e300])
def test_a_particle_spacing_outside_a_micrometre_to_ten_kilometres_is_refused(spacing):
    with pytest.raises(ParameterError, match="`particle_spacing`") as info:
        granusph.Simulation(2, particle_spacing=spacing)
    assert info.value.parameter == "particle_spacing"
    granusph.Simulation(2, particle_spacing=1e-6)
    granusph.Simulation(3, particle_spacing=1e4)


def test_gravity_beyond_a_million_metres_per_second_squared_is_refused():
    with pytest.raises(ParameterError, match="`gravity`"):
        granusph.Simulation(2, particle_spacing=0.1, gravity=(1e308, 1e308))
    with pytest.raises(ParameterError, match="`gravity`"):
        granusph.Simulation(3, particle_spacing=0.1, gravity=(0.0, 0.0, -2e6))
    granusph.Simulation(2, particle_spacing=0.1, gravity=(0.0, -1e3))


@pytest.mark.parametrize("name,value", [
    ("density", 1e-320), ("density", 0.5), ("density", 2e5),
    ("youngs_modulus", 1e300), ("youngs_modulus", 0.1),
    ("cohesion", 1e308), ("cohesion", 2e10),
])
def test_material_parameters_far_outside_any_granular_material_are_refused(name, value):
    """A density of 1e-320 kg/m^3 had made the wave speed infinite and the time step zero
    (the run stepped with the time frozen), a cohesion of 1e308 Pa an infinite cone."""
    with pytest.raises(ParameterError, match=f"`{name}`") as info:
        granusph.DruckerPrager(**dict(SAND, **{name: value}))
    assert info.value.parameter == name
    for edge in (dict(density=1.0), dict(density=1e5), dict(youngs_modulus=1.0),
                 dict(youngs_modulus=1e13), dict(cohesion=1e10)):
        granusph.DruckerPrager(**dict(SAND, **edge))


def test_positions_in_millimetres_against_a_spacing_in_metres_are_refused_before_the_build():
    """400 particles in each cell of side particle_spacing: refused before the neighbour
    lists are built (they would hold every pair of the scene), naming the particle."""
    sim = granusph.Simulation(2, particle_spacing=0.02)
    sim.add_wall(scenes.floor(-1.0, 1.0, 0.02, layers=3))
    sim.add_sediment(scenes.block([0.0, 0.0], [200.0, 200.0], 1.0) * 1e-3,
                     granusph.DruckerPrager(**SAND))
    with pytest.raises(InputError, match="sediment particle 0 shares a cell .* with 399 others"
                                         ".*millimetres"):
        sim.step()
    assert sim.step_count == 0
    walls = granusph.Simulation(2, particle_spacing=0.02)
    walls.add_wall(scenes.floor(-1.0, 1.0, 0.02, layers=3) * 1e-3)
    walls.add_sediment(scenes.block([0.0, 0.0], [0.2, 0.2], 0.02),
                       granusph.DruckerPrager(**SAND))
    with pytest.raises(InputError, match="wall particle 0 shares a cell"):
        walls.step()
    # The threshold, 4^2 = 16 a cell: a lattice of dx/4 puts 16 in each cell and is left
    # to the kernel-sum check after the build; one of dx/5 puts 25 and is refused before.
    for division, message in ((4, "kernel sum"), (5, "shares a cell")):
        dense = granusph.Simulation(2, particle_spacing=0.02)
        dense.add_wall(scenes.floor(-1.0, 1.0, 0.02, layers=3))
        dense.add_sediment(scenes.block([0.0, 0.0], [0.2, 0.2], 0.02 / division),
                           granusph.DruckerPrager(**SAND))
        with pytest.raises(InputError, match=message):
            dense.step()


# ---- the validation suite, the reference laws, clusters, the benchmark -------------

@pytest.mark.parametrize("cases,name,where", [
    ([dict(kind="column_2d", aspect=1.0), dict(kind="colum_2d")], "kind", "cases[1]"),
    ([dict(aspect=1.0)], "kind", "cases[0]"),
    ([dict(kind="column_2d", aspect=1.0), dict(kind="column_2d", aspect=2.0, fricton=30)],
     "fricton", "cases[1]"),
    ([dict(kind="column_2d", aspect=1.0), dict(kind="column_3d", aspect=1.0,
                                               until=float("nan"))], "until", "cases[1]"),
    ([dict(kind="flume", snapshots=5)], "snapshots", "cases[0]"),
    ([dict(kind="flume", duration=1.0, snapshots=[0.5, 2.0])], "snapshots", "cases[0]"),
    ([dict(kind="flume", duration=0.01)], "duration", "cases[0]"),
    (["column_2d"], "cases[0]", None),
    ("column_2d", "cases", None),
])
def test_the_suite_checks_every_case_before_the_first_runs(tmp_path, cases, name, where):
    from granusph import validation

    out = tmp_path / "suite"
    with pytest.raises(ParameterError, match=where and re.escape(where)) as info:
        validation.run_suite(cases, out, echo=lambda *_: None)
    assert info.value.parameter == name
    assert not out.exists()  # nothing ran, nothing was written


def test_the_suite_takes_the_keywords_of_its_runners_scenes_and_simulation(tmp_path):
    from granusph import validation

    with pytest.raises(ParameterError) as info:
        validation.run_suite([dict(kind="column_2d", aspect=1.0)], tmp_path, echo=5)
    assert info.value.parameter == "echo"
    # Every case of the full suite passes the check (runner, scene and Simulation
    # keywords, and the study tag).
    validation._check_cases(validation.full_cases() + validation.quick_cases(), print)


@pytest.mark.parametrize("until", [float("nan"), -1.0, "1", float("inf")])
def test_column_runners_check_until_before_building(until):
    from granusph import validation

    for run in (lambda: validation.run_column_2d(1.0, particle_spacing=0.05, until=until),
                lambda: validation.run_column_3d(1.0, particle_spacing=0.05, until=until)):
        with pytest.raises(ParameterError) as info:
            run()
        assert info.value.parameter == "until"


@pytest.mark.parametrize("law", [scenes.lube_2005_runout, scenes.lube_2005_height,
                                 scenes.lube_2004_runout, scenes.lube_2004_height])
def test_reference_laws_refuse_impossible_aspect_ratios(law):
    for aspect in (-1.0, 0.0, float("nan"), [1.0, float("inf")]):
        with pytest.raises(ParameterError) as info:
            law(aspect)
        assert info.value.parameter == "aspect"
    with pytest.raises(InputError, match="aspect"):
        law("a")
    assert np.ndim(law(2.0)) == 0 and np.shape(law([1.0, 2.0])) == (2,)


def test_clusters_refuse_non_finite_positions():
    with pytest.raises(ParameterError) as info:
        measure.clusters([[np.nan, 0.0], [0.0, 0.0]], 0.5)
    assert info.value.parameter == "positions"
    with pytest.raises(InputError, match="positions"):
        measure.clusters([["a", "b"]], 0.5)


@pytest.mark.parametrize("call,name", [
    (lambda b: b.measure_case(7, 100, 1), "dim"),
    (lambda b: b.measure_case(2, -5, 1), "particles"),
    (lambda b: b.measure_case(2, 100, 1, repeats=0), "repeats"),
    (lambda b: b.measure_case(2, 100, 1, seconds=float("nan")), "seconds"),
    (lambda b: b.measure_case(2, 100, True), "threads"),
    (lambda b: b.scaling_case(4, 100), "dim"),
    (lambda b: b.flatness_case(1, [100]), "dim"),
    (lambda b: b.flatness_case(2, 100), "sizes"),
    (lambda b: b.compute_ceiling(True), "threads"),
    (lambda b: b.memory_ceiling(8, megabytes=4096), "megabytes"),
    # Each with a coarse spacing and one step: a check that came after the build would
    # fail these quickly, not run the seed's case.
    (lambda b: b.seed_case("half", steps=1, particle_spacing=0.04), "form"),
    (lambda b: b.seed_case(["quarter"], steps=1, particle_spacing=0.04), "form"),
    (lambda b: b.seed_case(steps=0, particle_spacing=0.04), "steps"),
    (lambda b: b.seed_case(steps=10, chunks=11, particle_spacing=0.04), "chunks"),
    (lambda b: b.seed_case(steps=1, threads=True, particle_spacing=0.04), "threads"),
    (lambda b: b.seed_case(steps=1, particle_spacing=0.001), "particle_spacing"),
    (lambda b: b.seed_case(steps=1, particle_spacing=0.04, store_kernel_gradients=2),
     "store_kernel_gradients"),
    (lambda b: b.seed_case(steps=1, particle_spacing=0.04, echo="yes"), "echo"),
])
def test_benchmark_functions_name_bad_arguments_before_building(call, name):
    from granusph import benchmark

    with pytest.raises(ParameterError) as info:
        call(benchmark)
    assert info.value.parameter == name


@pytest.mark.parametrize("call,name", [
    (lambda: scenes.column_collapse(floor_length=1e7), "floor_length"),
    (lambda: scenes.axisymmetric_collapse(floor_radius=1e4), "floor_radius"),
    (lambda: scenes.flume_impact(flume_length=1e8), "flume_length"),
    (lambda: scenes.flume_impact(wall_height=1e8), "wall_height"),
])
def test_a_scene_too_large_to_build_names_the_length_that_sized_it(call, name):
    with pytest.raises(ParameterError, match="lattice points") as info:
        call()
    assert info.value.parameter == name


@pytest.mark.parametrize("call,error,name", [
    (lambda: scenes.block(["a", 0], [1, 1], 0.1), InputError, "lower"),
    (lambda: scenes.box([0, 0], [1, "b"], 0.1, 2), InputError, "upper"),
    (lambda: scenes.floor("a", 1.0, 0.1, 2), ParameterError, "x_min"),
    (lambda: scenes.floor(0.0, 1.0, 0.1, 2, top=None), ParameterError, "top"),
    (lambda: scenes.cylinder(("a", "b"), 0.2, 0.2, 0.05), ParameterError, "center"),
    (lambda: scenes.cylinder((float("nan"), 0.0), 0.2, 0.2, 0.05), ParameterError, "center"),
    (lambda: scenes.cylinder((0.0, 0.0), 0.2, 0.2, 0.05, base="0"), ParameterError, "base"),
    (lambda: scenes.cylinder((0.0, 0.0), 0.035, 0.2, 0.05), ParameterError, "radius"),
    (lambda: measure.mobilised_friction("abc"), InputError, "stress"),
])
def test_builders_and_measures_name_non_numeric_or_empty_input(call, error, name):
    with pytest.raises(error, match=f"`{name}`"):
        call()


def test_the_smallest_cylinder_holds_its_four_nearest_columns():
    # Radius just above dx / sqrt(2): the four columns of points nearest the axis.
    pts = scenes.cylinder((0.0, 0.0), 0.0354, 0.2, 0.05)
    assert pts.shape == (16, 3)


def test_element_tests_hold_a_low_confining_pressure():
    # 1 Pa against E = 20 MPa: the driver's difference step shrinks so as not to cross
    # the cone's apex, and the test fails on the same cone as at 100 kPa.
    sand = granusph.DruckerPrager(**SAND)
    low = granusph.triaxial_compression(sand, confining_pressure=1.0)
    high = granusph.triaxial_compression(sand, confining_pressure=1e5)
    assert low.q[-1] / low.p[-1] == pytest.approx(high.q[-1] / high.p[-1], rel=1e-9)
    assert abs(low.stress[-1][1, 1] + 1.0) < 1e-6


def test_an_element_test_stress_the_update_cannot_hold_names_its_parameter():
    sand = granusph.DruckerPrager(**SAND)
    with pytest.raises(ParameterError) as info:
        granusph.simple_shear(sand, normal_stress=1e9)
    assert info.value.parameter == "normal_stress"
    with pytest.raises(ParameterError) as info:
        granusph.simple_shear(sand, normal_stress=1e5, increments=10**7)
    assert info.value.parameter == "increments"


def test_run_refuses_an_end_time_beyond_any_run_and_takes_a_past_one():
    sim = small_scene()
    with pytest.raises(ParameterError) as info:
        sim.run(1e300, progress=False)
    assert info.value.parameter == "until"
    sim.run(-1e308, progress=False)  # in the past: nothing to do
    assert sim.step_count == 0


@pytest.mark.parametrize("viscosity,name", [((1e300, 0.0), "artificial_viscosity alpha"),
                                            ((-0.1, 0.0), "artificial_viscosity alpha"),
                                            ((0.1, 101.0), "artificial_viscosity beta")])
def test_artificial_viscosity_coefficients_are_bounded(viscosity, name):
    with pytest.raises(ParameterError, match=r"\[0, 100\]") as info:
        granusph.Simulation(2, particle_spacing=0.1, artificial_viscosity=viscosity)
    assert info.value.parameter == name
    granusph.Simulation(2, particle_spacing=0.1, artificial_viscosity=(100.0, 100.0))


def test_the_suite_reads_its_cases_once_and_checks_them_whole(tmp_path):
    from fractions import Fraction

    from granusph import validation

    # A generator is read once, by the check, and its cases kept for the runs.
    assert len(validation._check_cases((c for c in validation.quick_cases()), print)) == \
        len(validation.quick_cases())
    with pytest.raises(ParameterError, match="aspect") as info:
        validation.run_suite([dict(kind="column_2d")], tmp_path / "out", echo=lambda *_: None)
    assert info.value.parameter == "cases[0]"
    with pytest.raises(ParameterError) as info:
        validation.run_suite([dict(kind="column_2d", aspect=1.0, seed=3)], tmp_path / "out",
                             ensemble=4, echo=lambda *_: None)
    assert info.value.parameter == "seed"
    assert not (tmp_path / "out").exists()
    # Exact numbers other than floats stay accepted where they were.
    assert scenes.lube_2005_runout(Fraction(1)) == pytest.approx(2.2)
    assert scenes.block([Fraction(0), 0], [Fraction(1, 5), 0.2], 0.1).shape == (4, 2)
