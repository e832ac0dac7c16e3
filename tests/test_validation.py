"""Quick validation cases (the seed's experiments at coarse resolution) and the
symmetry planes. Tolerances are those of the validation issue, loosened only where the
coarse resolution requires and stated at each assertion; the full suite runs from
``granusph validate --full``."""

import json

import numpy as np
import pytest

import granusph
from granusph import measure, scenes, validation


def test_half_column_equals_full_column():
    """A half column against a mirror plane gives the runout and height of the full
    column within 1% (a = 2, dx = 0.04 m, run to rest)."""
    got = [validation.run_column_2d(2.0, particle_spacing=0.04, half=half) for half in (False, True)]
    full, half = got
    assert half["particles"] * 2 == full["particles"]
    assert half["runout"] == pytest.approx(full["runout"], rel=0.01)
    assert half["height"] == pytest.approx(full["height"], rel=0.01)


def test_quarter_cylinder_equals_full_cylinder():
    """Two mirror planes: the quarter cylinder gives the full cylinder's runout and height
    within 1% (a = 0.5, dx = 0.05 m, 0.4 s)."""
    got = [validation.run_column_3d(0.5, particle_spacing=0.05, quarter=q, until=0.4)
           for q in (False, True)]
    full, quarter = got
    assert quarter["runout"] == pytest.approx(full["runout"], rel=0.01)
    assert quarter["height"] == pytest.approx(full["height"], rel=0.01)


def test_3d_slab_between_two_mirrors_reproduces_the_plane_strain_column():
    """The 3D code path on a plane-strain problem: the a = 1 half column (dx = 0.02 m,
    plane-strain match) extruded five particles along y between mirror planes at y = 0
    and y = 5 dx gives the 2D column's deposit. Measured: 90% of the mass within 1.514
    (2D) and 1.506 d0 (3D), heights 0.913 and 0.892 d0; held to 2% and 4% (the two
    runs' sums differ in order and the collapse amplifies round-off)."""
    dx, d0, aspect = 0.02, 0.2, 1.0
    two = scenes.column_collapse(aspect=aspect, d0=d0, particle_spacing=dx, half=True)
    validation._run_to_rest(two, 1.5)
    width = 5 * dx
    three = granusph.Simulation(3, particle_spacing=dx,
                                symmetry_planes=[(0, 0.0), (1, 0.0), (1, width)])
    layers = scenes.wall_layers(three.smoothing_length, dx)
    three.add_wall(scenes.block([-layers * dx, -layers * dx, -layers * dx],
                                [two.scene["floor_half_length"], width + layers * dx, 0.0], dx))
    with pytest.warns(UserWarning, match="plane-strain"):
        three.add_sediment(scenes.block([0.0, 0.0, 0.0], [d0, width, aspect * d0], dx),
                           two.scene["material"])
    validation._run_to_rest(three, 1.5)
    p2, p3 = two.positions, three.positions
    assert three.diagnostics()["escaped"] == 0
    # Every particle stays between the mirrors (crossers are replaced by their images).
    assert 0.0 < p3[:, 1].min() and p3[:, 1].max() < width
    ext2, ext3 = (np.quantile(p[:, 0], 0.9) / d0 for p in (p2, p3))
    assert ext3 == pytest.approx(ext2, rel=0.02)
    top = lambda x, z: z[x < 2 * dx].max() / d0
    assert top(p3[:, 0], p3[:, 2]) == pytest.approx(top(p2[:, 0], p2[:, 1]), rel=0.04)


def _slab(y0, y1, dx=0.02, h=0.04, steps=150):
    """A 3D block collapsing against a back wall on a floor, between mirrors at y0 and
    y1, the walls built across them by their thickness; h = 2 dx (4 wall layers)."""
    sim = granusph.Simulation(3, particle_spacing=dx, smoothing_length=h, threads=1,
                              symmetry_planes=[(1, y0), (1, y1)])
    pad = scenes.wall_layers(h, dx) * dx
    sim.add_wall(scenes.block([-pad, y0 - pad, -pad], [0.4 + pad, y1 + pad, 0.0], dx))
    sim.add_wall(scenes.block([-pad, y0 - pad, 0.0], [0.0, y1 + pad, 0.3], dx))
    sand = granusph.DruckerPrager(density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3,
                                  friction_angle=30.0, match="compression_cone")
    sim.add_sediment(scenes.block([0.0, y0, 0.0], [0.1, y1, 0.2], dx), sand)
    sim.step(steps)
    return sim


@pytest.mark.parametrize("cells", [5, 6])
def test_a_narrow_slice_between_two_mirrors_equals_the_doubled_slice(cells):
    """Mirrors at 0 and L make the scene of mirrors at -L and L (the unfolded scene is
    the same), so the slice [0, L] runs as the half y > 0 of the slice [-L, L]. At L =
    5 dx, under H plus the walls' depth behind a plane (4 + 3.5 dx), the walls across
    a plane reach the sediment's images translated by 2 L: without them the velocities
    differed by 4.2e-10 m/s (5e-9 of the largest speed, 0.080 m/s) and the positions by
    1.7e-12 m after 150 steps; with them by 4.6e-13 m/s and 2.7e-15 m, the round-off of
    the two runs' summation orders (4.9e-13 m/s at L = 6 dx, where no translated image
    is in reach). Held to 1e-10 of the largest speed and 1e-12 m."""
    dx = 0.02
    width = cells * dx
    narrow, doubled = _slab(0.0, width), _slab(-width, width)
    upper = scenes.block([0.0, -width, 0.0], [0.1, width, 0.2], dx)[:, 1] > 0
    v = np.abs(narrow.velocities).max()
    assert v > 0.05
    np.testing.assert_allclose(narrow.velocities, doubled.velocities[upper], rtol=0,
                               atol=1e-10 * v)
    np.testing.assert_allclose(narrow.positions, doubled.positions[upper], rtol=0,
                               atol=1e-12)


def test_two_mirrors_on_one_axis_must_enclose_the_sediment_a_neighbour_radius_apart():
    sand = granusph.DruckerPrager(density=2016, youngs_modulus=20.16e6, poisson_ratio=0.3,
                                  friction_angle=37, match="compression_cone")
    with pytest.raises(granusph.InputError, match="neighbour radius"):
        granusph.Simulation(3, particle_spacing=0.02, symmetry_planes=[(1, 0.0), (1, 0.06)])
    sim = granusph.Simulation(3, particle_spacing=0.02, symmetry_planes=[(1, 0.0), (1, -0.1)])
    sim.add_sediment(scenes.block([0.0, 0.0, 0.0], [0.1, 0.1, 0.1], 0.02), sand)
    with pytest.raises(granusph.InputError, match="between them"):
        sim.step()


def test_sediment_crossing_a_symmetry_plane_is_an_error_before_stepping():
    sim = granusph.Simulation(2, particle_spacing=0.02, symmetry_planes=[(0, 0.0)])
    sim.add_sediment(scenes.block([-0.04, 0.0], [0.2, 0.2], 0.02),
                     granusph.DruckerPrager(density=2016, youngs_modulus=20.16e6,
                                            poisson_ratio=0.3, friction_angle=37))
    with pytest.raises(granusph.InputError, match="symmetry plane"):
        sim.step()


@pytest.mark.parametrize("aspect,runout_tol,height_tol", [
    # Targets: runout within 10% of Lube, height within 8%. At dx = d0/20 the runout of
    # a = 1 reads 12% short (the deposit criterion's bias of about one support radius
    # is 0.03 m on a 0.44 m runout), so it is held to 15%; heights to 10%.
    (1.0, 0.15, 0.10),
    (4.0, 0.10, 0.10),
])
def test_quick_plane_strain_columns_against_lube(aspect, runout_tol, height_tol):
    r = validation.run_column_2d(aspect, particle_spacing=0.01)
    assert r["runout_error"] < runout_tol, r
    assert r["height_error"] < height_tol, r
    assert r["diagnostics"]["escaped"] == 0 and r["diagnostics"]["inside_walls"] == 0
    assert r["ended"].startswith("at rest")
    # The flow, sampled every 0.05 s: non-dilatant plastic flow in plane strain keeps the
    # out-of-plane stress at the in-plane mean (Lode parameter 0.5), where the seed's
    # associative plane-strain cone mobilises arcsin(alpha_phi / sqrt(3)) = 34.64 deg,
    # not 37 (measured: 0.5000 and 34.644 deg for both aspects).
    assert r["flow_samples"] >= 5
    assert r["flow_lode_parameter"] == pytest.approx(0.5, abs=0.01)
    alpha = 3 * np.tan(np.radians(37)) / np.sqrt(3 + 4 * np.tan(np.radians(37)) ** 2)
    phi_ps = np.degrees(np.arcsin(alpha / np.sqrt(3)))
    assert r["flow_mobilised_friction"] == pytest.approx(phi_ps, abs=0.2)


def test_quick_flume_impact():
    """phi = 35 deg, dx = 0.02 m, 1.5 s: the sand hits the wall (a positive peak force),
    a static wedge forms against it, and the time integral of the wall forces plus
    gravity equals the sand's momentum change within 5% with the force sampled every
    5 ms, and to round-off (1e-9) with the impulse the steps applied."""
    r = validation.run_flume(35.0, particle_spacing=0.02, duration=1.5)
    assert r["peak_force"] > 0 and 0.3 < r["time_of_peak_s"] < 1.5
    assert r["wedge_particles"] >= 20
    assert r["impulse_error"] < 0.05, r["impulse_error"]
    assert r["impulse_error_exact"] < 1e-9, r["impulse_error_exact"]
    # No sand leaves the domain in 1.5 s. (Wall penetration, where the thin tail of the
    # flow sinks a fraction of dx into the bed, is the stability suite's subject.)
    assert r["diagnostics"]["escaped"] == 0


def test_transition_band_scoring():
    # Between the branches (3.76 .. 4.31 at a = 2.3) the error is zero.
    assert validation.score_runout_2d(2.3, 4.0) == 0.0
    assert validation.score_runout_2d(2.3, 3.0) == pytest.approx((3.76 - 3.0) / 3.76)
    assert validation.score_runout_2d(1.0, 2.2) == pytest.approx(0.0, abs=1e-12)


def test_mass_extent_of_a_block_is_the_mass_quantile():
    """A uniform block of half width 0.4 m against a mirror plane at x = 0: the fraction
    f of its mass lies within f * 0.4 m (to one spacing: the quantile is a particle's
    centre), in 2D and, for a quarter cylinder, within sqrt(f) * r0 (the area grows as
    r^2)."""
    dx = 0.02
    sim = granusph.Simulation(2, particle_spacing=dx, symmetry_planes=[(0, 0.0)])
    sim.add_sediment(scenes.block([0.0, 0.0], [0.4, 0.2], dx), scenes._sand(
        2016.0, 20.16e6, 0.3, 37.0, 0.0, 0.0, "plane_strain"))
    for f in (0.5, 0.9, 0.99):
        assert measure.mass_extent(sim, fraction=f) == pytest.approx(f * 0.4, abs=dx)
    sim3 = scenes.axisymmetric_collapse(aspect=0.5, r0=0.2, particle_spacing=0.02, quarter=True)
    for f in (0.5, 0.9):
        assert measure.mass_extent(sim3, fraction=f) == pytest.approx(np.sqrt(f) * 0.2, abs=0.02)
    with pytest.raises(granusph.ParameterError, match="fraction"):
        measure.mass_extent(sim, fraction=1.0)


def test_position_noise_gives_reproducible_perturbed_starts():
    """``position_noise`` moves each sediment particle by at most that fraction of dx per
    axis, the same way for the same seed and differently for another; 0 is the lattice
    itself. The initial geostatic stress stays that of the lattice. Out of its range it is
    an error that names it. A run from a perturbed start is as deterministic as any
    other."""
    dx = 0.02
    reference = scenes.column_collapse(aspect=1.0, particle_spacing=dx, half=True)
    lattice = reference.positions
    a = scenes.column_collapse(aspect=1.0, particle_spacing=dx, half=True,
                               position_noise=0.05, seed=3)
    b = scenes.column_collapse(aspect=1.0, particle_spacing=dx, half=True,
                               position_noise=0.05, seed=3)
    c = scenes.column_collapse(aspect=1.0, particle_spacing=dx, half=True,
                               position_noise=0.05, seed=4)
    offset = np.abs(a.positions - lattice)
    assert 0.04 * dx < offset.max() <= 0.05 * dx
    # The geostatic stress is the lattice's: computed on the offset points, it would put
    # particles into the neighbouring vertical column and change their depth by dx or more.
    assert np.array_equal(a.cauchy_stress, reference.cauchy_stress)
    assert np.array_equal(a.positions, b.positions) and not np.array_equal(a.positions, c.positions)
    assert np.array_equal(scenes.column_collapse(aspect=1.0, particle_spacing=dx, half=True,
                                                 position_noise=0.0, seed=9).positions, lattice)
    for sim in (a, b):
        sim.run(0.1, progress=False)
    assert np.array_equal(a.positions, b.positions)
    for scene in (scenes.axisymmetric_collapse, scenes.flume_impact):
        ref = scene(particle_spacing=0.04).positions
        moved = scene(particle_spacing=0.04, position_noise=0.1, seed=1).positions - ref
        assert 0.09 * 0.04 < np.abs(moved).max() <= 0.1 * 0.04
    with pytest.raises(granusph.ParameterError, match="position_noise"):
        scenes.column_collapse(position_noise=0.2)


def test_clusters_link_chains_of_close_points():
    """Points closer than the link length belong to one cluster, transitively: a chain of
    points 0.9 apart is one cluster at link 1 and falls apart at link 0.8; compared with
    a brute-force search on random points in 2D and 3D. The main body of a block with
    two grains thrown ahead is the block."""
    chain = np.column_stack([0.9 * np.arange(12), np.zeros(12)])
    assert np.all(measure.clusters(chain, 1.0) == 0)
    assert np.array_equal(measure.clusters(chain, 0.8), np.arange(12))
    rng = np.random.default_rng(7)
    for dim, n, link in ((2, 600, 0.04), (3, 400, 0.1)):
        pts = rng.random((n, dim))
        near = np.linalg.norm(pts[:, None] - pts[None], axis=2) < link
        ref = -np.ones(n, dtype=int)
        for seed in range(n):
            if ref[seed] >= 0:
                continue
            stack, ref[seed] = [seed], ref.max() + 1
            while stack:
                k = stack.pop()
                for j in np.flatnonzero(near[k] & (ref < 0)):
                    ref[j] = ref[seed]
                    stack.append(j)
        got = measure.clusters(pts, link)
        assert ref.max() > 10 and np.array_equal(got, ref)
    dx = 0.02
    sim = granusph.Simulation(2, particle_spacing=dx)
    sand = scenes._sand(2016.0, 20.16e6, 0.3, 37.0, 0.0, 0.0, "plane_strain")
    sim.add_sediment(scenes.block([0.0, 0.0], [0.4, 0.2], dx), sand)
    sim.add_sediment(np.array([[0.6, 0.01], [0.7, 0.01]]), sand)
    body = measure.main_body(sim)
    assert body.sum() == sim.n_sediment - 2 and not body[-2:].any()
    with pytest.raises(granusph.ParameterError, match="link"):
        measure.main_body(sim, link=0.5)


def test_validate_command_writes_results(tmp_path, monkeypatch):
    """`granusph validate` writes the JSON, the Markdown table and the plots."""
    monkeypatch.setattr(validation, "quick_cases", lambda: [
        dict(kind="column_2d", aspect=1.0, particle_spacing=0.04, until=0.3),
        dict(kind="flume", friction_angle=35.0, particle_spacing=0.04, duration=1.2,
             snapshots=(0.1,)),
    ])
    from granusph import cli

    assert cli.main(["validate", "--quick", "--output", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert [d["case"] for d in data] == ["column_2d", "flume"]
    for key in ("particles", "steps", "wall_time_s", "threads", "particle_steps_per_s",
                "runout", "runout_law", "runout_error", "match", "mass_extent_90",
                "mass_extent_99", "mass_extent_99_error", "flow_samples",
                "flow_lode_parameter", "flow_mobilised_friction"):
        assert key in data[0]
    r = data[0]
    assert r["mass_extent_99_error"] == pytest.approx(
        validation.score_runout_2d(r["aspect"], r["mass_extent_99"]))
    assert "| column_2d | 1 | 37 |" in (tmp_path / "results.md").read_text()
    for name in ("runout_height_2d.png", "flume_force.png", "flume_snapshots.png"):
        assert (tmp_path / name).stat().st_size > 5000
    flume = data[1]
    assert len(flume["wedge_particles_series"]) == len(flume["time"])
    assert flume["wedge_particles"] == flume["wedge_particles_series"][-1]
    peak = flume["time"].index(flume["time_of_peak_s"])
    assert flume["wedge_particles_at_peak"] == flume["wedge_particles_series"][peak]
    criteria = json.loads((tmp_path / "criteria.json").read_text())
    assert [c["criterion"] for c in criteria] == ["static wedge grows after the peak",
                                                  "impulse balance (sampled)"]
    assert criteria[0]["value"] == flume["wedge_particles"]
    assert criteria[0]["holds"] == (flume["wedge_particles"] > flume["wedge_particles_at_peak"])
    assert criteria[1]["value"] == flume["impulse_error"]
    assert "What cases.md says must hold" in (tmp_path / "results.md").read_text()


def test_flume_criteria_are_those_of_cases_md():
    """The spread of the peak across friction angles at one spacing, its change with four
    times the particles at one angle, and per run the wedge's growth and the impulse
    balance, each against its target."""
    def run(phi, dx, peak, at_peak=10, end=30, impulse=0.01):
        return dict(case="flume", friction_angle=phi, particle_spacing=dx, slope=45.0,
                    peak_force=peak, wedge_particles_at_peak=at_peak, wedge_particles=end,
                    impulse_error=impulse)

    results = [run(33.0, 0.01, 390.0), run(35.0, 0.01, 400.0), run(44.0, 0.01, 430.0),
               run(35.0, 0.02, 390.0, end=5), run(35.0, 0.005, 350.0, impulse=0.07),
               dict(case="flume", friction_angle=35.0, particle_spacing=0.04, failed="x"),
               run(33.0, 0.02, 0.0, at_peak=0, end=0)]
    rows = validation.flume_criteria(results)
    spread = [r for r in rows if r["criterion"] == "peak force across friction angles"]
    assert len(spread) == 1
    assert spread[0]["value"] == pytest.approx(40.0 / 430.0)
    assert spread[0]["holds"]
    change = {r["runs"]: r for r in rows if r["criterion"].startswith("peak force with")}
    assert len(change) == 2
    assert change["phi = 35, dx = 0.02 -> 0.01 m"]["value"] == pytest.approx(10.0 / 390.0)
    assert change["phi = 35, dx = 0.02 -> 0.01 m"]["holds"]
    assert change["phi = 35, dx = 0.01 -> 0.005 m"]["value"] == pytest.approx(50.0 / 400.0)
    assert not change["phi = 35, dx = 0.01 -> 0.005 m"]["holds"]
    wedge = {r["runs"]: r["holds"] for r in rows if r["criterion"].startswith("static")}
    assert wedge["phi = 35, dx = 0.02 m"] is False and wedge["phi = 33, dx = 0.01 m"] is True
    impulse = {r["runs"]: r["holds"] for r in rows if r["criterion"].startswith("impulse")}
    assert impulse["phi = 35, dx = 0.005 m"] is False and len(impulse) == 6
    # The run that never reached the wall (peak 0) joins no peak-force or wedge criterion.
    assert not any("dx = 0.02 m, slope" in r["runs"] for r in rows)
    assert "phi = 33, dx = 0.02 m" not in wedge
    # The targets are strict: a spread of exactly 10% and a change of exactly 5% fail.
    edge = validation.flume_criteria([run(33.0, 0.02, 90.0), run(35.0, 0.02, 100.0),
                                      run(35.0, 0.01, 105.0)])
    assert [r["holds"] for r in edge if r["criterion"].startswith("peak")] == [False, False]


def test_time_step_ensemble_compares_the_means_of_two_time_steps():
    """The ensemble comparison of two time steps: the members are the seeded runs at
    each CFL number, the same whether run in worker processes or in this one, and the
    change and its standard errors are those of the members' means."""
    spec = dict(aspect=2.0, particle_spacing=0.04, until=0.6, threads=1)
    r = validation.time_step_ensemble(2, processes=2, **spec)
    assert r["members"] == 2 and r["cfls"] == [0.2, 0.1]
    serial = [validation.run_ensemble("column_2d", 2, cfl=c, **spec) for c in (0.2, 0.1)]
    assert r["runs"][0]["steps"] > 0
    assert r["runs"][1]["steps"] > 1.9 * r["runs"][0]["steps"]
    for field in validation.ENSEMBLE_FIELDS:
        a, b = (np.array(s[f"{field}_members"]) for s in serial)
        assert [run[f"{field}_members"] for run in r["runs"]] == [a.tolist(), b.tolist()]
        got = r["change"][field]
        assert got["relative"] == pytest.approx(b.mean() / a.mean() - 1.0, rel=1e-12)
        assert got["standard_error"] == pytest.approx(
            np.sqrt((np.var(a, ddof=1) + np.var(b, ddof=1)) / 2) / a.mean(), rel=1e-12)
        assert got["paired_standard_error"] == pytest.approx(
            np.std(b - a, ddof=1) / np.sqrt(2) / a.mean(), rel=1e-12)
    assert r["change"]["runout"]["standard_error"] > 0
    for cfls in [(0.2, 0.2), (0.2, 0.7), (0.0, 0.1), (0.2,)]:
        with pytest.raises(granusph.ParameterError, match="cfls"):
            validation.time_step_ensemble(2, cfls=cfls)
    with pytest.raises(granusph.ParameterError, match="processes"):
        validation.run_ensemble("column_2d", 2, processes=0, aspect=2.0)


def test_validate_ensemble_reports_means_and_spreads(tmp_path, monkeypatch):
    """`granusph validate --ensemble 3` runs each column three times from starts perturbed
    by up to 1% of dx and reports the mean and the one-run standard deviation of each of them,
    equal to those of three separate runs with the same seeds (also with the members in
    two worker processes, as here); the errors are those of the means; the flume runs
    once."""
    column = dict(kind="column_2d", aspect=2.0, particle_spacing=0.04, until=0.6)
    monkeypatch.setattr(validation, "quick_cases", lambda: [
        column, dict(kind="flume", friction_angle=35.0, particle_spacing=0.04, duration=0.1)])
    from granusph import cli

    assert cli.main(["validate", "--ensemble", "3", "--processes", "2",
                     "--output", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    r = data[0]
    assert r["ensemble"] == 3 and "ensemble" not in data[1]
    spec = {k: v for k, v in column.items() if k != "kind"}
    alone = [validation.run_column_2d(position_noise=validation.ENSEMBLE_NOISE, seed=k, **spec)
             for k in (1, 2, 3)]
    for field in validation.ENSEMBLE_FIELDS:
        values = [a[field] for a in alone]
        assert r[f"{field}_members"] == values
        assert r[field] == pytest.approx(np.mean(values), rel=1e-12)
        assert r[f"{field}_sd"] == pytest.approx(np.std(values, ddof=1), rel=1e-12)
    assert r["runout_sd"] > 0
    assert r["runout_error"] == pytest.approx(validation.score_runout_2d(2.0, r["runout"]))
    assert f"{r['runout']:.3f} ± {r['runout_sd']:.3f}" in (tmp_path / "results.md").read_text()
    with pytest.raises(SystemExit):
        cli.main(["validate", "--ensemble", "0"])
    with pytest.raises(SystemExit):
        cli.main(["validate", "--ensemble", "2", "--processes", "0"])
    with pytest.raises(granusph.ParameterError, match="members"):
        validation.run_ensemble("column_2d", 1, aspect=2.0)


def test_full_suite_runs_table_2_with_the_compression_cone_and_mohr_coulomb():
    cases = [c for c in validation.full_cases() if c["kind"] == "column_3d"]
    for match in (None, "mohr_coulomb"):
        got = sorted((c["aspect"], c["friction_angle"]) for c in cases if c.get("match") == match)
        assert got == sorted(validation.TABLE_2), match


def test_resolution_studies_are_plotted(tmp_path):
    """The resolution studies give the plots of seed Figs. 3 and 15: the deposits of one
    column at several spacings, and the flume force at several spacings; a sweep of one
    match and spacing gives the mass-extent plot."""
    # As in `full_cases`: the base spacing comes from the sweep (no study tag), the
    # other spacings from the study.
    cases = [dict(kind="column_2d", aspect=1.0, particle_spacing=0.02, until=0.2,
                  keep_positions=True),
             dict(kind="column_2d", aspect=1.0, particle_spacing=0.04, until=0.2,
                  study="resolution", keep_positions=True)]
    cases += [dict(kind="flume", friction_angle=35.0, particle_spacing=0.02, duration=0.1),
              dict(kind="flume", friction_angle=35.0, particle_spacing=0.04, duration=0.1,
                   study="resolution")]
    # Three aspect ratios of one match and spacing: the mass-extent plot.
    cases += [dict(kind="column_2d", aspect=a, particle_spacing=0.04, until=0.1,
                   match="plane_strain_psi0", study="fine") for a in (0.5, 1.0, 2.0)]
    results = validation.run_suite(cases, tmp_path, echo=lambda *_: None)
    assert [len(r["positions"]) for r in results[:2]] == [r["particles"] for r in results[:2]]
    for name in ("resolution_2d.png", "flume_resolution.png", "flume_force.png",
                 "mass_extent_2d.png"):
        assert (tmp_path / name).stat().st_size > 5000


def test_a_case_that_stops_unstable_is_rerun_with_options_and_marked(tmp_path, monkeypatch):
    """A run of the suite that stops unstable without options is run again with the
    density floor and the wall contact, and the result and results.md say so with the
    diagnosis; one that had options already is not retried."""
    real = validation.run_flume
    calls = []

    def unstable_without_options(*args, **kw):
        options = {k: kw[k] for k in validation.RERUN_OPTIONS if k in kw}
        calls.append(options)
        if not options:
            raise granusph.InstabilityError("simulation went unstable at step 7, particle 3")
        return real(*args, **kw)

    monkeypatch.setattr(validation, "run_flume", unstable_without_options)
    case = dict(kind="flume", friction_angle=35.0, particle_spacing=0.04, duration=0.05)
    results = validation.run_suite([case], tmp_path, echo=lambda *_: None)
    assert calls == [{}, validation.RERUN_OPTIONS]
    rerun = results[0]["rerun_with_options"]
    assert rerun["options"] == validation.RERUN_OPTIONS
    assert rerun["reason"] == "simulation went unstable at step 7, particle 3"
    md = (tmp_path / "results.md").read_text()
    assert "Rerun with options" in md and "step 7, particle 3" in md
    assert "min_density_ratio=0.25" in md

    tries = []

    def always_unstable(*args, **kw):
        tries.append(kw)
        raise granusph.InstabilityError("unstable anyway")

    monkeypatch.setattr(validation, "run_flume", always_unstable)
    for options in (dict(artificial_viscosity=(0.1, 0.0)), dict(wall_contact=0.5)):
        tries.clear()
        results = validation.run_suite([dict(case, **options)], tmp_path, echo=lambda *_: None)
        assert len(tries) == 1, tries
        assert "unstable anyway" in results[0]["failed"]


def test_a_case_that_fails_is_recorded_and_the_suite_goes_on(tmp_path, monkeypatch):
    """A case that stops unstable also with the rerun's options is recorded as failed,
    the cases after it still run, the results are on disk after every case, and
    `granusph validate` exits with 1."""
    def always_unstable(*args, **kw):
        raise granusph.InstabilityError("simulation went unstable at step 9, particle 4")

    written = []
    real_write = validation._write_results

    def watch(out, results):
        written.append(len(results))
        real_write(out, results)

    monkeypatch.setattr(validation, "run_flume", always_unstable)
    monkeypatch.setattr(validation, "_write_results", watch)
    monkeypatch.setattr(validation, "quick_cases", lambda: [
        dict(kind="flume", friction_angle=35.0, particle_spacing=0.04, duration=0.05),
        dict(kind="column_2d", aspect=1.0, particle_spacing=0.04, until=0.1),
    ])
    from granusph import cli

    assert cli.main(["validate", "--output", str(tmp_path)]) == 1
    assert written == [1, 2]
    data = json.loads((tmp_path / "results.json").read_text())
    assert "step 9, particle 4" in data[0]["failed"] and data[0]["case"] == "flume"
    assert data[1]["case"] == "column_2d" and "failed" not in data[1]
    md = (tmp_path / "results.md").read_text()
    assert "Failed" in md and "step 9, particle 4" in md and "| column_2d |" in md


def test_an_ensemble_member_that_stops_unstable_is_rerun_and_the_ensemble_marked(monkeypatch):
    """Ensemble members go through the suite's rerun: the member that stops unstable is run
    again with RERUN_OPTIONS, and the pooled result names it."""
    real = validation.run_column_2d
    calls = []

    def second_unstable(*args, **kw):
        calls.append((kw["seed"], {k: kw[k] for k in validation.RERUN_OPTIONS if k in kw}))
        if kw.get("seed") == 2 and "wall_contact" not in kw:
            raise granusph.InstabilityError("simulation went unstable at step 5, particle 1")
        return real(*args, **kw)

    monkeypatch.setitem(validation._COLUMN_RUNNERS, "column_2d", second_unstable)
    r = validation.run_ensemble("column_2d", 2, aspect=1.0, particle_spacing=0.04, until=0.1)
    rerun = r["rerun_with_options"]
    assert rerun["options"] == validation.RERUN_OPTIONS
    assert "[2]" in rerun["reason"] and "step 5, particle 1" in rerun["reason"]
    assert calls == [(1, {}), (2, {}), (2, validation.RERUN_OPTIONS)]


def test_an_ensemble_is_scored_at_the_aspect_it_built():
    """a = 1.5 at dx = 0.04 m builds a column 8 spacings high on 5 wide, a = 1.6: the
    ensemble's laws and errors are those of 1.6, as a single run's are."""
    r = validation.run_ensemble("column_2d", 2, aspect=1.5, particle_spacing=0.04, until=0.1)
    assert r["aspect"] == 1.5 and r["aspect_built"] == pytest.approx(1.6)
    assert r["runout_law"] == pytest.approx(float(scenes.lube_2005_runout(1.6)))
    assert r["height_law"] == pytest.approx(float(scenes.lube_2005_height(1.6)))
    assert r["runout_error"] == pytest.approx(validation.score_runout_2d(1.6, r["runout"]))


def test_a_particle_crossing_a_symmetry_plane_is_replaced_by_its_image():
    """Sediment thrown across a mirror plane comes back as the twin from the other side:
    reflected position and velocity, and counted."""
    sim = granusph.Simulation(2, particle_spacing=0.02, gravity=(0.0, 0.0),
                              symmetry_planes=[(0, 0.0)])
    pts = scenes.block([0.0, 0.0], [0.1, 0.1], 0.02)
    sim.add_sediment(pts, granusph.DruckerPrager(density=2016, youngs_modulus=20.16e6,
                                                 poisson_ratio=0.3, friction_angle=37),
                     initial_stress="none")
    v = np.zeros_like(pts)
    v[0] = [-400.0, 0.0]  # particle 0 at x = dx/2 moves 0.024 m: across the plane
    sim.set_velocities(v)
    sim.step(1)
    assert sim.positions[0, 0] > 0.0
    assert sim.velocities[0, 0] > 0.0
    d = sim.diagnostics()
    assert d["plane_reflections"] == 1 and d["escaped"] == 0


def test_axisymmetric_flow_is_not_in_triaxial_compression():
    """The a = 1 quarter cylinder (dx = 0.02 m, compression cone, phi = 37 deg): the
    flowing sand's Lode parameter lies between plane strain (0.5) and triaxial
    compression (1), where the compression cone, exact only at 1, mobilises more than
    phi. Measured: b = 0.64-0.76 and 47-53 deg over the flow (docs/validation.md,
    section 2); held to b in (0.55, 0.9) and above 42 deg."""
    r = validation.run_column_3d(1.0, particle_spacing=0.02, until=0.4)
    assert r["flow_samples"] >= 5
    assert 0.55 < r["flow_lode_parameter"] < 0.9
    assert r["flow_mobilised_friction"] > 42.0


def test_mohr_coulomb_plane_strain_flow_mobilises_phi_at_the_elastic_out_of_plane_stress():
    """The Mohr–Coulomb surface in a 2D collapse (a = 1, dx = 0.02 m, psi = 0): on its
    face the plastic flow has no out-of-plane part, so the out-of-plane strain stays
    elastic and zero and sigma_zz = nu (s1 + s3); with s1 + s3 = -2 p' and s1 - s3 =
    2 p' sin(phi) the Lode parameter is (1 - 2 nu + sin(phi)) / (2 sin(phi)) = 0.832,
    and the mobilised friction is phi. Measured: 0.832 and 37.0 deg."""
    r = validation.run_column_2d(1.0, particle_spacing=0.02, match="mohr_coulomb", until=0.6)
    s, nu = np.sin(np.radians(37.0)), 0.3
    assert r["flow_samples"] >= 5
    assert r["flow_lode_parameter"] == pytest.approx((1 - 2 * nu + s) / (2 * s), abs=0.005)
    assert r["flow_mobilised_friction"] == pytest.approx(37.0, abs=0.05)


def test_column_criteria_are_those_of_cases_md():
    """The median errors over the aspects in each of the seed's ranges against the seed's
    own, and the deposit's change between the two finest of three spacings."""
    def run(a, dx=0.02, runout_error=0.01, height_error=0.05, runout=3.0, case="column_2d"):
        return dict(case=case, aspect=a, aspect_built=a, friction_angle=37.0,
                    match="plane_strain", particle_spacing=dx, runout_error=runout_error,
                    height_error=height_error, runout=runout, height=1.2,
                    mass_extent_90=2.5)

    results = [run(0.5, height_error=0.10), run(1.0, height_error=0.07),
               run(2.0, runout_error=0.0), run(4.0, runout_error=0.03), run(8.0),
               run(8.0, dx=0.01, runout=3.3), run(8.0, dx=0.005, runout=3.366),
               dict(case="column_2d", failed="x")]
    rows = {(r["criterion"], r["runs"].split(",")[-1].strip()): r
            for r in validation.column_criteria(results)}
    runout = rows[("median runout error, column_2d", "every a (5 runs)")]
    assert runout["value"] == pytest.approx(0.01) and runout["holds"]
    linear = rows[("median height error, column_2d", "a <= 1.15 (2 runs)")]
    assert linear["value"] == pytest.approx(0.085) and not linear["holds"]
    nonlinear = rows[("median height error, column_2d", "a > 1.15 (3 runs)")]
    assert nonlinear["value"] == pytest.approx(0.05) and nonlinear["holds"]
    # a = 1.15 belongs to the linear height range only; no runout bar at phi = 30; 3D.
    edge = validation.column_criteria([run(1.15), run(0.5), run(2.0)])
    heights = {r["runs"].split(",")[-1].strip(): r["value"] for r in edge
               if r["criterion"] == "median height error, column_2d"}
    assert heights == {"a <= 1.15 (2 runs)": pytest.approx(0.05)}
    assert not [r for r in validation.column_criteria([dict(run(a), friction_angle=30.0)
                                                       for a in (1.0, 2.0, 4.0)])]
    three = validation.column_criteria([run(a, case="column_3d", runout_error=0.013)
                                        for a in (2.0, 4.0)])
    assert [(r["criterion"], r["holds"]) for r in three] == [
        ("median runout error, column_3d", True), ("median height error, column_3d", True)]
    moved = [r for r in validation.column_criteria(results) if r["criterion"].startswith("runout between")]
    assert len(moved) == 1 and moved[0]["holds"] is None
    assert moved[0]["value"] == pytest.approx(0.02)
    assert "dx = 0.01 -> 0.005 m" in moved[0]["runs"]


def test_the_package_exports_the_validation_suite():
    """`granusph.validation` is reachable from the package, and every name of the
    package's and the suite's `__all__` resolves."""
    assert granusph.validation is validation
    for module in (granusph, validation):
        missing = [name for name in module.__all__ if not hasattr(module, name)]
        assert not missing, (module.__name__, missing)
    assert {"RERUN_OPTIONS", "quick_cases", "full_cases", "column_criteria",
            "flume_criteria"} <= set(validation.__all__)
