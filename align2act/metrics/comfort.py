"""Comfort as a closed-loop metric: nuPlan's ego_is_comfortable and ego_mean_speed over a simulation history.

The signals, bounds and statistics are the core's (`align2act.core.comfort`), the one definition the MPC's
self-check uses too; re-exported here for the metrics.
"""

from __future__ import annotations

import numpy as np

from ..core.comfort import (  # noqa: F401
    COMFORT_BOUNDS,
    ComfortResult,
    acceleration,
    comfort_from_states,
    comfort_signals,
    jerk,
    percentile_closest_observation,
    phase_unwrap,
    raw_acceleration,
    signal_statistics,
    within_bounds,
    yaw_derivative,
)
from ..types import EgoIndex


def ego_is_comfortable(history, scenario) -> ComfortResult:
    """ego_is_comfortable of a SimulationHistory (its Scenario gives the vehicle)."""
    return comfort_from_states(history.ego_states, history.times, scenario.vehicle)


def ego_mean_speed(ego_states: np.ndarray) -> float:
    """Mean rear-axle speed over the history (nuPlan's ego_mean_speed)."""
    return float(np.mean(np.hypot(ego_states[:, EgoIndex.VELOCITY_X], ego_states[:, EgoIndex.VELOCITY_Y])))
