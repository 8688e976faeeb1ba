"""The shield's planar geometry: exact box-to-box distance and segment crossings (boxes, angles and polylines
are the core's, re-exported here)."""

from __future__ import annotations

import numpy as np

from align2act.core.frames import wrap_angle  # noqa: F401
from align2act.core.geometry import box_corners, rear_axle_to_center  # noqa: F401
from align2act.core.jit import jit
from align2act.core.polyline import interpolate_polyline, polyline_arclength, polyline_headings, project_to_polyline  # noqa: F401

# Candidate (point, segment) pairs above which the shield's projections search coarse-to-fine (see
# project_to_polyline's `budget`): many agent samples against a long route.
FAST_PROJECTION_BUDGET = 4000


def _local_extent(points: np.ndarray, center: np.ndarray, half_l: np.ndarray, half_w: np.ndarray):
    """points (K, 4, 2) in the frame of boxes (center (K, 3), half sizes (K,)).
    Returns (separated (K,): the box's own axes separate the points from it,
    d2 (K,): smallest squared distance of a point to the box)."""
    c, s = np.cos(center[:, 2])[:, None], np.sin(center[:, 2])[:, None]
    rx = points[..., 0] - center[:, 0, None]
    ry = points[..., 1] - center[:, 1, None]
    x = c * rx + s * ry
    y = c * ry - s * rx
    hl, hw = half_l[:, None], half_w[:, None]
    ax, ay = np.abs(x), np.abs(y)
    # the box's own axes separate the points iff all of them lie beyond one of its four sides
    sep = ((x > hl).all(1) | (x < -hl).all(1) | (y > hw).all(1) | (y < -hw).all(1))
    ex = np.maximum(ax - hl, 0.0)
    ey = np.maximum(ay - hw, 0.0)
    return sep, (ex * ex + ey * ey).min(1)


def _half(v, k: int) -> np.ndarray:
    """Half of a length given as a scalar or (K,) array, as a (K,) array."""
    if isinstance(v, (int, float)):
        return np.full(k, 0.5 * v)
    return np.broadcast_to(0.5 * np.asarray(v, float), (k,))


def box_distance(ca: np.ndarray, la, wa, cb: np.ndarray, lb, wb, corners_a: np.ndarray | None = None,
                 corners_b: np.ndarray | None = None) -> np.ndarray:
    """Exact distance between oriented rectangles A and B, 0 where they overlap or touch (as shapely's
    `distance`). ca, cb: (K, 3) centres [x, y, heading]; la, wa, lb, wb: lengths/widths broadcastable to (K,);
    corners_*: optional precomputed (K, 4, 2) corners. Returns (K,).
    Why this is exact: two disjoint convex polygons are closest at a vertex of one of them, and rectangles
    are disjoint iff one of their four edge normals separates them (separating-axis theorem)."""
    ca = np.asarray(ca, dtype=float).reshape(-1, 3)
    cb = np.asarray(cb, dtype=float).reshape(-1, 3)
    k = max(ca.shape[0], cb.shape[0])
    if ca.shape[0] != k:
        ca = np.broadcast_to(ca, (k, 3))
    if cb.shape[0] != k:
        cb = np.broadcast_to(cb, (k, 3))
    hla, hwa, hlb, hwb = _half(la, k), _half(wa, k), _half(lb, k), _half(wb, k)
    pa = box_corners(ca, 2 * hla, 2 * hwa) if corners_a is None else corners_a
    pb = box_corners(cb, 2 * hlb, 2 * hwb) if corners_b is None else corners_b
    # both directions in one pass: A's corners in B's frame and B's corners in A's frame, stacked
    sep, d2 = _local_extent(np.concatenate([pa, pb]), np.concatenate([cb, ca]), np.concatenate([hlb, hla]),
                            np.concatenate([hwb, hwa]))
    return np.where(sep[:k] | sep[k:], np.sqrt(np.minimum(d2[:k], d2[k:])), 0.0)


# -------------------------------------------------------------------------------------- crossings


def segment_crossings(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray):
    """Proper-or-touching intersection of segments p0->p1 and q0->q1 (broadcast (..., 2)).
    Returns (hit (...) bool, u (...) fraction along p where it hits)."""
    r = p1 - p0
    s = q1 - q0
    denom = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qp = q0 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / denom
        v = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    return hit, np.where(hit, u, np.nan)


@jit
def path_crossings(path: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """hit (T, Q) bool: `segment_crossings` of each step path[t] -> path[t + 1] of a polyline path (T + 1, 2)
    with each of `segments` (Q, 2, 2), in one compiled pass (a path against every lane line near it: most
    pairs are far apart, and a bounding-box test skips them before the arithmetic)."""
    t_n, q_n = path.shape[0] - 1, segments.shape[0]
    hit = np.zeros((t_n, q_n), np.bool_)
    for q in range(q_n):
        q0x, q0y, q1x, q1y = segments[q, 0, 0], segments[q, 0, 1], segments[q, 1, 0], segments[q, 1, 1]
        sx, sy = q1x - q0x, q1y - q0y
        lo_x, hi_x, lo_y, hi_y = min(q0x, q1x), max(q0x, q1x), min(q0y, q1y), max(q0y, q1y)
        for t in range(t_n):
            p0x, p0y, p1x, p1y = path[t, 0], path[t, 1], path[t + 1, 0], path[t + 1, 1]
            if max(p0x, p1x) < lo_x or min(p0x, p1x) > hi_x or max(p0y, p1y) < lo_y or min(p0y, p1y) > hi_y:
                continue    # disjoint bounding boxes cannot cross (segment_crossings then says no too)
            rx, ry = p1x - p0x, p1y - p0y
            denom = rx * sy - ry * sx
            if not abs(denom) > 1e-12:
                continue
            qpx, qpy = q0x - p0x, q0y - p0y
            u = (qpx * sy - qpy * sx) / denom
            v = (qpx * ry - qpy * rx) / denom
            hit[t, q] = u >= 0 and u <= 1 and v >= 0 and v <= 1
    return hit
