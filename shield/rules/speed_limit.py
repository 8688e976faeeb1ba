"""Speed-limit rule: no speed above the lane's limit, no acceleration while at or above it."""

from __future__ import annotations

import numpy as np

from ..types import Level, Violation

RULE = "speed_limit"


def limits_at(points: np.ndarray, centerline: np.ndarray, limits: np.ndarray, window: float = 10.0) -> np.ndarray:
    """Speed limit (K,) at the route vertex nearest each query point (K, 2). The route is sampled densely
    (about 1 m) by the scene builders, so the nearest vertex stands for the lane the point is in.
    Fast paths, same result: one limit everywhere; only the vertices within `window` m of the points' bounding
    box are searched (exact: a point whose nearest cropped vertex is farther than `window` is searched fully)."""
    limits = np.asarray(limits, float)
    if centerline.shape[0] == 0:
        return np.full(points.shape[0], np.nan)
    if points.shape[0] == 0:
        return np.zeros(0)
    if limits.size and (limits == limits[0]).all():
        return np.full(points.shape[0], limits[0])
    lo, hi = points.min(axis=0) - window, points.max(axis=0) + window
    sel = np.nonzero(((centerline >= lo) & (centerline <= hi)).all(axis=1))[0]
    if sel.size == 0:
        sel = np.arange(centerline.shape[0])
    cl = centerline[sel]
    dx = points[:, 0, None] - cl[None, :, 0]
    dy = points[:, 1, None] - cl[None, :, 1]
    d2 = dx * dx + dy * dy
    j = np.argmin(d2, axis=1)
    out = limits[sel[j]]
    far = d2[np.arange(points.shape[0]), j] > window * window
    if far.any() and sel.size < centerline.shape[0]:
        q = points[far]
        dx = q[:, 0, None] - centerline[None, :, 0]
        dy = q[:, 1, None] - centerline[None, :, 1]
        out[far] = limits[np.argmin(dx * dx + dy * dy, axis=1)]
    return out


def speed_limit_rule(times: np.ndarray, speeds: np.ndarray, accels: np.ndarray, limits: np.ndarray,
                     tolerance: float = 0.0, at_limit_band: float = 0.1, accel_tolerance: float = 0.1,
                     v0: float | None = None, slowdown_decel: float = 2.0, slowdown_delay: float = 1.0) -> list:
    """times, speeds, accels, limits: (T,) (limits at each pose; nan = unknown, skipped).
    Over the limit (+tolerance) -> HAZARD 'overspeed' at the worst excess; accelerating (> accel_tolerance)
    while at (within at_limit_band below) or above the limit -> HAZARD 'accel_at_limit' at the first time.
    v0 (the speed now) given: a speed the ego cannot have shed yet is not flagged — the bound is at least
    v0 - slowdown_decel * (t - slowdown_delay) (a limit that drops, or an ego already too fast)."""
    out = []
    known = np.isfinite(limits)
    if not known.any():
        return out
    lim = np.where(known, limits, np.inf)
    bound = lim + tolerance
    if v0 is not None and np.isfinite(v0):
        bound = np.maximum(bound, v0 - slowdown_decel * np.maximum(times - slowdown_delay, 0.0))
    excess = speeds - bound
    if (excess > 0).any():
        i = int(np.argmax(excess))
        out.append(Violation(RULE, Level.HAZARD, float(times[i]), -1, float(speeds[i]), float(bound[i]),
                             "overspeed"))
    bad = (speeds >= lim - at_limit_band) & (accels > accel_tolerance)
    if bad.any():
        i = int(np.argmax(bad))
        out.append(Violation(RULE, Level.HAZARD, float(times[i]), -1, float(accels[i]), float(accel_tolerance),
                             "accel_at_limit"))
    return out
