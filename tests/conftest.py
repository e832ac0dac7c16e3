"""Shared fixtures of the test suite."""

import numpy as np
import pytest

import granusph


@pytest.fixture
def rng():
    """A seeded generator: every test run sees the same random inputs."""
    return np.random.default_rng(20180527)


@pytest.fixture
def sand():
    """The seed's 2D column-collapse sand (cases.md §1), phi = 37 deg."""
    return granusph.DruckerPrager(
        density=2016.0, youngs_modulus=20.16e6, poisson_ratio=0.3, friction_angle=37.0
    )
