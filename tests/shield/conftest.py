import numpy as np
import pytest

from shield import EgoSpec, ShieldConfig


@pytest.fixture
def cfg():
    return ShieldConfig()


@pytest.fixture
def ego():
    return EgoSpec(np.zeros(3), 10.0, 0.0)
