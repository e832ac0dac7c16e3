"""Argument checks shared by the Python layer: each names the parameter and what it
must be, before any work starts."""

from __future__ import annotations

import contextlib
import math
import numbers

import numpy as np

from .errors import InputError, ParameterError

#: The most steps (or other counts) one call takes: far beyond any run, and within the
#: engine's 64-bit counters.
MAX_COUNT = 2**53


def is_real(x) -> bool:
    """A real number: a Python or numpy number, a 0-d numeric array, or any other object
    that converts to a float (``Fraction``, ``Decimal``), but not a bool or a string."""
    if isinstance(x, (bool, np.bool_, str, bytes)):
        return False
    if isinstance(x, np.ndarray):
        return x.ndim == 0 and x.dtype.kind in "iuf"
    if isinstance(x, np.generic):
        return isinstance(x, (np.integer, np.floating))
    if isinstance(x, numbers.Real):
        return True
    return hasattr(type(x), "__float__") and not isinstance(x, numbers.Complex)


def is_finite(x) -> bool:
    """A finite real number (an integer too large for a float is not)."""
    try:
        return is_real(x) and math.isfinite(x)
    except (OverflowError, TypeError, ValueError):
        return False


def count(name: str, n, minimum: int = 0, unit: str = "steps",
          maximum: int = MAX_COUNT) -> int:
    """A whole number in ``[minimum, maximum]``: an integer, or a float with no
    fraction."""
    if not (is_finite(n) and n == int(n) and minimum <= n <= maximum):
        top = "2**53" if maximum == MAX_COUNT else str(maximum)
        raise error(name, n, f"a whole number in [{minimum}, {top}] ({unit})")
    return int(n)


def pair(name: str, value, must: str) -> tuple:
    """The two items of ``value``, or a :class:`ParameterError` naming ``name`` where it
    is not a pair (``must`` says what it must be)."""
    try:
        first, second = value
    except (TypeError, ValueError):
        raise error(name, value, must) from None
    return first, second


def error(name: str, value, must: str) -> ParameterError:
    """A :class:`ParameterError` naming ``name``, with its ``parameter`` and ``value``
    attributes set as the engine's are."""
    e = ParameterError(f"invalid parameter `{name}` = {value!r}: must be {must}")
    e.parameter, e.value, e.allowed = name, value, must
    return e


@contextlib.contextmanager
def blamed_on(name: str, value, caught, must):
    """Re-raises an exception of type ``caught`` met inside as a :class:`ParameterError`
    naming ``name`` (the argument that led to it), with ``must(e)`` saying what the
    argument must be."""
    try:
        yield
    except caught as e:
        raise error(name, value, must(e)) from None


def real(name: str, x, unit: str, *, optional: bool = False):
    """A real number (``None`` too where ``optional``), as a float: the type is checked
    here, the range (finiteness included) by the engine, which names it."""
    if optional and x is None:
        return None
    kind = "None or a number" if optional else "a number"
    if is_real(x):
        try:
            return float(x)
        except OverflowError:
            kind += " within the floating-point range"
        except (TypeError, ValueError):
            pass
    raise error(name, x, f"{kind} ({unit})")


def in_range(name: str, x, must: str, ok) -> float:
    """A finite real number for which ``ok(x)`` holds, as a float: a
    :class:`ParameterError` naming ``name`` and saying what it ``must`` be otherwise (a
    string, ``None`` or a bool included)."""
    if not (is_finite(x) and ok(float(x))):
        raise error(name, x, must)
    return float(x)


def positive(name: str, x, unit: str) -> float:
    """A finite real number above zero, as a float (:func:`in_range`)."""
    return in_range(name, x, f"a finite number > 0 ({unit})", lambda v: v > 0.0)


def flag(name: str, x) -> bool:
    """A bool (Python or numpy)."""
    if not isinstance(x, (bool, np.bool_)):
        raise error(name, x, "True or False")
    return bool(x)


def vector(name: str, v, dim: int, unit: str) -> list:
    """A sequence of ``dim`` finite numbers, as a list of floats: an :class:`InputError`
    for another shape, a :class:`ParameterError` for an entry that is not a finite
    number."""
    try:
        items = list(v)
    except TypeError:
        items = None
    if items is None or len(items) != dim:
        raise InputError(f"`{name}` must be a sequence of {dim} numbers ({unit}), got {v!r}")
    if not all(is_finite(c) for c in items):
        raise error(name, v, f"a sequence of {dim} finite numbers ({unit})")
    return [float(c) for c in items]


def real_array(name: str, a, *, objects: bool = False) -> np.ndarray:
    """``a`` (an array or nested sequences of integers or floats) as a C-contiguous
    float64 array; an :class:`InputError` naming ``name`` for anything else: bools,
    complex numbers, dates, strings, objects, or sequences of uneven lengths. With
    ``objects``, an array of Python objects that are all real numbers (``Fraction``,
    ``Decimal``; :func:`is_real`) is taken too."""
    try:
        raw = np.asarray(a)
    except (TypeError, ValueError) as e:
        raise InputError(f"`{name}` must be an array of real numbers: {e}") from None
    if objects and raw.dtype.kind == "O" and all(is_real(x) for x in raw.ravel()):
        raw = raw.astype(np.float64)
    if raw.dtype.kind not in "iuf":
        raise InputError(
            f"`{name}` must be an array of real numbers (integers or floats), got dtype "
            f"{raw.dtype}")
    return np.ascontiguousarray(raw, dtype=np.float64)
