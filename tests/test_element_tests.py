"""Element tests against the analytic Drucker–Prager and Mohr–Coulomb strengths."""

import matplotlib
import numpy as np
import pytest

import granusph

matplotlib.use("Agg")


def sand(phi, match, cohesion=0.0, psi=0.0):
    return granusph.DruckerPrager(
        density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3,
        friction_angle=phi, dilation_angle=psi, cohesion=cohesion, match=match,
    )


@pytest.mark.parametrize("phi", [30.0, 37.0, 44.0])
@pytest.mark.parametrize("confining", [20e3, 100e3])
def test_triaxial_peak_is_the_compression_cone_strength(phi, confining):
    mat = sand(phi, "compression_cone")
    path = granusph.triaxial_compression(mat, confining_pressure=confining, axial_strain=0.05)
    s = np.sin(np.radians(phi))
    # At failure q/p' = 6 sin(phi) / (3 - sin(phi)): tolerance 1e-9 relative.
    assert path.stress_ratio.max() == pytest.approx(6 * s / (3 - s), rel=1e-9)
    assert path.plastic[-1]
    # The lateral stress is held at the confining pressure throughout.
    np.testing.assert_allclose(path.stress[:, 1, 1], -confining, rtol=1e-9)
    np.testing.assert_allclose(path.stress[:, 2, 2], -confining, rtol=1e-9)
    # Drained compression from p' = sigma_c follows dq/dp' = 3 (to the driver's
    # 1e-10 sigma_c hold on each lateral stress).
    elastic = ~path.plastic
    np.testing.assert_allclose(path.q[elastic], 3 * (path.p[elastic] - confining),
                               rtol=1e-9, atol=1e-8 * confining)


@pytest.mark.parametrize("match", granusph.DP_MATCHES)
def test_triaxial_failure_line_with_cohesion(match):
    mat = sand(35.0, match, cohesion=5e3)
    path = granusph.triaxial_compression(mat, confining_pressure=50e3, axial_strain=0.05)
    # The cone is written in Kirchhoff stress tau = J sigma: at failure
    # J q = alpha_phi J p' + kappa, within 1e-9 of the stress.
    j = np.exp(-path.volumetric_strain[-1])
    assert j * path.q[-1] == pytest.approx(mat.alpha_phi * j * path.p[-1] + mat.kappa, rel=1e-9)
    assert abs(mat.yield_function(j * path.stress[-1])) <= 1e-9 * 50e3


def test_dilation_shows_in_the_volumetric_strain():
    dense = granusph.triaxial_compression(sand(37.0, "compression_cone", psi=10.0),
                                          confining_pressure=100e3, axial_strain=0.05)
    still = granusph.triaxial_compression(sand(37.0, "compression_cone", psi=0.0),
                                          confining_pressure=100e3, axial_strain=0.05)
    # With psi = 0 plastic flow is isochoric: the volume stops changing at failure.
    plastic = still.plastic
    np.testing.assert_allclose(np.diff(still.volumetric_strain[plastic]), 0.0, atol=1e-12)
    # With psi > 0 the sample dilates (volumetric strain decreases, compression-positive),
    # at the rate of the flow rule: plastic log strains dgamma (3/2 s/q + alpha_psi/3 1),
    # so d eps_v / d eps_a = -alpha_psi / (1 - alpha_psi / 3) once the stress stays on
    # the cone (-0.420 here; an associative rule, alpha_phi, would give -3.0). Within
    # 3%: the Kirchhoff stress still grows as the sample dilates at a held Cauchy
    # confining pressure, and the path is one of finite strain (measured -0.412).
    assert dense.plastic.sum() > 50 and still.plastic.sum() > 50
    assert np.all(np.diff(dense.volumetric_strain[dense.plastic]) < 0)
    late = np.nonzero(dense.plastic)[0]
    late = late[len(late) // 2:]
    rate = np.diff(dense.volumetric_strain[late]) / np.diff(dense.axial_strain[late])
    a = dense.material.alpha_psi
    np.testing.assert_allclose(rate, -a / (1 - a / 3), rtol=0.03)


@pytest.mark.parametrize("phi", [25.0, 30.0, 40.0])
def test_simple_shear_mobilises_mohr_coulomb_in_plane_strain(phi):
    mat = sand(phi, "plane_strain_psi0")
    path = granusph.simple_shear(mat, normal_stress=100e3, shear_strain=0.5, increments=500)
    s = path.stress[-1]
    np.testing.assert_allclose(path.stress[:, 1, 1], -100e3, rtol=1e-9)
    # The psi = 0 plane-strain match reproduces Mohr–Coulomb in plane strain: the in-plane
    # maximum shear over the in-plane mean stress is sin(phi), to 1e-9.
    t_max = np.hypot((s[0, 0] - s[1, 1]) / 2, s[0, 1])
    s_mean = -(s[0, 0] + s[1, 1]) / 2
    assert t_max / s_mean == pytest.approx(np.sin(np.radians(phi)), rel=1e-9)
    assert mat.yield_function(s) <= 1e-9 * 100e3


def test_plane_strain_match_without_dilation_mobilises_less_than_phi():
    """The seed's 2D match (the associative plane-strain cone) with its psi = 0: plastic
    plane-strain flow without dilation keeps sigma_zz at the in-plane mean, so the
    mobilised Mohr–Coulomb angle is arcsin(alpha_phi / sqrt(3)), 34.64 deg for phi = 37
    deg (alpha_phi = 0.985), not phi: the 2D columns run on a weaker sand than their
    phi says (docs/validation.md)."""
    mat = sand(37.0, "plane_strain")
    path = granusph.simple_shear(mat, normal_stress=100e3, shear_strain=0.5, increments=500)
    s = path.stress[-1]
    t_max = np.hypot((s[0, 0] - s[1, 1]) / 2, s[0, 1])
    s_mean = -(s[0, 0] + s[1, 1]) / 2
    mobilised = np.degrees(np.arcsin(t_max / s_mean))
    assert mobilised == pytest.approx(np.degrees(np.arcsin(mat.alpha_phi / np.sqrt(3))), rel=1e-6)
    assert mobilised == pytest.approx(34.64, abs=0.01)
    assert s[2, 2] == pytest.approx((s[0, 0] + s[1, 1]) / 2, rel=1e-6)


def test_stress_path_plot(tmp_path):
    path = granusph.triaxial_compression(sand(37.0, "compression_cone"),
                                         confining_pressure=100e3, axial_strain=0.02,
                                         increments=20)
    fig = path.plot()
    out = tmp_path / "path.png"
    fig.savefig(out)
    assert out.stat().st_size > 10_000
    assert fig.axes[0].get_xlabel().startswith("p'")


def test_mohr_coulomb_fails_in_triaxial_compression_where_the_compression_cone_does():
    """On the compression meridian the Mohr–Coulomb surface and the compression cone
    coincide: drained triaxial paths end at the same stress (to 1e-9)."""
    paths = [granusph.triaxial_compression(sand(35.0, m, cohesion=5e3), confining_pressure=50e3,
                                           axial_strain=0.05)
             for m in ("mohr_coulomb", "compression_cone")]
    assert paths[0].plastic.any()
    np.testing.assert_allclose(paths[0].stress[-1], paths[1].stress[-1], rtol=0, atol=1e-9 * 50e3)


@pytest.mark.parametrize("match,expected", [
    # Plane-strain simple shear without dilation: the Mohr–Coulomb surface mobilises phi;
    # the seed's plane-strain cone arcsin(alpha_phi / sqrt(3)) (34.64 deg at 37).
    ("mohr_coulomb", 37.0),
    ("plane_strain", float(np.degrees(np.arcsin(
        3 * np.tan(np.radians(37)) / np.sqrt(3 + 4 * np.tan(np.radians(37)) ** 2) / np.sqrt(3))))),
])
def test_simple_shear_mobilises_the_friction_angle_of_the_surface(match, expected):
    mat = sand(37.0, match)
    path = granusph.simple_shear(mat, normal_stress=50e3, shear_strain=0.3)
    assert path.plastic[-1]
    phi, b = granusph.measure.mobilised_friction(path.stress[-1:])
    assert phi[0] == pytest.approx(expected, abs=1e-3)


@pytest.mark.parametrize("youngs_modulus,confining", [(20.16e6, 10.0), (20.16e6, 1.0),
                                                      (1e9, 500.0)])
def test_element_tests_hold_stresses_far_below_the_stiffness(youngs_modulus, confining):
    """A confining stress 1e-6 of Young's modulus or less is held to the stretch's
    round-off (the driver had given up there: its tolerance, 1e-10 of the stress, lay
    below what a stretch resolved to one unit in the last place can give). The peak is
    still the cone's, and the lateral stress the confining one to 1e-6."""
    mat = granusph.DruckerPrager(density=2016.0, youngs_modulus=youngs_modulus,
                                 poisson_ratio=0.3, friction_angle=37.0,
                                 match="compression_cone")
    path = granusph.triaxial_compression(mat, confining_pressure=confining, axial_strain=0.01)
    s = np.sin(np.radians(37.0))
    assert path.stress_ratio.max() == pytest.approx(6 * s / (3 - s), rel=1e-6)
    np.testing.assert_allclose(path.stress[:, 1, 1], -confining, rtol=1e-6)
    shear = granusph.simple_shear(mat, normal_stress=3 * confining, shear_strain=0.01)
    np.testing.assert_allclose(shear.stress[:, 1, 1], -3 * confining, rtol=1e-6)
    # The sample reaches the surface: a shear strain of 0.01 is far past yield at a
    # stress 1e-6 of the stiffness.
    assert path.plastic[-1] and shear.plastic[-1]
