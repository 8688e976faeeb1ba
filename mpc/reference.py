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

import numpy as np
from scipy.interpolate import CubicSpline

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


def _unwrap(a: np.ndarray) -> np.ndarray:
    """np.unwrap for a 1-D angle array, with fewer passes (it runs on every call)."""
    if a.size < 2:
        return a.copy()
    d = np.diff(a)
    out = np.empty_like(a)
    out[0] = a[0]
    np.cumsum(d - (2.0 * np.pi) * np.round(d / (2.0 * np.pi)), out=out[1:])
    out[1:] += a[0]
    return out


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
    for a given set of knot times are computed once and cached: one call is then a few small products."""

    _cache: dict = {}

    def __init__(self, t, xy, psi, t_fine, t_grid):
        key = (np.round(t, 9).tobytes(), len(t_fine), float(t_fine[-1]), len(t_grid), float(t_grid[-1]))
        ops = self._cache.get(key)
        if ops is None:
            ops = self._operators(t, t_fine, t_grid)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = ops
        data = np.column_stack([xy, psi])  # (K, 3)
        self.fine = [m @ data for m in ops[0]]  # pos+psi, vel, acc at t_fine
        self.grid = [m @ data for m in ops[1]]

    @staticmethod
    def _operators(t, t_fine, t_grid):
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
        return mf, mg

    @staticmethod
    def split(vals, tq, t_end, psi_end):
        p, v, a = vals
        psi = p[:, 2].copy()
        psi[tq > t_end] = psi_end
        return p[:, :2], v[:, :2], a[:, :2], psi


def _stop_reference(x0: np.ndarray, cfg: MPCConfig):
    """A comfortable stop along the current heading: used when no reference pose is usable."""
    t = np.arange(1, int(round(cfg.horizon_s / 0.5)) + 1) * 0.5
    d = cfg.retime_decel
    ts = x0[3] / d
    s = np.where(t < ts, x0[3] * t - 0.5 * d * t * t, 0.5 * x0[3] * ts)
    poses = np.stack([x0[0] + s * np.cos(x0[2]), x0[1] + s * np.sin(x0[2]), np.full_like(t, x0[2])], 1)
    return t, poses, np.maximum(x0[3] - d * t, 0.0)


def prepare(ref: Reference, init: InitialState, cfg: MPCConfig) -> GridReference:
    """Sanitise the reference and put it on the plan grid (re-timed where needed). Never raises on bad values."""
    notes: list[str] = []
    x0 = sanitize_initial(init, cfg, notes)
    t, p, sp = _clean_rows(ref, notes)
    if t.size == 0:
        notes.append("no usable reference pose: planning a comfortable stop along the current heading")
        t, p, sp = _stop_reference(x0, cfg)
    psi = _unwrap(p[:, 2])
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

    n = cfg.n_steps
    tk = np.arange(n + 1) * cfg.dt
    # fine grid along reference time for arc length, curvature and the speed profile
    hf = min(cfg.dt, 0.05)
    tf = np.arange(int(np.ceil(cfg.horizon_s / hf)) + 1) * hf
    path = _Path(t, xy, psi, tf, tk)
    pf, vf, af, psif = _Path.split(path.fine, tf, t[-1], psi[-1])
    pg, vg, ag, psig = _Path.split(path.grid, tk, t[-1], psi[-1])

    def at(tq):  # evaluation at arbitrary reference times: linear on the fine grid
        return (np.column_stack([np.interp(tq, tf, pf[:, 0]), np.interp(tq, tf, pf[:, 1])]),
                np.column_stack([np.interp(tq, tf, vf[:, 0]), np.interp(tq, tf, vf[:, 1])]),
                np.interp(tq, tf, psif))
    spd = np.hypot(vf[:, 0], vf[:, 1])
    cross = vf[:, 0] * af[:, 1] - vf[:, 1] * af[:, 0]
    kap = np.where(spd > 0.3, cross / np.maximum(spd, 0.3) ** 3, 0.0)
    sf = np.concatenate([[0.0], np.cumsum(0.5 * (spd[1:] + spd[:-1]) * hf)])

    retimed = False
    s_eff = None if stop_s is None else stop_s - cfg.stop_margin_m
    if cfg.retime:
        ak = np.maximum(np.abs(kap), 1e-9)
        vlim = np.minimum.reduce([spd, np.sqrt(cfg.retime_lat_accel / ak), cfg.retime_yaw_rate / ak])
        if s_eff is not None:
            vlim = np.where(sf >= s_eff, 0.0, vlim)
        w2 = vlim ** 2
        # backward pass (braking reachable), then forward pass from the actual speed (acceleration reachable)
        bwd = np.minimum.accumulate((w2 + 2 * cfg.retime_decel * sf)[::-1])[::-1] - 2 * cfg.retime_decel * sf
        bwd[0] = x0[3] ** 2
        fwd = np.minimum.accumulate(bwd - 2 * cfg.retime_accel * sf) + 2 * cfg.retime_accel * sf
        envelope = x0[3] ** 2 + 2 * cfg.a_min * sf  # hardest braking from the current speed
        vnew = np.sqrt(np.maximum(np.maximum(fwd, envelope), 0.0))
        tol = 1e-3 * (1.0 + spd)
        if np.any(spd[1:] - vnew[1:] > tol[1:]):
            retimed = True
    if retimed:
        ds = np.diff(sf)
        vs = vnew[1:] + vnew[:-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            dtn = np.where(ds <= 1e-12, 0.0, 2.0 * ds / vs)
        stuck = ~np.isfinite(dtn) | (dtn > 1e6)
        if np.any(stuck):  # the profile reaches zero speed: the reference ends there
            cut = int(np.argmax(stuck))
            tnew = np.concatenate([[0.0], np.cumsum(dtn[:cut])])
            s_lim = sf[: cut + 1]
            v_lim = vnew[: cut + 1]
        else:
            tnew = np.concatenate([[0.0], np.cumsum(dtn)])
            s_lim, v_lim = sf, vnew
        # np.interp needs increasing xp: collapse zero-duration pieces
        keep = np.concatenate([[True], np.diff(tnew) > 1e-9])
        tnew, s_lim, v_lim = tnew[keep], s_lim[keep], v_lim[keep]
        sk = np.interp(tk, tnew, s_lim)
        vk = np.interp(tk, tnew, v_lim)
        vk[tk > tnew[-1]] = v_lim[-1] if not np.any(stuck) else 0.0
        # reference time at which the original path reaches sk
        sf_inc = np.maximum.accumulate(sf)
        uniq = np.concatenate([[True], np.diff(sf_inc) > 1e-9])
        tau = np.interp(sk, sf_inc[uniq], tf[uniq])
        pk, _, psik = at(tau)
        kk = np.interp(tau, tf, kap)
        ak_ = np.gradient(vk, tk)
        notes.append("reference re-timed to respect curvature/stop/acceleration limits")
    else:
        pk, vvk, aak, psik = pg, vg, ag, psig
        vk = np.hypot(vvk[:, 0], vvk[:, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            ak_ = np.where(vk > 1e-6, (vvk * aak).sum(1) / np.maximum(vk, 1e-6), 0.0)
        if sp is not None:
            vk = np.interp(tk, t, sp)
        kk = np.interp(tk, tf, kap)
    L = cfg.vehicle.wheelbase
    dk = np.clip(np.arctan(L * kk), -cfg.delta_max, cfg.delta_max)
    states = np.column_stack([pk, psik, vk, np.clip(ak_, cfg.a_min, cfg.a_max), dk])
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
