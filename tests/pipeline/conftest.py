import sys
from pathlib import Path

# tests/ is on sys.path (rootdir conftest), so tests/shield/ could shadow the real `shield` package as a
# namespace package: put the repository root first so `import shield` finds /work/main/shield.
_REPO = str(Path(__file__).resolve().parents[2])
if _REPO not in sys.path:
    sys.path.insert(0, _REPO)
if "shield" in sys.modules and getattr(sys.modules["shield"], "__file__", None) is None:
    del sys.modules["shield"]
