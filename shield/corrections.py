"""Corrections, least intervention first: (a) re-time, (b) pull back to the lane, (d) emergency stop.
(c), the replacement by a rule-based proposal, lives in proposals.py."""

from __future__ import annotations

import numpy as np

from .check import PreparedScene
from .config import ShieldConfig
from .geometry import interpolate_polyline, project_to_polyline, wrap_angle
from .longitudinal import SpeedTarget, rollout_along, sample_rollout
from .motion import Motion, PathFrame, stop_profile


def _sample(path: PathFrame, t_roll: np.ndarray, s_roll: np.ndarray, times: np.ndarray) -> np.ndarray:
    return path.at(np.interp(times, t_roll, s_roll))


def retime(prep: PreparedScene, times: np.ndarray, poses: np.ndarray, motion: Motion,
           cfg: ShieldConfig, factors=None) -> list:
    """(a) Keep the path, re-time it: for each speed factor f, an IDM profile along the path with target
    min(f x the proposal's own speed, the limit), stopping for red/stoppable-yellow lines and agents in the
    corridor, and at the path's end when the proposal stops there. Returns [(factor, poses (T, 3))]."""
    factors = np.asarray(cfg.retime_speed_factors if factors is None else factors, float)
    stops = motion.speed[-1] < 0.5
    path = PathFrame.from_poses(np.vstack([prep.pose0, poses]), extend=0.0 if stops else 200.0)
    s_knots = np.concatenate([[0.0], motion.s])
    v_knots = np.maximum(np.concatenate([[prep.v0], motion.speed]), 0.0)
    lim_path = prep.speed_limits_at(path.xy)
    lim_path = np.where(np.isfinite(lim_path), lim_path + cfg.speed_tolerance, np.inf)
    dt = cfg.proposals.rollout_dt
    steps = int(np.ceil(times[-1] / dt - 1e-9))

    # look 3 m ahead so that a proposal starting from standstill can start
    v_target = SpeedTarget(factors, s_knots, v_knots, 3.0, path.cum_s, lim_path)
    end = float(motion.s[-1]) if stops else None
    s, v, a = rollout_along(prep, path, v_target, steps, dt, cfg, end_stop=end,
                            s_max=None if end is None else np.full(factors.size, end))
    s_t, _, _ = sample_rollout(dt, s, v, times)
    return [(float(f), path.at(s_t[j])) for j, f in enumerate(factors)]


def pull_back(prep: PreparedScene, times: np.ndarray, motion: Motion | None, blend_time: float = 3.0):
    """(b) The proposal's progress along the route centerline, with the ego's current lateral offset
    blended to zero over `blend_time` s. Returns poses (T, 3) or None without a route."""
    if prep.route_xy is None:
        return None
    s0, lat0, _ = project_to_polyline(prep.pose0[None, :2], prep.route_xy, prep.route_s)
    prog = np.maximum.accumulate(np.maximum(motion.s, 0.0)) if motion is not None else \
        np.maximum(prep.v0, 0.0) * times
    w = np.clip(times / blend_time, 0.0, 1.0)
    lat = lat0[0] * (1.0 - w * w * (3 - 2 * w))
    xy, hd = interpolate_polyline(prep.route_xy, prep.route_s, s0[0] + prog)
    pts = xy + lat[:, None] * np.stack([-np.sin(hd), np.cos(hd)], axis=1)
    allp = np.vstack([prep.pose0[None, :2], pts])
    step = np.diff(allp, axis=0)
    moving = np.hypot(step[:, 0], step[:, 1]) > 0.05
    head = np.where(moving, np.arctan2(step[:, 1], step[:, 0]), hd)
    return np.column_stack([pts, wrap_angle(head)])


def emergency_stop(prep: PreparedScene, times: np.ndarray, poses: np.ndarray | None, cfg: ShieldConfig,
                   hard: bool = False) -> np.ndarray:
    """(d) Decelerate to a standstill along the proposal's path (if usable), else along the route
    centerline when the ego is on it, else straight ahead: a deceleration profile, never "stop here now".
    Comfortable (emergency_decel) unless `hard` (hard_emergency_decel, when a collision is otherwise certain)."""
    decel = cfg.hard_emergency_decel if hard else cfg.emergency_decel
    dt = 0.05
    steps = int(np.ceil(max(float(times[-1]), dt) / dt))
    s, _, _ = stop_profile(prep.v0, prep.a0, dt, steps, decel, cfg.jerk_max * (3.0 if hard else 1.0))
    stop_len = float(s[-1]) + 1.0
    path = None
    if poses is not None and np.isfinite(poses).all() and poses.shape[0] >= 1:
        cand = PathFrame.from_poses(np.vstack([prep.pose0, poses]), extend=stop_len)
        if cand.length >= stop_len and cand.xy.shape[0] >= 2:
            path = cand
    if path is None and prep.route_xy is not None:
        s0, lat0, _ = project_to_polyline(prep.pose0[None, :2], prep.route_xy, prep.route_s)
        if abs(lat0[0]) < 1.5:
            grid = np.linspace(0.0, stop_len + 5.0, 64)
            xy, hd = interpolate_polyline(prep.route_xy, prep.route_s, s0[0] + grid)
            xy[0] = prep.pose0[:2]
            path = PathFrame.from_poses(np.column_stack([xy, hd]))
    if path is None:
        h = prep.pose0[2]
        end = prep.pose0 + np.array([np.cos(h), np.sin(h), 0.0]) * (stop_len + 5.0)
        path = PathFrame.from_poses(np.vstack([prep.pose0, end]))
    return _sample(path, dt * np.arange(steps + 1), s, times)
