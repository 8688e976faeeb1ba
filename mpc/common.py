"""Pieces shared by both back-ends: the result builders, fallback and bound-violation report."""
from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from align2act.core.frames import wrap_angle
from align2act.core.jit import jit

from .config import MPCConfig
from .model import chain
from .reference import GridReference, prepare
from .types import InitialState, MPCResult, Reference

HARD_TOL = 1e-6  # violations below this are solver round-off and reported as 0


@jit
def _extremes(states, inputs, dt, L):
    """One pass over a finite plan (states (N+1, 6), inputs (N, 2)) for `violations`: min and max
    acceleration, max |jerk|, max |steering|, max |steering rate|, the exact minimum speed (knots, and where
    v(t) = v + a t + j t^2 / 2 bottoms out inside a step), max |lateral acceleration| and |yaw rate| over the
    knots and max |yaw acceleration| over the steps (model.lat_accel, yaw_rate, yaw_accel)."""
    n = inputs.shape[0]
    a_lo, a_hi, v_lo = states[0, 4], states[0, 4], states[0, 3]
    d_abs = lat = yr = 0.0
    for k in range(n + 1):
        v, a, d = states[k, 3], states[k, 4], states[k, 5]
        a_lo, a_hi, v_lo, d_abs = min(a_lo, a), max(a_hi, a), min(v_lo, v), max(d_abs, abs(d))
        tn = np.tan(d)
        lat, yr = max(lat, abs(v ** 2 * tn / L)), max(yr, abs(v * tn / L))
    j_abs = r_abs = ya = 0.0
    for k in range(n):
        v, a, d = states[k, 3], states[k, 4], states[k, 5]
        j, r = inputs[k, 0], inputs[k, 1]
        j_abs, r_abs = max(j_abs, abs(j)), max(r_abs, abs(r))
        ya = max(ya, abs((a * np.tan(d) + v * r / np.cos(d) ** 2) / L))
        if j > 1e-12:
            ts = -a / j
            if 0.0 < ts < dt:
                v_lo = min(v_lo, v + a * ts + 0.5 * j * ts * ts)
    return a_lo, a_hi, j_abs, d_abs, r_abs, v_lo, lat, yr, ya


@jit
def _outside_hard_bounds(states, dt, a_min, a_max, delta_max):
    """Whether a finite state sequence leaves the acceleration or steering box, has v < 0 at a knot, or
    v + a dt / 2 < 0 before the last knot (v < 0 between knots: the QP's Bernstein condition)."""
    n = states.shape[0]
    for k in range(n):
        v, a, d = states[k, 3], states[k, 4], states[k, 5]
        if a < a_min or a > a_max or abs(d) > delta_max or v < 0.0 or (k < n - 1 and v + 0.5 * dt * a < 0.0):
            return True
    return False


def violations(states: np.ndarray, inputs: np.ndarray, g: GridReference, cfg: MPCConfig) -> dict[str, float]:
    """Max violation per bound (>= 0; hard bounds below HARD_TOL reported as 0) of a finite plan."""
    a_lo, a_hi, j_abs, d_abs, r_abs, v_lo, lat, yr, ya = _extremes(
        np.ascontiguousarray(states, dtype=float), np.ascontiguousarray(inputs, dtype=float), float(cfg.dt),
        float(cfg.vehicle.wheelbase))
    out = {
        "a_min": max(0.0, cfg.a_min - a_lo),
        "a_max": max(0.0, a_hi - cfg.a_max),
        "jerk": max(0.0, j_abs - cfg.jerk_max),
        "delta": max(0.0, d_abs - cfg.delta_max),
        "delta_rate": max(0.0, r_abs - cfg.delta_rate_max),
        "v_min": max(0.0, cfg.v_min - v_lo),
    }
    out = {k: (0.0 if v < HARD_TOL else v) for k, v in out.items()}
    out["lat_accel_soft"] = max(0.0, lat - cfg.lat_accel_max)
    out["yaw_rate_soft"] = max(0.0, yr - cfg.yaw_rate_max)
    out["yaw_accel_soft"] = max(0.0, ya - cfg.yaw_accel_max)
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


def stoppable(v: float, a: float, dt: float, jm: float, tol: float = 1e-12) -> bool:
    """Whether (v, a) lies in the set from which jerk held per step (|jerk| <= jm) can bring the car to rest
    at a knot without v < 0 and without overshooting into a positive acceleration: a >= 0 and v >= 0;
    -jm dt <= a < 0 and v + a dt / 2 >= 0 (one step of jerk -a/dt lands on v = a = 0: the QP's Bernstein
    condition); a < -jm dt and v >= a^2 / (2 jm) + jm dt^2 / 8 (full jerk keeps v - a^2 / (2 jm) constant until
    the previous case; the margin covers where a lands then). The set is invariant under that policy."""
    if a >= 0.0:
        return v >= -tol
    if a >= -jm * dt:
        return v + 0.5 * a * dt >= -tol
    return v - a * a / (2.0 * jm) - jm * dt * dt / 8.0 >= -tol


@jit
def _jerk_floor(v: float, a: float, dt: float, jm: float) -> float:
    """Smallest jerk held over one step from (v, a) that keeps v(t) >= 0 on the whole step and lands in the
    `stoppable` set (feasibility is monotone in jerk: more jerk means more speed and less braking). From a
    stoppable state the result is <= jm (full jerk, or -a/dt in the last braking step), so a greedy forward
    pass can never be cornered into a reversal or an overshoot."""
    h = dt
    # (1) v(t) >= 0 on the step
    j_end = (-v - a * h) / (0.5 * h * h)  # v(h) = 0
    if a < 0.0 and j_end > -a / h:  # v(t) would bottom out inside the step: touch zero at the vertex
        j_b = a * a / (2.0 * v) if v > 1e-12 else -a / h
    else:
        j_b = j_end
    # (2) the next state stoppable; a1 = a + j h
    j_m1 = (-jm * h - a) / h  # below it, a1 < -jm h: hard-braking branch
    c2 = -h * h / (2.0 * jm)
    c1 = 0.5 * h * h - a * h / jm
    c0 = v + a * h - a * a / (2.0 * jm) - jm * h * h / 8.0
    disc = c1 * c1 - 4.0 * c2 * c0
    root = (-c1 + np.sqrt(disc)) / (2.0 * c2) if disc >= 0.0 else np.inf  # smaller root (c2 < 0)
    if root < j_m1:
        j_s = root
    else:  # -jm h <= a1 < 0: v1 + a1 h / 2 >= 0, else a1 >= 0 (then (1) gives v1 >= 0)
        j_s = max(j_m1, min((-v - 1.5 * a * h) / (h * h), -a / h))
    return max(j_b, j_s)


def project_inputs(x0: np.ndarray, u: np.ndarray, cfg: MPCConfig, target: np.ndarray | None = None) -> np.ndarray:
    """Make the hard bounds hold exactly after an approximate (ADMM) solve: one forward pass that clips each
    input so the next knot keeps a, delta in range and v >= 0 on the whole step, and stays in the set from
    which the car can still come to rest cleanly (`stoppable`, `_jerk_floor`), so a greedy clip can never be
    cornered later. Changes are of the order of the solver tolerance (x0 is sanitised into that set). With
    `target` ((N+1, 6): the solver's states, or the rollout of `u`), each step steers back onto the target
    (two-step deadbeat on speed and acceleration, one step on steering) instead of replaying u, so a forced
    change does not leave a lasting offset (e.g. creeping past a stop line); on the target this reproduces u
    exactly."""
    u = np.ascontiguousarray(u, dtype=float)
    tgt = np.zeros((0, 3)) if target is None else np.ascontiguousarray(np.asarray(target, float)[:, 3:6])
    out = np.empty_like(u)
    _project_loop(np.ascontiguousarray(x0, dtype=float), u, tgt, float(cfg.dt), float(cfg.jerk_max),
                  float(cfg.delta_rate_max), float(cfg.a_min), float(cfg.a_max), float(cfg.delta_max), out)
    return out


@jit
def _project_loop(x0, u, tgt, dt, jm, rm, a_min, a_max, delta_max, out):
    """`project_inputs` into out (N, 2), a compiled loop over the steps; tgt: the target's (v, a, delta)
    (N+1, 3), or (0, 3) to replay u."""
    v, a, d = x0[3], x0[4], x0[5]
    n = u.shape[0]
    for k in range(n):
        j, r = u[k, 0], u[k, 1]
        if tgt.shape[0] > 0:
            r = (tgt[k + 1, 2] - d) / dt
            if k + 2 <= n:  # two-step deadbeat on (v, a): exactly u[k] when on the target
                s_ = (tgt[k + 2, 1] - a) / dt  # j_k + j_{k+1}
                j = (tgt[k + 2, 0] - v - 2.0 * a * dt) / (dt * dt) - 0.5 * s_
            else:
                j = (tgt[k + 1, 1] - a) / dt
        j_hi = min(jm, (a_max - a) / dt)
        j = min(max(j, -jm, (a_min - a) / dt), j_hi)
        j_lo = _jerk_floor(v, a, dt, jm)
        if j < j_lo:
            j = min(j_lo, j_hi)
        r = min(max(r, -rm, (-delta_max - d) / dt), rm, (delta_max - d) / dt)
        v = v + a * dt + 0.5 * j * dt * dt
        a = a + j * dt
        d = d + r * dt
        out[k, 0], out[k, 1] = j, r


def finalize(x0, inputs, g: GridReference, cfg: MPCConfig, states: np.ndarray | None = None,
             target: np.ndarray | None = None, **kw) -> MPCResult:
    """Clip inputs to their bounds, roll the exact model out from x0 and report. `states`, when given, is
    that rollout already computed by the caller for inputs already inside their bounds. If a hard bound
    fails, the inputs are projected (`project_inputs`) tracking `target` ((N+1, 6): the solver's own state
    trajectory; default the rollout) — the QP's states, not the open-loop rollout of its slightly inexact
    inputs, which drifts (e.g. creeps off again after a stop)."""
    u = np.asarray(inputs, float).copy()
    if states is None:
        u[:, 0] = np.clip(u[:, 0], -cfg.jerk_max, cfg.jerk_max)
        u[:, 1] = np.clip(u[:, 1], -cfg.delta_rate_max, cfg.delta_rate_max)
        states = chain(x0, u, cfg.dt, cfg.vehicle.wheelbase)
    else:
        states = np.array(states, float)
    finite = bool(np.isfinite(states).all())
    if finite and _outside_hard_bounds(states, float(cfg.dt), float(cfg.a_min), float(cfg.a_max),
                                       float(cfg.delta_max)):
        u = project_inputs(x0, u, cfg, target=states if target is None else target)
        states = chain(x0, u, cfg.dt, cfg.vehicle.wheelbase)
        finite = bool(np.isfinite(states).all())
    if not finite:
        return fallback(g, cfg, message="non-finite plan", **{k: v for k, v in kw.items() if k != "message"})
    viol = violations(states, u, g, cfg)
    states[:, 2] = wrap_angle(states[:, 2])
    msg = "; ".join([kw.pop("message", "")] + g.notes).strip("; ")
    return MPCResult(times=g.times.copy(), states=states, inputs=u, violations=viol, message=msg, fallback=False, **kw)


def fallback(g: GridReference, cfg: MPCConfig, status="fallback", iterations=0, solve_time_s=0.0,
             sqp_passes=0, message="solver failed", success=False, exception: str = "") -> MPCResult:
    """The reference resampled onto the plan grid, flagged."""
    states = np.nan_to_num(g.states.copy(), nan=0.0, posinf=0.0, neginf=0.0)
    states[0] = g.x0
    u = nominal_inputs(states, cfg)
    viol = violations(states, u, g, cfg)
    states[:, 2] = wrap_angle(states[:, 2])
    msg = "; ".join([message] + g.notes).strip("; ")
    return MPCResult(times=g.times.copy(), states=states, inputs=u, status=status, success=False, fallback=True,
                     iterations=int(iterations), solve_time_s=float(solve_time_s), sqp_passes=int(sqp_passes),
                     violations=viol, message=msg, exception=exception)


def guarded_solve(solve: Callable[[GridReference, float], MPCResult], reset: Callable[[], None], label: str,
                  reference: Reference, initial_state: InitialState, cfg: MPCConfig) -> MPCResult:
    """`solve(grid, t0)` that never raises: a rejected reference plans a stop from a sanitised state, and any
    numerical trouble becomes a flagged fallback (both named in `MPCResult.exception`)."""
    t0 = time.perf_counter()
    rejected = ""
    try:
        g = prepare(reference, initial_state, cfg)
    except Exception as exc:
        g = prepare(Reference(np.zeros(0), np.zeros((0, 3))), initial_state, cfg)
        rejected = f"reference rejected ({type(exc).__name__}: {exc})"
        g.notes.append(rejected)
    try:
        res = solve(g, t0)
    except Exception as exc:
        reset()
        error = f"{label} smoother error: {type(exc).__name__}: {exc}"
        res = fallback(g, cfg, status="error", solve_time_s=time.perf_counter() - t0, message=error, exception=error)
    if rejected and not res.exception:
        res.exception = rejected
    return res
