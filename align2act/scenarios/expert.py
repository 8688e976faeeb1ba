"""The logged human-like expert ego: a previewing, jerk-limited speed profile along a path.

Not IDM: the expert knows the scenario's future (as a human anticipates it), so its speed profile is the
solution of a small quadratic programme over the whole log — track a personal desired speed (a fraction of
the limit with a slow drift), keep acceleration and jerk small, never exceed the limit or the curvature
speed, stay behind a lead with a personal time headway, and stop before stop lines / yield zones when told
to. Each scenario samples its own `Driver` (desired speed, comfort, headway, margins), so two scenarios of
one type drive differently. Piecewise-jerk formulation (as Apollo's speed optimiser), solved with OSQP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from ..types import EGO_STATE_DIM, EgoIndex
from .paths import Path


OSQP_SETTINGS = dict(verbose=False, eps_abs=1e-5, eps_rel=1e-5, max_iter=8000, polishing=True)


class ScenarioGenerationError(RuntimeError):
    """A generated scenario that cannot be built or fails its checks (the generator retries)."""


@dataclass(frozen=True)
class Driver:
    """A human driver's personality; every bound is inside nuPlan's comfort limits with margin."""

    desired_factor: float = 0.95  # desired speed as a fraction of the limit
    accel_max: float = 1.6  # m/s^2
    decel_max: float = 2.8  # m/s^2 (comfortable braking bound of the QP)
    jerk_max: float = 2.2  # m/s^3 (nuPlan lon jerk bound 4.13)
    lat_accel_max: float = 2.5  # m/s^2 (nuPlan 4.89)
    yaw_rate_max: float = 0.6  # rad/s (nuPlan 0.95)
    headway: float = 1.6  # s
    min_gap: float = 3.0  # m, bumper to bumper when stopped
    stop_margin: float = 1.5  # m, front bumper to the stop line
    w_speed: float = 1.0
    w_accel: float = 2.0
    w_jerk: float = 4.0
    wobble_amp: float = 0.02  # relative amplitude of the desired-speed drift
    wobble_period: float = 9.0  # s
    wobble_phase: float = 0.0

    @classmethod
    def sample(cls, rng: np.random.Generator, **overrides) -> "Driver":
        d = dict(desired_factor=rng.uniform(0.88, 0.99), accel_max=rng.uniform(1.2, 1.9),
                 decel_max=rng.uniform(2.4, 3.2), jerk_max=rng.uniform(1.6, 2.6), lat_accel_max=rng.uniform(2.0, 2.8),
                 headway=rng.uniform(1.3, 2.2), min_gap=rng.uniform(2.5, 4.0), stop_margin=rng.uniform(1.0, 2.5),
                 w_speed=1.0, w_accel=rng.uniform(1.0, 4.0), w_jerk=rng.uniform(2.0, 8.0),
                 wobble_amp=rng.uniform(0.0, 0.03), wobble_period=rng.uniform(6.0, 14.0),
                 wobble_phase=rng.uniform(0.0, 2 * np.pi))
        d.update(overrides)
        return cls(**d)


def curvature_speed_limit(path: Path, limits: np.ndarray, driver: Driver, window: float = 8.0) -> np.ndarray:
    """Max speed `(P,)` on the path grid: the lane limit, lateral acceleration and yaw rate; widened by
    `window` m each way so a slightly different arrival time still respects it."""
    k = np.maximum(np.abs(path.kappa), 1e-6)
    v = np.minimum(limits, np.minimum(np.sqrt(driver.lat_accel_max / k), driver.yaw_rate_max / k))
    step = max(path.s[1] - path.s[0], 1e-3) if len(path.s) > 1 else 1.0
    w = int(np.ceil(window / step))
    if w > 0:
        from scipy.ndimage import minimum_filter1d
        v = minimum_filter1d(v, size=2 * w + 1, mode="nearest")
    return v


def plan_speed(path: Path, limits: np.ndarray, n: int, dt: float, v0: float, driver: Driver,
               s_upper: np.ndarray | None = None, lead_upper: np.ndarray | None = None,
               a0: float = 0.0, v_desired: float | np.ndarray | None = None, iterations: int = 3, s0: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed profile over `n` frames: returns s, v, a `(n,)` (rear axle arc length along `path`).

    limits: `(P,)` speed limit on the path grid; s_upper: `(n,)` hard upper bound on s (stop lines,
    yield zones; inf = none); lead_upper: `(n,)` bound on s + headway * v (lead vehicle; inf = none);
    v_desired: the speed the driver wants (default: desired_factor x the limit under it); `s0`: the
    start's arc length (bounds and the returned s are absolute)."""
    vmax_grid = curvature_speed_limit(path, limits, driver)
    t = np.arange(n) * dt
    wobble = 1.0 + driver.wobble_amp * np.sin(2 * np.pi * t / driver.wobble_period + driver.wobble_phase)
    s_up = np.full(n, np.inf) if s_upper is None else np.asarray(s_upper, float) - s0
    lead = np.full(n, np.inf) if lead_upper is None else np.asarray(lead_upper, float) - s0

    # feasibility repair: no bound closer than the hardest comfortable stop from the initial state
    # (a bound that the expert then cannot keep shows up as a failed check, and the draft is retried)
    s_brake = braking_distance(n, dt, v0, a0, driver)
    hard_lead = lead + driver.min_gap - 1.0  # bumper gap of at least 1 m, always
    s_up = np.minimum(s_up, hard_lead)
    # s never decreases, so a bound at a later frame binds every earlier frame too
    s_up = np.minimum.accumulate(s_up[::-1])[::-1]
    s_up = np.maximum(s_up, s_brake + 0.05)  # a little room: ADMM stalls on a one-point feasible set

    if v0 < 1e-3 and abs(a0) < 1e-9:
        # at rest and held (red light, yield): the expert simply waits; plan only from the release
        # (ADMM converges very slowly on long stretches of a one-point feasible set)
        held = np.nonzero(s_up > 0.6)[0]
        k_go = int(held[0]) if len(held) else n
        if k_go >= n - 2:
            return np.full(n, s0), np.zeros(n), np.zeros(n)
        if k_go > 0:
            vd = v_desired if v_desired is None or np.ndim(v_desired) == 0 else np.asarray(v_desired)[k_go:]
            s2, v2, a2 = plan_speed(path, limits, n - k_go, dt, 0.0, driver, s_up[k_go:] + s0,
                                    lead[k_go:] + s0, 0.0, vd, iterations, s0)
            return (np.concatenate([np.full(k_go, s0), s2]), np.concatenate([np.zeros(k_go), v2]),
                    np.concatenate([np.zeros(k_go), a2]))
    iv, ia, isl = n, 2 * n, 3 * n
    nz = 4 * n  # s, v, a, headway slack
    # objective: w_v (v - vref)^2 + w_a a^2 + w_j (da/dt)^2 + w_h slack^2 (the headway is a soft wish)
    d = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
    pa = 2 * driver.w_accel * sp.eye(n) + 2 * driver.w_jerk / dt**2 * (d.T @ d)
    p = sp.block_diag([sp.csc_matrix((n, n)), 2 * driver.w_speed * sp.eye(n), pa, 2 * 5.0 * sp.eye(n)], format="csc")
    rows = [sp.eye(nz, format="csc")]
    # dynamics (trapezoidal in a): s' = s + v dt + a dt^2/3 + a' dt^2/6 ; v' = v + (a + a') dt/2
    e0 = sp.eye(n - 1, n, 0)
    e1 = sp.eye(n - 1, n, 1)
    zero = sp.csc_matrix((n - 1, n))
    rows.append(sp.hstack([e1 - e0, -dt * e0, -(dt**2 / 3) * e0 - (dt**2 / 6) * e1, zero]))
    rows.append(sp.hstack([zero, e1 - e0, -(dt / 2) * (e0 + e1), zero]))
    rows.append(sp.hstack([zero, zero, e1 - e0, zero]))  # jerk
    rows.append(sp.hstack([sp.eye(n), driver.headway * sp.eye(n), sp.csc_matrix((n, n)), -sp.eye(n)]))  # headway
    a_mat = sp.vstack(rows, format="csc")
    inf = np.inf

    s_guess = v0 * t
    prob = None
    for _ in range(iterations):
        vmax = np.interp(np.clip(s0 + s_guess, 0, path.length), path.s, vmax_grid)
        if v_desired is None:
            vref = driver.desired_factor * vmax * wobble
        else:
            vref = np.minimum(np.broadcast_to(np.asarray(v_desired, float), (n,)) * wobble, vmax)
        # a human wants no more speed than lets them stop comfortably at the next bound: keeps the
        # objective from pushing against held constraints (ADMM converges slowly on those)
        room = np.maximum(s_up - s_guess, 0.0)
        vref = np.minimum(vref, np.sqrt(2.0 * 1.2 * room))
        vmax_b = np.maximum(vmax, 0.0)
        vmax_b[0] = max(vmax_b[0], v0)
        lo = np.concatenate([np.full(n, -inf), np.zeros(n), np.full(n, -driver.decel_max), np.zeros(n)])
        hi = np.concatenate([s_up, vmax_b, np.full(n, driver.accel_max), np.full(n, inf)])
        lo[0], hi[0] = 0.0, 0.0
        lo[iv], hi[iv] = v0, v0
        lo[ia], hi[ia] = a0, a0
        dyn = np.zeros(2 * (n - 1))
        jerk = np.full(n - 1, driver.jerk_max * dt)
        l_all = np.concatenate([lo, dyn, -jerk, np.full(n, -inf)])
        u_all = np.concatenate([hi, dyn, jerk, lead])
        q = np.concatenate([np.zeros(n), -2 * driver.w_speed * vref, np.zeros(n), np.zeros(n)])
        if prob is None:
            prob = osqp.OSQP()
            prob.setup(p, q, a_mat, l_all, u_all, **OSQP_SETTINGS)
        else:
            prob.update(q=q, l=l_all, u=u_all)
        res = prob.solve(raise_error=False)
        if res.info.status_val not in (1, 2):  # solved / solved inaccurate
            raise ScenarioGenerationError(f"expert speed profile: QP {res.info.status}")
        z = res.x
        s_guess = z[:n]
    s, v, a = z[:n].copy(), z[iv:ia].copy(), z[ia:isl].copy()
    v = np.maximum(v, 0.0)
    s = s0 + np.maximum.accumulate(s)
    a = np.where((v < 1e-3) & (np.abs(a) < 0.05), 0.0, a)
    return s, v, a


def braking_distance(n: int, dt: float, v0: float, a0: float, driver: Driver) -> np.ndarray:
    """Arc length `(n,)` (from 0) of the hardest comfortable stop: jerk-limited ramp to -decel_max."""
    s = np.zeros(n)
    v, a = v0, a0
    for k in range(1, n):
        if v <= 0.0:
            s[k:] = s[k - 1]
            break
        a = max(-driver.decel_max, a - driver.jerk_max * dt)
        v_new = max(0.0, v + a * dt)
        s[k] = s[k - 1] + 0.5 * (v + v_new) * dt
        v = v_new
    return s


def ego_states_along(path: Path, s: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float,
                     wheelbase: float) -> np.ndarray:
    """Ego states `(n, 11)` (rear axle) driving `path` with the profile s, v, a."""
    n = len(s)
    out = np.zeros((n, EGO_STATE_DIM))
    out[:, :3] = path.poses(s)
    k = path.curvature(s)
    out[:, EgoIndex.VELOCITY_X] = v
    out[:, EgoIndex.ACCELERATION_X] = a
    out[:, EgoIndex.ACCELERATION_Y] = v**2 * k
    yaw_rate = v * k
    out[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    out[:, EgoIndex.ANGULAR_ACCELERATION] = np.gradient(yaw_rate, dt)
    steer = np.arctan(wheelbase * k)
    out[:, EgoIndex.STEERING_ANGLE] = steer
    out[:, EgoIndex.STEERING_RATE] = np.gradient(steer, dt)
    return out
