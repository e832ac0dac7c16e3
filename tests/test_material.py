"""The material update against an independent numpy implementation of physics.md."""

import numpy as np
import pytest

import granusph
from granusph import measure

MATCHES = granusph.DP_MATCHES


def reference_coefficients(match, angle_deg, cohesion):
    """(alpha, kappa) from physics.md's table, written out independently."""
    a = np.radians(angle_deg)
    s, c, t = np.sin(a), np.cos(a), np.tan(a)
    if match == "compression_cone":
        return 6 * s / (3 - s), 6 * cohesion * c / (3 - s)
    if match == "extension_cone":
        return 6 * s / (3 + s), 6 * cohesion * c / (3 + s)
    if match == "plane_strain":
        d = np.sqrt(3 + 4 * t * t)
        return 3 * t / d, 3 * cohesion / d
    if match == "plane_strain_psi0":
        return np.sqrt(3) * s, np.sqrt(3) * cohesion * c
    raise AssertionError(match)


def reference_update(params, f, be):
    """physics.md's update: predictor, spectral decomposition, Hencky, closed-form return.
    Returns tau, be and the branch (0 elastic, 1 cone, 2 apex)."""
    E, nu, phi, psi, c, match = params
    K = E / (3 * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    a_phi, kappa = reference_coefficients(match, phi, c)
    a_psi, _ = reference_coefficients(match, psi, 0.0)
    be_tr = f @ be @ f.T
    lam2, n = np.linalg.eigh(0.5 * (be_tr + be_tr.T))
    eps = 0.5 * np.log(lam2)
    ev = eps.sum()
    tau_tr = K * ev + 2 * mu * (eps - ev / 3)
    p = tau_tr.mean()
    s = tau_tr - p
    q = np.sqrt(1.5 * s @ s)
    F = q + a_phi * p - kappa
    if F <= 1e-12 * max(q, abs(p), kappa):
        tau_p, branch = tau_tr, 0
    else:
        dg = F / (3 * mu + K * a_phi * a_psi)
        q_new = q - 3 * mu * dg
        if q_new <= 0:
            tau_p, branch = np.full(3, kappa / a_phi), 2
        else:
            tau_p, branch = (p - K * a_psi * dg) + s * q_new / q, 1
    pm = tau_p.mean()
    eps_e = (tau_p - pm) / (2 * mu) + pm / (3 * K)
    return n @ np.diag(tau_p) @ n.T, n @ np.diag(np.exp(2 * eps_e)) @ n.T, branch


def random_states(material, rng, count, amplitude, plane_strain=False):
    """Random deformation gradients (det > 0) and prior states reached by one update."""
    def draw():
        out = []
        while len(out) < count:
            f = np.eye(3) + amplitude * rng.uniform(-1, 1, (3, 3))
            if plane_strain:
                f[2, :2] = f[:2, 2] = 0.0
                f[2, 2] = 1.0
            if np.linalg.det(f) > 0.05:
                out.append(f)
        return np.array(out)

    f0, f = draw(), draw()
    be0 = np.broadcast_to(np.eye(3), f0.shape)
    _, be = material.update(f0, be0, plane_strain=plane_strain)
    return f, be


@pytest.mark.parametrize("match", MATCHES)
@pytest.mark.parametrize("amplitude", [1e-3, 2e-2, 0.3])
@pytest.mark.parametrize("cohesion", [0.0, 4e3])
def test_update_matches_numpy_reference(rng, match, amplitude, cohesion):
    params = (20.16e6, 0.3, 37.0, 10.0, cohesion, match)
    mat = granusph.DruckerPrager(
        density=2016.0, youngs_modulus=params[0], poisson_ratio=params[1],
        friction_angle=params[2], dilation_angle=params[3], cohesion=cohesion, match=match,
    )
    a_phi, kappa = reference_coefficients(match, 37.0, cohesion)
    assert mat.alpha_phi == pytest.approx(a_phi, rel=1e-14)
    assert mat.kappa == pytest.approx(kappa, rel=1e-14, abs=1e-12)
    assert mat.alpha_psi == pytest.approx(reference_coefficients(match, 10.0, 0)[0], rel=1e-14)

    seen = set()
    for plane_strain in (False, True):
        f, be = random_states(mat, rng, 64, amplitude, plane_strain)
        tau, be_new, branch = mat.update_with_branch(f, be, plane_strain=plane_strain)
        ref = [reference_update(params, f[i], be[i]) for i in range(len(f))]
        tau_ref = np.array([r[0] for r in ref])
        be_ref = np.array([r[1] for r in ref])
        # Relative 1e-10 of the batch's stress scale (a returned apex state is exactly 0).
        scale = np.abs(tau_ref).max() + 1e-6 * params[0]
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-10, atol=1e-10 * scale)
        np.testing.assert_allclose(be_new, be_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(branch, [r[2] for r in ref])
        seen.update(int(b) for b in branch)
    # The parametrisation reaches the returns: the larger amplitudes put states on the
    # cone, the largest (without cohesion) at the apex too.
    if amplitude >= 2e-2:
        assert 1 in seen, seen
    if amplitude == 0.3 and cohesion == 0.0:
        assert 2 in seen, seen


def test_single_tensor_and_stack_agree(sand, rng):
    f, be = random_states(sand, rng, 5, 0.05)
    tau, be_new = sand.update(f, be)
    for i in range(5):
        t1, b1 = sand.update(f[i], be[i])
        assert t1.shape == (3, 3) and b1.shape == (3, 3)
        np.testing.assert_array_equal(t1, tau[i])
        np.testing.assert_array_equal(b1, be_new[i])


def test_update_returns_admissible_states(sand, rng):
    f, be = random_states(sand, rng, 200, 0.2)
    tau, be_new = sand.update(f, be)
    F = sand.yield_function(tau)
    assert np.all(F <= 1e-9 * (np.abs(tau).max(axis=(1, 2)) + 1.0))
    assert np.all(np.linalg.eigvalsh(be_new) > 0)


def test_elastic_steps_are_unchanged_and_geostatic_round_trip(sand):
    sigma = np.diag([-0.4286 * 5e3, -5e3, -0.4286 * 5e3])
    be = sand.elastic_state_from_stress(sigma, plane_strain=True)
    tau, be_new, branch = sand.update_with_branch(np.eye(3), be, plane_strain=True)
    assert branch == 0
    np.testing.assert_allclose(tau, sigma, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(be_new, be)


def test_tension_goes_to_the_apex(sand):
    tau, be_new, branch = sand.update_with_branch(1.02 * np.eye(3), np.eye(3))
    assert branch == 2
    np.testing.assert_array_equal(tau, np.zeros((3, 3)))
    np.testing.assert_allclose(be_new, np.eye(3), atol=1e-15)


def test_derived_constants(sand):
    E, nu = 20.16e6, 0.3
    assert sand.bulk_modulus == pytest.approx(E / (3 * (1 - 2 * nu)))
    assert sand.shear_modulus == pytest.approx(E / (2 * (1 + nu)))
    assert sand.wave_speed == pytest.approx(np.sqrt(E / 2016.0))
    assert sand.match == "plane_strain"
    assert sand.earth_pressure_at_rest == pytest.approx(0.3 / 0.7)
    assert "friction_angle=37.0" in repr(sand)


def on_yield_surface(material, b):
    """A stress on the yield surface at Lode parameter ``b`` (principal stresses
    ``-(1 - x) >= s2 >= -(1 + x)`` kPa, x by bisection on the yield function)."""
    def stress(x):
        s1, s3 = -(1 - x), -(1 + x)
        return np.diag([s1, s3 + b * (s1 - s3), s3])[None] * 1e3
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if material.yield_function(stress(mid))[0] < 0 else (lo, mid)
    return stress(lo)


@pytest.mark.parametrize("match,lode", [
    ("compression_cone", 1.0), ("extension_cone", 0.0), ("plane_strain_psi0", 0.5)])
def test_each_cone_mobilises_the_friction_angle_at_its_lode_parameter(match, lode):
    """A stress on the yield surface (found by bisection on the yield function) at the
    Lode parameter where the cone equals Mohr–Coulomb mobilises phi = 37 deg to 1e-6
    (measure.mobilised_friction); at every other Lode parameter b it mobilises the
    cone's closed form: with s1 = -(1 - x), s3 = -(1 + x), s2 = s3 + b (s1 - s3) on
    the cone q = alpha (-p), sin phi_mob = x = alpha / (2 sqrt(1 - b + b^2) -
    alpha (1 - 2 b) / 3), so the compression cone mobilises more than phi away from
    b = 1 (and near b = 0 holds every compressive state: sin phi_mob >= 1)."""
    sand = granusph.DruckerPrager(density=2016, youngs_modulus=20.16e6, poisson_ratio=0.3,
                                  friction_angle=37, match=match)
    phi, b = measure.mobilised_friction(on_yield_surface(sand, lode))
    assert b[0] == pytest.approx(lode, abs=1e-9)
    assert phi[0] == pytest.approx(37.0, abs=1e-6)
    other = [x for x in (0.0, 0.25, 0.5, 0.75, 1.0) if x != lode]
    a = sand.alpha_phi
    for x in other:
        sin_phi = a / (2 * np.sqrt(1 - x + x * x) - a * (1 - 2 * x) / 3)
        if sin_phi >= 1:
            # The cone reaches past every compressive state at this b (the compression
            # cone near triaxial extension): s1 = 0 still lies inside it.
            assert sand.yield_function(np.diag([0.0, 2 * x - 2, -2.0])[None] * 1e3)[0] < 0
            continue
        phi_mob = measure.mobilised_friction(on_yield_surface(sand, x))[0][0]
        assert phi_mob == pytest.approx(np.degrees(np.arcsin(sin_phi)), abs=1e-6), x
        if match == "compression_cone":
            assert phi_mob > 37.1


def test_mohr_coulomb_mobilises_the_friction_angle_at_every_lode_parameter():
    sand = granusph.DruckerPrager(density=2016, youngs_modulus=20.16e6, poisson_ratio=0.3,
                                  friction_angle=37, match="mohr_coulomb")
    for lode in np.linspace(0.0, 1.0, 11):
        phi, b = measure.mobilised_friction(on_yield_surface(sand, lode))
        assert phi[0] == pytest.approx(37.0, abs=1e-6), lode


def test_mobilised_friction_rejects_a_bad_shape():
    with pytest.raises(granusph.ParameterError, match="stress"):
        measure.mobilised_friction(np.zeros((4, 2, 2)))


def _block_collapse_3d(material, steps=150):
    """A small 3D block on a floor, run ``steps`` steps; returns (positions, warnings)."""
    import warnings

    from granusph import scenes

    dx = 0.05
    sim = granusph.Simulation(3, particle_spacing=dx, threads=1)
    n = scenes.wall_layers(sim.smoothing_length, dx)
    sim.add_wall(scenes.block([-0.4 - n * dx, -0.4 - n * dx, -n * dx], [0.4 + n * dx,
                              0.4 + n * dx, 0.0], dx))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim.add_sediment(scenes.block([-0.1, -0.1, 0.0], [0.1, 0.1, 0.4], dx), material)
    sim.step(steps)
    return sim.positions, caught


def test_default_match_is_the_seeds_choice_for_the_scene_dimension(sand):
    """physics.md, "Material": the associative plane-strain match in 2D and the
    compression cone in 3D are the defaults. A material left at ``match=None`` is the
    plane-strain one on its own and in 2D, and a 3D scene runs it as the compression
    cone, with no warning; an explicit plane-strain match in 3D still warns."""
    assert sand.match_is_default and sand.match == "plane_strain"
    assert "match=None" in repr(sand)
    assert sand.for_dimension(2) is sand
    cone = sand.for_dimension(3)
    assert cone.match == "compression_cone" and not cone.match_is_default
    assert cone.alpha_phi == pytest.approx(6 * np.sin(np.radians(37)) / (3 - np.sin(np.radians(37))))
    explicit = {k: getattr(sand, k) for k in ("density", "youngs_modulus", "poisson_ratio",
                                              "friction_angle", "dilation_angle", "cohesion")}
    plane = granusph.DruckerPrager(**explicit, match="plane_strain")
    assert plane.for_dimension(3) is plane and not plane.match_is_default

    default_run, default_warnings = _block_collapse_3d(sand)
    cone_run, _ = _block_collapse_3d(cone)
    plane_run, plane_warnings = _block_collapse_3d(plane)
    assert not default_warnings
    assert any("plane-strain" in str(w.message) for w in plane_warnings)
    # The same arithmetic as the explicit cone, bit for bit; not that of plane strain.
    np.testing.assert_array_equal(default_run, cone_run)
    assert np.abs(default_run - plane_run).max() > 1e-6


def test_match_must_be_a_name_or_none():
    with pytest.raises(granusph.InputError, match="match"):
        granusph.DruckerPrager(density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3,
                               friction_angle=37.0, match=3)
