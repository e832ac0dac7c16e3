"""The material model: Hencky hyperelasticity with Drucker–Prager perfect plasticity."""

from __future__ import annotations

from typing import Tuple

import numpy as np

from . import _checks, _core
from .errors import InputError

__all__ = ["DruckerPrager", "DP_MATCHES", "MATCHES"]

#: The Drucker–Prager matches to Mohr–Coulomb, by name (physics.md, "Material").
DP_MATCHES = ("compression_cone", "extension_cone", "plane_strain", "plane_strain_psi0")

#: The seed's match in each dimension (physics.md, "Material"): what ``match=None``
#: resolves to in a scene of that dimension.
_DEFAULT_MATCH = {2: "plane_strain", 3: "compression_cone"}

#: Every accepted ``match``: the cones, and ``"mohr_coulomb"``, the Mohr–Coulomb surface
#: itself (an extension of physics.md; see :class:`DruckerPrager`).
MATCHES = DP_MATCHES + ("mohr_coulomb",)


def _as_stack(name: str, a) -> Tuple[np.ndarray, bool]:
    """``a`` as a C-contiguous float64 ``(N, 3, 3)`` array, and whether it was one tensor."""
    arr = _checks.real_array(name, a)
    if arr.shape == (3, 3):
        return arr.reshape(1, 3, 3), True
    if arr.ndim == 3 and arr.shape[1:] == (3, 3):
        return arr, False
    raise InputError(f"`{name}` must have shape (3, 3) or (N, 3, 3), got {arr.shape}")


class DruckerPrager(_core.DruckerPrager):
    """Hencky hyperelasticity with Drucker–Prager perfect plasticity.

    Yield function ``F = q + alpha_phi p - kappa``, plastic potential
    ``Q = q + alpha_psi p`` (non-associative for ``dilation_angle < friction_angle``),
    stress tension-positive, ``p = tr(tau)/3``, ``q = sqrt(3 J2)``.

    Parameters (keyword-only, SI units, angles in degrees)
    ----------
    density : float
        Reference density ``rho_0`` (kg/m^3), in [1, 1e5].
    youngs_modulus : float
        Young's modulus ``E`` (Pa), in [1, 1e13].
    poisson_ratio : float
        Poisson's ratio ``nu``, in (-1, 0.5).
    friction_angle : float
        Friction angle ``phi`` (degrees), in [0, 90).
    dilation_angle : float, default 0
        Dilation angle ``psi`` (degrees), in [0, friction_angle].
    cohesion : float, default 0
        Cohesion ``c`` (Pa), in [0, 1e10].
    match : str or None, default None
        How the cone is matched to Mohr–Coulomb: ``"compression_cone"``,
        ``"extension_cone"``, ``"plane_strain"`` (associative, the seed's 2D choice) or
        ``"plane_strain_psi0"``. ``None`` takes the seed's choice for the dimension
        the material is used in (physics.md, "Material"): a 2D scene uses
        ``"plane_strain"``, a 3D scene ``"compression_cone"``
        (:meth:`for_dimension`). Outside a scene (the element tests, :meth:`update`,
        ``alpha_phi``) such a material is the 2D one, ``"plane_strain"``, and
        ``match_is_default`` is true. Use ``"compression_cone"`` for triaxial
        calibration against ``6 sin(phi) / (3 - sin(phi))``.
        ``"mohr_coulomb"`` replaces the cone by the Mohr–Coulomb surface itself,
        ``F = (s1 - s3) + (s1 + s3) sin(phi) - 2 c cos(phi)`` on the ordered principal
        stresses with the potential of ``dilation_angle`` (returned onto its faces,
        edges and apex in closed form): it mobilises ``phi`` at every Lode angle, where
        a cone is exact at one only. Not in the seed's method; ``alpha_phi`` and
        ``kappa`` then report the circumscribing compression cone. In 2D it takes the
        per-particle update (the eight-lane plane-strain path knows the cones only).

    Raises
    ------
    ParameterError
        A parameter outside its range; the message names it and the range.
    """

    def __new__(cls, *, density, youngs_modulus, poisson_ratio, friction_angle,
                dilation_angle=0.0, cohesion=0.0, match=None):
        if match is not None and not isinstance(match, str):
            raise InputError(f"`match` must be one of {', '.join(MATCHES)} or None, "
                             f"got {match!r}")
        # The types here, each named on a mismatch; the ranges in the engine.
        self = super().__new__(
            cls, density=_checks.real("density", density, "kg/m^3"),
            youngs_modulus=_checks.real("youngs_modulus", youngs_modulus, "Pa"),
            poisson_ratio=_checks.real("poisson_ratio", poisson_ratio, "-"),
            friction_angle=_checks.real("friction_angle", friction_angle, "degrees"),
            dilation_angle=_checks.real("dilation_angle", dilation_angle, "degrees"),
            cohesion=_checks.real("cohesion", cohesion, "Pa"),
            match=_DEFAULT_MATCH[2] if match is None else match)
        self._match_is_default = match is None
        return self

    def _parameters(self) -> dict:
        """The keywords that rebuild this material."""
        return dict(density=self.density, youngs_modulus=self.youngs_modulus,
                    poisson_ratio=self.poisson_ratio, friction_angle=self.friction_angle,
                    dilation_angle=self.dilation_angle, cohesion=self.cohesion,
                    match=None if self._match_is_default else self.match)

    def __reduce__(self):
        # Pickling and copying rebuild the material from its parameters (the engine's
        # object holds nothing else).
        return (_rebuild, (type(self), self._parameters()))

    def __eq__(self, other):
        if not isinstance(other, DruckerPrager):
            return NotImplemented
        return self._parameters() == other._parameters()

    def __hash__(self):
        return hash(tuple(self._parameters().items()))

    @property
    def match_is_default(self) -> bool:
        """Whether ``match`` was left to the dimension (``match=None``): such a material
        is ``"plane_strain"`` in 2D and outside a scene, ``"compression_cone"`` in a 3D
        scene."""
        return self._match_is_default

    def for_dimension(self, dim: int) -> "DruckerPrager":
        """The material a scene of dimension ``dim`` (2 or 3) uses: itself when its
        ``match`` was given, else a copy with the seed's match for ``dim``
        (``"plane_strain"`` in 2D, ``"compression_cone"`` in 3D)."""
        if dim not in _DEFAULT_MATCH:
            raise InputError(f"`dim` must be 2 or 3, got {dim!r}")
        if not self._match_is_default or self.match == _DEFAULT_MATCH[dim]:
            return self
        return DruckerPrager(density=self.density, youngs_modulus=self.youngs_modulus,
                             poisson_ratio=self.poisson_ratio,
                             friction_angle=self.friction_angle,
                             dilation_angle=self.dilation_angle, cohesion=self.cohesion,
                             match=_DEFAULT_MATCH[dim])

    def update(self, f, be, *, plane_strain: bool = False):
        """One material update: ``(f, be_n) -> (tau, be_{n+1})``.

        Parameters
        ----------
        f : array_like, shape (3, 3) or (N, 3, 3)
            Relative deformation gradients of the step.
        be : array_like, same shape
            Elastic left Cauchy–Green tensors at the start of the step (identity when
            stress-free).
        plane_strain : bool, default False
            Use the closed-form plane-strain path (the third axis must be principal:
            no ``13``/``23`` coupling in ``f`` and ``be``).

        Returns
        -------
        tau, be_new : numpy.ndarray
            Kirchhoff stress (Pa) and the new elastic left Cauchy–Green tensor, of the
            input's shape. Computed in Rust with the GIL released.

        Raises
        ------
        DeformationError
            ``det f <= 0``, a non-finite entry, or ``be`` not positive definite.
        """
        tau, be_new, _ = self.update_with_branch(f, be, plane_strain=plane_strain)
        return tau, be_new

    def update_with_branch(self, f, be, *, plane_strain: bool = False):
        """Like :meth:`update`, also returning the return-map branch of each tensor
        (0 elastic, 1 cone, 2 apex)."""
        f_arr, single = _as_stack("f", f)
        be_arr, single_be = _as_stack("be", be)
        if single != single_be or f_arr.shape != be_arr.shape:
            raise InputError(
                f"`f` and `be` must have the same shape, got {np.shape(f)} and {np.shape(be)}"
            )
        tau, be_new, branch = self._update(f_arr, be_arr, _checks.flag("plane_strain", plane_strain))
        if single:
            return tau[0], be_new[0], int(branch[0])
        return tau, be_new, branch

    def yield_function(self, tau):
        """Yield function ``F = q + alpha_phi p - kappa`` (Pa) of stresses of shape
        (3, 3) or (N, 3, 3); with ``match="mohr_coulomb"`` ``F = (s1 - s3) + (s1 + s3)
        sin(phi) - 2 c cos(phi)`` of the ordered principal stresses. Admissible states
        have ``F <= 0``."""
        arr, single = _as_stack("tau", tau)
        skew = np.abs(arr - arr.transpose(0, 2, 1)).max(initial=0.0)
        if skew > 1e-10 * np.abs(arr).max(initial=0.0):
            raise InputError(f"`tau` must be symmetric (a stress), got a skew part of up to "
                             f"{skew:g} Pa")
        values = self._yield_function(arr)
        return float(values[0]) if single else values

    def elastic_state_from_stress(self, tau, *, plane_strain: bool = False):
        """The elastic left Cauchy–Green tensor whose Hencky stress is ``tau`` (Pa)."""
        arr, single = _as_stack("tau", tau)
        be = self._elastic_state_from_stress(arr, _checks.flag("plane_strain", plane_strain))
        return be[0] if single else be

    @property
    def earth_pressure_at_rest(self) -> float:
        """``K0 = nu / (1 - nu)``, the ratio of horizontal to vertical stress at rest."""
        return self.poisson_ratio / (1.0 - self.poisson_ratio)

    def __repr__(self) -> str:
        return (
            f"DruckerPrager(density={self.density!r}, youngs_modulus={self.youngs_modulus!r}, "
            f"poisson_ratio={self.poisson_ratio!r}, friction_angle={self.friction_angle!r}, "
            f"dilation_angle={self.dilation_angle!r}, cohesion={self.cohesion!r}, "
            f"match={None if self._match_is_default else self.match!r})"
        )


def _rebuild(cls, parameters: dict) -> "DruckerPrager":
    """A material of class ``cls`` from :meth:`DruckerPrager._parameters` (pickling)."""
    return cls(**parameters)
