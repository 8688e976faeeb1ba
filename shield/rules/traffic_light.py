"""Traffic-light rule: the footprint's front must not cross a red stop line on the route (yellow: DESIGN §4)."""

from __future__ import annotations

import numpy as np

from align2act.core.jit import jit

from ..geometry import crossing_fraction, polyline_arclength
from ..types import Level, LightState, Violation

RULE = "traffic_light"
_RED = int(LightState.RED)   # a plain int for the compiled loop


def state_at(states: np.ndarray, light_times: np.ndarray, t: float) -> int:
    """Light state (M-row `states` (H,)) holding at time t: the last sample at or before t (first if earlier)."""
    if states.size == 0:
        return int(LightState.UNKNOWN)
    i = int(np.clip(np.searchsorted(light_times, t + 1e-9, side="right") - 1, 0, states.size - 1))
    return int(states[i])


def states_at(states: np.ndarray, light_times: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Vectorised state_at: states (M, H), light_times (H,), times (F,) -> (M, F) ints."""
    states = np.asarray(states).reshape(-1, np.asarray(light_times).size) if np.size(states) else \
        np.zeros((np.asarray(states).shape[0] if np.ndim(states) else 0, 0), int)
    m = states.shape[0]
    if states.shape[1] == 0:
        return np.full((m, np.size(times)), int(LightState.UNKNOWN))
    i = np.minimum(np.maximum(np.searchsorted(light_times, np.asarray(times, float) + 1e-9, side="right") - 1, 0),
                   states.shape[1] - 1)   # np.clip, without its overhead
    return states[:, i].astype(int)


def first_crossings(pose0: np.ndarray, times: np.ndarray, poses: np.ndarray, front_offset: float,
                    half_width: float, stop_lines: np.ndarray):
    """For each stop line (M, 2, 2): time the bumper (centre, left and right corner) first crosses it within
    the horizon (nan if never) and the rear-axle arc length s at which it does. Returns (t_cross (M,),
    s_cross (M,)). One compiled pass (`_first_crossings`), the hit as segment_crossings defines it."""
    m = stop_lines.shape[0]
    tc, sc = np.full(m, np.nan), np.full(m, np.nan)
    if m and len(times):
        _first_crossings(np.asarray(pose0, float)[:3].copy(), np.ascontiguousarray(times, dtype=float),
                         np.ascontiguousarray(poses, dtype=float), float(front_offset), float(half_width),
                         np.ascontiguousarray(stop_lines, dtype=float), tc, sc)
    return tc, sc


@jit
def _bumper_crossing(px, py, ph, x, y, h, front, half_w, q0x, q0y, sx, sy):
    """Smallest fraction along one rear-axle step (px, py, ph) -> (x, y, h) at which the front bumper's centre,
    left or right corner crosses the line from (q0x, q0y) along (sx, sy); inf if none does. A hit as
    segment_crossings defines it: proper or touching, |denominator| > 1e-12."""
    c0, s0, c1, s1 = np.cos(ph), np.sin(ph), np.cos(h), np.sin(h)
    u_min = np.inf
    for side in (0.0, 1.0, -1.0):
        a0x = px + front * c0 - side * half_w * s0
        a0y = py + front * s0 + side * half_w * c0
        rx = x + front * c1 - side * half_w * s1 - a0x
        ry = y + front * s1 + side * half_w * c1 - a0y
        u_min = min(u_min, crossing_fraction(a0x, a0y, rx, ry, q0x, q0y, sx, sy))
    return u_min


@jit
def _first_crossings(pose0, times, poses, front, half_w, lines, tc, sc):
    """first_crossings into tc, sc (M,) (a compiled loop; this function is also its reference)."""
    for ln in range(lines.shape[0]):
        q0x, q0y, q1x, q1y = lines[ln, 0, 0], lines[ln, 0, 1], lines[ln, 1, 0], lines[ln, 1, 1]
        sx, sy = q1x - q0x, q1y - q0y
        px, py, ph, pt, cum = pose0[0], pose0[1], pose0[2], 0.0, 0.0
        for t in range(times.size):
            x, y, h = poses[t, 0], poses[t, 1], poses[t, 2]
            seg = np.hypot(x - px, y - py)
            u_min = _bumper_crossing(px, py, ph, x, y, h, front, half_w, q0x, q0y, sx, sy)
            if u_min < np.inf:
                tc[ln] = pt + u_min * (times[t] - pt)
                sc[ln] = cum + u_min * seg
                break
            px, py, ph, pt, cum = x, y, h, times[t], cum + seg


def traffic_light_rule(pose0: np.ndarray, times: np.ndarray, poses: np.ndarray, speeds: np.ndarray, v0: float,
                       front_offset: float, half_width: float, stop_lines: np.ndarray, states: np.ndarray,
                       light_times: np.ndarray, on_route: np.ndarray, comfort_decel: float = 3.0,
                       stop_margin: float = 0.5) -> list:
    """pose0: (3,) now; times (T,), poses (T, 3) rear axle, speeds (T,); stop_lines (M, 2, 2);
    states (M, H) LightState at light_times (H,); on_route (M,) bool.
    RED when the front crosses -> CRITICAL. YELLOW when the front crosses -> CRITICAL only if, from the state
    the ego had when the light turned yellow (or now), a stop before the line needed <= comfort_decel
    ("stop if you can"); otherwise it proceeds with caution (no violation)."""
    out = []
    if stop_lines.shape[0] == 0 or times.size == 0:
        return out
    idx = np.nonzero(np.asarray(on_route, bool))[0]
    if idx.size == 0:
        return out
    tc, sc = first_crossings(pose0, times, poses, front_offset, half_width, stop_lines[idx])
    t_all = np.concatenate([[0.0], times])
    v_all = np.concatenate([[v0], speeds])
    s_all = polyline_arclength(np.concatenate([pose0[None, :3], poses])[:, :2])
    for j, line in enumerate(idx):
        if not np.isfinite(tc[j]):
            continue
        st = state_at(states[line], light_times, tc[j])
        v_cross = float(np.interp(tc[j], t_all, v_all))
        if st == LightState.RED:
            out.append(Violation(RULE, Level.CRITICAL, float(tc[j]), -1, v_cross, 0.0, f"red_light line={line}"))
        elif st == LightState.YELLOW:
            # when did it turn yellow (within the run of yellow samples ending at the crossing)?
            row = states[line]
            k = int(np.clip(np.searchsorted(light_times, tc[j] + 1e-9, side="right") - 1, 0, row.size - 1))
            k0 = k
            while k0 > 0 and row[k0 - 1] == LightState.YELLOW:
                k0 -= 1
            t_y = 0.0 if k0 == 0 else float(light_times[k0])
            v_y = float(np.interp(t_y, t_all, v_all))
            gap = float(sc[j] - np.interp(t_y, t_all, s_all)) - stop_margin
            need = np.inf if gap <= 0 else v_y * v_y / (2.0 * gap)
            if need <= comfort_decel:
                out.append(Violation(RULE, Level.CRITICAL, float(tc[j]), -1, float(need), comfort_decel,
                                     f"yellow_light_stoppable line={line}"))
    return out


def red_crossings(pose0: np.ndarray, times: np.ndarray, poses: np.ndarray, front_offset: float,
                  half_width: float, stop_lines: np.ndarray, states: np.ndarray, light_times: np.ndarray,
                  on_route: np.ndarray) -> np.ndarray:
    """Vectorised red-light test for K trajectories: poses (K, T, 3) rear axle at times (T,).
    Returns (K,) bool: the front bumper (centre, left and right corner) first crosses an on-route stop line
    while its light is red (the light's state at the crossing time, interpolated within the step, as
    `state_at`). One compiled pass (`_red_crossings`): the scorer runs it on every candidate set."""
    k, t_n = poses.shape[:2]
    idx = np.nonzero(np.asarray(on_route, bool))[0]
    out = np.zeros(k, bool)
    if idx.size == 0 or t_n == 0:
        return out
    light_times = np.ascontiguousarray(light_times, dtype=float)
    st = np.asarray(states)[idx].reshape(idx.size, light_times.size) if light_times.size else \
        np.full((idx.size, 1), int(LightState.UNKNOWN))
    _red_crossings(np.asarray(pose0, float)[:3].copy(), np.ascontiguousarray(times, dtype=float),
                   np.ascontiguousarray(poses, dtype=float), float(front_offset), float(half_width),
                   np.ascontiguousarray(stop_lines[idx], dtype=float), np.ascontiguousarray(st, dtype=np.int64),
                   light_times if light_times.size else np.zeros(1), out)
    return out


@jit
def _red_crossings(pose0, times, poses, front, half_w, lines, states, light_times, out):
    """red_crossings' test per trajectory and line, into out (K,) (a compiled loop; this function is also its
    reference). segment_crossings' definition of a hit (proper or touching, |denominator| > 1e-12)."""
    k_n, t_n = poses.shape[0], poses.shape[1]
    h_n = light_times.size
    for k in range(k_n):
        for ln in range(lines.shape[0]):
            q0x, q0y, q1x, q1y = lines[ln, 0, 0], lines[ln, 0, 1], lines[ln, 1, 0], lines[ln, 1, 1]
            sx, sy = q1x - q0x, q1y - q0y
            px, py, ph, pt = pose0[0], pose0[1], pose0[2], 0.0
            for t in range(t_n):
                x, y, h = poses[k, t, 0], poses[k, t, 1], poses[k, t, 2]
                u_min = _bumper_crossing(px, py, ph, x, y, h, front, half_w, q0x, q0y, sx, sy)
                if u_min < np.inf:
                    tc = pt + u_min * (times[t] - pt)
                    i = min(max(np.searchsorted(light_times, tc + 1e-9, side="right") - 1, 0), h_n - 1)
                    if states[ln, i] == _RED:
                        out[k] = True
                    break           # only the first crossing of a line counts
                px, py, ph, pt = x, y, h, times[t]
