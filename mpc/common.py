"""Pieces shared by both back-ends: the result builders, fallback and bound-violation report."""
from __future__ import annotations

import numpy as np

from .config import MPCConfig
from .model import chain, lat_accel, wrap_angle, yaw_accel, yaw_rate
from .reference import GridReference
from .types import MPCResult

HARD_TOL = 1e-6  # violations below this are solver round-off and reported as 0


def v_min_between(states: np.ndarray, inputs: np.ndarray, dt: float) -> float:
    """Exact minimum speed over the plan, knots and between knots (v is quadratic in t per interval)."""
    v, a, j = states[:-1, 3], states[:-1, 4], inputs[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(j > 1e-12, -a / j, -1.0)
    inside = (ts > 0) & (ts < dt)
    vm = np.where(inside, v + a * ts + 0.5 * j * ts * ts, np.inf)
    return float(min(states[:, 3].min(), vm.min() if vm.size else np.inf))


def violations(states: np.ndarray, inputs: np.ndarray, g: GridReference, cfg: MPCConfig) -> dict[str, float]:
    """Max violation per bound (>= 0; hard bounds below HARD_TOL reported as 0)."""
    L = cfg.vehicle.wheelbase
    a, d = states[:, 4], states[:, 5]
    out = {
        "a_min": max(0.0, float(cfg.a_min - a.min())),
        "a_max": max(0.0, float(a.max() - cfg.a_max)),
        "jerk": max(0.0, float(np.abs(inputs[:, 0]).max() - cfg.jerk_max)),
        "delta": max(0.0, float(np.abs(d).max() - cfg.delta_max)),
        "delta_rate": max(0.0, float(np.abs(inputs[:, 1]).max() - cfg.delta_rate_max)),
        "v_min": max(0.0, float(cfg.v_min - v_min_between(states, inputs, cfg.dt))),
    }
    out = {k: (0.0 if v < HARD_TOL else v) for k, v in out.items()}
    out["lat_accel_soft"] = max(0.0, float(np.abs(lat_accel(states, L)).max() - cfg.lat_accel_max))
    out["yaw_rate_soft"] = max(0.0, float(np.abs(yaw_rate(states, L)).max() - cfg.yaw_rate_max))
    out["yaw_accel_soft"] = max(0.0, float(np.abs(yaw_accel(states[:-1], inputs[:, 1], L)).max() - cfg.yaw_accel_max))
    stop = 0.0
    if g.stop_normal is not None:
        m = g.stop_active
        if np.any(m):
            stop = max(0.0, float(((states[m, :2] - g.stop_point) @ g.stop_normal).max() - cfg.stop_margin_m))
    out["stop"] = stop if stop > 1e-4 else 0.0
    return out


def nominal_inputs(states: np.ndarray, cfg: MPCConfig) -> np.ndarray:
    """(N, 2) inputs implied by a state sequence, clipped to the input bounds."""
    u = np.diff(states[:, 4:6], axis=0) / cfg.dt
    u[:, 0] = np.clip(u[:, 0], -cfg.jerk_max, cfg.jerk_max)
    u[:, 1] = np.clip(u[:, 1], -cfg.delta_rate_max, cfg.delta_rate_max)
    return u


def project_inputs(x0: np.ndarray, u: np.ndarray, cfg: MPCConfig) -> np.ndarray:
    """Make the hard bounds hold exactly after an approximate (ADMM) solve: one forward pass that clips each
    input so the next knot keeps a, delta in range and v >= 0 between knots (Bernstein condition
    v_k + a_k dt/2 >= 0). Changes are of the order of the solver tolerance."""
    dt = cfg.dt
    jm, rm = cfg.jerk_max, cfg.delta_rate_max
    v, a, d = float(x0[3]), float(x0[4]), float(x0[5])
    out = np.empty_like(u)
    for k, (j, r) in enumerate(u.tolist()):
        j = min(max(j, -jm, (cfg.a_min - a) / dt), jm, (cfg.a_max - a) / dt)
        # v_{k+1} >= 0 and v_{k+1} + a_{k+1} dt / 2 >= 0
        j_lo = max((-v - a * dt) / (0.5 * dt * dt), (-2.0 * v / dt - 3.0 * a) / (2.0 * dt))
        if j < j_lo:
            j = min(j_lo, jm, (cfg.a_max - a) / dt)
        r = min(max(r, -rm, (-cfg.delta_max - d) / dt), rm, (cfg.delta_max - d) / dt)
        v = v + a * dt + 0.5 * j * dt * dt
        a = a + j * dt
        d = d + r * dt
        out[k, 0], out[k, 1] = j, r
    return out


def finalize(x0, inputs, g: GridReference, cfg: MPCConfig, **kw) -> MPCResult:
    """Clip inputs to their bounds, roll the exact model out from x0 and report."""
    u = np.asarray(inputs, float).copy()
    u[:, 0] = np.clip(u[:, 0], -cfg.jerk_max, cfg.jerk_max)
    u[:, 1] = np.clip(u[:, 1], -cfg.delta_rate_max, cfg.delta_rate_max)
    states = chain(x0, u, cfg.dt, cfg.vehicle.wheelbase)
    if np.all(np.isfinite(states)):
        v, a, d = states[:, 3], states[:, 4], states[:, 5]
        if (a.min() < cfg.a_min or a.max() > cfg.a_max or np.abs(d).max() > cfg.delta_max or v.min() < 0
                or np.any(v[:-1] + 0.5 * cfg.dt * a[:-1] < 0)):
            u = project_inputs(x0, u, cfg)
            states = chain(x0, u, cfg.dt, cfg.vehicle.wheelbase)
    if not np.all(np.isfinite(states)):
        return fallback(g, cfg, message="non-finite plan", **{k: v for k, v in kw.items() if k != "message"})
    viol = violations(states, u, g, cfg)
    states[:, 2] = wrap_angle(states[:, 2])
    msg = "; ".join([kw.pop("message", "")] + g.notes).strip("; ")
    return MPCResult(times=g.times.copy(), states=states, inputs=u, violations=viol, message=msg, fallback=False, **kw)


def fallback(g: GridReference, cfg: MPCConfig, status="fallback", iterations=0, solve_time_s=0.0,
             sqp_passes=0, message="solver failed", success=False) -> MPCResult:
    """The reference resampled onto the plan grid, flagged."""
    states = np.nan_to_num(g.states.copy(), nan=0.0, posinf=0.0, neginf=0.0)
    states[0] = g.x0
    u = nominal_inputs(states, cfg)
    viol = violations(states, u, g, cfg)
    states[:, 2] = wrap_angle(states[:, 2])
    msg = "; ".join([message] + g.notes).strip("; ")
    return MPCResult(times=g.times.copy(), states=states, inputs=u, status=status, success=False, fallback=True,
                     iterations=int(iterations), solve_time_s=float(solve_time_s), sqp_passes=int(sqp_passes),
                     violations=viol, message=msg)
