"""granusph: SPH simulation of dry granular flows.

Smoothed Particle Hydrodynamics in an updated Lagrangian form with finite-strain
Hencky–Drucker–Prager elastoplasticity, after Fávero Neto & Borja (2018). SI units
throughout, angles in degrees, stress tension-positive unless a name says otherwise.
"""

from . import errors, measure, scenes, validation
from ._core import MAX_CFL, MAX_SAFE_CFL, __version__
from .element_tests import StressPath, plot_stress_path, simple_shear, triaxial_compression
from .errors import (
    ConvergenceError,
    DeformationError,
    GranusphError,
    InputError,
    InstabilityError,
    ParameterError,
    TimeStepError,
)
from .material import DP_MATCHES, MATCHES, DruckerPrager
from .simulation import Simulation

__all__ = [
    "__version__",
    "MAX_CFL",
    "MAX_SAFE_CFL",
    "errors",
    "measure",
    "scenes",
    "validation",
    "Simulation",
    "DruckerPrager",
    "DP_MATCHES",
    "MATCHES",
    "StressPath",
    "triaxial_compression",
    "simple_shear",
    "plot_stress_path",
    "GranusphError",
    "ParameterError",
    "TimeStepError",
    "DeformationError",
    "InputError",
    "InstabilityError",
    "ConvergenceError",
]
