"""Collision rule: ego footprint vs every agent's predicted footprint at the same times."""

from __future__ import annotations

import numpy as np

from ..geometry import box_corners, box_distance
from ..types import CollisionReport, Level, Side, Violation

RULE = "collision"
_LEVELS = tuple(Level)
_SIDES = tuple(x.name.lower() for x in Side)


def pair_distances(ego_centers: np.ndarray, ego_length: float, ego_width: float, agent_centers: np.ndarray,
                   agent_sizes: np.ndarray, agent_valid: np.ndarray, cutoff: float,
                   ego_corners: np.ndarray | None = None) -> np.ndarray:
    """Footprint distances for B ego trajectories against N agents.
    ego_centers: (B, T, 3) box centres; agent_centers: (N, T, 3); agent_sizes: (N, 2); agent_valid: (N, T).
    Returns (B, N, T): exact box distance where the bounding-circle lower bound is < cutoff, otherwise that
    lower bound (>= cutoff); inf where the prediction is invalid."""
    b, t = ego_centers.shape[:2]
    n = agent_centers.shape[0]
    sizes = np.abs(agent_sizes)
    r_ego = 0.5 * np.hypot(ego_length, ego_width)
    r_ag = 0.5 * np.hypot(sizes[:, 0], sizes[:, 1])                          # (N,)
    dx = agent_centers[None, :, :, 0] - ego_centers[:, None, :, 0]            # (B, N, T)
    dy = agent_centers[None, :, :, 1] - ego_centers[:, None, :, 1]
    lb = np.sqrt(dx * dx + dy * dy) - r_ego - r_ag[None, :, None]
    out = np.where(agent_valid[None], np.maximum(lb, 0.0), np.inf)
    near = agent_valid[None] & (lb < cutoff)
    if near.any():
        bi, ni, ti = np.nonzero(near)
        if ego_corners is None:
            ego_corners = box_corners(ego_centers, ego_length, ego_width)      # (B, T, 4, 2)
        out[bi, ni, ti] = box_distance(ego_centers[bi, ti], ego_length, ego_width, agent_centers[ni, ti],
                                       sizes[ni, 0], sizes[ni, 1], corners_a=ego_corners[bi, ti])
    return out


def side_of(ego_center: np.ndarray, ego_length: float, ego_width: float, point: np.ndarray) -> np.ndarray:
    """Side of the ego (front/rear/left/right) facing each point. ego_center (K, 3), point (K, 2) -> (K,)."""
    c, s = np.cos(ego_center[:, 2]), np.sin(ego_center[:, 2])
    rx, ry = point[:, 0] - ego_center[:, 0], point[:, 1] - ego_center[:, 1]
    lon, lat = c * rx + s * ry, -s * rx + c * ry
    # compare offsets relative to the ego's half extents, so deep overlaps still classify sensibly
    longitudinal = np.abs(lon) / ego_length >= np.abs(lat) / ego_width
    return np.where(longitudinal, np.where(lon >= 0, Side.FRONT, Side.REAR),
                    np.where(lat >= 0, Side.LEFT, Side.RIGHT)).astype(int)


def classify(distance: np.ndarray, hazard: float, critical: float) -> np.ndarray:
    """Level per distance: 0 -> COLLISION, < critical -> CRITICAL, < hazard -> HAZARD, else NONE."""
    d = np.asarray(distance, float)
    return np.where(d <= 0.0, Level.COLLISION,
                    np.where(d < critical, Level.CRITICAL, np.where(d < hazard, Level.HAZARD, Level.NONE))
                    ).astype(int)


def collision_rule(times: np.ndarray, ego_centers: np.ndarray, ego_length: float, ego_width: float,
                   agent_ids: np.ndarray, agent_sizes: np.ndarray, agent_centers: np.ndarray,
                   agent_valid: np.ndarray, hazard: float = 3.0, critical: float = 1.5,
                   ego_corners: np.ndarray | None = None) -> CollisionReport:
    """times: (T,); ego_centers: (T, 3) ego box centres; agent_centers: (N, T, 3) agent box centres at the
    same times (interpolate first with motion.interp_predictions); agent_valid: (N, T).
    Per agent: min footprint distance over the horizon, its time, the ego side facing the agent, the level.
    The distance is exact when below `hazard`; otherwise it is an exact distance >= hazard (at the closest
    bounding circles when those never come within `hazard`), so the level is NONE either way."""
    n, t = agent_centers.shape[0], times.shape[0]
    ids = np.asarray(agent_ids).astype(int)
    if n == 0 or t == 0:
        e = np.zeros(0)
        return CollisionReport(ids[:0], e, e.copy(), e.astype(int), e.astype(int), [])
    sizes = np.abs(agent_sizes)
    rows = np.arange(n)
    # bounding-circle lower bound (N, T); exact box distances only where it is below the hazard distance,
    # and, for an agent never that close, at its closest-circle time (one exact pair) — a single batch
    r_ego = 0.5 * np.hypot(ego_length, ego_width)
    r_ag = 0.5 * np.hypot(sizes[:, 0], sizes[:, 1])
    dx = agent_centers[:, :, 0] - ego_centers[None, :, 0]
    dy = agent_centers[:, :, 1] - ego_centers[None, :, 1]
    lb = np.where(agent_valid, np.sqrt(dx * dx + dy * dy) - r_ego - r_ag[:, None], np.inf)
    need = lb < hazard
    k_lb = np.argmin(lb, axis=1)
    lone = ~need.any(axis=1) & np.isfinite(lb[rows, k_lb])
    need[rows[lone], k_lb[lone]] = True
    ni, ti = np.nonzero(need)
    d = np.full((n, t), np.inf)
    if ni.size:
        ecor = ego_corners[ti] if ego_corners is not None else None
        d[ni, ti] = box_distance(ego_centers[ti], ego_length, ego_width, agent_centers[ni, ti], sizes[ni, 0],
                                 sizes[ni, 1], corners_a=ecor)
    k = np.argmin(d, axis=1)
    dmin = d[rows, k]
    tmin = np.where(np.isfinite(dmin), times[k], np.nan)
    side = side_of(ego_centers[k], ego_length, ego_width, agent_centers[rows, k, :2])
    level = classify(dmin, hazard, critical)
    viol = []
    thr = (0.0, hazard, critical, 0.0)
    for i in np.nonzero(level > Level.NONE)[0].tolist():
        lv = _LEVELS[level[i]]
        viol.append(Violation(RULE, lv, float(tmin[i]), int(ids[i]), float(dmin[i]), float(thr[lv]),
                              _SIDES[side[i]]))
    return CollisionReport(ids, dmin, tmin, side, level, viol)
