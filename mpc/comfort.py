"""nuPlan's comfort on a plan (DESIGN §7): the score's own definition (`align2act.core.comfort`), so the
MPC's self-check and the closed-loop metric agree.

The plan's states [x, y, psi, v, a, delta] become the ego-state rows the score reads: rear-axle body-frame
velocity (v, 0), acceleration (a, v * yaw_rate), model yaw rate v tan(delta) / L and its finite-difference
derivative. The lateral acceleration keeps the centripetal term v * yaw_rate of the rear axle (nuPlan's
simulator reports 0 there), so the check is the stricter of the two readings.
"""
from __future__ import annotations

import numpy as np

from align2act.core.comfort import COMFORT_BOUNDS, comfort_signals, within_bounds
from align2act.core.types import EGO_STATE_DIM, EgoIndex

from .config import VehicleParameters

# result key -> the core's signal name
_KEYS = {"lon_accel": "lon_acceleration", "lat_accel": "lat_acceleration", "jerk": "jerk", "lon_jerk": "lon_jerk",
         "yaw_accel": "yaw_acceleration", "yaw_rate": "yaw_rate"}


def plan_ego_states(times: np.ndarray, states: np.ndarray, params: VehicleParameters) -> np.ndarray:
    """Ego states `(T, 11)` (EgoIndex) of plan states `(T, 6)` [x, y, psi, v, a, delta] at `times (T,)`."""
    dt = float(np.mean(np.diff(times)))
    v, a, delta = states[:, 3], states[:, 4], states[:, 5]
    w = v * np.tan(delta) / params.wheelbase
    out = np.zeros((len(states), EGO_STATE_DIM))
    out[:, EgoIndex.X:EgoIndex.HEADING + 1] = states[:, :3]
    out[:, EgoIndex.VELOCITY_X] = v
    out[:, EgoIndex.ACCELERATION_X] = a
    out[:, EgoIndex.ACCELERATION_Y] = v * w
    out[:, EgoIndex.STEERING_ANGLE] = delta
    out[:, EgoIndex.STEERING_RATE] = np.gradient(delta, dt)
    out[:, EgoIndex.ANGULAR_VELOCITY] = w
    out[:, EgoIndex.ANGULAR_ACCELERATION] = np.gradient(w, dt)
    return out


def comfort_check(times: np.ndarray, states: np.ndarray, params: VehicleParameters | None = None) -> dict:
    """times: (T,), states: (T, 6) [x, y, psi, v, a, delta] -> {"comfortable": bool, "<q>": max |value|
    (lon_accel as (min, max)), "<q>_ok": bool} for the six nuPlan comfort quantities."""
    params = params or VehicleParameters()
    t = np.asarray(times, float).reshape(-1)
    s = np.asarray(states, float)
    if s.ndim != 2 or s.shape[1] < 6 or s.shape[0] != t.shape[0]:
        raise ValueError(f"comfort_check: states must be (T, 6) matching times (T,), got {s.shape} and {t.shape}")
    if t.size < 4:
        raise ValueError(f"comfort_check: need at least 4 samples (a cubic fit for the yaw acceleration), got {t.size}")
    signals = comfort_signals(plan_ego_states(t, s, params), t, params)
    lon = signals["lon_acceleration"]
    out: dict = {"lon_accel": (float(lon.min()), float(lon.max()))}
    for key in ("lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate"):
        out[key] = float(np.abs(signals[_KEYS[key]]).max())
    for key, name in _KEYS.items():
        out[f"{key}_ok"] = within_bounds(signals[name], *COMFORT_BOUNDS[name])
    out["comfortable"] = all(out[f"{k}_ok"] for k in _KEYS)
    return out
