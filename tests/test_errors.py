"""Bad input raises a clear error naming the parameter and its range, before any work."""

import numpy as np
import pytest

import granusph
from granusph import DeformationError, InputError, ParameterError

GOOD = dict(density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3, friction_angle=37.0)

BAD = [
    ("density", 0.0, "in [1, 1e5]"),
    ("density", -5.0, "in [1, 1e5]"),
    ("density", float("nan"), "in [1, 1e5]"),
    ("youngs_modulus", 0.0, "in [1, 1e13]"),
    ("youngs_modulus", float("inf"), "in [1, 1e13]"),
    ("poisson_ratio", 0.5, "(-1, 0.5)"),
    ("poisson_ratio", -1.0, "(-1, 0.5)"),
    ("friction_angle", 90.0, "[0, 90)"),
    ("friction_angle", -1.0, "[0, 90)"),
    ("dilation_angle", 38.0, "[0, friction_angle]"),
    ("dilation_angle", -2.0, "[0, friction_angle]"),
    ("cohesion", -1.0, "in [0, 1e10]"),
]


@pytest.mark.parametrize("name,value,allowed", BAD)
def test_bad_parameter_names_itself_and_its_range(name, value, allowed):
    with pytest.raises(ParameterError) as info:
        granusph.DruckerPrager(**{**GOOD, name: value})
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, granusph.GranusphError)
    assert err.parameter == name
    assert f"`{name}`" in str(err) and allowed in str(err)


def test_unknown_match_is_an_input_error():
    with pytest.raises(InputError, match="compression_cone"):
        granusph.DruckerPrager(**GOOD, match="circumscribed")


def test_parameters_are_keyword_only():
    with pytest.raises(TypeError):
        granusph.DruckerPrager(2016.0, 20.16e6, 0.3, 37.0)


@pytest.mark.parametrize(
    "f",
    [
        np.diag([-1.0, 1.0, 1.0]),  # det < 0
        np.zeros((3, 3)),  # det = 0
        np.where(np.eye(3) > 0, np.nan, 0.0),  # non-finite
    ],
)
def test_bad_deformation_gradient_is_an_error_not_nan(sand, f):
    with pytest.raises(DeformationError):
        sand.update(f, np.eye(3))


def test_bad_deformation_in_a_stack_names_its_entry(sand):
    f = np.repeat(np.eye(3)[None], 4, axis=0)
    f[2, 0, 0] = -1.0
    with pytest.raises(DeformationError, match="entry 2"):
        sand.update(f, np.repeat(np.eye(3)[None], 4, axis=0))


def test_be_must_be_positive_definite(sand):
    with pytest.raises(DeformationError, match="positive definite"):
        sand.update(np.eye(3), -np.eye(3))


def test_plane_strain_rejects_out_of_plane_coupling(sand):
    f = np.eye(3)
    f[0, 2] = 0.1
    with pytest.raises(DeformationError, match="plane strain"):
        sand.update(f, np.eye(3), plane_strain=True)


@pytest.mark.parametrize("shape", [(3,), (2, 2), (4, 3, 2), (2, 3, 3, 3)])
def test_wrong_shapes_are_named(sand, shape):
    with pytest.raises(InputError, match="`f`"):
        sand.update(np.ones(shape), np.eye(3))


def test_mismatched_batches(sand):
    with pytest.raises(InputError, match="same shape"):
        sand.update(np.repeat(np.eye(3)[None], 2, 0), np.repeat(np.eye(3)[None], 3, 0))


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(confining_pressure=0.0), "confining_pressure"),
        (dict(confining_pressure=-1e3), "confining_pressure"),
        (dict(confining_pressure=1e5, axial_strain=0.0), "axial_strain"),
        (dict(confining_pressure=1e5, increments=0), "increments"),
    ],
)
def test_driver_parameters_are_checked(sand, kwargs, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        granusph.triaxial_compression(sand, **kwargs)
