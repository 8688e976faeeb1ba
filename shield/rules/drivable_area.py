"""Drivable-area rule (corners outside by more than the tolerance) and lane-boundary crossings."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import shapely

from ..geometry import segment_crossings
from ..types import Level, Maneuver, Violation

RULE = "drivable_area"
LANE_RULE = "lane_boundary"


def prepare_drivable_area(area) -> "shapely.Geometry | None":
    """shapely (Multi)Polygon, or a list of (P, 2) exterior rings (unioned) -> a prepared shapely geometry."""
    if area is None:
        return None
    if isinstance(area, shapely.Geometry):
        geom = area
    else:
        polys = [shapely.Polygon(np.asarray(r, float)) for r in area if np.asarray(r).shape[0] >= 3]
        geom = shapely.union_all(shapely.make_valid(np.array(polys, dtype=object))) if polys else None
        if geom is None:
            return None
    shapely.prepare(geom)
    return geom


def drivable_area_rule(times: np.ndarray, corners: np.ndarray, area, tolerance: float = 0.3) -> list:
    """times: (T,); corners: (T, 4, 2) ego footprint corners; area: prepared shapely geometry.
    A corner farther than `tolerance` outside -> CRITICAL at the worst time (value = distance outside)."""
    if area is None or times.size == 0:
        return []
    pts = corners.reshape(-1, 2)
    inside = shapely.contains_xy(area, pts[:, 0], pts[:, 1])
    if inside.all():
        return []
    out_idx = np.nonzero(~inside)[0]
    dist = shapely.distance(area, shapely.points(pts[out_idx]))
    if not (dist > tolerance).any():
        return []
    w = int(np.argmax(dist))
    i = out_idx[w] // 4
    return [Violation(RULE, Level.CRITICAL, float(times[i]), -1, float(dist[w]), float(tolerance),
                      f"corner_outside corner={out_idx[w] % 4}")]


def prepare_boundaries(boundaries: Sequence) -> tuple:
    """List of LaneBoundary -> (segments (Q, 2, 2), crossable (Q,) bool, boundary index (Q,))."""
    segs, flags, bid = [], [], []
    for j, b in enumerate(boundaries or []):
        p = np.asarray(b.points, float)
        if p.ndim != 2 or p.shape[0] < 2 or not np.isfinite(p).all():
            continue
        segs.append(np.stack([p[:-1], p[1:]], axis=1))
        flags.append(np.full(p.shape[0] - 1, bool(b.crossable)))
        bid.append(np.full(p.shape[0] - 1, j))
    if not segs:
        return np.zeros((0, 2, 2)), np.zeros(0, bool), np.zeros(0, int)
    return np.concatenate(segs), np.concatenate(flags), np.concatenate(bid)


_ALLOWED = {Maneuver.CHANGE_LANE_LEFT: (True, False), Maneuver.CHANGE_LANE_RIGHT: (False, True),
            Maneuver.TURN_LEFT: (True, True), Maneuver.TURN_RIGHT: (True, True)}


def lane_boundary_rule(times: np.ndarray, centers: np.ndarray, segments: np.ndarray, crossable: np.ndarray,
                       boundary_index: np.ndarray, maneuver: Maneuver = Maneuver.FOLLOW_LANE) -> list:
    """times: (T,); centers: (T+1, 3) footprint centres, index 0 = now; segments (Q, 2, 2) from
    prepare_boundaries. The footprint centre crossing a road edge -> CRITICAL 'road_edge'; crossing a lane
    divider in a direction the maneuver did not announce -> HAZARD 'unannounced_crossing_left/right'."""
    if segments.shape[0] == 0 or times.size == 0:
        return []
    c = centers[:, :2]
    lo, hi = c.min(0) - 1.0, c.max(0) + 1.0
    smin, smax = segments.min(axis=1), segments.max(axis=1)
    keep = np.nonzero(((smax >= lo) & (smin <= hi)).all(axis=1))[0]
    if keep.size == 0:
        return []
    sg = segments[keep]
    hit, _ = segment_crossings(c[:-1, None], c[1:, None], sg[None, :, 0], sg[None, :, 1])   # (T, Q')
    if not hit.any():
        return []
    left_ok, right_ok = _ALLOWED.get(Maneuver.parse(maneuver), (False, False))
    out, seen = [], set()
    for k, q in zip(*np.nonzero(hit)):
        j = keep[q]
        b = sg[q, 1] - sg[q, 0]
        h = np.array([np.cos(centers[k + 1, 2]), np.sin(centers[k + 1, 2])])
        if b @ h < 0:
            b = -b
        d = c[k + 1] - c[k]
        left = (b[0] * d[1] - b[1] * d[0]) > 0
        key = (int(boundary_index[j]), left)
        if key in seen:
            continue
        seen.add(key)
        side = "left" if left else "right"
        if not crossable[j]:
            out.append(Violation(LANE_RULE, Level.CRITICAL, float(times[k]), -1, float(boundary_index[j]), -1.0,
                                 f"road_edge_{side}"))
        elif not (left_ok if left else right_ok):
            out.append(Violation(LANE_RULE, Level.HAZARD, float(times[k]), -1, float(boundary_index[j]), -1.0,
                                 f"unannounced_crossing_{side}"))
    return out
