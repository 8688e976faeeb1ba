import sys
from pathlib import Path

# make the repository root importable when pytest is run without an installed package
_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

import pytest  # noqa: E402

from mpc import MPCConfig, make_smoother  # noqa: E402


@pytest.fixture(scope="module")
def osqp80():
    return make_smoother(MPCConfig())


@pytest.fixture(scope="module")
def osqp16():
    return make_smoother(MPCConfig(dt=0.5))
