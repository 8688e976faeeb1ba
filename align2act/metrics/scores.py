"""Per-scenario CLS / OLS, the ScenarioMetrics record and the aggregate over a set (nuPlan's weighted averages)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# nuPlan's closed-loop aggregation: multipliers, then a weighted average of the rest.
CLS_MULTIPLIERS = ("no_ego_at_fault_collisions", "drivable_area_compliance", "ego_is_making_progress",
                   "driving_direction_compliance")
CLS_WEIGHTS = {"ego_progress_along_expert_route": 5.0, "time_to_collision_within_bound": 5.0,
               "speed_limit_compliance": 4.0, "ego_is_comfortable": 2.0}
OLS_MULTIPLIERS = ("planner_miss_rate_within_bound",)
OLS_WEIGHTS = {"planner_expert_ADE_within_bound": 1.0, "planner_expert_FDE_within_bound": 1.0,
               "planner_expert_AHE_within_bound": 2.0, "planner_expert_FHE_within_bound": 2.0}


def _weighted(terms: dict[str, float], multipliers, weights) -> float:
    missing = [n for n in (*multipliers, *weights) if n not in terms]
    if missing:
        raise ValueError(f"scores: missing terms {missing}")
    product = float(np.prod([terms[n] for n in multipliers]))
    return product * sum(w * terms[n] for n, w in weights.items()) / sum(weights.values())


def cls_score(terms: dict[str, float]) -> float:
    """CLS of one scenario = Π multipliers × (5·progress + 5·TTC + 4·speed limit + 2·comfort) / 16."""
    return _weighted(terms, CLS_MULTIPLIERS, CLS_WEIGHTS)


def ols_score(terms: dict[str, float]) -> float:
    """OLS of one scenario = miss × (ADE + FDE + 2·AHE + 2·FHE) / 6."""
    return _weighted(terms, OLS_MULTIPLIERS, OLS_WEIGHTS)


def _json_ready(value: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(float(value)) else None
    if hasattr(value, "to_dict"):
        return _json_ready(value.to_dict())
    return value


@dataclass
class ScenarioMetrics:
    """The metrics of one simulated scenario.

    terms: the per-term scores that enter the formula (CLS or OLS terms, names as nuPlan's metrics);
    values: what they were computed from (progress in m, min TTC in s, collisions, comfort extrema, ...) and
    the metrics reported but not scored (closed loop: ego_expert_l2_error[_with_yaw], max / mean / p90);
    cls / ols: the scenario's score in [0, 1] (the one of its mode; the other is None).
    """

    scenario_token: str
    scenario_type: str
    planner_name: str
    mode: str
    num_iterations: int
    terms: dict[str, float]
    values: dict[str, Any] = field(default_factory=dict)
    cls: float | None = None
    ols: float | None = None
    planner_failures: int = 0

    @property
    def score_name(self) -> str:
        return "ols" if self.mode == "open_loop" else "cls"

    @property
    def score(self) -> float:
        return float(self.ols if self.mode == "open_loop" else self.cls)

    def to_dict(self) -> dict:
        """JSON-ready (plain types; inf/nan as null)."""
        return _json_ready({
            "scenario_token": self.scenario_token, "scenario_type": self.scenario_type,
            "planner_name": self.planner_name, "mode": self.mode, "num_iterations": self.num_iterations,
            "score_name": self.score_name, "score": self.score, "cls": self.cls, "ols": self.ols,
            "terms": self.terms, "values": self.values, "planner_failures": self.planner_failures,
        })


def _summary(items: list[ScenarioMetrics]) -> dict:
    terms = sorted({t for m in items for t in m.terms})
    return {
        "score": 100.0 * float(np.mean([m.score for m in items])),
        "num_scenarios": len(items),
        "terms": {t: 100.0 * float(np.mean([m.terms[t] for m in items if t in m.terms])) for t in terms},
    }


def aggregate(items: list[ScenarioMetrics]) -> dict:
    """Plain means over scenarios × 100, per mode (CLS for nonreactive/reactive, OLS for open_loop), with
    each term's mean and the same per scenario type. A single-mode set also gets top-level `score`."""
    if not items:
        return {"num_scenarios": 0, "modes": {}}
    modes: dict[str, dict] = {}
    for mode in sorted({m.mode for m in items}):
        group = [m for m in items if m.mode == mode]
        summary = _summary(group)
        summary["score_name"] = group[0].score_name
        summary["per_type"] = {t: _summary([m for m in group if m.scenario_type == t])
                               for t in sorted({m.scenario_type for m in group})}
        summary["planner_failures"] = int(sum(m.planner_failures for m in group))
        modes[mode] = summary
    out: dict = {"num_scenarios": len(items), "modes": modes}
    if len(modes) == 1:
        only = next(iter(modes.values()))
        out["score_name"], out["score"] = only["score_name"], only["score"]
    return out
