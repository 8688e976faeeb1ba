"""Polylines `(P, 2)`: arc length, headings, interpolation and projection, written once.

One projection family, `project_to_polyline`, whose options are the variants the stages need:
- `ends`: what happens beyond the first and last points. "extend" (default): the nearest segment is found on
  the polyline itself; when it is an end segment the foot may slide onto its extension (s < 0 or > length).
  "clamp": feet stay on the polyline. "lines": the end segments count as lines running to infinity
  already while the nearest segment is chosen (a point far behind the start projects behind it).
- `lateral`: "line" (default): signed distance to the chosen segment's line, + left of the direction of
  travel. "foot": signed distance to the foot point itself (differs from "line" where a foot is clamped to a vertex).
- the search: every segment (default); `budget`: coarse-to-fine for many points on long polylines;
  `near`: only the two segments beside a given vertex per point (e.g. from a k-d tree).
`project_to_segments` gives the foot on every segment (for callers with their own choice rule), and
`project_to_samples` the cheap variant for paths resampled at a fixed spacing.
"""

from __future__ import annotations

import functools

import numpy as np

from .jit import jit

_TINY = 1e-300  # floor on squared segment lengths: a repeated point gives a zero-length segment, never a NaN
_ENDS = ("extend", "clamp", "lines")
_LATERAL = ("line", "foot")


def polyline_arclength(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length `(P,)` of a polyline `(P, 2)`, starting at 0."""
    p = np.asarray(points, dtype=np.float64)
    out = np.empty(p.shape[0])
    if p.shape[0]:
        _arclength_into(p, out)   # one compiled pass (the route is re-cropped, so re-measured, at every step)
    return out


@jit
def _arclength_into(p, out):
    """polyline_arclength's loop: sqrt(dx^2 + dy^2) per segment (rounding as np.linalg.norm(axis=1) does: the
    generated scenarios depend on it), summed in order as np.cumsum does; `_arclength_reference` is the numpy
    form."""
    out[0] = 0.0
    for i in range(1, p.shape[0]):
        dx, dy = p[i, 0] - p[i - 1, 0], p[i, 1] - p[i - 1, 1]
        out[i] = out[i - 1] + np.sqrt(dx * dx + dy * dy)


def _arclength_reference(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] == 0:
        return np.zeros(0)
    d = np.diff(p[:, :2], axis=0)
    return np.concatenate([[0.0], np.cumsum(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]))])


def polyline_headings(points: np.ndarray) -> np.ndarray:
    """Heading `(P,)` at each vertex of a polyline `(P, 2)`: of the segment leaving it, the last repeats."""
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] < 2:
        return np.zeros(p.shape[0])
    d = np.diff(p[:, :2], axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([h, h[-1:]])


def interpolate_polyline(polyline: np.ndarray, cum_s: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points `(K, 2)` and segment headings `(K,)` at arc lengths `s (K,)` (linear extrapolation past the ends)."""
    line = np.ascontiguousarray(polyline, dtype=np.float64)
    s = np.ascontiguousarray(s, dtype=np.float64).reshape(-1)
    pts, d = np.empty((s.size, 2)), np.empty((s.size, 2))
    _interpolate_loop(line, np.ascontiguousarray(cum_s, dtype=np.float64), s, pts, d)
    # the headings by numpy's arctan2 (a compiled one may round differently)
    return pts, np.arctan2(d[:, 1], d[:, 0])


@jit
def _interpolate_loop(line, cum_s, s, pts, d):
    """interpolate_polyline's points into pts (K, 2) and each one's segment vector into d (K, 2): the
    segment whose start is the last vertex at or before s (the first or last segment beyond the ends), with
    numpy's arithmetic (a compiled loop: a dozen numpy calls otherwise; this function is also its reference)."""
    last = line.shape[0] - 2
    for k in range(s.size):
        j = min(max(np.searchsorted(cum_s, s[k], side="right") - 1, 0), last)
        dx, dy = line[j + 1, 0] - line[j, 0], line[j + 1, 1] - line[j, 1]
        t = (s[k] - cum_s[j]) / max(cum_s[j + 1] - cum_s[j], 1e-12)
        pts[k, 0], pts[k, 1] = line[j, 0] + t * dx, line[j, 1] + t * dy
        d[k, 0], d[k, 1] = dx, dy


def _bounds(ends: str, seg_index: np.ndarray, n_seg: int):
    """Clip bounds of the fraction along each candidate segment while the nearest one is chosen."""
    if ends == "lines":
        return (np.where(seg_index == 0, -np.inf, 0.0), np.where(seg_index == n_seg - 1, np.inf, 1.0))
    return 0.0, 1.0


def _feet(q: np.ndarray, a: np.ndarray, d: np.ndarray, dd: np.ndarray, lo, hi, foot: bool):
    """Feet of points `q (K, 2)` on candidate segments a -> a + d: shared `(S, 2)` or per point `(K, W, 2)`.
    Returns rel (K, S, 2), t_raw (K, S) unclipped fraction, t (K, S) clipped to [lo, hi], dist2 (K, S)."""
    rel = q[:, None, :] - a
    t_raw = (np.einsum("ksd,sd->ks", rel, d) if a.ndim == 2 else np.einsum("ksd,ksd->ks", rel, d)) / dd
    t = np.clip(t_raw, lo, hi)
    # "foot" measures q - foot (as the callers that report that distance always did); "line" the cheaper rel - t d
    diff = q[:, None, :] - (a + t[..., None] * d) if foot else rel - t[..., None] * d
    return rel, t_raw, t, np.einsum("ksd,ksd->ks", diff, diff)


def _check(ends: str, lateral: str) -> None:
    if ends not in _ENDS:
        raise ValueError(f"polyline projection: ends must be one of {_ENDS}, got {ends!r}")
    if lateral not in _LATERAL:
        raise ValueError(f"polyline projection: lateral must be one of {_LATERAL}, got {lateral!r}")


def project_to_polyline(points: np.ndarray, polyline: np.ndarray, cum_s: np.ndarray | None = None, *,
                        ends: str = "extend", lateral: str = "line", budget: int | None = None,
                        near: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest point on a polyline `(P, 2)`, P >= 2, for each of `points (K, 2)` (see the module doc for options).

    cum_s: the polyline's arc length `(P,)` when known (else computed). budget: above K * (P - 1) candidate
    pairs (and 24 segments), the nearest segment of a decimated polyline is found first and only the fine
    segments around it are searched; identical to the full search whenever the nearest fine segment lies
    within a coarse segment of the coarse nearest one (always, for points near a path that does not fold back
    on itself within a few metres; a point far off, near a centre of curvature, may get a foot up to about
    1e-4 of its distance farther than the nearest). near: `(K,)` vertex index per point; only the segments
    on either side are searched.
    Returns s `(K,)` arc length of the foot, lateral `(K,)` signed offset, seg `(K,)` segment index.
    """
    _check(ends, lateral)
    q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    line = np.ascontiguousarray(polyline, dtype=np.float64)
    n_seg = line.shape[0] - 1
    cs = polyline_arclength(line) if cum_s is None else np.ascontiguousarray(cum_s, dtype=np.float64)
    if near is not None:
        idx = np.clip(np.asarray(near, dtype=np.int64)[:, None] + np.array([-1, 0]), 0, n_seg - 1)
    elif budget is not None and n_seg > 24 and q.shape[0] * n_seg > budget:
        knots, m = _coarse_knots(n_seg)
        cseg = np.empty(q.shape[0], np.int64)   # the coarse segment of each point: every coarse one searched
        _project_loop(q, line[knots], cs[knots], _ALL, _ENDS.index(ends), False, np.empty(q.shape[0]),
                      np.empty(q.shape[0]), cseg)
        idx = np.empty((q.shape[0], 3 * m + 1), np.int64)   # (K, W) fine segments from the one before it
        _fine_windows(knots, cseg, n_seg - 1, idx)
    else:
        idx = _ALL  # every segment, for every point
    s = np.empty(q.shape[0])
    lat = np.empty(q.shape[0])
    seg = np.empty(q.shape[0], np.int64)
    _project_loop(q, line, cs, np.ascontiguousarray(idx, dtype=np.int64), _ENDS.index(ends), lateral == "foot",
                  s, lat, seg)
    return s, lat, seg


_ALL = np.zeros((0, 0), np.int64)


@functools.lru_cache(maxsize=64)
def _coarse_knots(n_seg: int) -> tuple[np.ndarray, int]:
    """The decimated polyline's vertices for a coarse-to-fine search over n_seg segments (every m-th and the
    last, m = max(2, int(sqrt(n_seg)))), and m; read-only, shared by every search of that length."""
    m = max(2, int(np.sqrt(n_seg)))
    knots = np.unique(np.concatenate([np.arange(0, n_seg + 1, m), [n_seg]]))
    knots.flags.writeable = False
    return knots, m


@jit
def _fine_windows(knots, cseg, last, idx):
    """idx (K, W): the fine segments searched for each point, W from the start of the coarse segment before
    its own (cseg), capped at `last` (numpy's min(max(knots[max(cseg - 1, 0)], 0) + arange(W), last))."""
    for k in range(idx.shape[0]):
        lo = max(knots[max(cseg[k] - 1, 0)], 0)
        for w in range(idx.shape[1]):
            idx[k, w] = min(lo + w, last)


@jit
def _project_loop(q, line, cs, idx, ends, foot, s_out, lat_out, seg_out):
    """The nearest foot of each point q[k] (K, 2) among the segments idx[k] (or all, when idx has no columns)
    of `line` (P, 2); ends: 0 extend, 1 clamp, 2 lines. Writes s, lateral, segment index (a compiled loop:
    per point and candidate segment, no (K, S) arrays; this function is also its reference)."""
    n_seg = line.shape[0] - 1
    every = idx.shape[1] == 0
    w_n = n_seg if every else idx.shape[1]
    for k in range(q.shape[0]):
        qx, qy = q[k, 0], q[k, 1]
        best, bj, bt_raw, bt = np.inf, 0, 0.0, 0.0
        for w in range(w_n):
            j = w if every else idx[k, w]
            ax, ay = line[j, 0], line[j, 1]
            dx, dy = line[j + 1, 0] - ax, line[j + 1, 1] - ay
            dd = max(dx * dx + dy * dy, _TINY)
            rx, ry = qx - ax, qy - ay
            t_raw = (rx * dx + ry * dy) / dd
            lo = -np.inf if (ends == 2 and j == 0) else 0.0
            hi = np.inf if (ends == 2 and j == n_seg - 1) else 1.0
            t = min(max(t_raw, lo), hi)
            # "foot" measures q - foot (as the callers that report that distance always did); "line" rel - t d
            if foot:
                ex, ey = qx - (ax + t * dx), qy - (ay + t * dy)
            else:
                ex, ey = rx - t * dx, ry - t * dy
            d2 = ex * ex + ey * ey
            if w == 0 or d2 < best:  # the first minimum (numpy's argmin; a NaN point keeps its NaN)
                best, bj, bt_raw, bt = d2, j, t_raw, t
        ax, ay = line[bj, 0], line[bj, 1]
        dx, dy = line[bj + 1, 0] - ax, line[bj + 1, 1] - ay
        dd = max(dx * dx + dy * dy, _TINY)
        tr = bt
        if ends == 0:
            past_end = (bj == 0 and bt_raw < 0) or (bj == n_seg - 1 and bt_raw > 1)
            tr = bt_raw if past_end else min(max(bt_raw, 0.0), 1.0)
        seglen = np.sqrt(dd)
        s_out[k] = cs[bj] + tr * seglen
        seg_out[k] = bj
        cross = dx * (qy - ay) - dy * (qx - ax)
        if not foot:
            lat_out[k] = cross / seglen
        else:
            if ends == 0:  # the foot may have moved onto the extension: measure to where it ended up
                fx, fy = qx - (ax + tr * dx), qy - (ay + tr * dy)
                dist = np.sqrt(fx * fx + fy * fy)
            else:
                dist = np.sqrt(best)
            lat_out[k] = np.sign(cross) * dist


def project_to_segments(points: np.ndarray, polyline: np.ndarray, cum_s: np.ndarray | None = None, *,
                        ends: str = "lines") -> tuple[np.ndarray, np.ndarray]:
    """The foot of each of `points (K, 2)` on every segment of `polyline (P, 2)`: arc length `(K, P-1)` and
    distance `(K, P-1)`, for callers that choose among them by their own rule (e.g. continuity along a log).
    ends: "lines" or "clamp" as in `project_to_polyline`."""
    if ends not in ("lines", "clamp"):
        raise ValueError(f"project_to_segments: ends must be 'lines' or 'clamp', got {ends!r}")
    q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    line = np.asarray(polyline, dtype=np.float64)
    n_seg = line.shape[0] - 1
    cs = polyline_arclength(line) if cum_s is None else cum_s
    a = line[:-1]
    d = line[1:] - a
    dd = np.maximum(np.einsum("sd,sd->s", d, d), _TINY)
    tlo, thi = _bounds(ends, np.arange(n_seg), n_seg)
    _, _, t, dist2 = _feet(q, a, d, dd, tlo, thi, True)
    return cs[None, :-1] + t * np.sqrt(dd)[None], np.sqrt(dist2)


def project_to_samples(points: np.ndarray, samples: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Along-path (m from the first sample) and lateral (+ left) coordinates of points against a path
    resampled every `spacing` m: nearest sample, refined on its tangent (no segment search; exact on
    straight stretches, within spacing^2 * curvature / 2 on curves).

    samples: `(K, 3)` [x, y, heading] with points `(..., 2)`; or one path per row, `(B, K, 3)` with points
    `(B, Q, 2)`. Returns two arrays shaped as the points without their last axis."""
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim == 3:  # one path per row: line the samples up behind the rows' point axis
        samples = samples[:, None]
    dx = points[..., 0, None] - samples[..., 0]  # (..., K)
    dy = points[..., 1, None] - samples[..., 1]
    near = np.argmin(dx * dx + dy * dy, axis=-1)[..., None]
    ex = np.take_along_axis(dx, near, -1)[..., 0]
    ey = np.take_along_axis(dy, near, -1)[..., 0]
    h = np.take_along_axis(np.broadcast_to(samples[..., 2], dx.shape), near, -1)[..., 0]
    c, s = np.cos(h), np.sin(h)
    return near[..., 0] * spacing + c * ex + s * ey, -s * ex + c * ey


@jit
def interp_at(x, xp, fp, j):
    """np.interp(x, xp, fp) for one x, where j is the index of the last xp <= x (-1 below xp[0]; xp increasing):
    numpy's arithmetic, for compiled callers (np.searchsorted(xp, x, "right") - 1 gives j)."""
    n = xp.size
    if np.isnan(x):
        return x
    if j < 0:
        return fp[0]
    if j >= n - 1 or xp[j] == x:
        return fp[min(j, n - 1)]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if np.isnan(out):
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@jit
def interp_scalar(x, xp, fp):
    """np.interp(x, xp, fp) for one x (xp increasing): its knot by a binary search, numpy's arithmetic
    (interp_at). For compiled loops: numba's own np.interp of a scalar costs about three times as much."""
    if xp.size == 1:       # numpy's one-knot case: fp[0] for every x, nan included
        return fp[0]
    return interp_at(x, xp, fp, np.searchsorted(xp, x, side="right") - 1)
