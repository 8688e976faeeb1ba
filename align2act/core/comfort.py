"""Comfort: six bounds on Savitzky–Golay-filtered signals, computed as nuPlan's state extractors do.

nuPlan's recipe (`nuplan/planning/metrics/utils/state_extractors.py`), restated:
- acceleration: the raw signal — `x`/`y` of the acceleration at the box centre, or the magnitude of the
  rear-axle acceleration — smoothed by a Savitzky–Golay filter (order 2, window min(8, n)), rounded to 8 decimals;
- jerk: the first derivative of that smoothed acceleration (S-G order 2, window min(15, n)), rounded;
- yaw rate / yaw acceleration: first / second derivative (S-G order 2 / 3, window min(5, n)) of the
  phase-unwrapped rear-axle heading, rounded;
- derivatives use the mean time step; a signal is within bounds when every value is strictly inside.
The centre acceleration follows nuPlan's `get_acceleration_shifted` literally: a_centre = a_rear +
d·(ω² + α) applied to the displacement vector (d, 0), i.e. only the x component changes.

The one definition of comfort: the closed-loop score (`align2act.metrics`) and the MPC's self-check
(`mpc.comfort_check`) both call `comfort_signals` / `comfort_from_states`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from .types import EgoIndex
from .vehicle import PACIFICA, VehicleParameters

# nuPlan's default comfort thresholds (closed-loop metric config).
COMFORT_BOUNDS: dict[str, tuple[float, float]] = {
    "lon_acceleration": (-4.05, 2.40),
    "lat_acceleration": (-4.89, 4.89),
    "jerk": (-8.37, 8.37),
    "lon_jerk": (-4.13, 4.13),
    "yaw_acceleration": (-1.93, 1.93),
    "yaw_rate": (-0.95, 0.95),
}

_DECIMALS = 8


def phase_unwrap(headings: np.ndarray) -> np.ndarray:
    """Headings shifted by multiples of 2π so that successive differences are within π (nuPlan's rounding rule)."""
    headings = np.asarray(headings, dtype=np.float64)
    adjustments = np.zeros_like(headings)
    adjustments[1:] = np.cumsum(np.round(np.diff(headings) / (2.0 * np.pi)))
    return headings - 2.0 * np.pi * adjustments


def _savgol(y: np.ndarray, window: int, order: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    window = min(window, len(y))
    if order >= window:
        raise ValueError(f"comfort: needs more than {order} samples for a Savitzky-Golay fit of order {order}, "
                         f"got {len(y)}")
    return savgol_filter(y, window_length=window, polyorder=order, deriv=deriv, delta=delta)


def _mean_step(times: np.ndarray) -> float:
    dt = np.diff(times)
    if not np.all(dt > 0):
        i = int(np.argmax(~(dt > 0)))
        raise ValueError(f"comfort: times must be strictly increasing, but [{i}]={times[i]!r} then "
                         f"[{i + 1}]={times[i + 1]!r}")
    return float(dt.mean())


def raw_acceleration(ego_states: np.ndarray, coordinate: str, vehicle: VehicleParameters = PACIFICA) -> np.ndarray:
    """Unfiltered acceleration `(S,)`: "x" / "y" at the box centre (body frame) or "magnitude" at the rear axle."""
    ax = ego_states[:, EgoIndex.ACCELERATION_X]
    ay = ego_states[:, EgoIndex.ACCELERATION_Y]
    if coordinate == "magnitude":
        return np.hypot(ax, ay)
    w = ego_states[:, EgoIndex.ANGULAR_VELOCITY]
    alpha = ego_states[:, EgoIndex.ANGULAR_ACCELERATION]
    d = vehicle.rear_axle_to_center
    if coordinate == "x":
        return ax + d * w**2 + d * alpha
    if coordinate == "y":
        return ay.copy()
    raise ValueError(f"comfort: acceleration coordinate must be x, y or magnitude, got {coordinate!r}")


def acceleration(ego_states: np.ndarray, coordinate: str, vehicle: VehicleParameters = PACIFICA,
                 window: int = 8, order: int = 2) -> np.ndarray:
    """Filtered acceleration `(S,)` (nuPlan's extract_ego_acceleration)."""
    a = _savgol(raw_acceleration(ego_states, coordinate, vehicle), window, order)
    return np.round(a, _DECIMALS)


def jerk(ego_states: np.ndarray, times: np.ndarray, coordinate: str, vehicle: VehicleParameters = PACIFICA,
         window: int = 15, order: int = 2) -> np.ndarray:
    """Jerk `(S,)`: derivative of the filtered acceleration (nuPlan's extract_ego_jerk)."""
    a = acceleration(ego_states, coordinate, vehicle)
    return np.round(_savgol(a, window, order, deriv=1, delta=_mean_step(times)), _DECIMALS)


def yaw_derivative(ego_states: np.ndarray, times: np.ndarray, deriv: int = 1, order: int = 2,
                   window: int = 5) -> np.ndarray:
    """Yaw rate (deriv 1, order 2) or yaw acceleration (deriv 2, order 3) `(S,)` (nuPlan's extract_ego_yaw_rate;
    its window stays at the filter's default of 5)."""
    heading = phase_unwrap(ego_states[:, EgoIndex.HEADING])
    return np.round(_savgol(heading, window, order, deriv=deriv, delta=_mean_step(times)), _DECIMALS)


def comfort_signals(ego_states: np.ndarray, times: np.ndarray,
                    vehicle: VehicleParameters = PACIFICA) -> dict[str, np.ndarray]:
    """The six comfort signals `(S,)` each, plus the acceleration magnitude, keyed as COMFORT_BOUNDS."""
    return {
        "lon_acceleration": acceleration(ego_states, "x", vehicle),
        "lat_acceleration": acceleration(ego_states, "y", vehicle),
        "jerk": jerk(ego_states, times, "magnitude", vehicle),
        "lon_jerk": jerk(ego_states, times, "x", vehicle),
        "yaw_acceleration": yaw_derivative(ego_states, times, deriv=2, order=3),
        "yaw_rate": yaw_derivative(ego_states, times, deriv=1, order=2),
        "acceleration": acceleration(ego_states, "magnitude", vehicle),
    }


def within_bounds(values: np.ndarray, low: float, high: float) -> bool:
    """Every value strictly inside (low, high), as nuPlan's WithinBoundMetricBase."""
    return bool(np.all((values > low) & (values < high)))


def percentile_closest_observation(values: np.ndarray, q: float) -> float:
    """The q-th percentile as the order statistic numpy < 2.1 returned for method="closest_observation",
    which nuPlan used when it recorded its expected values (numpy 2.1 changed the tie rule, e.g. the 90th
    percentile of 5 samples moved from the 5th to the 4th value). Ignores NaNs."""
    v = np.sort(np.asarray(values, dtype=np.float64)[~np.isnan(values)])
    if len(v) == 0:
        return float("nan")
    index = len(v) * q / 100.0 - 1.5  # 0-based, as numpy 1.22-2.0 computed it
    below = np.floor(index)
    k = below if (index == below and below % 2 == 0) else below + 1
    return float(v[int(np.clip(k, 0, len(v) - 1))])


def signal_statistics(values: np.ndarray) -> dict[str, float]:
    """MAX, MIN, MEAN, P90 (closest observation) of a time series, as nuPlan reports them."""
    return {"max": float(np.nanmax(values)), "min": float(np.nanmin(values)), "mean": float(np.nanmean(values)),
            "p90": percentile_closest_observation(values, 90)}


@dataclass
class ComfortResult:
    """score: 1.0 when all six bounds hold else 0.0; within: bound name -> bool; statistics: name -> stats."""

    score: float
    within: dict[str, bool]
    statistics: dict[str, dict[str, float]] = field(default_factory=dict)
    signals: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


def comfort_from_states(ego_states: np.ndarray, times: np.ndarray, vehicle: VehicleParameters = PACIFICA,
                        bounds: dict[str, tuple[float, float]] | None = None) -> ComfortResult:
    """ego_is_comfortable over ego states `(S, 11)` at `times (S,)` (s)."""
    bounds = COMFORT_BOUNDS if bounds is None else bounds
    ego_states = np.asarray(ego_states, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    if len(ego_states) != len(times):
        raise ValueError(f"comfort: {len(ego_states)} ego states but {len(times)} times")
    signals = comfort_signals(ego_states, times, vehicle)
    within = {name: within_bounds(signals[name], lo, hi) for name, (lo, hi) in bounds.items()}
    stats = {name: signal_statistics(v) for name, v in signals.items()}
    return ComfortResult(float(all(within.values())), within, stats, signals)
