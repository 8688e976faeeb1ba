"""ego_expert_l2_error and ego_expert_l2_error_with_yaw: how far the closed-loop ego drove from the expert.

The definition of nuPlan's `EgoExpertL2ErrorStatistics` / `EgoExpertL2ErrorWithYawStatistics` (metrics
`ego_expert_L2_error`, `ego_expert_l2_error_with_yaw` of its `common_metrics` set), reproduced on arrays:
1. compared: box-centre poses (rear axle moved `rear_axle_to_center` forward along the heading) of the ego's
   simulated states, iterations 0 .. S-1, and of the expert's logged states, paired by index from the
   scenario's first iteration. The expert may have one state more than the ego (nuPlan's history records
   N-1 ego states of a scenario of N iterations, the expert has N): its last one is then not compared;
2. per step k: e_k = |c_ego,k - c_expert,k| (m, the 2-D distance of the centres); with yaw,
   e_k += w * |wrap(h_ego,k - h_expert,k)| with w = `heading_diff_weight` (2.5 in nuPlan's config; the sum of
   metres and weighted radians has no unit);
3. discounted: e_k * gamma**k, gamma = `discount_factor` (1 in nuPlan's configs: no discounting);
4. reported: the maximum, the mean and the 90th percentile (the closest observation, nuPlan's numpy < 2.1
   rule) of e_0 .. e_{S-1}.
Neither metric has a score: nuPlan's metric_score is None for both, so its weighted-average aggregator skips
them and they are not part of the CLS (nor, here, of `cls_score`). nuPlan computes them in its default
metric set; its closed-loop and open-loop challenge metric sets leave `common_metrics` commented out.

Our simulator's history holds all N states (the state after the last step as well): `evaluate` compares
N ego states with the N expert states of the same iterations, one step more than nuPlan's loop scores.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.comfort import percentile_closest_observation
from ..core.frames import wrap_angle
from ..core.geometry import rear_axle_to_center
from ..vehicle import PACIFICA, VehicleParameters

DISCOUNT_FACTOR = 1.0  # nuPlan's ego_expert_l2_error*_statistics.yaml
HEADING_DIFF_WEIGHT = 2.5
L2_ERROR = "ego_expert_l2_error"
L2_ERROR_WITH_YAW = "ego_expert_l2_error_with_yaw"


@dataclass
class ExpertL2Result:
    """errors: e_k per compared step `(S,)`; max / mean / p90 of them (nuPlan's MAX, MEAN, P90)."""

    max: float
    mean: float
    p90: float
    errors: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def to_dict(self) -> dict[str, float]:
        return {"max": self.max, "mean": self.mean, "p90": self.p90}


def _poses(name: str, poses, columns: int) -> np.ndarray:
    a = np.asarray(poses, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] < columns:
        raise ValueError(f"{name}: expected shape (S, >={columns}), got {a.shape}")
    if not np.all(np.isfinite(a[:, :columns])):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a[:, :columns]))[0])
        raise ValueError(f"{name}: non-finite value at index {bad}")
    return a


def expert_l2_errors(ego_centers: np.ndarray, expert_centers: np.ndarray, discount_factor: float = DISCOUNT_FACTOR,
                     heading_diff_weight: float = 0.0) -> np.ndarray:
    """e_k `(S,)` of box-centre poses: the ego's `(S, 2 or 3)` against the expert's `(S or S + 1, 2 or 3)`
    (x, y[, heading]; headings needed when `heading_diff_weight` is not 0), see the module doc."""
    columns = 3 if heading_diff_weight != 0 else 2
    ego = _poses("ego_centers", ego_centers, columns)
    expert = _poses("expert_centers", expert_centers, columns)
    s = len(ego)
    if s == 0:
        raise ValueError("ego_centers: needs at least one state, got none")
    if len(expert) not in (s, s + 1):
        raise ValueError(f"expert_centers: expected {s} or {s + 1} states for {s} ego states, got {len(expert)}")
    if not (np.isfinite(discount_factor) and discount_factor > 0):
        raise ValueError(f"discount_factor: expected a finite number > 0, got {discount_factor}")
    if not (np.isfinite(heading_diff_weight) and heading_diff_weight >= 0):
        raise ValueError(f"heading_diff_weight: expected a finite number >= 0, got {heading_diff_weight}")
    expert = expert[:s]
    errors = np.hypot(ego[:, 0] - expert[:, 0], ego[:, 1] - expert[:, 1])
    if heading_diff_weight != 0:
        errors = errors + heading_diff_weight * np.abs(wrap_angle(ego[:, 2] - expert[:, 2]))
    if discount_factor != 1:
        errors = errors * np.power(discount_factor, np.arange(s))
    return errors


def _result(errors: np.ndarray) -> ExpertL2Result:
    return ExpertL2Result(float(np.max(errors)), float(np.mean(errors)),
                          percentile_closest_observation(errors, 90), errors)


def _centers(name: str, states, vehicle: VehicleParameters) -> np.ndarray:
    return rear_axle_to_center(_poses(name, states, 3)[:, :3], vehicle.rear_axle_to_center)


def ego_expert_l2_error(ego_states: np.ndarray, expert_states: np.ndarray, vehicle: VehicleParameters = PACIFICA,
                        discount_factor: float = DISCOUNT_FACTOR) -> ExpertL2Result:
    """nuPlan's ego_expert_L2_error of rear-axle states (x, y, heading, ...): the ego's `(S, >=3)` against the
    expert's `(S or S + 1, >=3)`."""
    return _result(expert_l2_errors(_centers("ego_states", ego_states, vehicle),
                                    _centers("expert_states", expert_states, vehicle), discount_factor))


def ego_expert_l2_error_with_yaw(ego_states: np.ndarray, expert_states: np.ndarray,
                                 vehicle: VehicleParameters = PACIFICA, discount_factor: float = DISCOUNT_FACTOR,
                                 heading_diff_weight: float = HEADING_DIFF_WEIGHT) -> ExpertL2Result:
    """nuPlan's ego_expert_l2_error_with_yaw of rear-axle states, as `ego_expert_l2_error` plus
    `heading_diff_weight` x |heading error| (rad) per step."""
    return _result(expert_l2_errors(_centers("ego_states", ego_states, vehicle),
                                    _centers("expert_states", expert_states, vehicle), discount_factor,
                                    heading_diff_weight))


def ego_expert_l2_metrics(history, scenario) -> dict[str, ExpertL2Result | None]:
    """Both metrics of a SimulationHistory against its scenario's expert over the simulated frames; None for
    each where the scenario has no logged expert there."""
    lo, hi = scenario.start_index, scenario.start_index + len(history.times)
    if not scenario.logs_expert(lo, hi):
        return {L2_ERROR: None, L2_ERROR_WITH_YAW: None}
    expert = scenario.ego_states[lo:hi]
    return {L2_ERROR: ego_expert_l2_error(history.ego_states, expert, scenario.vehicle),
            L2_ERROR_WITH_YAW: ego_expert_l2_error_with_yaw(history.ego_states, expert, scenario.vehicle)}
