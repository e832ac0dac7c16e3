"""The exceptions of granusph.

Every error the engine raises is a :class:`GranusphError`. Bad input is also a
``ValueError`` (so ``except ValueError`` keeps working); an unstable run is also a
``RuntimeError``.
"""

from __future__ import annotations

__all__ = [
    "GranusphError",
    "ParameterError",
    "TimeStepError",
    "DeformationError",
    "InputError",
    "InstabilityError",
    "ConvergenceError",
]


class GranusphError(Exception):
    """Base class of every granusph error."""


class ParameterError(GranusphError, ValueError):
    """A parameter outside its allowed range.

    Attributes ``parameter`` (the name), ``value`` and ``allowed`` (in words) are set
    when the engine raises it.
    """


class TimeStepError(ParameterError):
    """A requested time step above the stable (CFL) limit: ``limit`` holds the limit (s),
    ``cfl`` its CFL number, ``value`` the step asked for (s) and ``parameter`` what set
    it, ``"dt"`` or, where no ``dt`` was given, ``"cfl"``."""


class DeformationError(GranusphError, ValueError):
    """A deformation gradient or elastic state the material cannot take (det <= 0, NaN)."""


class InputError(GranusphError, ValueError):
    """Inconsistent input: wrong array shapes, an empty scene, an unknown option."""


class ConvergenceError(GranusphError, RuntimeError):
    """An iterative driver (the element tests' stress control) did not converge."""


class InstabilityError(GranusphError, RuntimeError):
    """The simulation produced a non-finite value; ``step``, ``particle`` and
    ``quantity`` say where and what."""
