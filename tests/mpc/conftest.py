import pytest

from mpc import MPCConfig, make_smoother


@pytest.fixture(scope="module")
def osqp80():
    return make_smoother(MPCConfig())


@pytest.fixture(scope="module")
def osqp16():
    return make_smoother(MPCConfig(dt=0.5))
