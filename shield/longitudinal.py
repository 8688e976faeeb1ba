"""Speed profiles along a fixed path: obstacles (agents in the corridor, stop lines) and the IDM rollout."""

from __future__ import annotations

import numpy as np

from .geometry import project_to_polyline
from .motion import Path, idm_rollout
from .rules.traffic_light import first_crossings, state_at
from .types import LightState


class PathObstacles:
    """Agents and stop lines expressed along a path, at the rollout times (F,) = dt * (1..steps)."""

    def __init__(self, prep, path: Path, dt: float, steps: int, cfg):
        self.cfg = cfg
        self.front = prep.ego.front_offset
        self.end_stop = None          # rear-axle arc length where the path ends and the ego must stop
        self.half_w = 0.5 * prep.ego.width + cfg.proposals.corridor_margin
        times = dt * np.arange(0, steps + 1)
        self.times = times
        ac, av = prep.agents_at(np.maximum(times, 1e-6))             # (N, F+1, 3)
        n = ac.shape[0]
        self.n = n
        if n:
            # agents far from the path's bounding box cannot be obstacles
            lo, hi = path.xy.min(0), path.xy.max(0)
            r = 0.5 * np.hypot(prep.agent_sizes[:, 0], prep.agent_sizes[:, 1])[:, None] + self.half_w + 2.0
            near = av & (ac[..., 0] > lo[0] - r) & (ac[..., 0] < hi[0] + r) & \
                (ac[..., 1] > lo[1] - r) & (ac[..., 1] < hi[1] + r)
            keep = near.any(axis=1)
            ac, av = ac[keep], av[keep] & near[keep]
            sizes = prep.agent_sizes[keep]
            self.n = ac.shape[0]
        if self.n and path.xy.shape[0] >= 2:
            s, lat, seg = project_to_polyline(ac[..., :2].reshape(-1, 2), path.xy, path.cum_s)
            s, lat = s.reshape(ac.shape[:2]), lat.reshape(ac.shape[:2])
            dh = ac[..., 2] - np.interp(s, path.cum_s, path.headings)
            c, sn = np.abs(np.cos(dh)), np.abs(np.sin(dh))
            hl, hw = 0.5 * sizes[:, 0, None], 0.5 * sizes[:, 1, None]
            self.s_lo = s - (hl * c + hw * sn)
            self.s_c = s
            self.lat = lat
            self.ext_lat = hl * sn + hw * c
            v = np.gradient(s, dt, axis=1) if s.shape[1] > 1 else np.zeros_like(s)
            self.v_along = np.maximum(v, 0.0)
            self.valid = av & (s > -10.0) & (s < path.length + 10.0)
        else:
            self.n = 0
        # stop lines on the route: arc length at which the front bumper reaches each one
        self.lines = []
        if prep.stop_lines.shape[0] and path.xy.shape[0] >= 2:
            idx = np.nonzero(prep.on_route)[0]
            if idx.size:
                ps = path.at(path.cum_s)
                tc, sc = first_crossings(ps[0], path.cum_s[1:] + 1.0, ps[1:], self.front,
                                         0.5 * prep.ego.width, prep.stop_lines[idx])
                for j, line in enumerate(idx):
                    if np.isfinite(sc[j]):
                        states = np.array([state_at(prep.light_states[line], prep.light_times, t) for t in times])
                        self.lines.append((float(sc[j]), states))

    def fn(self, lateral_of_s=None):
        """obstacle_fn for idm_rollout; lateral_of_s(s (K,)) -> (K,) ego lateral offset from the path."""
        cfg = self.cfg
        committed = {}

        def obstacle_fn(i, s, v):
            k = s.shape[0]
            gaps, vos, s0s = [], [], []
            if self.n:
                lat_e = np.zeros(k) if lateral_of_s is None else lateral_of_s(s)
                inside = (np.abs(self.lat[None, :, i] - lat_e[:, None]) - self.ext_lat[None, :, i]) < self.half_w
                ahead = self.s_c[None, :, i] > s[:, None]
                m = inside & ahead & self.valid[None, :, i]
                g = np.where(m, self.s_lo[None, :, i] - (s[:, None] + self.front), np.inf)
                j = np.argmin(g, axis=1)
                gmin = g[np.arange(k), j]
                gaps.append(np.where(np.isfinite(gmin), np.maximum(gmin, 1e-3), np.inf))
                vos.append(self.v_along[j, i])
                s0s.append(np.full(k, cfg.proposals.idm_min_gap))
            for li, (s_line, states) in enumerate(self.lines):
                g = s_line - s                      # front bumper to the line
                st = states[min(i, states.size - 1)]
                com = committed.setdefault(li, np.zeros(k, bool))
                active = np.zeros(k, bool)
                if st == LightState.RED:
                    active = ~com
                elif st == LightState.YELLOW:
                    stoppable = v * v <= 2.0 * cfg.comfort_decel * np.maximum(g - cfg.stop_line_margin, 1e-6)
                    com |= ~stoppable & (g > 0)
                    active = ~com
                active &= g > -0.5
                gaps.append(np.where(active, np.maximum(g, 1e-3), np.inf))
                vos.append(np.zeros(k))
                s0s.append(np.full(k, cfg.stop_line_margin))
            if self.end_stop is not None:
                gaps.append(np.full(k, max(self.end_stop, 0.0)) - s + 0.3)
                vos.append(np.zeros(k))
                s0s.append(np.full(k, 0.3))
            if not gaps:
                z = np.zeros((k, 0))
                return z, z, z
            return np.stack(gaps, 1), np.stack(vos, 1), np.stack(s0s, 1)

        return obstacle_fn


def rollout_along(prep, path: Path, v_target, steps: int, dt: float, cfg, lateral_of_s=None, s_max=None,
                  hard: bool = False, end_stop=None):
    """IDM rollout along `path` for K candidate target-speed functions at once (v_target(step, s (K,)) -> (K,)).
    Returns s, v, a: (K, steps + 1)."""
    pc = cfg.proposals
    obs = PathObstacles(prep, path, dt, steps, cfg)
    obs.end_stop = end_stop
    return idm_rollout(prep.v0, prep.a0, dt, steps, v_target, obs.fn(lateral_of_s),
                       accel_max=min(pc.idm_accel_max, cfg.accel_max), decel=cfg.comfort_decel,
                       min_gap=pc.idm_min_gap, headway=pc.idm_headway, delta=pc.idm_delta, a_min=cfg.accel_min,
                       jerk_max=cfg.jerk_max, hard_decel=cfg.hard_emergency_decel if hard else -cfg.accel_min,
                       s_max=s_max)
