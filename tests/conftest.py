import os
from pathlib import Path

import pytest
from hypothesis import settings

# "fast" keeps property tests quick on a 2-core machine; "thorough" for longer local runs; "ci" (where the CI
# variable is set) draws the same examples every run, so a red CI is a change's doing, not the draw's (new
# examples are explored in the other profiles, and what they find is pinned with @example).
settings.register_profile("fast", max_examples=60, deadline=None)
settings.register_profile("thorough", max_examples=1000, deadline=None)
settings.register_profile("ci", max_examples=60, deadline=None, derandomize=True, database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "fast"))

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO / ".." / "shared").resolve()


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared data folder not found at {SHARED}")
    return SHARED
