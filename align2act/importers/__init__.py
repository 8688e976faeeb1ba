"""Real-log importers: ScenarioNet pickles (Waymo, nuScenes, ...) and CommonRoad XML -> Scenario.

`import_files(source, paths, out_dir)` converts files to `.a2a.npz` (scenario_io); `load_scenarionet`
and `load_commonroad` return Scenario objects. Bad input raises ScenarioImportError (a ValueError)
naming the file and the field; one bad track in a good file is dropped with a warning.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..scenario import Scenario
from ..scenario_io import save_scenario
from .common import ScenarioImportError
from .safe_pickle import UnsafePickleError

SOURCES = ("scenarionet", "commonroad")

__all__ = ["SOURCES", "ScenarioImportError", "UnsafePickleError", "import_files", "load_commonroad",
           "load_scenarionet", "load_source"]


def load_scenarionet(path: str | Path) -> Scenario:
    """One ScenarioNet scenario pickle -> Scenario (read with the restricted unpickler)."""
    from .scenarionet import load_scenarionet as _load
    return _load(path)


def load_commonroad(path: str | Path) -> list[Scenario]:
    """One CommonRoad XML file -> one Scenario per planning problem."""
    from .commonroad import load_commonroad as _load
    return _load(path)


def load_source(source: str, path: str | Path) -> list[Scenario]:
    """The scenarios in one file of the given source format."""
    if source == "scenarionet":
        return [load_scenarionet(path)]
    if source == "commonroad":
        return load_commonroad(path)
    raise ScenarioImportError(f"{path}: unknown source format {source!r} (known: {', '.join(SOURCES)})")


def _safe_name(token: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", token).strip("_") or "scenario"


def import_files(source: str, paths: list[Path], out_dir: Path) -> list[Path]:
    """Convert each file to `<out_dir>/<token>.a2a.npz`; returns the written paths in order."""
    if source not in SOURCES:
        raise ScenarioImportError(f"source: unknown format {source!r} (known: {', '.join(SOURCES)})")
    out_dir = Path(out_dir)
    written: list[Path] = []
    for path in paths:
        for scenario in load_source(source, Path(path)):
            written.append(save_scenario(scenario, out_dir / _safe_name(scenario.token)))
    return written
