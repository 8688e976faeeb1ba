"""The unit of work of an evaluation: one planner spec on one scenario in one mode."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Job:
    planner: str  # NAME or NAME:CONFIG, as on the command line
    scenario: str  # a scenario id or a `.a2a.npz` path
    mode: str  # nonreactive | reactive | open_loop

    @property
    def key(self) -> str:
        return f"{self.planner}|{self.mode}|{self.scenario}"


def build_jobs(planners: list[str], scenarios: list[str], modes: list[str]) -> list[Job]:
    """Every (planner, scenario, mode), scenario-major: the first results of a run then cover every planner
    and mode, so the progress bar's ETA is representative early and an interrupted run keeps comparable rows."""
    return [Job(p, s, m) for s in dict.fromkeys(scenarios) for p in dict.fromkeys(planners)
            for m in dict.fromkeys(modes)]


def safe_name(text: str, limit: int = 80) -> str:
    """A file name for any id or spec: its readable tail (`builtin_starting_left_turn_3`) and a hash of the
    whole text, so that two ids that read alike after the clean-up never share a file."""
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[-limit:].lstrip("._-") or "x"
    return f"{slug}-{hashlib.sha1(text.encode('utf-8')).hexdigest()[:8]}"
