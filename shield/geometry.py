"""The shield's planar geometry: exact box-to-box distance and segment crossings (boxes, angles and polylines
are the core's, re-exported here)."""

from __future__ import annotations

import numpy as np

from align2act.core.frames import unwrap, wrap_angle  # noqa: F401
from align2act.core.geometry import box_corners, box_footprints, ego_footprints, rear_axle_to_center  # noqa: F401
from align2act.core.jit import jit
from align2act.core.polyline import interpolate_polyline, polyline_arclength, polyline_headings, project_to_polyline  # noqa: F401

# Candidate (point, segment) pairs above which the shield's projections search coarse-to-fine (see
# project_to_polyline's `budget`): many agent samples against a long route.
FAST_PROJECTION_BUDGET = 4000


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
    out = np.empty(k)
    _box_distances(np.ascontiguousarray(pa, dtype=float), np.ascontiguousarray(ca), np.ascontiguousarray(hla),
                   np.ascontiguousarray(hwa), np.ascontiguousarray(pb, dtype=float), np.ascontiguousarray(cb),
                   np.ascontiguousarray(hlb), np.ascontiguousarray(hwb), out)
    return out


@jit
def _box_distances(pa, ca, hla, hwa, pb, cb, hlb, hwb, out):
    """box_distance of each pair k into out (K,) (a compiled loop; this function is also its reference)."""
    for k in range(out.size):
        out[k] = _box_distance(pa[k], ca[k, 0], ca[k, 1], np.cos(ca[k, 2]), np.sin(ca[k, 2]), hla[k], hwa[k],
                               pb[k], cb[k, 0], cb[k, 1], np.cos(cb[k, 2]), np.sin(cb[k, 2]), hlb[k], hwb[k])


@jit
def _box_distance(pa, ax, ay, ca, sa, hla, hwa, pb, bx, by, cb, sb, hlb, hwb):
    """box_distance of one pair of boxes: corners (4, 2), centre, cos/sin of the heading and half sizes of
    each."""
    sep_a, d2_a = _points_extent(pa, bx, by, cb, sb, hlb, hwb)     # A's corners in B's frame
    sep_b, d2_b = _points_extent(pb, ax, ay, ca, sa, hla, hwa)
    return np.sqrt(min(d2_a, d2_b)) if sep_a or sep_b else 0.0


@jit
def _points_extent(points, cx, cy, c, s, hl, hw):
    """4 points against one box (centre, cos/sin of its heading, half sizes): whether the box's own axes
    separate them from it (all beyond one of its four sides), and the smallest squared distance of a point
    to it."""
    above_x = below_x = above_y = below_y = True
    d2 = np.inf
    for i in range(4):
        rx, ry = points[i, 0] - cx, points[i, 1] - cy
        x, y = c * rx + s * ry, c * ry - s * rx
        above_x &= x > hl
        below_x &= x < -hl
        above_y &= y > hw
        below_y &= y < -hw
        ex, ey = max(abs(x) - hl, 0.0), max(abs(y) - hw, 0.0)
        d2 = min(d2, ex * ex + ey * ey)
    return above_x or below_x or above_y or below_y, d2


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
            hit[t, q] = crossing_fraction(p0x, p0y, p1x - p0x, p1y - p0y, q0x, q0y, sx, sy) < np.inf
    return hit


@jit
def crossing_fraction(p0x, p0y, rx, ry, q0x, q0y, sx, sy):
    """segment_crossings of one pair, p0 -> p0 + r against q0 -> q0 + s: the fraction along p where they cross
    (proper or touching, |denominator| > 1e-12), inf where they do not."""
    denom = rx * sy - ry * sx
    if not abs(denom) > 1e-12:
        return np.inf
    qpx, qpy = q0x - p0x, q0y - p0y
    u = (qpx * sy - qpy * sx) / denom
    v = (qpx * ry - qpy * rx) / denom
    return u if 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0 else np.inf
