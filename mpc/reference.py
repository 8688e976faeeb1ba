"""Reference handling: sanitise, interpolate onto the plan grid, and re-time where it is infeasible.

The reference path is a cubic spline in time through the given poses (exact for constant speed and constant
acceleration). Where its speed profile asks for more lateral acceleration or yaw rate than the bounds allow,
or runs past a stop limit, the path is kept and the speed profile along it is lowered (forward/backward
passes on v^2(s)), so the MPC tracks something it can actually follow: a 90 deg turn at 10 m/s becomes a
slower turn on the same path, not a cut corner. A feasible reference is left untouched.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.interpolate import CubicSpline

from align2act.core.gradient import gradient_into
from align2act.core.jit import jit
from align2act.core.polyline import interp_scalar

from .config import MPCConfig
from .types import InitialState, Reference


@dataclass
class GridReference:
    """The reference on the plan grid. times (N+1,); states (N+1, 6) [x, y, psi (unwrapped), v, a, delta];
    k = 0 is the (sanitised) initial state. stop_normal/stop_point define the half-plane n.(p - p_stop) <= 0
    applied at knots where stop_active (N+1,) is True; None when there is no stop limit."""

    times: np.ndarray
    states: np.ndarray
    x0: np.ndarray
    stop_normal: np.ndarray | None = None
    stop_point: np.ndarray | None = None
    stop_active: np.ndarray | None = None
    retimed: bool = False
    notes: list[str] = field(default_factory=list)


def sanitize_initial(init: InitialState, cfg: MPCConfig, notes: list[str]) -> np.ndarray:
    """(6,) initial state, finite and inside the hard bounds (so the QP is always feasible). Scalar math:
    this runs on every call and six numbers do not need numpy."""
    try:
        x = [float(init.x), float(init.y), float(init.heading), float(init.speed), float(init.acceleration),
             float(init.steering)]
    except (TypeError, ValueError, AttributeError):
        notes.append("initial state not numeric; zeros used")
        return np.zeros(6)
    if not all(math.isfinite(e) for e in x):
        notes.append("non-finite initial state entries set to 0")
        x = [e if math.isfinite(e) else 0.0 for e in x]
    x[2] = math.atan2(math.sin(x[2]), math.cos(x[2]))
    orig = list(x)
    x[3] = max(x[3], 0.0)
    x[4] = min(max(x[4], cfg.a_min), cfg.a_max)
    x[5] = min(max(x[5], -cfg.delta_max), cfg.delta_max)
    if x[4] < 0.0:
        # a car this slow cannot keep braking this hard without reversing: its deceleration is ending
        x[4] = max(x[4], -math.sqrt(cfg.jerk_max * x[3]), -2.0 * x[3] / cfg.dt)
    if any(abs(e - o) > 1e-12 for e, o in zip(x[3:], orig[3:])):
        notes.append("initial speed/acceleration/steering clipped into bounds")
    return np.array(x)


@jit
def _unwrap(a):
    """np.unwrap of a 1-D angle array (a compiled loop: it runs on every call). Each step's jump is taken
    modulo 2 pi, and the output is a[0] plus the running sum of the corrected steps (np.unwrap's order)."""
    out = np.empty_like(a)
    if a.size == 0:
        return out
    out[0] = a[0]
    acc = 0.0
    for i in range(1, a.size):
        d = a[i] - a[i - 1]
        acc += d - (2.0 * np.pi) * np.rint(d / (2.0 * np.pi))
        out[i] = acc + a[0]
    return out


@jit
def _rows_clean(t, p):
    """Whether every reference row is finite with t > 1e-9 and the times increase by more than 1e-6: then
    `_clean_rows` has nothing to drop or reorder."""
    for i in range(t.size):
        if not (np.isfinite(t[i]) and t[i] > 1e-9) or (i > 0 and not t[i] - t[i - 1] > 1e-6):
            return False
        for j in range(p.shape[1]):
            if not np.isfinite(p[i, j]):
                return False
    return True


@jit
def _retimed_knots(sf, v, tf, tk, kap, vk, tau, kk, ak):
    """The re-timed reference at the plan knots tk (N+1,), from the speed profile v (F,) along the fine grid's
    arc lengths sf (F,) at times tf: each piece's duration 2 ds / (v0 + v1) (0 where ds <= 1e-12; the reference
    ends at the first piece that does not finish: zero speed), zero-duration pieces collapsed, and at the knots
    the speed vk (the profile's last beyond its end, 0 when it stopped), the original time tau at which the path
    reaches the knot's arc length, the curvature kk there and the acceleration ak (np.gradient of vk over tk).
    One pass with numpy's arithmetic: np.diff / np.where / np.cumsum / np.interp (interp_scalar) /
    np.maximum.accumulate / np.gradient (gradient_into), which the tests compare it with."""
    n = sf.size
    tnew = np.empty(n)
    tnew[0] = 0.0
    cut = n - 1               # the last profile sample the reference keeps
    acc = 0.0
    for i in range(n - 1):
        ds = sf[i + 1] - sf[i]
        den = v[i + 1] + v[i]
        # (numpy's inf or nan for a zero speed sum: a piece that does not finish either way)
        d = 0.0 if ds <= 1e-12 else (2.0 * ds / den if den != 0.0 else np.inf)
        if not np.isfinite(d) or d > 1e6:
            cut = i
            break
        acc = d if i == 0 else acc + d
        tnew[i + 1] = acc
    stuck = cut < n - 1
    # np.interp needs increasing times: keep a sample only where its time moves on from the one before it
    m = 0
    t_k, s_k, v_k = np.empty(cut + 1), np.empty(cut + 1), np.empty(cut + 1)
    for i in range(cut + 1):
        if i == 0 or tnew[i] - tnew[i - 1] > 1e-9:
            t_k[m], s_k[m], v_k[m] = tnew[i], sf[i], v[i]
            m += 1
    t_k, s_k, v_k = t_k[:m], s_k[:m], v_k[:m]
    # the path's own arc length, non-decreasing, its repeated values collapsed (tau's inverse interpolation)
    s_inc, t_inc = np.empty(n), np.empty(n)
    top = sf[0]
    q = 0
    for i in range(n):
        prev = top
        if sf[i] > top or sf[i] != sf[i]:     # np.maximum's running value (a nan carries on)
            top = sf[i]
        if i == 0 or top - prev > 1e-9:
            s_inc[q], t_inc[q] = top, tf[i]
            q += 1
    s_inc, t_inc = s_inc[:q], t_inc[:q]
    for j in range(tk.size):
        sk = interp_scalar(tk[j], t_k, s_k)
        vk[j] = (0.0 if stuck else v_k[m - 1]) if tk[j] > t_k[m - 1] else interp_scalar(tk[j], t_k, v_k)
        tau[j] = interp_scalar(sk, s_inc, t_inc)
        kk[j] = interp_scalar(tau[j], tf, kap)
    gradient_into(vk, tk, ak)


def _clean_rows(ref: Reference, notes: list[str]):
    try:
        t = np.asarray(ref.times, float).reshape(-1)
        p = np.asarray(ref.poses, float).reshape(-1, 3)
    except (TypeError, ValueError):
        notes.append("reference times/poses not numeric arrays; ignored")
        return np.zeros(0), np.zeros((0, 3)), None
    if t.shape[0] != p.shape[0]:
        notes.append(f"reference times ({t.shape[0]}) and poses ({p.shape[0]}) differ in length; truncated")
        k = min(t.shape[0], p.shape[0])
        t, p = t[:k], p[:k]
    sp = None
    if ref.speeds is not None:
        try:
            sp = np.asarray(ref.speeds, float).reshape(-1)
            if sp.shape[0] != t.shape[0]:
                notes.append("reference speeds length mismatch; speeds ignored")
                sp = None
        except (TypeError, ValueError):
            notes.append("reference speeds not numeric; ignored")
            sp = None
    if sp is None and _rows_clean(np.ascontiguousarray(t), np.ascontiguousarray(p)):
        return t, p, None  # the usual case: nothing to drop, reorder or clip (the caller's arrays, read only)
    ok = np.isfinite(t) & np.all(np.isfinite(p), axis=1) & (t > 1e-9)
    if not np.all(ok):
        notes.append(f"{int((~ok).sum())} reference rows dropped (non-finite or t <= 0)")
    t, p = t[ok], p[ok]
    if sp is not None:
        sp = sp[ok]
        if not np.all(np.isfinite(sp)):
            notes.append("non-finite reference speeds; speeds ignored")
            sp = None
        else:
            sp = np.maximum(sp, 0.0)
    order = np.argsort(t, kind="stable")
    t, p = t[order], p[order]
    sp = sp[order] if sp is not None else None
    keep = np.concatenate([[True], np.diff(t) > 1e-6]) if t.size else np.zeros(0, bool)
    if not np.all(keep):
        notes.append("duplicate reference times dropped")
    return t[keep], p[keep], (sp[keep] if sp is not None else None)


class _Path:
    """Positions and headings as functions of reference time (not-a-knot cubic splines through the poses,
    linear extrapolation past the last pose). A spline is linear in its data, so the evaluation matrices
    for a given set of knot times are computed once and cached, stacked so that each query is one product,
    and a query runs only when asked for: the fine velocity and acceleration always (speed, curvature), the
    grid values when the reference is kept as it is, the fine positions when it is re-timed or has a stop."""

    _cache: dict = {}

    def __init__(self, t, xy, psi, t_fine, t_grid):
        # knot times to 1e-9 (the classes of np.round(t, 9), one ufunc call instead of three)
        key = (np.rint(t * 1e9).tobytes(), len(t_fine), float(t_fine[-1]), len(t_grid), float(t_grid[-1]))
        ops = self._cache.get(key)
        if ops is None:
            ops = self._operators(t, t_fine, t_grid)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = ops
        self._ops = ops
        self._data = np.empty((len(t), 3))  # (K, 3): x, y, psi
        self._data[:, :2], self._data[:, 2] = xy, psi
        self._t_end, self._psi_end = t[-1], psi[-1]
        self._t_fine, self._t_grid = t_fine, t_grid
        self._fine_pose = None
        nf = len(t_fine)
        va = ops[0] @ self._data[:, :2]
        self.fine_vel, self.fine_acc = va[:nf], va[nf:]  # (nf, 2) each

    @staticmethod
    def _operators(t, t_fine, t_grid):
        """(velocity; acceleration at t_fine), position at t_fine, (position; velocity; acceleration at
        t_grid): each a matrix over the K knot values."""
        eye = np.eye(len(t))
        cs = CubicSpline(t, eye, bc_type="not-a-knot", axis=0)
        d1, d2 = cs.derivative(1), cs.derivative(2)

        def mats(tq):
            ti = np.minimum(tq, t[-1])
            out = [cs(ti), d1(ti), d2(ti)]
            beyond = tq > t[-1]
            v_end = d1(t[-1])
            out[0][beyond] = eye[-1] + (tq[beyond] - t[-1])[:, None] * v_end
            out[2][beyond] = 0.0
            return out

        mf, mg = mats(t_fine), mats(t_grid)
        return np.vstack(mf[1:]), mf[0], np.vstack(mg)

    def _heading(self, vals, tq):
        psi = vals[:, 2].copy()
        psi[tq > self._t_end] = self._psi_end
        return psi

    def fine_pose(self):
        """Positions (nf, 2) and headings (nf,) on the fine grid (computed on the first call)."""
        if self._fine_pose is None:
            p = self._ops[1] @ self._data
            self._fine_pose = p[:, :2], self._heading(p, self._t_fine)
        return self._fine_pose

    def grid(self):
        """Positions (ng, 2), velocities, accelerations and headings (ng,) on the plan grid."""
        ng = len(self._t_grid)
        g = self._ops[2] @ self._data
        return g[:ng, :2], g[ng:2 * ng, :2], g[2 * ng:, :2], self._heading(g[:ng], self._t_grid)


@jit
def _fine_geometry(vel, acc, h):
    """Speed, signed curvature (0 below 0.3 m/s) and arc length (trapezoids) along the fine grid, from the
    path's velocity and acceleration (nf, 2) there."""
    n = vel.shape[0]
    spd, kap, arc = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        spd[i] = np.hypot(vel[i, 0], vel[i, 1])
        cross = vel[i, 0] * acc[i, 1] - vel[i, 1] * acc[i, 0]
        kap[i] = cross / max(spd[i], 0.3) ** 3.0 if spd[i] > 0.3 else 0.0
    s = 0.0
    arc[0] = 0.0
    for i in range(1, n):
        s += 0.5 * (spd[i] + spd[i - 1]) * h
        arc[i] = s
    return spd, kap, arc


@jit
def _speed_and_accel(vel, acc):
    """Speed |v| and tangential acceleration v.a / |v| (0 below 1e-6 m/s) from velocity and acceleration
    (n, 2)."""
    n = vel.shape[0]
    spd, tan_acc = np.empty(n), np.empty(n)
    for i in range(n):
        spd[i] = np.hypot(vel[i, 0], vel[i, 1])
        dot = vel[i, 0] * acc[i, 0] + vel[i, 1] * acc[i, 1]
        tan_acc[i] = dot / max(spd[i], 1e-6) if spd[i] > 1e-6 else 0.0
    return spd, tan_acc


@jit
def _retime_profile(spd, kap, sf, v0, stop, s_stop, lat_max, yaw_max, decel, accel, a_min, vnew):
    """The speed profile on the fine grid that keeps the curvature limits (lateral acceleration, yaw rate)
    and stops before arc length s_stop (if `stop`), into vnew: a backward pass on v^2(s) (what braking at
    `decel` can still reach), then a forward pass from the actual speed v0 (what accelerating at `accel`
    can reach), held no lower than the hardest braking (a_min) from v0. Returns whether it lowers the
    reference speed anywhere past the start (beyond a relative 1e-3): then the reference is re-timed.
    Finite inputs (the spline of cleaned rows); the sums in the order of the vectorised form it replaced."""
    n = spd.size
    cd, ca = 2.0 * decel, 2.0 * accel
    run = np.inf
    for i in range(n - 1, -1, -1):  # backward: min over j >= i of (v_lim_j^2 + cd s_j), less cd s_i
        ak = max(abs(kap[i]), 1e-9)
        vlim = min(min(spd[i], np.sqrt(lat_max / ak)), yaw_max / ak)
        if stop and sf[i] >= s_stop:
            vlim = 0.0
        run = min(run, vlim * vlim + cd * sf[i])
        vnew[i] = run - cd * sf[i]
    vnew[0] = v0 * v0
    run = np.inf
    retimed = False
    for i in range(n):  # forward, from the actual speed
        run = min(run, vnew[i] - ca * sf[i])
        envelope = v0 * v0 + (2.0 * a_min) * sf[i]
        vnew[i] = np.sqrt(max(max(run + ca * sf[i], envelope), 0.0))
        if i > 0 and spd[i] - vnew[i] > 1e-3 * (1.0 + spd[i]):
            retimed = True
    return retimed


def _stop_reference(x0: np.ndarray, cfg: MPCConfig):
    """A comfortable stop along the current heading: used when no reference pose is usable."""
    t = np.arange(1, int(round(cfg.horizon_s / 0.5)) + 1) * 0.5
    d = cfg.retime_decel
    ts = x0[3] / d
    s = np.where(t < ts, x0[3] * t - 0.5 * d * t * t, 0.5 * x0[3] * ts)
    poses = np.stack([x0[0] + s * np.cos(x0[2]), x0[1] + s * np.sin(x0[2]), np.full_like(t, x0[2])], 1)
    return t, poses, np.maximum(x0[3] - d * t, 0.0)


@lru_cache(maxsize=8)
def _grids(n: int, dt: float, horizon_s: float):
    """The plan grid (n + 1 knots at dt), the fine step and the fine grid over the horizon, on which the
    path's speed and curvature are evaluated; read-only, shared by every call with the same config."""
    tk = np.arange(n + 1) * dt
    hf = min(dt, 0.05)
    tf = np.arange(int(np.ceil(horizon_s / hf)) + 1) * hf
    tk.flags.writeable = tf.flags.writeable = False
    return tk, hf, tf


def prepare(ref: Reference, init: InitialState, cfg: MPCConfig) -> GridReference:
    """Sanitise the reference and put it on the plan grid (re-timed where needed). Never raises on bad values."""
    notes: list[str] = []
    x0 = sanitize_initial(init, cfg, notes)
    t, p, sp = _clean_rows(ref, notes)
    if t.size == 0:
        notes.append("no usable reference pose: planning a comfortable stop along the current heading")
        t, p, sp = _stop_reference(x0, cfg)
    psi = _unwrap(np.ascontiguousarray(p[:, 2]))
    psi += x0[2] + np.arctan2(np.sin(psi[0] - x0[2]), np.cos(psi[0] - x0[2])) - psi[0]
    xy = p[:, :2]
    if t.size == 1:  # a single target: go there from where we are
        t = np.concatenate([[0.0], t]); xy = np.vstack([x0[:2], xy]); psi = np.concatenate([[x0[2]], psi])
        sp = np.concatenate([[x0[3]], sp]) if sp is not None else None
    stop_s = ref.stop_s
    try:
        stop_s = None if stop_s is None else float(stop_s)
        if stop_s is not None and not np.isfinite(stop_s):
            notes.append("non-finite stop_s ignored"); stop_s = None
    except (TypeError, ValueError):
        notes.append("stop_s not numeric; ignored"); stop_s = None

    tk, hf, tf = _grids(cfg.n_steps, cfg.dt, cfg.horizon_s)
    path = _Path(t, xy, psi, tf, tk)
    spd, kap, sf = _fine_geometry(path.fine_vel, path.fine_acc, float(hf))

    def at(tq):  # evaluation at arbitrary reference times: linear on the fine grid
        pf, psif = path.fine_pose()
        vf = path.fine_vel
        return (np.column_stack([np.interp(tq, tf, pf[:, 0]), np.interp(tq, tf, pf[:, 1])]),
                np.column_stack([np.interp(tq, tf, vf[:, 0]), np.interp(tq, tf, vf[:, 1])]),
                np.interp(tq, tf, psif))

    retimed = False
    s_eff = None if stop_s is None else stop_s - cfg.stop_margin_m
    if cfg.retime:
        vnew = np.empty_like(spd)
        retimed = _retime_profile(spd, kap, sf, float(x0[3]), s_eff is not None,
                                  0.0 if s_eff is None else float(s_eff), float(cfg.retime_lat_accel),
                                  float(cfg.retime_yaw_rate), float(cfg.retime_decel), float(cfg.retime_accel),
                                  float(cfg.a_min), vnew)
    if retimed:
        vk, tau, kk, ak_ = np.empty(tk.size), np.empty(tk.size), np.empty(tk.size), np.empty(tk.size)
        _retimed_knots(sf, vnew, tf, tk, kap, vk, tau, kk, ak_)
        pf, psif = path.fine_pose()
        pk = np.column_stack([np.interp(tau, tf, pf[:, 0]), np.interp(tau, tf, pf[:, 1])])
        psik = np.interp(tau, tf, psif)
        notes.append("reference re-timed to respect curvature/stop/acceleration limits")
    else:
        pk, vvk, aak, psik = path.grid()
        vk, ak_ = _speed_and_accel(vvk, aak)
        if sp is not None:
            vk = np.interp(tk, t, sp)
        kk = np.interp(tk, tf, kap)
    L = cfg.vehicle.wheelbase
    states = np.empty((tk.size, 6))
    states[:, :2], states[:, 2], states[:, 3] = pk, psik, vk
    # np.clip as maximum, then minimum (the same values, NaN included, without np.clip's per-call cost)
    np.minimum(np.maximum(ak_, cfg.a_min), cfg.a_max, out=states[:, 4])
    np.minimum(np.maximum(np.arctan(L * kk), -cfg.delta_max), cfg.delta_max, out=states[:, 5])
    states[0] = x0
    g = GridReference(times=tk, states=states, x0=x0, retimed=retimed, notes=notes)

    if s_eff is not None:
        if s_eff > sf[-1]:
            notes.append("stop_s beyond the reference path; not binding")
        else:
            sf_inc = np.maximum.accumulate(sf)
            uniq = np.concatenate([[True], np.diff(sf_inc) > 1e-9])
            ts = float(np.interp(max(s_eff, 0.0), sf_inc[uniq], tf[uniq]))
            ps, vs_, psis = at(np.array([ts]))
            tang = (vs_[0] / np.hypot(*vs_[0]) if np.hypot(*vs_[0]) > 1e-3
                    else np.array([np.cos(psis[0]), np.sin(psis[0])]))
            g.stop_normal = tang
            g.stop_point = ps[0] if s_eff > 0 else x0[:2] + tang * s_eff
            # a single half-plane is the arc-length limit only where the path has turned < ~70 deg since
            g.stop_active = np.abs(states[:, 2] - psis[0]) < 1.2
            g.stop_active[0] = False
    return g
