"""Kinematic sanity: well-formed, finite, reachable from the current state, within the MPC's bounds."""

from __future__ import annotations

import math

import numpy as np

from align2act.core.jit import jit

from ..motion import Motion, derive_motion
from ..types import Level, Violation

RULE = "kinematics"


def _bad(detail, value=float("nan"), thr=float("nan")) -> list:
    return [Violation(RULE, Level.CRITICAL, float("nan"), -1, float(value), float(thr), detail)]


@jit
def _order_fault(t, p):
    """0 when every pose and time is finite and the times start after 0 and increase, 1 when a value is not
    finite, 2 when the times do not increase (structure_violations' two value checks in one compiled pass)."""
    for i in range(p.shape[0]):
        for j in range(p.shape[1]):
            if not np.isfinite(p[i, j]):
                return 1
    for i in range(t.size):
        if not np.isfinite(t[i]):
            return 1
    if t.size and not t[0] > 0:
        return 2
    for i in range(1, t.size):
        if not t[i] > t[i - 1]:
            return 2
    return 0


def structure_violations(times, poses, pose_counts=(16, 80), max_horizon: float = 8.05) -> list:
    """Shape/finite/ordering checks on raw inputs; any finding is CRITICAL (the trajectory is unusable)."""
    try:
        t = np.asarray(times, dtype=float)
        p = np.asarray(poses, dtype=float)
    except (TypeError, ValueError):
        return _bad("not_numeric")
    if p.ndim != 2 or p.shape[1] != 3:
        return _bad(f"poses_shape {tuple(p.shape)}")
    if t.ndim != 1 or t.shape[0] != p.shape[0]:
        return _bad(f"times_shape {tuple(t.shape)} vs poses {tuple(p.shape)}")
    if p.shape[0] not in tuple(pose_counts):
        return _bad("pose_count", p.shape[0], max(pose_counts) if pose_counts else 0)
    fault = _order_fault(t, p)
    if fault == 1:
        return _bad("non_finite", int((~np.isfinite(p)).any(axis=1).sum() + (~np.isfinite(t)).sum()), 0)
    if fault == 2:      # a step <= 0 (np.diff's sign)
        return _bad("times_not_increasing", float(t[0]), 0.0)
    if t[-1] > max_horizon:
        return _bad("horizon_too_long", float(t[-1]), max_horizon)
    return []


def reach_violation(pose0, v0, a0, t1, pose1, accel_min, accel_max, max_curvature, yaw_rate_max, tolerance,
                    heading_tolerance) -> list:
    """Is the first pose (at t1) reachable from the current state within the acceleration, curvature and
    yaw-rate bounds (+ tolerances)? Scalar math on Python floats (numpy's scalar calls cost more than this
    arithmetic; both are IEEE doubles)."""
    x0, y0, h0 = float(pose0[0]), float(pose0[1]), float(pose0[2])
    c, s = math.cos(h0), math.sin(h0)
    dx, dy = float(pose1[0]) - x0, float(pose1[1]) - y0
    lon, lat = c * dx + s * dy, -s * dx + c * dy
    v0p = max(v0, 0.0)
    if v0p + accel_min * t1 >= 0:
        s_min = v0p * t1 + 0.5 * accel_min * t1 * t1
    else:
        s_min = v0p * v0p / (2 * -accel_min)
    s_max = v0p * t1 + 0.5 * accel_max * t1 * t1
    out = []
    if lon < s_min - tolerance or lon > s_max + tolerance:
        thr = s_min - tolerance if lon < s_min - tolerance else s_max + tolerance
        out.append(Violation(RULE, Level.CRITICAL, float(t1), -1, float(lon), float(thr), "first_pose_longitudinal"))
    # a constant-curvature arc bounds the lateral reach; so does the heading change the yaw rate allows
    lat_max = min(0.5 * max_curvature * s_max * s_max,
                  s_max * math.sin(min(yaw_rate_max * t1, math.pi) / 2)) + tolerance
    if abs(lat) > lat_max:
        out.append(Violation(RULE, Level.CRITICAL, float(t1), -1, float(abs(lat)), float(lat_max),
                             "first_pose_lateral"))
    d = float(pose1[2]) - h0
    dpsi = abs(math.atan2(math.sin(d), math.cos(d)))      # the wrapped heading change
    psi_max = yaw_rate_max * t1 + heading_tolerance
    if dpsi > psi_max:
        out.append(Violation(RULE, Level.CRITICAL, float(t1), -1, dpsi, float(psi_max), "first_pose_heading"))
    return out


_BOUNDS = ("speed", "reversing", "accel", "decel", "jerk", "curvature", "yaw_rate")


def bounds_violations(times: np.ndarray, motion: Motion, cfg) -> list:
    """Speed, acceleration, jerk, curvature and yaw-rate bounds (x (1 + kinematic_bound_slack)); HAZARD.
    One violation per bound, at the worst sample (the first of equals; non-finite samples never count)."""
    k = 1.0 + cfg.kinematic_bound_slack
    bound = np.array([cfg.speed_max * k, cfg.max_reverse_speed, cfg.accel_max * k, -cfg.accel_min * k,
                      cfg.jerk_max * k, cfg.max_curvature * k, cfg.yaw_rate_max * k])
    out = []
    if motion.speed.shape[0] == 0:
        return out
    worst, at = np.empty(7), np.empty(7, np.int64)
    _worst_samples(*(np.ascontiguousarray(a, dtype=float) for a in (motion.speed, motion.accel, motion.jerk,
                                                                    motion.curvature, motion.yaw_rate)), worst, at)
    for r in np.nonzero(worst > bound)[0]:
        i = int(at[r])
        value = (motion.speed, motion.speed, motion.accel, motion.accel, motion.jerk, motion.curvature,
                 motion.yaw_rate)[r][i]
        out.append(Violation(RULE, Level.HAZARD, float(times[i]), -1, float(value), float(bound[r]), _BOUNDS[r]))
    return out


@jit
def _worst_samples(speed, accel, jerk, curvature, yaw_rate, worst, at):
    """Per bound of _BOUNDS, the largest magnitude into worst (7,) and its first index into at (7,): |speed|,
    -speed (reversing), accel, -accel (deceleration), |jerk|, |curvature|, |yaw rate|; a non-finite sample
    counts as -inf (a compiled loop in place of seven masked (7, T) array passes; this is also its reference)."""
    rows = (speed, speed, accel, accel, jerk, curvature, yaw_rate)
    for r in range(7):
        worst[r] = -np.inf
        at[r] = 0
    for i in range(speed.shape[0]):
        for r in range(7):
            v = rows[r][i]
            m = -v if r == 1 or r == 3 else (v if r == 2 else abs(v))
            if not np.isfinite(m):
                m = -np.inf
            if m > worst[r]:
                worst[r] = m
                at[r] = i


def kinematics_rule(pose0: np.ndarray, v0: float, a0: float, times: np.ndarray, poses: np.ndarray, cfg,
                    motion: Motion | None = None) -> tuple:
    """All kinematic checks. cfg: ShieldConfig. Returns (violations, motion or None when unusable)."""
    out = structure_violations(times, poses, cfg.pose_counts, cfg.max_horizon)
    if out:
        return out, None
    times = np.asarray(times, float)
    poses = np.asarray(poses, float)
    out = reach_violation(pose0, v0, a0, float(times[0]), poses[0], cfg.accel_min, cfg.accel_max,
                          cfg.max_curvature, cfg.yaw_rate_max, cfg.reach_tolerance, cfg.reach_heading_tolerance)
    if motion is None:
        motion = derive_motion(pose0, v0, a0, times, poses, cfg.min_step_for_curvature)
    out += bounds_violations(times, motion, cfg)
    return out, motion
