"""Material-point drivers for element tests, the way a material is calibrated.

Each driver applies strain increments to one material point, keeps the stress
components the test prescribes constant by a scalar Newton solve on the matching
stretch, and returns the stress path. Stresses here follow soil mechanics: ``p`` and the
confining and normal stresses are compression-positive (Pa); the full Cauchy stress
tensors in :attr:`StressPath.stress` keep the engine's tension-positive convention.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from . import _checks
from .errors import ConvergenceError, DeformationError, InputError, ParameterError
from .material import DruckerPrager

__all__ = ["StressPath", "triaxial_compression", "simple_shear", "plot_stress_path"]


@dataclass(frozen=True)
class StressPath:
    """The stress path of an element test, one entry per increment (initial state first).

    Attributes
    ----------
    test : str
        ``"triaxial_compression"`` or ``"simple_shear"``.
    p : ndarray
        Mean stress, compression-positive (Pa).
    q : ndarray
        Equivalent (deviatoric) stress ``sqrt(3 J2)`` (Pa).
    axial_strain : ndarray
        Logarithmic axial strain, compression-positive (triaxial); the vertical strain
        (simple shear).
    volumetric_strain : ndarray
        Logarithmic volumetric strain ``ln J``, compression-positive.
    shear_strain : ndarray
        Engineering shear strain (simple shear; zeros for triaxial).
    stress : ndarray, shape (N, 3, 3)
        Cauchy stress, tension-positive (Pa).
    plastic : ndarray of bool
        Whether the increment ended on the yield surface.
    """

    test: str
    p: np.ndarray
    q: np.ndarray
    axial_strain: np.ndarray
    volumetric_strain: np.ndarray
    shear_strain: np.ndarray
    stress: np.ndarray
    plastic: np.ndarray
    material: DruckerPrager = field(repr=False)

    @property
    def stress_ratio(self) -> np.ndarray:
        """``q / p``."""
        return self.q / self.p

    def plot(self, ax=None):
        """Plot the path; see :func:`plot_stress_path`."""
        return plot_stress_path(self, ax=ax)


def _invariants(sigma: np.ndarray):
    p = np.trace(sigma) / 3.0
    s = sigma - p * np.eye(3)
    return -p, np.sqrt(1.5 * np.sum(s * s))


def _solve_stretch(residual: Callable[[float], float], guess: float, scale: float) -> float:
    """Newton on one stretch with a finite-difference slope; raises if it fails."""
    x = guess
    for _ in range(60):
        r = residual(x)
        if abs(r) <= 1e-10 * scale:
            return x
        # The difference step: 1e-7 of the stretch, smaller where that would move the
        # stress by more than a tenth of its scale (a low confining pressure, where a
        # step of 1e-7 crosses the cone's apex and the slope is that of the wrong branch).
        h = 1e-7 * x
        rh = residual(x + h)
        while abs(rh - r) > 0.1 * scale and h > 1e-13 * x:
            h *= 0.1
            rh = residual(x + h)
        slope = (rh - r) / h
        if slope == 0.0 or not np.isfinite(slope):
            break
        # Within a few units in the last place of the stretch, no better one exists:
        # the residual's round-off is the material's stiffness times the stretch's
        # resolution, which a stress far below the stiffness (1e-7 of it) cannot beat.
        if abs(r) <= 16.0 * np.finfo(float).eps * abs(slope * x):
            return x
        x -= r / slope
    raise ConvergenceError("the element-test driver could not hold the prescribed stress "
                           "(Newton on the free stretch did not converge in 60 iterations)")


#: The largest final strains the drivers take: a sample compressed to 5% of its height
#: (``ln 20``), sheared by ten times its height.
MAX_AXIAL_STRAIN = 3.0
MAX_SHEAR_STRAIN = 10.0


def _check_material(material):
    if not isinstance(material, DruckerPrager):
        raise InputError(f"`material` must be a granusph.DruckerPrager, got {material!r}")


def _check_driver(name: str, value: float, unit: str, most: float = math.inf):
    _checks.positive(name, value, unit)
    if value > most:
        raise _checks.error(name, value, f"at most {most:g} ({unit})")


def _start(material, sigma0, name: str, value: float, plane_strain: bool = False):
    """The elastic state of the test's starting stress, set by the parameter ``name``."""
    try:
        return material.elastic_state_from_stress(sigma0, plane_strain=plane_strain)
    except InputError as e:
        raise ParameterError(f"invalid parameter `{name}` = {value}: the starting stress is "
                             f"out of the material's elastic range ({e})") from None


#: Most increments a driver takes (each a Newton solve in Python, about 0.1 ms).
MAX_INCREMENTS = 10**6


def _check_increments(increments) -> int:
    return _checks.count("increments", increments, minimum=1, unit="load increments",
                         maximum=MAX_INCREMENTS)


def _held_stress(name: str, value: float, material: DruckerPrager):
    """A state the material update cannot take, met while the driver holds the stress
    ``name``, as an error of that parameter: a stress many times the stiffness leaves
    the elastic stretch at the edge of the floating-point range."""
    return _checks.blamed_on(
        name, value, DeformationError,
        lambda e: f"a stress the material's elastic state can hold through the test (this "
                  f"one is {value / material.youngs_modulus:.3g} times its Young's modulus; "
                  f"the update failed: {e})")


def triaxial_compression(
    material: DruckerPrager,
    *,
    confining_pressure: float,
    axial_strain: float = 0.1,
    increments: int = 200,
) -> StressPath:
    """Drained triaxial compression at constant confining pressure.

    Starts from an isotropic stress ``-confining_pressure * I``, compresses axis 0 by
    logarithmic strain increments ``axial_strain / increments``, and holds the two
    lateral Cauchy stresses at the confining pressure.

    Parameters
    ----------
    material : DruckerPrager
    confining_pressure : float
        Cell pressure (Pa), > 0, compression-positive; one the material update cannot
        hold (many times Young's modulus) is a :class:`ParameterError` naming it.
    axial_strain : float, default 0.1
        Final logarithmic axial strain, in (0, 3].
    increments : int, default 200
        Number of strain increments, in [1, 1e6].

    Returns
    -------
    StressPath
        At failure ``q / p`` tends to ``alpha_phi`` (for example
        ``6 sin(phi) / (3 - sin(phi))`` with the compression cone and ``c = 0``).
    """
    _check_material(material)
    _check_driver("confining_pressure", confining_pressure, "Pa")
    _check_driver("axial_strain", axial_strain, "logarithmic strain", MAX_AXIAL_STRAIN)
    increments = _check_increments(increments)
    sigma_c = float(confining_pressure)
    d_eps = axial_strain / increments

    sigma0 = -sigma_c * np.eye(3)
    be = _start(material, sigma0, "confining_pressure", confining_pressure)
    record = _Recorder()
    record.add(sigma0, 0.0, 0.0, 0.0, False)
    axial_stretch = np.exp(-d_eps)

    with _held_stress("confining_pressure", confining_pressure, material):
        log_j = 0.0
        for n in range(1, increments + 1):

            def trial(r: float):
                f = np.diag([axial_stretch, r, r])
                tau, be_new, branch = material.update_with_branch(f, be)
                j = np.exp(log_j) * axial_stretch * r * r
                return tau / j, be_new, branch, j

            def lateral_residual(r: float) -> float:
                return trial(r)[0][1, 1] + sigma_c

            r = _solve_stretch(lateral_residual, np.exp(material.poisson_ratio * d_eps), sigma_c)
            sigma, be, branch, j = trial(r)
            log_j = np.log(j)
            record.add(sigma, n * d_eps, -log_j, 0.0, branch != 0)
    return record.finish("triaxial_compression", material)


def simple_shear(
    material: DruckerPrager,
    *,
    normal_stress: float,
    shear_strain: float = 0.2,
    increments: int = 200,
) -> StressPath:
    """Simple shear in plane strain at constant normal stress (a direct simple shear test).

    Starts from the at-rest state ``sigma_yy = -normal_stress``,
    ``sigma_xx = sigma_zz = K0 sigma_yy``, shears the x-y plane by engineering shear
    strain increments ``shear_strain / increments`` (displacement along x growing with
    y), keeps the lateral extent fixed, and holds ``sigma_yy`` by the vertical stretch.

    Parameters
    ----------
    material : DruckerPrager
    normal_stress : float
        Vertical stress (Pa), > 0, compression-positive; one the material update cannot
        hold (many times Young's modulus) is a :class:`ParameterError` naming it.
    shear_strain : float, default 0.2
        Final engineering shear strain, in (0, 10].
    increments : int, default 200
        Number of increments, in [1, 1e6].
    """
    _check_material(material)
    _check_driver("normal_stress", normal_stress, "Pa")
    _check_driver("shear_strain", shear_strain, "engineering shear strain", MAX_SHEAR_STRAIN)
    increments = _check_increments(increments)
    sigma_n = float(normal_stress)
    d_gamma = shear_strain / increments
    k0 = material.earth_pressure_at_rest

    sigma0 = -sigma_n * np.diag([k0, 1.0, k0])
    be = _start(material, sigma0, "normal_stress", normal_stress, plane_strain=True)
    record = _Recorder()
    record.add(sigma0, 0.0, 0.0, 0.0, False)

    with _held_stress("normal_stress", normal_stress, material):
        log_j = 0.0
        log_height = 0.0
        for n in range(1, increments + 1):

            def trial(r: float):
                f = np.array([[1.0, d_gamma, 0.0], [0.0, r, 0.0], [0.0, 0.0, 1.0]])
                tau, be_new, branch = material.update_with_branch(f, be, plane_strain=True)
                j = np.exp(log_j) * r
                return tau / j, be_new, branch, j

            def normal_residual(r: float) -> float:
                return trial(r)[0][1, 1] + sigma_n

            r = _solve_stretch(normal_residual, 1.0, sigma_n)
            sigma, be, branch, j = trial(r)
            log_j = np.log(j)
            log_height += np.log(r)
            record.add(sigma, -log_height, -log_j, n * d_gamma, branch != 0)
    return record.finish("simple_shear", material)


class _Recorder:
    def __init__(self):
        self.rows = []

    def add(self, sigma, axial, volumetric, shear, plastic):
        p, q = _invariants(sigma)
        self.rows.append((p, q, axial, volumetric, shear, np.array(sigma), plastic))

    def finish(self, test: str, material: DruckerPrager) -> StressPath:
        cols = list(zip(*self.rows))
        return StressPath(
            test=test,
            p=np.array(cols[0]),
            q=np.array(cols[1]),
            axial_strain=np.array(cols[2]),
            volumetric_strain=np.array(cols[3]),
            shear_strain=np.array(cols[4]),
            stress=np.array(cols[5]),
            plastic=np.array(cols[6], dtype=bool),
            material=material,
        )


def plot_stress_path(path: StressPath, ax=None):
    """Plot ``q`` against ``p`` with the yield line ``q = alpha_phi p + kappa``, and ``q``
    against the axial (or shear) strain.

    Parameters
    ----------
    path : StressPath
    ax : sequence of two matplotlib Axes, optional
        Where to draw; a new figure with two panels when omitted.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not isinstance(path, StressPath):
        raise InputError("`path` must be a StressPath")
    if ax is None:
        # pyplot's own backend choice (Agg where there is no display): the caller's
        # setting is left alone.
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    else:
        fig = ax[0].figure
    mat = path.material
    kpa = 1e-3
    p_line = np.linspace(0.0, path.p.max() * 1.1, 50)
    ax[0].plot(path.p * kpa, path.q * kpa, "o-", ms=2, label="stress path")
    ax[0].plot(p_line * kpa, (mat.alpha_phi * p_line + mat.kappa) * kpa, "k--",
               label=f"yield, {mat.match}")
    ax[0].set_xlabel("p' (kPa, compression positive)")
    ax[0].set_ylabel("q (kPa)")
    ax[0].legend()
    strain = path.shear_strain if path.test == "simple_shear" else path.axial_strain
    ax[1].plot(strain, path.q * kpa)
    ax[1].set_xlabel("shear strain" if path.test == "simple_shear" else "axial strain")
    ax[1].set_ylabel("q (kPa)")
    fig.suptitle(f"{path.test.replace('_', ' ')}: phi = {mat.friction_angle} deg")
    fig.tight_layout()
    return fig
