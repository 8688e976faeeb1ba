"""Speed-limit rule: no speed above the lane's limit, no acceleration while at or above it."""

from __future__ import annotations

import numpy as np

from ..types import Level, Violation

RULE = "speed_limit"


def limits_at(points: np.ndarray, centerline: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Speed limit (K,) at the route vertex nearest each query point (K, 2). The route is sampled densely
    (about 1 m) by the scene builders, so the nearest vertex stands for the lane the point is in."""
    if centerline.shape[0] == 0:
        return np.full(points.shape[0], np.nan)
    dx = points[:, 0, None] - centerline[None, :, 0]
    dy = points[:, 1, None] - centerline[None, :, 1]
    return np.asarray(limits, float)[np.argmin(dx * dx + dy * dy, axis=1)]


def speed_limit_rule(times: np.ndarray, speeds: np.ndarray, accels: np.ndarray, limits: np.ndarray,
                     tolerance: float = 0.0, at_limit_band: float = 0.1, accel_tolerance: float = 0.1) -> list:
    """times, speeds, accels, limits: (T,) (limits at each pose; nan = unknown, skipped).
    Over the limit (+tolerance) -> HAZARD 'overspeed' at the worst excess; accelerating (> accel_tolerance)
    while at (within at_limit_band below) or above the limit -> HAZARD 'accel_at_limit' at the first time."""
    out = []
    known = np.isfinite(limits)
    if not known.any():
        return out
    lim = np.where(known, limits, np.inf)
    excess = speeds - (lim + tolerance)
    if (excess > 0).any():
        i = int(np.argmax(excess))
        out.append(Violation(RULE, Level.HAZARD, float(times[i]), -1, float(speeds[i]), float(lim[i] + tolerance),
                             "overspeed"))
    bad = (speeds >= lim - at_limit_band) & (accels > accel_tolerance)
    if bad.any():
        i = int(np.argmax(bad))
        out.append(Violation(RULE, Level.HAZARD, float(times[i]), -1, float(accels[i]), float(accel_tolerance),
                             "accel_at_limit"))
    return out
