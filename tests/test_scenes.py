"""The scene builders build what they record, on one lattice with their walls and mirror
planes, and the measures read a one-sided deposit from its side."""

import numpy as np
import pytest

import granusph
from granusph import measure, scenes, validation


@pytest.mark.parametrize("dx", [0.015, 0.016, 0.03, 0.02])
def test_a_quarter_cylinder_continues_across_its_mirror_planes(dx):
    """Whether or not r0 is a multiple of dx, the quarter's particles lie at dx/2, 3 dx/2,
    ... from both mirror planes (so their images continue the lattice, neither
    overlapping nor leaving a gap), on the floor plate's lattice, and the quarter is a
    quarter of the whole cylinder."""
    quarter = scenes.axisymmetric_collapse(aspect=1.0, particle_spacing=dx)
    whole = scenes.axisymmetric_collapse(aspect=1.0, particle_spacing=dx, quarter=False)
    p = quarter.positions
    for axis in (0, 1):
        cells = p[:, axis] / dx - 0.5
        np.testing.assert_allclose(cells, np.round(cells), atol=1e-9)
        assert p[:, axis].min() == pytest.approx(0.5 * dx, rel=1e-9)
        walls = quarter.wall_positions[:, axis] / dx - 0.5
        np.testing.assert_allclose(walls, np.round(walls), atol=1e-9)
    assert 4 * len(p) == len(whole.positions)
    # The whole cylinder is centred on its axis.
    np.testing.assert_allclose(whole.positions[:, :2].mean(axis=0), 0.0, atol=1e-12)


def test_the_scenes_record_the_dimensions_they_build():
    """A column or a block whose sides are not whole spacings is built to the nearest
    whole spacings, and `scene` records what was built (with the arguments under
    `requested`), so that a result divided by `d0` is divided by the column's width."""
    dx = 0.015
    sim = scenes.column_collapse(aspect=1.2, particle_spacing=dx, half=False)
    sc, p = sim.scene, sim.positions
    assert sc["requested"] == dict(d0=0.2, h0=pytest.approx(0.24), aspect=1.2)
    assert sc["d0"] == pytest.approx(13 * dx) and sc["h0"] == pytest.approx(16 * dx)
    assert p[:, 0].max() + 0.5 * dx == pytest.approx(sc["d0"])
    assert p[:, 0].min() - 0.5 * dx == pytest.approx(-sc["d0"])
    assert p[:, 1].max() + 0.5 * dx == pytest.approx(sc["h0"])
    assert sc["aspect"] == pytest.approx(sc["h0"] / sc["d0"])
    # On the floor's lattice.
    for q in (p, sim.wall_positions):
        cells = q[:, 0] / dx - 0.5
        np.testing.assert_allclose(cells, np.round(cells), atol=1e-9)

    flume = scenes.flume_impact(particle_spacing=0.04)
    q = flume.positions
    assert flume.scene["requested"] == dict(block_length=0.5, block_height=0.3)
    assert q[:, 0].max() + 0.02 == pytest.approx(flume.scene["block_length"]) == 0.48
    assert q[:, 1].max() + 0.02 == pytest.approx(flume.scene["block_height"]) == 0.32

    # Dimensions that are whole spacings are kept as given.
    exact = scenes.column_collapse(aspect=2.0, half=True).scene
    assert (exact["d0"], exact["h0"], exact["aspect"]) == (0.2, 0.4, 2.0)
    tall = scenes.axisymmetric_collapse(aspect=1.0, particle_spacing=0.015).scene
    assert tall["h0"] == pytest.approx(13 * 0.015) and tall["r0"] == 0.2


def test_the_validation_scores_the_column_it_built():
    """The column of a = 1.5 at dx = 0.04 m is 8 spacings high, not 7.5: the run is
    scored against Lube's law at the built a = 1.6."""
    r = validation.run_column_2d(1.5, particle_spacing=0.04, until=0.05)
    assert r["aspect"] == 1.5 and r["aspect_built"] == pytest.approx(1.6)
    law = float(scenes.lube_2005_runout(1.6))
    assert r["runout_error"] == pytest.approx(abs(r["runout"] - law) / law)


def test_a_box_without_the_side_walls_of_one_axis_keeps_the_others():
    dx, layers = 0.1, 3
    walls = scenes.box([0, 0, 0], [1, 1, 1], dx, layers, sides=[True, False])
    above = walls[walls[:, 2] > 0]
    # Only the walls normal to x stand above the floor: two of layers x 10 x 10 points.
    assert len(above) == 2 * layers * 10 * 10
    assert np.all((above[:, 0] < 0) | (above[:, 0] > 1))
    assert np.all((above[:, 1] > 0) & (above[:, 1] < 1))
    lidded = scenes.box([0, 0, 0], [1, 1, 1], dx, layers, open_top=False, sides=[False, False])
    assert not np.any((lidded[:, 2] > 0) & (lidded[:, 2] < 1))
    assert np.sum(lidded[:, 2] > 1) == np.sum(lidded[:, 2] < 0) == 16 * 16 * layers
    # The 2D floor is the box without its side walls, as before.
    floor = scenes.floor(-0.5, 0.5, dx, layers)
    assert len(floor) == 16 * layers and np.all(floor[:, 1] < 0)


def test_the_runout_of_a_column_against_a_back_wall_is_read_from_the_wall():
    """Without a mirror plane, a deposit on one side of the origin is measured on that
    side: the mean of both sides would halve it."""
    dx = 0.02
    sand = granusph.DruckerPrager(density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3,
                                  friction_angle=37.0, match="plane_strain")
    for sign, side in ((1.0, "right"), (-1.0, "left")):
        sim = granusph.Simulation(2, particle_spacing=dx)
        sim.add_wall(scenes.floor(-1.0, 1.0, dx, 3))
        lo, hi = sorted([0.0, sign * 0.3])
        sim.add_sediment(scenes.block([lo, 0.0], [hi, 0.1], dx), sand)
        assert measure.runout(sim) == measure.runout(sim, side=side)
        assert measure.runout(sim) > 0.25
    # A deposit on both sides keeps the mean.
    sim = granusph.Simulation(2, particle_spacing=dx)
    sim.add_wall(scenes.floor(-1.0, 1.0, dx, 3))
    sim.add_sediment(scenes.block([-0.1, 0.0], [0.3, 0.1], dx), sand)
    assert measure.runout(sim) == measure.runout(sim, side="mean")


def test_a_3d_runout_names_its_origin_as_a_number():
    sim = scenes.axisymmetric_collapse(aspect=0.5, particle_spacing=0.05)
    with pytest.raises(granusph.ParameterError, match=r"`origin`.*x of the centreline"):
        measure.runout(sim, origin=(0.0, 0.0))


@pytest.mark.parametrize("kw, name", [
    (dict(duration=0.02), "duration"),
    (dict(duration=0.1, peak_window=0.001), "peak_window"),
    (dict(duration=float("nan")), "duration"),
    (dict(sample_interval=0.0), "sample_interval"),
])
def test_a_flume_run_too_short_for_its_force_window_is_refused(kw, name):
    with pytest.raises(granusph.ParameterError, match=f"`{name}`"):
        validation.run_flume(35.0, particle_spacing=0.05, **kw)


def test_a_lattice_too_fine_names_the_scene_s_spacing():
    with pytest.raises(granusph.ParameterError, match="`particle_spacing`"):
        scenes.column_collapse(particle_spacing=1e-5)
