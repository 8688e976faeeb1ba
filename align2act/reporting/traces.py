"""Where a job's trace lives: beside its result, OUT/runs/<planner>/<mode>/<scenario>.trace.json, written
atomically before the result itself (so a stored result with --render always has its trace)."""

from __future__ import annotations

import json
from pathlib import Path

from ..atomic import write_atomic


def trace_path(result_path: Path) -> Path:
    return result_path.with_name(result_path.name[: -len(".json")] + ".trace.json")


def write_trace(result_path: Path, trace: dict) -> Path:
    path = trace_path(result_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, json.dumps(trace, separators=(",", ":"), allow_nan=False) + "\n")


def load_trace(result_path: Path) -> dict | None:
    """The trace stored beside a result, None when there is none (a run without --render) or it is unreadable."""
    try:
        trace = json.loads(trace_path(result_path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return trace if isinstance(trace, dict) and "frames" in trace else None
