"""Motion from poses (finite differences over time), prediction interpolation, and path re-timing (IDM)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from align2act.core.jit import jit

from .geometry import polyline_arclength, wrap_angle


@dataclass
class Motion:
    """Quantities at each proposal time (T,), derived with the current state prepended at t = 0.
    s: arc length of the rear axle from now; speed signed (+ forward); curvature nan where the step is too
    short to measure it."""

    s: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    jerk: np.ndarray
    yaw_rate: np.ndarray
    curvature: np.ndarray


def derive_motion(pose0: np.ndarray, v0: float, a0: float, times: np.ndarray, poses: np.ndarray,
                  min_step: float = 0.2) -> Motion:
    """pose0: (3,) now; times: (T,); poses: (T, 3). Speeds from segment displacement over time (at segment
    mid-times, then interpolated to the pose times), accelerations and jerks by differences of those; the
    first jerk is nan: it would mix the measured a0 with a finite-difference estimate (off by ~25 % on a
    0.1 s grid), and continuity with the current state is the reach check's job. The one-trajectory case of
    derive_motion_batch (one compiled pass)."""
    return Motion(*_motion_rows(pose0, v0, a0, times, np.asarray(poses, float)[None], min_step)[:, 0])


def interp_predictions(boxes: np.ndarray, valid: np.ndarray, pred_times: np.ndarray, times: np.ndarray):
    """Linear interpolation of predicted box centres to query times.
    boxes: (N, H, 3); valid: (N, H); pred_times: (H,) increasing; times: (T,).
    Returns (N, T, 3) and validity (N, T): both neighbours valid and t within one grid step of the range
    (within one step outside the range the first/last two samples are extrapolated)."""
    n, h = boxes.shape[:2]
    if n == 0 or h == 0:
        return np.zeros((n, times.size, 3)), np.zeros((n, times.size), bool)
    if h == 1:
        return np.repeat(boxes, times.size, axis=1), np.repeat(valid, times.size, axis=1)
    times = np.ascontiguousarray(times, dtype=float)
    pred_key = np.ascontiguousarray(pred_times, dtype=float).tobytes()
    qi = _grid_indices(times.tobytes(), pred_key)
    if qi is not None:  # query times on the (uniform) prediction grid -> plain indexing, no interpolation
        return boxes[:, qi], valid[:, qi]
    step = _median_step(pred_key)
    out = np.empty((n, times.size, 3))
    ok = np.empty((n, times.size), np.bool_)
    _interp_boxes(np.ascontiguousarray(boxes, dtype=float), np.ascontiguousarray(valid, dtype=np.bool_),
                  np.ascontiguousarray(pred_times, dtype=float), times, step, out, ok)
    return out, ok


@functools.lru_cache(maxsize=64)
def _grid_indices(times_key: bytes, pred_key: bytes) -> np.ndarray | None:
    """The prediction-grid index of each query time (as bytes), or None when a time is not on the grid (or the
    grid is not increasing at its start). Both grids repeat at every step of a run: decided once per pair."""
    times, pred_times = np.frombuffer(times_key, dtype=np.float64), np.frombuffer(pred_key, dtype=np.float64)
    step = float(pred_times[1] - pred_times[0])
    if step <= 0 or times.size == 0:
        return None
    q = (times - pred_times[0]) / step
    qi = np.rint(q).astype(int)
    if qi.min() >= 0 and qi.max() < pred_times.size and np.abs(q - qi).max() < 1e-6 and \
            np.abs(pred_times[qi] - times).max() < 1e-6 * max(step, 1.0):
        qi.flags.writeable = False
        return qi
    return None


@functools.lru_cache(maxsize=16)
def _median_step(key: bytes) -> float:
    """The median spacing of the prediction times (as bytes): the same grid at every step of a run."""
    return float(np.median(np.diff(np.frombuffer(key, dtype=np.float64))))


@jit
def _interp_boxes(boxes, valid, pred_times, times, step, out, ok):
    """interp_predictions off the grid, into out (N, T, 3) and ok (N, T): between the neighbouring samples
    (heading along the shorter way round), up to one grid step outside the prediction range extrapolated
    linearly (t = 0 before a 0.1 s grid) (a compiled loop; this function is also its reference)."""
    h = pred_times.size
    for t in range(times.size):
        q = times[t]
        i1 = min(max(np.searchsorted(pred_times, q, side="left"), 1), h - 1)
        i0 = i1 - 1
        span = pred_times[i1] - pred_times[i0]
        w = min(max((q - pred_times[i0]) / (span if span > 0 else 1.0), -1.0), 2.0)
        in_range = q >= pred_times[0] - step - 1e-9 and q <= pred_times[h - 1] + step + 1e-9
        for n in range(boxes.shape[0]):
            for j in range(2):
                out[n, t, j] = boxes[n, i0, j] + w * (boxes[n, i1, j] - boxes[n, i0, j])
            d = np.pi - (np.pi - (boxes[n, i1, 2] - boxes[n, i0, 2])) % (2.0 * np.pi)
            out[n, t, 2] = boxes[n, i0, 2] + w * (np.pi if d == -np.pi else d)
            ok[n, t] = valid[n, i0] and valid[n, i1] and in_range


# ------------------------------------------------------------------------------------- paths


@dataclass
class PathFrame:
    """A rear-axle path: xy (S, 2), headings (S,) unwrapped, cum_s (S,) arc length from the first point."""

    xy: np.ndarray
    headings: np.ndarray
    cum_s: np.ndarray

    @classmethod
    def from_poses(cls, poses: np.ndarray, extend: float = 0.0) -> PathFrame:
        """Poses (S, 3) -> path, dropping repeated points; `extend` m appended along the final heading."""
        p = np.asarray(poses, float)
        keep = np.concatenate([[True], np.hypot(*np.diff(p[:, :2], axis=0).T) > 1e-6])
        p = p[keep]
        if extend > 0:
            h = p[-1, 2]
            p = np.vstack([p, [p[-1, 0] + extend * np.cos(h), p[-1, 1] + extend * np.sin(h), h]])
        hd = np.unwrap(p[:, 2])
        return cls(p[:, :2].copy(), hd, polyline_arclength(p[:, :2]))

    @property
    def length(self) -> float:
        return float(self.cum_s[-1])

    def vertex_poses(self) -> np.ndarray:
        """self.at(self.cum_s), the poses at the vertices (S, 3), without the interpolation: np.interp at a
        knot returns the knot's value (so the two are equal where the arc lengths strictly increase)."""
        if self.xy.shape[0] < 2 or not (self.cum_s[1:] > self.cum_s[:-1]).all():
            return self.at(self.cum_s)
        return np.column_stack([self.xy, wrap_angle(self.headings)])

    def at(self, s: np.ndarray) -> np.ndarray:
        """Poses (K, 3) at arc lengths s (clamped to [0, length]; a 1-point path repeats its point)."""
        s = np.minimum(np.maximum(np.asarray(s, float), 0.0), self.length)   # np.clip, less overhead
        if self.xy.shape[0] == 1:
            return np.repeat(np.concatenate([self.xy[0], self.headings[:1]])[None], s.size, axis=0)
        x = np.interp(s, self.cum_s, self.xy[:, 0])
        y = np.interp(s, self.cum_s, self.xy[:, 1])
        h = np.interp(s, self.cum_s, self.headings)
        return np.stack([x, y, wrap_angle(h)], axis=1)


def stop_profile(v0: float, a0: float, dt: float, steps: int, decel: float, jerk_max: float):
    """Deceleration to standstill: jerk-limited ramp from a0 to -decel, then hold until v = 0.
    Returns s, v, a: (steps+1,) with index 0 = now."""
    s = np.zeros(steps + 1)
    v = np.zeros(steps + 1)
    a = np.zeros(steps + 1)
    v[0], a[0] = max(v0, 0.0), min(a0, 0.0)
    for i in range(steps):
        ai = max(a[i] - jerk_max * dt, -decel) if v[i] > 0 else 0.0
        vn = max(v[i] + ai * dt, 0.0)
        s[i + 1] = s[i] + 0.5 * (v[i] + vn) * dt
        v[i + 1], a[i + 1] = vn, (vn - v[i]) / dt
    return s, v, a


def derive_motion_batch(pose0: np.ndarray, v0: float, a0: float, times: np.ndarray, poses: np.ndarray,
                        min_step: float = 0.2) -> Motion:
    """derive_motion for K trajectories at once: poses (K, T, 3) -> Motion with (K, T) arrays (same
    definitions: signed segment speeds at mid-times interpolated to the pose times, etc.). One compiled pass
    (`_motion_batch`): the scorer calls this for every candidate set, where a dozen small numpy calls cost more
    than their arithmetic."""
    return Motion(*_motion_rows(pose0, v0, a0, times, poses, min_step))


def _motion_rows(pose0, v0, a0, times, poses, min_step) -> np.ndarray:
    """(6, K, T): s, speed, accel, jerk, yaw rate, curvature of poses (K, T, 3), by `_motion_batch`."""
    poses = np.ascontiguousarray(poses, dtype=float)
    times = np.ascontiguousarray(times, dtype=float)
    out = np.empty((6,) + poses.shape[:2])
    _motion_batch(np.asarray(pose0, float)[:3].copy(), float(v0), float(a0), times, poses, float(min_step), out)
    return out


@jit
def _motion_batch(pose0, v0, a0, times, poses, min_step, out):
    """derive_motion's definitions for each of K trajectories, into out (6, K, T): s, speed, accel, jerk,
    yaw rate, curvature (a compiled loop; this function is also its reference)."""
    k_n, t_n = poses.shape[0], poses.shape[1]
    dt = np.empty(t_n)
    xs = np.empty(t_n + 1)        # knots of the speed interpolation: t = 0, then the segment mid-times
    xs[0] = 0.0
    prev_t = 0.0
    for i in range(t_n):
        dt[i] = times[i] - prev_t
        xs[i + 1] = prev_t + 0.5 * dt[i]
        prev_t = times[i]
    # the interpolation's index and weight per pose time, shared by all trajectories
    jj = np.empty(t_n, np.int64)
    ww = np.empty(t_n)
    for i in range(t_n):
        j = np.searchsorted(xs, times[i], side="right") - 1
        j = min(max(j, 0), t_n - 1)
        jj[i] = j
        ww[i] = min(max((times[i] - xs[j]) / (xs[j + 1] - xs[j]), 0.0), 1.0)
    ys = np.empty(t_n + 1)
    for k in range(k_n):
        px, py, ph = pose0[0], pose0[1], pose0[2]
        cum = 0.0
        ys[0] = v0
        for i in range(t_n):
            x, y, h = poses[k, i, 0], poses[k, i, 1], poses[k, i, 2]
            dx, dy = x - px, y - py
            dist = np.hypot(dx, dy)
            d = np.pi - (np.pi - (h - ph)) % (2.0 * np.pi)
            dpsi = np.pi if d == -np.pi else d
            hmid = ph + 0.5 * dpsi
            sign = -1.0 if dx * np.cos(hmid) + dy * np.sin(hmid) < 0 else 1.0
            ys[i + 1] = sign * dist / dt[i]
            cum += dist
            out[0, k, i] = cum
            out[4, k, i] = dpsi / dt[i]
            out[5, k, i] = dpsi / max(dist, 1e-12) if dist >= min_step else np.nan
            px, py, ph = x, y, h
        v_prev, a_prev = v0, a0
        for i in range(t_n):
            j = jj[i]
            v = ys[j] + ww[i] * (ys[j + 1] - ys[j])
            acc = (v - v_prev) / dt[i]
            out[1, k, i] = v
            out[2, k, i] = acc
            out[3, k, i] = np.nan if i == 0 else (acc - a_prev) / dt[i]
            v_prev, a_prev = v, acc
