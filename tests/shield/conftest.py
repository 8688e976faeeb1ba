import sys
from pathlib import Path

# tests/ is on sys.path (rootdir conftest), so tests/shield/ would shadow the real `shield` package as a
# namespace package: put the repository root first so `import shield` finds /work/main/shield.
_REPO = str(Path(__file__).resolve().parents[2])
if _REPO not in sys.path:
    sys.path.insert(0, _REPO)
if "shield" in sys.modules and getattr(sys.modules["shield"], "__file__", None) is None:
    del sys.modules["shield"]

import numpy as np
import pytest

from shield import EgoSpec, ShieldConfig


@pytest.fixture
def cfg():
    return ShieldConfig()


@pytest.fixture
def ego():
    return EgoSpec(np.zeros(3), 10.0, 0.0)
