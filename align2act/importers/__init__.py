"""Real-log importers: ScenarioNet pickles (Waymo, nuScenes, ...), CommonRoad XML and nuPlan log databases
(with nuplan-devkit installed) -> Scenario.

`import_files(source, paths, out_dir)` converts files to `.a2a.npz` (scenario_io); `load_scenarionet`
and `load_commonroad` return Scenario objects, `nuplan_from_paths` yields nuPlan scenarios lazily. Bad input raises
ScenarioImportError (a ValueError)
naming the file and the field; one bad track in a good file is dropped with a warning.
`import_batch` converts many files, going on past the ones that fail, and says which failed and why.
"""

from __future__ import annotations

import re
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from ..scenario import Scenario
from ..scenario_io import save_scenario
from .common import ScenarioImportError
from .safe_pickle import UnsafePickleError

SOURCES = ("scenarionet", "commonroad")

__all__ = ["SOURCES", "BatchReport", "ScenarioImportError", "UnsafePickleError", "import_batch", "import_files",
           "load_commonroad",
           "load_scenarionet", "load_source", "import_nuplan", "nuplan_from_paths"]


def load_scenarionet(path: str | Path) -> Scenario:
    """One ScenarioNet scenario pickle -> Scenario (read with the restricted unpickler)."""
    from .scenarionet import load_scenarionet as _load
    return _load(path)


def load_commonroad(path: str | Path) -> list[Scenario]:
    """One CommonRoad XML file -> one Scenario per planning problem."""
    from .commonroad import load_commonroad as _load
    return _load(path)


def nuplan_from_paths(paths: list[str | Path], map_root: str | Path | None, scenario_types: list[str] | None = None,
                      limit: int | None = None, map_version: str = "nuplan-maps-v1.0"):
    """nuPlan scenarios (lazily) from log databases: `paths` is one data folder (every `.db` in it) or
    `.db` files; `map_root` the nuPlan maps folder. Needs nuplan-devkit (a clear error otherwise)."""
    from .nuplan import nuplan_scenarios

    if not map_root:
        raise ScenarioImportError("nuplan: the maps folder is required (--nuplan-map-root, or $NUPLAN_MAPS_ROOT)")
    paths = [Path(p) for p in paths]
    if not paths:
        raise ScenarioImportError("nuplan: give a data folder or .db files")
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise ScenarioImportError(f"nuplan: not found: {', '.join(missing)}")
    if len(paths) == 1 and paths[0].is_dir():
        data_root, db_files = paths[0], None
    elif all(p.suffix == ".db" and p.is_file() for p in paths):
        data_root, db_files = paths[0].parent, [str(p) for p in paths]
    else:
        raise ScenarioImportError(f"nuplan: expected one data folder or .db files, got {[str(p) for p in paths]}")
    return nuplan_scenarios(str(data_root), str(map_root), db_files, map_version=map_version,
                            scenario_types=scenario_types, limit=limit)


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


@dataclass
class BatchReport:
    """What `import_batch` did: the files written, one line per failed input, every warning raised."""

    written: list[Path] = field(default_factory=list)
    ok: list[Path] = field(default_factory=list)  # inputs that imported
    failed: list[tuple[Path, str]] = field(default_factory=list)  # (input, one-line reason)
    warnings: list[str] = field(default_factory=list)

    @property
    def summary(self) -> str:
        return f"{len(self.ok)} ok, {len(self.failed)} failed"


def import_batch(source: str, paths: list[Path], out_dir: Path, on_unexpected=None) -> BatchReport:
    """`import_files`, going on past the files that fail: each failure is one line in `failed`.

    Expected failures (ScenarioImportError and other ValueErrors, OSError) give their message; an
    unexpected exception is a bug: it is reported the same way, and `on_unexpected(path, text)` gets its
    traceback (the CLI prints it). Warnings (dropped tracks, defaults) are collected, once each."""
    if source not in SOURCES:
        raise ScenarioImportError(f"source: unknown format {source!r} (known: {', '.join(SOURCES)})")
    out_dir = Path(out_dir)
    report = BatchReport()
    for path in map(Path, paths):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                written = [save_scenario(sc, out_dir / _safe_name(sc.token)) for sc in load_source(source, path)]
            except (ValueError, OSError, MemoryError) as exc:
                msg = str(exc) if str(path) in str(exc) else f"{path}: {exc}"
                report.failed.append((path, " ".join(msg.split())))
                written = None
            except Exception as exc:  # noqa: BLE001  (a bug, not bad input: reported, and the batch goes on)
                report.failed.append((path, f"{path}: internal error ({type(exc).__name__}: {exc})"))
                if on_unexpected is not None:
                    on_unexpected(path, traceback.format_exc())
                written = None
        for w in caught:
            text = " ".join(str(w.message).split())
            if text not in report.warnings:
                report.warnings.append(text)
        if written is not None:
            report.ok.append(path)
            report.written.extend(written)
    return report


def import_nuplan(paths: list[str | Path], map_root: str | Path | None, out_dir: Path,
                  scenario_types: list[str] | None = None, limit: int | None = None) -> list[Path]:
    """nuPlan scenarios (see nuplan_from_paths) to `<out_dir>/<token>.a2a.npz`; returns the written paths."""
    out_dir = Path(out_dir)
    return [save_scenario(sc, out_dir / _safe_name(sc.token))
            for sc in nuplan_from_paths(paths, map_root, scenario_types, limit)]
