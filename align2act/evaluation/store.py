"""Finished results on disk, one JSON file per job under OUT/runs/<planner>/<mode>/<scenario>.json.

Each file is written atomically as its job finishes (align2act.atomic: temp file + rename), so an interrupted
run keeps everything that finished and a failed write never leaves a truncated file in place of a good one.
A re-run with the same OUT skips the jobs whose file is there and was made with the same settings and the
same planner configuration (its fingerprint: `worker.config_fingerprint`).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..atomic import write_atomic
from .jobs import Job, safe_name

FORMAT = 1  # bumped when a row's layout changes: older files are then run again, not misread


class ResultStore:
    def __init__(self, out: str | Path):
        self.root = Path(out) / "runs"

    def path(self, job: Job) -> Path:
        return self.root / safe_name(job.planner) / job.mode / f"{safe_name(job.scenario)}.json"

    def load(self, job: Job, settings: dict, fingerprint: str | None = None) -> dict | None:
        """The stored result of `job` made with `settings` (and, when given, the planner configuration
        `fingerprint`), else None (absent, unreadable, another job's, or made with other settings or another
        configuration: all of these are run again)."""
        try:
            row = json.loads(self.path(job).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(row, dict) or row.get("format") != FORMAT or row.get("settings") != settings:
            return None
        if (row.get("planner"), row.get("scenario"), row.get("mode")) != (job.planner, job.scenario, job.mode):
            return None
        if fingerprint is not None and row.get("planner_config") != fingerprint:
            return None
        return row

    def write(self, job: Job, row: dict) -> Path:
        path = self.path(job)
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_atomic(path, json.dumps(row, allow_nan=False) + "\n")
