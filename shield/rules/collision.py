"""Collision rule: ego footprint vs every agent's predicted footprint at the same times."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from align2act.core.geometry import box_corners_into
from align2act.core.jit import jit

from ..geometry import _box_distance, box_corners, box_distance
from ..types import AgentType, CollisionReport, Level, Side, Violation

RULE = "collision"
_NO_CORNERS = np.zeros((0, 0, 4, 2))
_LEVELS = tuple(Level)
_SIDES = tuple(x.name.lower() for x in Side)
_VEHICLE = int(AgentType.VEHICLE)
_NONE, _HAZARD, _CRITICAL, _COLLISION = (int(x) for x in (Level.NONE, Level.HAZARD, Level.CRITICAL, Level.COLLISION))
_FRONT, _REAR, _LEFT, _RIGHT = (int(x) for x in (Side.FRONT, Side.REAR, Side.LEFT, Side.RIGHT))


def pair_distances(ego_centers: np.ndarray, ego_length: float, ego_width: float, agent_centers: np.ndarray,
                   agent_sizes: np.ndarray, agent_valid: np.ndarray, cutoff: float,
                   ego_corners: np.ndarray | None = None) -> np.ndarray:
    """Footprint distances for B ego trajectories against N agents.
    ego_centers: (B, T, 3) box centres; agent_centers: (N, T, 3); agent_sizes: (N, 2); agent_valid: (N, T).
    Returns (B, N, T): exact box distance where the bounding-circle lower bound is < cutoff, otherwise that
    lower bound (>= cutoff); inf where the prediction is invalid."""
    b, t = ego_centers.shape[:2]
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
    ec = np.ascontiguousarray(ego_center, dtype=float).reshape(-1, 3)
    p = np.ascontiguousarray(point, dtype=float).reshape(-1, 2)
    out = np.empty(ec.shape[0], np.int64)
    _sides_into(ec, float(ego_length), float(ego_width), p, out)
    return out


@jit
def _side(ex, ey, eh, ego_length, ego_width, px, py):
    """The ego side facing point (px, py) from the box centred at (ex, ey) heading eh: FRONT / REAR when the
    point's offset along the ego, relative to its half length, is at least the one across, relative to its
    half width (so deep overlaps still classify sensibly), else LEFT / RIGHT."""
    c, s = np.cos(eh), np.sin(eh)
    rx, ry = px - ex, py - ey
    lon, lat = c * rx + s * ry, -s * rx + c * ry
    if abs(lon) / ego_length >= abs(lat) / ego_width:
        return _FRONT if lon >= 0 else _REAR
    return _LEFT if lat >= 0 else _RIGHT


@jit
def _sides_into(ec, ego_length, ego_width, p, out):
    for k in range(ec.shape[0]):
        out[k] = _side(ec[k, 0], ec[k, 1], ec[k, 2], ego_length, ego_width, p[k, 0], p[k, 1])


def classify(distance: np.ndarray, hazard: float, critical: float) -> np.ndarray:
    """Level per distance: 0 -> COLLISION, < critical -> CRITICAL, < hazard -> HAZARD, else NONE."""
    d = np.ascontiguousarray(distance, dtype=float)
    out = np.empty(d.shape, np.int64)
    _levels_into(d.reshape(-1), float(hazard), float(critical), out.reshape(-1))
    return out


@jit
def _level(d, hazard, critical):
    if d <= 0.0:
        return _COLLISION
    if d < critical:
        return _CRITICAL
    return _HAZARD if d < hazard else _NONE


@jit
def _levels_into(d, hazard, critical, out):
    for i in range(d.size):
        out[i] = _level(d[i], hazard, critical)


@jit
def _closest(d, times, ec, ac, ego_length, ego_width, hazard, critical, k_out, dmin, tmin, side, level):
    """Per agent n, from its distances d (N, T): the time index of the first minimum (np.argmin's: the first
    nan when there is one), the distance and time there (time nan where the distance is not finite), the ego
    side facing the agent then and the level (a compiled loop; collision_rule's per-agent summary)."""
    for n in range(d.shape[0]):
        kb, best = 0, d[n, 0]
        if best == best:
            for t in range(1, d.shape[1]):
                x = d[n, t]
                if x != x:
                    kb = t
                    break
                if x < best:
                    kb, best = t, x
        k_out[n] = kb
        dm = d[n, kb]
        dmin[n] = dm
        tmin[n] = times[kb] if np.isfinite(dm) else np.nan
        side[n] = _side(ec[kb, 0], ec[kb, 1], ec[kb, 2], ego_length, ego_width, ac[n, kb, 0], ac[n, kb, 1])
        level[n] = _level(dm, hazard, critical)


@dataclass(frozen=True)
class ParallelTraffic:
    """When a critical (close, no overlap) finding is side-by-side parallel traffic, hence advisory.
    heading_tolerance: rad, largest angle between the agent's and the ego's heading lines (same or opposite
    direction: oncoming traffic in its own lane counts too); min_lateral_gap: m, the lateral gap (in the
    ego's frame) may never fall below this; min_speed: m/s, the agent must move at least this fast unless the
    ego itself stands (0, the default: a car parked beside the path with a stable gap is passed, as people
    pass the cars in a pickup bay; > 0 keeps slower vehicles blocking)."""

    heading_tolerance: float = 0.2
    min_lateral_gap: float = 0.5
    min_speed: float = 0.0


def parallel_traffic(times: np.ndarray, ego_centers: np.ndarray, ego_width: float, ego_speed: np.ndarray,
                     agent_types: np.ndarray, agent_sizes: np.ndarray, agent_centers: np.ndarray,
                     window: np.ndarray, spec: ParallelTraffic) -> np.ndarray:
    """Which agents are vehicles driving beside the ego, roughly parallel, with a lateral gap that does not
    close. times: (T,); ego_centers: (T, 3) box centres; ego_speed: (T,) m/s or None (taken from the centres);
    agent_types: (N,); agent_sizes: (N, 2); agent_centers: (N, T, 3); window: (N, T) bool, the times that
    matter (valid and within the hazard distance). Heading, gap and side must hold at every window time; the
    agent's mean speed over its window must reach min_speed unless the ego stands there. Returns (N,) bool."""
    n, t = agent_centers.shape[:2]
    ai, ti = np.nonzero(window)
    if ai.size == 0:
        return np.zeros(n, bool)
    e, a = ego_centers[ti], agent_centers[ai, ti]
    c, s = np.cos(e[:, 2]), np.sin(e[:, 2])
    lat = c * (a[:, 1] - e[:, 1]) - s * (a[:, 0] - e[:, 0])                           # + left, ego frame
    dh = a[:, 2] - e[:, 2]
    sd, cd = np.abs(np.sin(dh)), np.abs(np.cos(dh))
    half = 0.5 * (agent_sizes[ai, 0] * sd + agent_sizes[ai, 1] * cd)                 # agent's lateral half extent
    gap = np.abs(lat) - 0.5 * ego_width - half                                         # lateral gap, m
    # parallel or anti-parallel (oncoming traffic keeping its own lane passes this close on every two-lane
    # road): the angle between the heading lines is <= tolerance iff |sin| <= sin(tolerance) (tolerance < pi/2)
    bad = (sd > np.sin(min(spec.heading_tolerance, 0.5 * np.pi))) | (gap < spec.min_lateral_gap)
    # one side only (it cannot switch sides without the gap closing, but be explicit)
    cnt = np.bincount(ai, minlength=n)
    left = np.bincount(ai, weights=lat > 0, minlength=n)
    ok = (np.bincount(ai, weights=bad, minlength=n) == 0) & ((left == 0) | (left == cnt)) & (cnt > 0)
    ok &= np.asarray(agent_types).astype(int) == _VEHICLE
    if spec.min_speed <= 0.0:          # the default: any speed counts, no speeds needed
        return ok
    # mean agent speed over its window (speed of the step arriving at each time; the first copies the next),
    # evaluated at the window's (agent, time) pairs only
    if t >= 2:
        dt = np.maximum(np.diff(times), 1e-9)
        tj = np.maximum(ti, 1)
        dv = agent_centers[ai, tj, :2] - agent_centers[ai, tj - 1, :2]
        va = np.hypot(dv[:, 0], dv[:, 1]) / dt[tj - 1]
        if ego_speed is None:
            de = np.diff(ego_centers[:, :2], axis=0)
            ego_speed = np.concatenate([[0.0], np.hypot(de[:, 0], de[:, 1]) / dt])
        ve = np.abs(np.asarray(ego_speed, float))[ti]
    else:
        va = ve = np.zeros(ai.size)
    agent_moving = np.bincount(ai, weights=va, minlength=n) >= spec.min_speed * np.maximum(cnt, 1)
    ego_max = np.zeros(n)
    np.maximum.at(ego_max, ai, ve)
    ego_standing = ego_max < spec.min_speed
    return ok & (agent_moving | ego_standing)


@jit
def _hazard_distances(ec, ecor, hl_e, hw_e, ac, acor, sizes, valid, hazard, d):
    """collision_rule's distances (N, T) into d: the exact footprint distance (geometry._box_distance) where
    the bounding circles come within `hazard`, and, for an agent that never does, at its closest-circle time
    (the first); inf elsewhere (a compiled loop; also its reference). acor (N, T, 4, 2): the agents' corners,
    or (0, 0, 4, 2): computed here for the pairs that need them (geometry.box_corners' arithmetic)."""
    r_ego = 0.5 * np.hypot(2.0 * hl_e, 2.0 * hw_e)
    buf = np.empty((4, 2))
    for n in range(ac.shape[0]):
        r_ag = 0.5 * np.hypot(sizes[n, 0], sizes[n, 1])
        best, kb, near = np.inf, 0, False
        for t in range(ec.shape[0]):
            d[n, t] = np.inf
            if not valid[n, t]:
                continue
            dx, dy = ac[n, t, 0] - ec[t, 0], ac[n, t, 1] - ec[t, 1]
            lb = np.sqrt(dx * dx + dy * dy) - r_ego - r_ag
            if lb < best:
                best, kb = lb, t
            if lb < hazard:
                near = True
                d[n, t] = _exact(ec, ecor, hl_e, hw_e, ac, acor, sizes, n, t, buf)
        if not near and best < np.inf:
            d[n, kb] = _exact(ec, ecor, hl_e, hw_e, ac, acor, sizes, n, kb, buf)


@jit
def _exact(ec, ecor, hl_e, hw_e, ac, acor, sizes, n, t, buf):
    hl, hw = 0.5 * sizes[n, 0], 0.5 * sizes[n, 1]
    cos, sin = np.cos(ac[n, t, 2]), np.sin(ac[n, t, 2])
    if acor.shape[0]:
        corners = acor[n, t]
    else:
        box_corners_into(ac[n, t, 0], ac[n, t, 1], cos, sin, hl, hw, buf)
        corners = buf
    return _box_distance(ecor[t], ec[t, 0], ec[t, 1], np.cos(ec[t, 2]), np.sin(ec[t, 2]), hl_e, hw_e, corners,
                         ac[n, t, 0], ac[n, t, 1], cos, sin, hl, hw)


def collision_rule(times: np.ndarray, ego_centers: np.ndarray, ego_length: float, ego_width: float,
                   agent_ids: np.ndarray, agent_sizes: np.ndarray, agent_centers: np.ndarray,
                   agent_valid: np.ndarray, hazard: float = 3.0, critical: float = 1.5,
                   ego_corners: np.ndarray | None = None, agent_types: np.ndarray | None = None,
                   parallel: ParallelTraffic | None = None, ego_speed: np.ndarray | None = None,
                   passable: np.ndarray | None = None, agent_corners: np.ndarray | None = None) -> CollisionReport:
    """times: (T,); ego_centers: (T, 3) ego box centres; agent_centers: (N, T, 3) agent box centres at the
    same times (interpolate first with motion.interp_predictions); agent_valid: (N, T).
    Per agent: min footprint distance over the horizon, its time, the ego side facing the agent, the level.
    The distance is exact when below `hazard`; otherwise it is an exact distance >= hazard (at the closest
    bounding circles when those never come within `hazard`), so the level is NONE either way.
    With `parallel` and `agent_types` (N,) given, a CRITICAL finding on the ego's left/right side that is
    parallel traffic (see parallel_traffic; ego_speed: (T,) m/s, optional) is marked advisory, and so is a
    CRITICAL finding, on any side, with `passable` (N,) bool (the blockers being passed, shield.blockage) whose
    footprints stay `parallel.min_lateral_gap` apart. ego_corners (T, 4, 2), agent_corners (N, T, 4, 2): the
    footprints' corners when known (box_corners of the centres)."""
    n, t = agent_centers.shape[0], times.shape[0]
    ids = np.asarray(agent_ids).astype(int)
    if n == 0 or t == 0:
        e = np.zeros(0)
        return CollisionReport(ids[:0], e, e.copy(), e.astype(int), e.astype(int), [])
    sizes = np.abs(agent_sizes)
    # bounding-circle lower bound (N, T); exact box distances only where it is below the hazard distance,
    # and, for an agent never that close, at its closest-circle time (one exact pair); one compiled pass
    ego_centers = np.ascontiguousarray(ego_centers, dtype=float)
    agent_centers = np.ascontiguousarray(agent_centers, dtype=float)
    ecor = box_corners(ego_centers, ego_length, ego_width) if ego_corners is None else ego_corners
    # without the agents' corners: only the few pairs measured exactly need theirs (computed in the loop)
    acor = _NO_CORNERS if agent_corners is None else agent_corners
    d = np.empty((n, t))
    _hazard_distances(ego_centers, np.ascontiguousarray(ecor, dtype=float), 0.5 * ego_length, 0.5 * ego_width,
                      agent_centers, np.ascontiguousarray(acor, dtype=float), sizes,
                      np.ascontiguousarray(agent_valid, dtype=np.bool_), float(hazard), d)
    k, side, level = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    dmin, tmin = np.empty(n), np.empty(n)
    _closest(d, np.ascontiguousarray(times, dtype=float), ego_centers, agent_centers, float(ego_length),
             float(ego_width), float(hazard), float(critical), k, dmin, tmin, side, level)
    advisory = np.zeros(n, bool)
    if parallel is not None and agent_types is not None:
        cand = (level == _CRITICAL) & ((side == _LEFT) | (side == _RIGHT))
        if cand.any():
            ci = np.nonzero(cand)[0]
            window = np.isfinite(d[ci]) & (d[ci] < hazard)
            types = np.asarray(agent_types).astype(int).reshape(-1)
            advisory[ci] = parallel_traffic(times, ego_centers, ego_width, ego_speed, types[ci], sizes[ci],
                                            agent_centers[ci], window, parallel)
    if passable is not None and parallel is not None:
        # a blocker being passed stands still (shield.blockage), at any heading (a stalled car skewed across the
        # kerb lane): kept `min_lateral_gap` clear on any side (its corner, swerving out round it, is ahead of
        # the ego's front), it is passed, not approached
        advisory |= np.asarray(passable, bool) & (level == _CRITICAL) & (dmin >= parallel.min_lateral_gap)
    viol = []
    thr = (0.0, hazard, critical, 0.0)
    for i in np.nonzero(level > _NONE)[0].tolist():
        lv = _LEVELS[level[i]]
        viol.append(Violation(RULE, lv, float(tmin[i]), int(ids[i]), float(dmin[i]), float(thr[lv]),
                              _SIDES[side[i]], bool(advisory[i])))
    return CollisionReport(ids, dmin, tmin, side, level, viol)
