"""nuPlan's comfort quantities computed on a plan (DESIGN §7).

Follows nuPlan's extractors: accelerations Savitzky-Golay filtered (poly 2, window 8), jerks and yaw
derivatives by Savitzky-Golay differentiation (poly 2 / 3, window 15), each window shortened to the
signal length. Accelerations are taken at the box centre (rear_axle_to_center ahead of the rear axle);
the lateral one includes the centripetal term v * yaw_rate, which is the stricter reading.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from .config import VehicleParameters

LIMITS = {
    "lon_accel": (-4.05, 2.40),
    "lat_accel": 4.89,
    "jerk": 8.37,
    "lon_jerk": 4.13,
    "yaw_accel": 1.93,
    "yaw_rate": 0.95,
}


def _window(n: int, window: int, poly: int) -> int | None:
    w = min(window, n)
    if w % 2 == 0:
        w -= 1  # odd windows are valid for every scipy version
    return w if w > poly else None


def _smooth(x, window, poly, deriv=0, delta=1.0):
    w = _window(len(x), window, poly)
    if w is None:
        return np.gradient(x, delta) if deriv == 1 else (np.gradient(np.gradient(x, delta), delta) if deriv == 2 else x)
    return savgol_filter(x, window_length=w, polyorder=poly, deriv=deriv, delta=delta)


def comfort_check(times: np.ndarray, states: np.ndarray, params: VehicleParameters | None = None) -> dict:
    """times: (T,), states: (T, 6) [x, y, psi, v, a, delta] -> {"comfortable": bool, "<q>": max |value|
    (lon_accel as (min, max)), "<q>_ok": bool} for the six nuPlan comfort quantities."""
    params = params or VehicleParameters()
    t = np.asarray(times, float).reshape(-1)
    s = np.asarray(states, float)
    if s.ndim != 2 or s.shape[1] < 6 or s.shape[0] != t.shape[0]:
        raise ValueError(f"comfort_check: states must be (T, 6) matching times (T,), got {s.shape} and {t.shape}")
    if t.size < 3:
        raise ValueError(f"comfort_check: need at least 3 samples, got {t.size}")
    dt = float(np.mean(np.diff(t)))
    r = params.rear_axle_to_center
    psi = np.unwrap(s[:, 2])
    v, a = s[:, 3], s[:, 4]
    yaw_rate = _smooth(psi, 15, 2, deriv=1, delta=dt)
    yaw_acc = _smooth(psi, 15, 3, deriv=2, delta=dt)
    w = v * np.tan(s[:, 5]) / params.wheelbase  # model yaw rate for the acceleration terms
    wd = np.gradient(w, dt)
    lon = _smooth(a - w * w * r, 8, 2)
    lat = _smooth(v * w + wd * r, 8, 2)
    mag = _smooth(np.hypot(a, v * w), 8, 2)
    jerk = _smooth(mag, 15, 2, deriv=1, delta=dt)
    lon_jerk = _smooth(lon, 15, 2, deriv=1, delta=dt)
    out = {
        "lon_accel": (float(lon.min()), float(lon.max())),
        "lat_accel": float(np.abs(lat).max()),
        "jerk": float(np.abs(jerk).max()),
        "lon_jerk": float(np.abs(lon_jerk).max()),
        "yaw_accel": float(np.abs(yaw_acc).max()),
        "yaw_rate": float(np.abs(yaw_rate).max()),
    }
    lo, hi = LIMITS["lon_accel"]
    out["lon_accel_ok"] = bool(lo < out["lon_accel"][0] and out["lon_accel"][1] < hi)
    for k in ("lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate"):
        out[f"{k}_ok"] = bool(out[k] < LIMITS[k])
    out["comfortable"] = all(out[f"{k}_ok"] for k in LIMITS)
    return out
