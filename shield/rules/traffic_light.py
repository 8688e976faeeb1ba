"""Traffic-light rule: the footprint's front must not cross a red stop line on the route (yellow: DESIGN §4)."""

from __future__ import annotations

import numpy as np

from ..geometry import polyline_arclength, segment_crossings
from ..types import Level, LightState, Violation

RULE = "traffic_light"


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
    i = np.clip(np.searchsorted(light_times, np.asarray(times, float) + 1e-9, side="right") - 1, 0,
                states.shape[1] - 1)
    return states[:, i].astype(int)


def front_points(poses: np.ndarray, front_offset: float, half_width: float) -> np.ndarray:
    """poses (K, 3) rear axle -> (K, 3, 2) front-centre, front-left, front-right bumper points."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    fx, fy = poses[:, 0] + front_offset * c, poses[:, 1] + front_offset * s
    lx, ly = -half_width * s, half_width * c
    return np.stack([np.stack([fx, fy], 1), np.stack([fx + lx, fy + ly], 1), np.stack([fx - lx, fy - ly], 1)],
                    axis=1)


def first_crossings(pose0: np.ndarray, times: np.ndarray, poses: np.ndarray, front_offset: float,
                    half_width: float, stop_lines: np.ndarray):
    """For each stop line (M, 2, 2): time the bumper first crosses it within the horizon (nan if never) and
    the rear-axle arc length s at which it does. Returns (t_cross (M,), s_cross (M,))."""
    m = stop_lines.shape[0]
    p = np.concatenate([pose0[None, :3], poses], axis=0)
    t = np.concatenate([[0.0], times])
    fp = front_points(p, front_offset, half_width)                                   # (T+1, 3, 2)
    a0, a1 = fp[:-1], fp[1:]                                                           # (T, 3, 2)
    q0 = stop_lines[:, None, None, 0, :]
    q1 = stop_lines[:, None, None, 1, :]
    hit, u = segment_crossings(a0[None], a1[None], q0, q1)                            # (M, T, 3)
    u = np.where(hit, u, np.inf).min(axis=2)                                         # (M, T)
    cum = polyline_arclength(p[:, :2])
    seg_len = np.diff(cum)
    tc = np.full(m, np.nan)
    sc = np.full(m, np.nan)
    any_hit = np.isfinite(u)
    for j in np.nonzero(any_hit.any(axis=1))[0]:
        k = int(np.argmax(any_hit[j]))
        tc[j] = t[k] + u[j, k] * (t[k + 1] - t[k])
        sc[j] = cum[k] + u[j, k] * seg_len[k]
    return tc, sc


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
    Returns (K,) bool: the front bumper crosses an on-route stop line while its light is red."""
    k, t_n = poses.shape[:2]
    idx = np.nonzero(np.asarray(on_route, bool))[0]
    if idx.size == 0 or t_n == 0:
        return np.zeros(k, bool)
    lines = stop_lines[idx]
    p = np.concatenate([np.broadcast_to(np.asarray(pose0, float)[:3], (k, 1, 3)), poses], axis=1)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    fx, fy = p[..., 0] + front_offset * c, p[..., 1] + front_offset * s
    lx, ly = -half_width * s, half_width * c
    fp = np.stack([np.stack([fx, fy], -1), np.stack([fx + lx, fy + ly], -1), np.stack([fx - lx, fy - ly], -1)],
                  axis=2)                                                           # (K, T+1, 3, 2)
    a0, a1 = fp[:, :-1], fp[:, 1:]
    hit, u = segment_crossings(a0[None], a1[None], lines[:, None, None, None, 0, :], lines[:, None, None, None, 1, :])
    u = np.where(hit, u, np.inf).min(axis=3)                                        # (L, K, T)
    crossed = np.isfinite(u)
    first = np.argmax(crossed, axis=2)                                              # (L, K)
    any_c = crossed.any(axis=2)
    t_all = np.concatenate([[0.0], times])
    uf = np.take_along_axis(u, first[..., None], axis=2)[..., 0]
    tc = t_all[first] + np.where(any_c, uf, 0.0) * (t_all[first + 1] - t_all[first])
    st = states_at(states[idx], light_times, tc.reshape(-1))                        # (L, L*K)
    st = st[np.arange(idx.size)[:, None], np.arange(idx.size * k).reshape(idx.size, k)]
    return (any_c & (st == LightState.RED)).any(axis=0)
