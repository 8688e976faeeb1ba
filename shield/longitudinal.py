"""Speed profiles along a fixed path: obstacles (agents in the corridor, stop lines) and the IDM rollout.

Everything that does not depend on the ego's own rollout is computed once per path, vectorised over agents and
steps: the agents' projections onto the path (at 0.5 s samples, interpolated to the rollout steps), their
corridor occupancy for each lateral offset of the ego, and the light state of each stop line at each step. The
IDM loop itself is a compiled scalar loop over steps and candidates (`align2act.core.jit`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from align2act.core.cache import IdentityCache
from align2act.core.geometry import bounding_box
from align2act.core.gradient import gradient_at, uniform_spacing
from align2act.core.idm import IDMParams
from align2act.core.jit import jit
from align2act.core.polyline import interp_at, interp_scalar

from .geometry import FAST_PROJECTION_BUDGET, project_to_polyline
from .motion import PathFrame
from .rules.traffic_light import first_crossings, states_at
from .types import LightState

_LINE_BACK_M = 1.5           # a red line up to this far behind the front bumper still holds the ego
_PROJECT_EVERY_S = 0.5       # project agents onto the path every 0.5 s, interpolate between
_END_MARGIN_M = 0.3          # the rear axle stops this far beyond end_stop at most (IDM standstill gap)
_OCCLUDER_LEAD_M = 5.0       # m ahead at which a rollout reads an occluder's speed cap
_RED, _YELLOW = int(LightState.RED), int(LightState.YELLOW)   # plain ints for the compiled loop


class PathObstacles:
    """Agents and stop lines expressed along a path at the rollout steps 0..steps (dt apart).

    group_lateral: (G, S) ego lateral offset from the path at each path vertex, one row per candidate group
    (None: one group driving on the path). Arrays built here:
    lead_lo (G, F, N) arc length of the agent's near edge along the path where it occupies (or, within
    CROSSING_LOOKAHEAD_S, will occupy) the group's corridor, inf otherwise; lead_c (G, F, N) its centre (-inf
    when not an obstacle); lead_v (F, N) its speed along the path (>= 0); lines: s of the front bumper at each
    on-route stop line (L,) and states (F, L)."""

    def __init__(self, prep, path: PathFrame, dt: float, steps: int, cfg, group_lateral: np.ndarray | None = None):
        self.cfg = cfg
        self.front = prep.ego.front_offset
        self.half_w = 0.5 * prep.ego.width + cfg.proposals.corridor_margin
        f = steps + 1
        self.f = f
        g = 1 if group_lateral is None else group_lateral.shape[0]
        self.g = g
        self.n = 0
        self.cap_s = None          # (S,) speed cap along the path near standing pedestrians/cyclists, or None
        if prep.agent_boxes.shape[0] and path.xy.shape[0] >= 2:
            self._agents(prep, path, dt, steps, group_lateral)   # sets lead_lo, lead_c, lead_v and n > 0 ...
        if not self.n:                                            # ... or there is no agent obstacle
            self.lead_lo = np.full((g, f, 0), np.inf)
            self.lead_c = np.full((g, f, 0), -np.inf)
            self.lead_v = np.zeros((f, 0))
        self.line_s = np.zeros(0)
        self.line_states = np.zeros((f, 0), int)
        if prep.stop_lines.shape[0] and path.xy.shape[0] >= 2:
            idx = np.nonzero(prep.on_route)[0]
            if idx.size:
                ps = path.vertex_poses()
                # start the search behind the ego: a front bumper that crept a little over a red line (tracker
                # overshoot) must stay stopped, not take the line as passed and drive on through the red
                h0 = ps[0, 2]
                back = ps[0] - np.array([_LINE_BACK_M * np.cos(h0), _LINE_BACK_M * np.sin(h0), 0.0])
                _, sc = first_crossings(back, path.cum_s + 1.0, ps, self.front, 0.5 * prep.ego.width,
                                        prep.stop_lines[idx])
                sc = sc - _LINE_BACK_M
                ok = np.isfinite(sc) & (sc > -_LINE_BACK_M + 1e-6)
                if ok.any():
                    self.line_s = sc[ok]
                    st = states_at(prep.light_states[idx[ok]], prep.light_times, dt * np.arange(f))   # (L, F)
                    self.line_states = st.T
        if self.line_states.size:
            self.any_yellow = bool((self.line_states == _YELLOW).any())
            self.red = self.line_states == _RED                     # (F, L)
        else:
            self.any_yellow, self.red = False, np.zeros(self.line_states.shape, bool)
        self.lines_merged = False
        if self.line_s.size and not self.any_yellow:
            # red lines become stopped pseudo-agents: same IDM standstill point (front bumper stop_line_margin
            # before the line), one obstacle search per step instead of two
            pc = cfg.proposals
            lo = np.where(self.red, self.line_s[None] + self.front + (pc.idm_min_gap - cfg.stop_line_margin), np.inf)
            c = np.where(self.red, self.line_s[None] + _LINE_BACK_M, -np.inf)
            self.lead_lo = np.concatenate([self.lead_lo, np.broadcast_to(lo, (g,) + lo.shape)], axis=2)
            self.lead_c = np.concatenate([self.lead_c, np.broadcast_to(c, (g,) + c.shape)], axis=2)
            self.lead_v = np.concatenate([self.lead_v, np.zeros_like(lo)], axis=1)
            self.n = self.lead_lo.shape[2]
            self.lines_merged = True

    def _agents(self, prep, path, dt, steps, group_lateral):
        f = self.f
        tc, tq, i0, i1, u = _coarse_steps(f, dt)
        ac, av = prep.agents_at(tq)                                              # (N, C, 3)
        # agents far from the path's bounding box cannot be obstacles
        r = 0.5 * np.hypot(prep.agent_sizes[:, 0], prep.agent_sizes[:, 1]) + self.half_w + 3.0
        r = r + np.abs(group_lateral).max() if group_lateral is not None and group_lateral.size else r
        near = np.empty(ac.shape[0], np.bool_)
        _near_box(np.ascontiguousarray(path.xy, dtype=float), np.ascontiguousarray(ac), np.ascontiguousarray(av),
                  np.ascontiguousarray(r, dtype=float), near)
        keep = np.nonzero(near)[0]
        if keep.size == 0:
            return
        sizes = prep.agent_sizes
        if keep.size < near.size:
            ac, av, sizes = ac[keep], av[keep], sizes[keep]
        n, c = ac.shape[:2]
        s, lat, _ = project_to_polyline(ac[..., :2].reshape(-1, 2), path.xy, path.cum_s,
                                       budget=FAST_PROJECTION_BUDGET)
        s, lat = s.reshape(n, c), lat.reshape(n, c)
        # the boxes' extents along and across the path, their speed along it, and all of it at the rollout
        # steps (predictions are piecewise linear: interpolating the projection is close), in one pass
        ext_s, ext_lat, v = np.empty((n, c)), np.empty((n, c)), np.empty((n, c))
        s_f, lat_f, exs_f, exl_f = np.empty((n, f)), np.empty((n, f)), np.empty((n, f)), np.empty((n, f))
        valid = np.empty((n, f), np.bool_)
        lead_v = np.empty((f, n))
        _along_path(s, lat, np.ascontiguousarray(ac[..., 2]), np.ascontiguousarray(sizes, dtype=float),
                    np.ascontiguousarray(av), path.cum_s, np.ascontiguousarray(path.headings, dtype=float), i0, i1,
                    u, tc, float(path.length + 10.0), ext_s, ext_lat, v, s_f, lat_f, exs_f, exl_f, valid, lead_v)
        pc = self.cfg.proposals
        vru = prep.agent_vru[keep]
        cap = None
        if vru.any():
            # a pedestrian/cyclist standing (or slow along the path) near the corridor ahead: approach at a speed
            # from which a gentle stop is possible, so that it starting to cross is not an emergency
            edge = np.abs(lat[:, 0]) - ext_lat[:, 0] - self.half_w
            caution = vru & av[:, 0] & (s[:, 0] > 0) & (edge < pc.vru_caution_lateral) & (np.abs(v[:, 0]) < 1.0)
            if caution.any():
                room = (s[caution, 0] - ext_s[caution, 0])[None, :] - path.cum_s[:, None] - self.front - \
                    pc.idm_min_gap
                vru_cap = np.sqrt(pc.vru_caution_speed ** 2 + 2.0 * pc.vru_caution_decel * np.maximum(room, 0.0))
                cap = np.where(path.cum_s[:, None] < s[caution, 0][None, :], vru_cap, np.inf).min(axis=1)
        occluders = prep.occluders(self.cfg)
        if occluders is not None:  # along the path as along the route: the paths here start at the ego
            # read _OCCLUDER_LEAD_M ahead (the IDM lags a falling target, and the cap is a bound, not a target),
            # and here: where the cap ends within that lead, the read-ahead alone would release the speed early
            occ = np.minimum(occluders.cap(path.cum_s), occluders.cap(path.cum_s + _OCCLUDER_LEAD_M))
            cap = occ if cap is None else np.minimum(cap, occ)
        self.cap_s = cap if cap is not None and np.isfinite(cap).any() else None
        s_lo = s_f - exs_f
        blocked = prep.blockage(self.cfg)
        if blocked is not None:  # wait for a gap far enough behind a blocker to swing out around it
            extra = max(self.cfg.proposals.blocker_gap - pc.idm_min_gap, 0.0)
            s_lo = s_lo - extra * np.isin(prep.agent_ids[keep], blocked.agent_ids)[:, None]
        gl = np.zeros((1, path.cum_s.size)) if group_lateral is None else np.ascontiguousarray(group_lateral, float)
        lead_lo, lead_c = np.empty((gl.shape[0], f, n)), np.empty((gl.shape[0], f, n))
        used = np.empty(n, np.bool_)
        _corridor_obstacles(np.ascontiguousarray(s_f), np.ascontiguousarray(lat_f), np.ascontiguousarray(exl_f),
                            np.ascontiguousarray(s_lo), np.ascontiguousarray(valid), np.ascontiguousarray(vru),
                            path.cum_s, gl, self.half_w, int(round(pc.lookahead_vru / dt)),
                            int(round(pc.lookahead_vehicle / dt)), lead_lo, lead_c, used)
        # drop agents that never become an obstacle: the IDM loop then skips the search
        if not used.all():
            lead_lo, lead_c, lead_v = lead_lo[:, :, used], lead_c[:, :, used], lead_v[:, used]
        self.lead_lo, self.lead_c, self.lead_v = lead_lo, lead_c, lead_v
        self.n = lead_lo.shape[2]


@jit
def _near_box(xy, ac, av, r, out):
    """out (N,): agent n is, at some valid coarse time, within r[n] of the path's bounding box (xy (S, 2);
    ac (N, C, 3), av (N, C)) — `_near_box_reference`'s comparisons in one compiled pass."""
    lo0, lo1, hi0, hi1 = bounding_box(xy)
    for n in range(ac.shape[0]):
        hit = False
        for c in range(ac.shape[1]):
            if av[n, c] and ac[n, c, 0] > lo0 - r[n] and ac[n, c, 0] < hi0 + r[n] and \
                    ac[n, c, 1] > lo1 - r[n] and ac[n, c, 1] < hi1 + r[n]:
                hit = True
                break
        out[n] = hit


def _near_box_reference(xy, ac, av, r):
    lo, hi = xy.min(0), xy.max(0)
    r = r[:, None]
    near = av & (ac[..., 0] > lo[0] - r) & (ac[..., 0] < hi[0] + r) & \
        (ac[..., 1] > lo[1] - r) & (ac[..., 1] < hi[1] + r)
    return near.any(axis=1)


@jit
def _along_path(s, lat, heading, sizes, av, cum_s, path_h, i0, i1, u, tc, s_end, ext_s, ext_lat, v, s_f, lat_f,
                exs_f, exl_f, valid, lead_v):
    """Agents projected on the path at the coarse times (s, lat (n, C); heading (n, C); sizes (n, 2); av
    (n, C)) -> their extents along and across the path (the box's half length and width turned by its heading
    against the path's there), speeds along it (np.gradient over the coarse times tc), and at the rollout steps
    (x[:, i0] + u * (x[:, i1] - x[:, i0])): s_f, lat_f, exs_f, exl_f, valid (both neighbours valid, s within
    10 m of the path: -10 < s < s_end) (n, F), lead_v (F, n) the speed floored at 0. numpy's expressions, one
    pass (a compiled loop; also its reference)."""
    n_n, c_n = s.shape
    f_n = s_f.shape[1]
    uniform = uniform_spacing(tc) if c_n > 1 else True
    for r in range(n_n):
        hl, hw = 0.5 * sizes[r, 0], 0.5 * sizes[r, 1]
        for j in range(c_n):
            x = s[r, j]
            dh = heading[r, j] - interp_scalar(x, cum_s, path_h)
            cth, sth = abs(np.cos(dh)), abs(np.sin(dh))
            ext_s[r, j] = hl * cth + hw * sth
            ext_lat[r, j] = hl * sth + hw * cth
            v[r, j] = gradient_at(s[r], tc, j, uniform) if c_n > 1 else 0.0
        for t in range(f_n):
            a, b, w = i0[t], i1[t], u[0, t]
            sf = s[r, a] + w * (s[r, b] - s[r, a])
            s_f[r, t] = sf
            lat_f[r, t] = lat[r, a] + w * (lat[r, b] - lat[r, a])
            exs_f[r, t] = ext_s[r, a] + w * (ext_s[r, b] - ext_s[r, a])
            exl_f[r, t] = ext_lat[r, a] + w * (ext_lat[r, b] - ext_lat[r, a])
            valid[r, t] = av[r, a] and av[r, b] and sf > -10.0 and sf < s_end
            lv = v[r, a] + w * (v[r, b] - v[r, a])
            lead_v[t, r] = lv if (lv >= 0.0 or lv != lv) else 0.0     # np.maximum(., 0.0): nan kept


@functools.lru_cache(maxsize=16)
def _coarse_steps(f: int, dt: float):
    """The coarse times at which PathObstacles projects the agents (every _PROJECT_EVERY_S and the last of the
    f rollout steps): times tc (C,), the query times (t = 0 nudged to 1e-6: the predictions' first sample is
    the current state), and per rollout step its coarse neighbours i0, i1 (F,) and weight u (1, F). Read-only:
    shared by every call with these steps."""
    stride = max(1, int(round(_PROJECT_EVERY_S / dt)))
    coarse = np.unique(np.concatenate([np.arange(0, f, stride), [f - 1]]))
    c = coarse.size
    w = np.interp(np.arange(f), coarse, np.arange(c))
    i0 = np.minimum(np.floor(w).astype(int), c - 1)
    i1 = np.minimum(i0 + 1, c - 1)
    out = (dt * coarse, np.maximum(dt * coarse, 1e-6), i0, i1, (w - i0)[None, :])
    for a in out:
        a.flags.writeable = False
    return out


@jit
def _corridor_obstacles(s_f, lat_f, exl_f, s_lo, valid, vru, cum_s, group_lateral, half_w, w_vru, w_vehicle,
                        lead_lo, lead_c, used):
    """For each candidate group g, agent n and step t (G, F, n): the agent's near edge and centre along the
    path where it is in the group's corridor (its lateral extent within half_w of the ego's offset there) now
    or within the next w steps (w_vru for pedestrians and cyclists, else w_vehicle: a crossing pedestrian or a
    cut-in is an obstacle before it arrives), inf / -inf elsewhere; used (n,): agent n's near edge is finite
    somewhere (a compiled loop; also its reference). The ego's offset at the agent's arc length is np.interp's,
    its knot found once for all groups."""
    n_n, f_n = s_f.shape
    inside = np.empty(f_n, np.bool_)
    used[:] = False
    knot = np.searchsorted(cum_s, s_f.ravel(), side="right").reshape(n_n, f_n) - 1
    for g in range(group_lateral.shape[0]):
        lat_g = group_lateral[g]
        for n in range(n_n):
            for t in range(f_n):
                lat_e = interp_at(s_f[n, t], cum_s, lat_g, knot[n, t])
                inside[t] = (abs(lat_f[n, t] - lat_e) - exl_f[n, t]) < half_w and valid[n, t]
            w = w_vru if vru[n] else w_vehicle
            count = 0                      # inside steps within t .. t + w
            for t in range(min(w + 1, f_n)):
                count += inside[t]
            for t in range(f_n):
                soon = count > 0 and valid[n, t]
                lead_lo[g, t, n] = s_lo[n, t] if soon else np.inf
                lead_c[g, t, n] = s_f[n, t] if soon else -np.inf
                if np.isfinite(lead_lo[g, t, n]):
                    used[n] = True
                count -= inside[t]
                if t + w + 1 < f_n:
                    count += inside[t + w + 1]


@dataclass(frozen=True)
class SpeedTarget:
    """A rollout's target speed at arc length s for candidate k (when it is not a constant per candidate):
    min(factors[k] * max(own(s), own(s + own_lead)), limit(s)), own and limit piecewise linear over their knots
    (`np.interp`: held beyond the ends)."""

    factors: np.ndarray          # (K,)
    own_s: np.ndarray            # knots of own(s)
    own_v: np.ndarray
    own_lead: float              # m: also read own this far ahead (a proposal starting from standstill starts)
    limit_s: np.ndarray          # knots of limit(s)
    limit_v: np.ndarray


# what the IDM loop is given for the inputs a rollout does not have (it reads them only when they are there):
# the target table of constant targets, the speed cap, s_max (empty, so nothing can be written to it; left
# writeable: numba compiles a read-only argument as a type of its own)
_NONE = np.zeros(0)
_NO_TABLE = SpeedTarget(_NONE, _NONE, _NONE, 0.0, _NONE, _NONE)


def rollout_along(prep, path: PathFrame, v_target, steps: int, dt: float, cfg, group_lateral=None, group_of=None,
                  s_max=None, hard: bool = False, end_stop=None, obstacles: PathObstacles | None = None):
    """IDM rollout along `path` for K candidates at once.

    v_target: (K,) constant target speeds, or a SpeedTarget (speeds along the path); group_lateral (G, S) and
    group_of (K,) ints: which lateral offset (see PathObstacles) each candidate drives at; s_max (K,): the ego
    never moves beyond it; end_stop: rear-axle arc length at which the path ends and the ego must stop.
    Comfortable decelerations are jerk-limited; when an obstacle asks for more than the comfort deceleration,
    the jerk limit is lifted, capped at -accel_min (hard_emergency_decel when `hard`).
    Returns s, v, a: (K, steps + 1), index 0 = now."""
    pc = cfg.proposals
    obs = obstacles if obstacles is not None else PathObstacles(prep, path, dt, steps, cfg, group_lateral)
    table = isinstance(v_target, SpeedTarget)
    if table:
        k = v_target.factors.size
        vt_c = np.zeros(k)
    else:
        vt_c = np.maximum(np.asarray(v_target, float).reshape(-1), 0.05)
        k = vt_c.size
        v_target = _NO_TABLE
    gk = np.zeros(k, int) if group_of is None else np.asarray(group_of, int)
    idm = shield_idm(cfg)
    hard_decel = cfg.hard_emergency_decel if hard else -cfg.accel_min
    dj_steps = _jerk_steps(float(dt), int(steps), float(pc.idm_jerk_ramp_in), float(min(pc.idm_jerk, cfg.jerk_max)))
    s = np.zeros((k, steps + 1))
    v = np.zeros((k, steps + 1))
    a = np.zeros((k, steps + 1))
    v[:, 0] = max(prep.v0, 0.0)
    a[:, 0] = prep.a0
    # the obstacles per candidate group (G, F, n); the loop reads its candidate's group (gk) and takes the
    # front bumper offset out of the near edges (no (K, F, n) copies)
    if obs.n:
        lo_g, c_g, lead_v = obs.lead_lo, obs.lead_c, obs.lead_v
    else:
        lo_g, c_g, lead_v = np.zeros((1, steps + 1, 0)), np.zeros((1, steps + 1, 0)), np.zeros((steps + 1, 0))
        gk = np.zeros(k, int)
    lines = obs.line_s.size > 0 and not obs.lines_merged
    cap = obs.cap_s
    params = np.array([idm.accel_max, idm.decel_max, idm.min_gap, idm.headway, idm.root, idm.delta,
                       idm.gap_floor, hard_decel, max(cfg.accel_min, -hard_decel), cfg.stop_line_margin, dt,
                       -1.0 if end_stop is None else max(float(end_stop), 0.0), float(obs.front)])
    _idm_loop(s, v, a, vt_c, table, v_target.factors, v_target.own_s, v_target.own_v, v_target.own_lead,
              v_target.limit_s, v_target.limit_v, cap is not None, path.cum_s, _NONE if cap is None else cap,
              np.ascontiguousarray(lo_g),
              np.ascontiguousarray(c_g), np.ascontiguousarray(gk, np.int64), np.ascontiguousarray(lead_v),
              obs.line_s if lines else np.zeros(0),
              np.ascontiguousarray(obs.line_states, np.int64), obs.any_yellow, end_stop is not None,
              _NONE if s_max is None else np.asarray(s_max, float), s_max is not None, dj_steps,
              params)
    return s, v, a


@jit
def _idm_loop(s, v, a, vt_c, table, factors, own_s, own_v, own_lead, limit_s, limit_v, has_cap, cap_s, cap_v,
              lo_g, c_g, group, lead_v, line_s, line_states, any_yellow, has_end, s_max, has_smax, dj_steps, params):
    """The IDM rollout of every candidate, step by step (a sequential recurrence: a compiled scalar loop,
    numba; this function is also its reference). s, v, a (K, F) are filled from their column 0; candidate k
    reads the obstacles lo_g, c_g (G, F, n) of its group[k], the near edges less the front offset params[12]."""
    accel_max, decel, min_gap, headway, root, delta, gap_floor = (params[0], params[1], params[2], params[3],
                                                                  params[4], params[5], params[6])
    hard_decel, a_floor, s0_line, dt, end_stop = params[7], params[8], params[9], params[10], params[11]
    front = params[12]
    half_dt = 0.5 * dt
    k_n, f_n = s.shape
    n_obs = lo_g.shape[2]
    n_lines = line_s.size
    committed = np.zeros((k_n, n_lines), np.bool_)

    def interaction(v, dv, gap, s0):
        # core.idm.interaction_accel for the shield's IDM (Treiber's clamped desired gap), one pair
        q = (s0 + max(v * headway + v * dv / root, 0.0)) / max(gap, gap_floor)
        return accel_max * (q * q)

    for i in range(f_n - 1):
        dj = dj_steps[i]
        for k in range(k_n):
            si, vi, ai = s[k, i], v[k, i], a[k, i]
            if table:
                own = interp_scalar(si, own_s, own_v)
                if own_lead != 0.0:
                    own = max(own, interp_scalar(si + own_lead, own_s, own_v))
                vt = max(min(factors[k] * own, interp_scalar(si, limit_s, limit_v)), 0.05)
            else:
                vt = vt_c[k]
            if has_cap:
                vt = min(vt, interp_scalar(si, cap_s, cap_v))
            r = (vi / vt) ** delta       # free road, gentle above the target (core.idm.free_road_accel)
            a_free = accel_max - accel_max * r if r <= 1.0 else decel / max(r, 1.0) - decel
            # the strongest braking any obstacle asks for (IDM interaction term; 0 without one)
            push = 0.0
            if n_obs:
                gap = np.inf
                j = 0
                gr = group[k]
                for n in range(n_obs):
                    g = lo_g[gr, i, n] - front if c_g[gr, i, n] > si else np.inf
                    if g < gap:
                        gap, j = g, n
                gap -= si
                if gap < np.inf:
                    push = interaction(vi, vi - lead_v[i, j], gap, min_gap)
            if n_lines:
                nearest = np.inf
                for n in range(n_lines):
                    gl = line_s[n] - si                                            # front bumper to the line
                    state = line_states[i, n]
                    if any_yellow:
                        yel = state == _YELLOW
                        stoppable = vi ** 2 <= 2.0 * decel * max(gl - s0_line, 1e-6)
                        if yel and not stoppable and gl > 0:
                            committed[k, n] = True
                        act = (state == _RED or yel) and not committed[k, n] and gl > -_LINE_BACK_M
                    else:
                        act = state == _RED and gl > -_LINE_BACK_M
                    if act and gl < nearest:
                        nearest = gl
                if nearest < np.inf:
                    push = max(push, interaction(vi, vi, nearest, s0_line))
            if has_end:
                push = max(push, interaction(vi, vi, end_stop - si + _END_MARGIN_M, _END_MARGIN_M))
            acc = min(a_free - push, accel_max)
            # the jerk limit is lifted only when an obstacle demands more than the comfort deceleration
            low = -hard_decel if push > decel else max(ai - dj, a_floor)
            acc = min(max(acc, low), ai + dj)
            # advance (speed floored at 0, trapezoidal distance, never beyond s_max)
            vn = max(vi + acc * dt, 0.0)
            ds = (vi + vn) * half_dt
            if has_smax:
                ds = min(ds, max(s_max[k] - si, 0.0))
                if si + ds >= s_max[k] - 1e-9:
                    vn = min(vn, ds / dt)
            s[k, i + 1] = si + ds
            v[k, i + 1] = vn
            a[k, i + 1] = (vn - vi) / dt


@functools.lru_cache(maxsize=16)
def _jerk_steps(dt: float, steps: int, ramp_in: float, jerk: float) -> np.ndarray:
    """The rollout's jerk allowance per step (steps,), read-only: it grows from 0 over the first `ramp_in` s,
    so that the plan first continues the current acceleration (the tracker then sees no step change in the
    demanded acceleration)."""
    ramp = np.minimum(np.maximum(dt * np.arange(1, steps + 1) / max(ramp_in, 1e-6), 0.0), 1.0)
    out = jerk * dt * (ramp if ramp_in > 0 else np.ones(steps))
    out.flags.writeable = False
    return out


_IDM = IdentityCache(16)


def shield_idm(cfg) -> IDMParams:
    """The shield's IDM (rule proposals and re-timed corrections): the proposals' gains, the comfort
    deceleration as b, braking gently towards a target below the speed, Treiber's clamped desired gap, and
    no gap floor but a guard against division by zero (the margins are in the gaps already). Built once
    per config object (it is read at every rollout)."""
    return _IDM.get((cfg,), lambda: _shield_idm(cfg))


def _shield_idm(cfg) -> IDMParams:
    pc = cfg.proposals
    return IDMParams(target_speed=pc.default_speed_limit, min_gap=pc.idm_min_gap, headway=pc.idm_headway,
                     accel_max=min(pc.idm_accel_max, cfg.accel_max), decel_max=cfg.comfort_decel,
                     delta=pc.idm_delta, gentle_above_target=True, clamp_dynamic_gap=True, gap_floor=1e-3)


def sample_rollout(dt: float, s: np.ndarray, v: np.ndarray, times: np.ndarray):
    """Rollout (K, S+1) at steps dt apart -> s, v, a (K, T) at `times`, constant acceleration within a step
    (so a 0.2 s rollout sampled at 0.1 s keeps smooth speeds)."""
    times = np.asarray(times, float)
    n = s.shape[1] - 1
    j, u = _sample_steps(float(dt), n, times.tobytes())
    k = s.shape[0]
    ss, vv, acc = np.empty((k, j.size)), np.empty((k, j.size)), np.empty((k, j.size))
    _sample(np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(v, dtype=float), j, u, float(dt), ss, vv,
            acc)
    return ss, vv, acc


@functools.lru_cache(maxsize=16)
def _sample_steps(dt: float, n: int, key: bytes):
    """The rollout step j (T,) each of the times (as bytes) falls in and the time u (T,) into it."""
    times = np.frombuffer(key, dtype=np.float64)
    j = np.clip(np.floor(times / dt + 1e-9).astype(np.int64), 0, n - 1)
    u = np.clip(times - dt * j, 0.0, dt)
    j.flags.writeable = u.flags.writeable = False
    return j, u


@jit
def _sample(s, v, j, u, dt, ss, vv, acc):
    """sample_rollout's arithmetic per candidate and time, into ss, vv, acc (K, T): acceleration of the step,
    position clipped to the step's ends, speed >= 0 (a compiled loop; also its reference)."""
    for k in range(s.shape[0]):
        for t in range(j.size):
            i, w = j[t], u[t]
            a = (v[k, i + 1] - v[k, i]) / dt
            acc[k, t] = a
            ss[k, t] = min(max(s[k, i] + v[k, i] * w + 0.5 * a * w * w, s[k, i]), s[k, i + 1])
            vv[k, t] = max(v[k, i] + a * w, 0.0)
