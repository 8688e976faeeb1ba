"""Vectorised planar geometry: oriented boxes, exact box-to-box distance, polyline projection, crossings."""

from __future__ import annotations

import numpy as np

_TINY = 1e-300


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap radians to (-pi, pi]."""
    w = np.remainder(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    edge = w == -np.pi
    if edge.any():
        return np.where(edge, np.pi, w)
    return w


def box_corners(centers: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """centers: (..., 3) [x, y, heading] of box centres; length, width broadcastable to (...).
    Returns (..., 4, 2) corners in order front-left, rear-left, rear-right, front-right (counter-clockwise)."""
    c = np.asarray(centers, dtype=float)
    hl = 0.5 * np.asarray(length, dtype=float)
    hw = 0.5 * np.asarray(width, dtype=float)
    cos, sin = np.cos(c[..., 2]), np.sin(c[..., 2])
    fx, fy = hl * cos, hl * sin       # half-length along heading
    lx, ly = -hw * sin, hw * cos      # half-width to the left
    x, y = c[..., 0], c[..., 1]
    out = np.empty(c.shape[:-1] + (4, 2))
    out[..., 0, 0], out[..., 0, 1] = x + fx + lx, y + fy + ly
    out[..., 1, 0], out[..., 1, 1] = x - fx + lx, y - fy + ly
    out[..., 2, 0], out[..., 2, 1] = x - fx - lx, y - fy - ly
    out[..., 3, 0], out[..., 3, 1] = x + fx - lx, y + fy - ly
    return out


def rear_axle_to_center(poses: np.ndarray, offset: float) -> np.ndarray:
    """poses: (..., 3) rear axle -> (..., 3) box centres `offset` m ahead along heading."""
    p = np.asarray(poses, dtype=float)
    out = p.copy()
    out[..., 0] += offset * np.cos(p[..., 2])
    out[..., 1] += offset * np.sin(p[..., 2])
    return out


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


# -------------------------------------------------------------------------------------- polylines


def polyline_arclength(points: np.ndarray) -> np.ndarray:
    """points: (P, 2) -> (P,) cumulative arc length from the first point."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] == 0:
        return np.zeros(0)
    seg = np.hypot(*np.diff(p, axis=0).T) if p.shape[0] > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def polyline_headings(points: np.ndarray) -> np.ndarray:
    """(P, 2) -> (P,) heading of each point (of the segment leaving it; the last copies the previous)."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] < 2:
        return np.zeros(p.shape[0])
    d = np.diff(p, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([h, h[-1:]])


def project_to_polyline(points: np.ndarray, polyline: np.ndarray, cum_s: np.ndarray | None = None):
    """Nearest point on a polyline for each query point.
    points: (K, 2); polyline: (P, 2) with P >= 2. Returns (s (K,), lateral (K,) signed, + left of the
    polyline's direction, seg (K,) segment index). Points beyond the ends are projected onto the extended
    first/last segment, so s can be < 0 or > length."""
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    line = np.asarray(polyline, dtype=float)
    cs = polyline_arclength(line) if cum_s is None else cum_s
    a = line[:-1]
    d = line[1:] - a                                              # (S, 2)
    dd = np.maximum(np.einsum("sd,sd->s", d, d), _TINY)
    rel = q[:, None, :] - a[None, :, :]                           # (K, S, 2)
    t_raw = np.einsum("ksd,sd->ks", rel, d) / dd
    t = np.clip(t_raw, 0.0, 1.0)
    diff = rel - t[..., None] * d
    dist2 = np.einsum("ksd,ksd->ks", diff, diff)
    seg = np.argmin(dist2, axis=1)
    k = np.arange(q.shape[0])
    tr = t_raw[k, seg]
    last = d.shape[0] - 1
    tr = np.where((seg == 0) & (tr < 0), tr, np.where((seg == last) & (tr > 1), tr, np.clip(tr, 0, 1)))
    seglen = np.sqrt(dd[seg])
    s = cs[seg] + tr * seglen
    r = rel[k, seg]
    lateral = (d[seg, 0] * r[:, 1] - d[seg, 1] * r[:, 0]) / seglen
    return s, lateral, seg


def interpolate_polyline(polyline: np.ndarray, cum_s: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points (K, 2) and headings (K,) at arc lengths s along a polyline (linear extrapolation past ends)."""
    line = np.asarray(polyline, dtype=float)
    s = np.asarray(s, dtype=float)
    seg = np.clip(np.searchsorted(cum_s, s, side="right") - 1, 0, line.shape[0] - 2)
    d = line[seg + 1] - line[seg]
    seglen = np.maximum(cum_s[seg + 1] - cum_s[seg], 1e-12)
    t = (s - cum_s[seg]) / seglen
    pts = line[seg] + t[:, None] * d
    return pts, np.arctan2(d[:, 1], d[:, 0])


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


def project_to_polyline_fast(points: np.ndarray, polyline: np.ndarray, cum_s: np.ndarray | None = None,
                             budget: int = 4000):
    """project_to_polyline for many points on long polylines: the nearest segment of a decimated polyline
    first, then the exact projection onto the fine segments around it. Same outputs as project_to_polyline;
    identical whenever the nearest fine segment lies within a coarse segment of the coarse nearest one
    (always, for paths that do not fold back on themselves within a few metres)."""
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    line = np.asarray(polyline, dtype=float)
    n_seg = line.shape[0] - 1
    if n_seg <= 24 or q.shape[0] * n_seg <= budget:
        return project_to_polyline(q, line, cum_s)
    cs = polyline_arclength(line) if cum_s is None else cum_s
    m = max(2, int(np.sqrt(n_seg)))
    knots = np.unique(np.concatenate([np.arange(0, n_seg + 1, m), [n_seg]]))
    _, _, cseg = project_to_polyline(q, line[knots], cs[knots])                 # coarse segment index
    lo = np.maximum(knots[np.maximum(cseg - 1, 0)], 0)                        # fine window start (K,)
    w = 3 * m + 1
    idx = np.minimum(lo[:, None] + np.arange(w)[None, :], n_seg - 1)          # (K, W) fine segments
    a = line[idx]                                                             # (K, W, 2)
    d = line[idx + 1] - a
    dd = np.maximum(np.einsum("kwd,kwd->kw", d, d), _TINY)
    rel = q[:, None, :] - a
    t_raw = np.einsum("kwd,kwd->kw", rel, d) / dd
    t = np.clip(t_raw, 0.0, 1.0)
    diff = rel - t[..., None] * d
    j = np.argmin(np.einsum("kwd,kwd->kw", diff, diff), axis=1)
    k = np.arange(q.shape[0])
    seg = idx[k, j]
    tr = t_raw[k, j]
    tr = np.where((seg == 0) & (tr < 0), tr, np.where((seg == n_seg - 1) & (tr > 1), tr, np.clip(tr, 0, 1)))
    seglen = np.sqrt(dd[k, j])
    s = cs[seg] + tr * seglen
    r, dv = rel[k, j], d[k, j]
    lateral = (dv[:, 0] * r[:, 1] - dv[:, 1] * r[:, 0]) / seglen
    return s, lateral, seg
