"""Forward simulation of several plans at once through nuPlan's LQR tracker and kinematic bicycle.

What the selection scores is what the ego would do, not what the plan says (PDM-Closed's forward simulation):
a plan that starts at the ego's pose but asks for a turn the lagging tracker cannot follow, or one that
corrects a lateral error too sharply and overshoots, shows it here.

The tracker is `controller.LQRTracker`'s over a batch `(K,)` of plans: the velocity and curvature profiles
are fitted once to each whole plan (the per-step refit over the plan's remaining poses differs only near its
first pose, the fits being nearly local: centimetres over 8 s), and the lateral LQR's chained error dynamics
are polynomials in the ego's speed and longitudinal command, their coefficients summed once for all steps
instead of multiplied out at each. The bicycle is `controller.KinematicBicycle`'s.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.frames import wrap_angle
from ..core.jit import jit
from ..types import EGO_STATE_DIM, EgoIndex
from ..vehicle import PACIFICA, VehicleParameters
from .controller import BicycleParameters, LQRParameters, fit_velocity_profiles


def _lookahead_sums(curvature: np.ndarray, steps: int, horizon: int, dt: float) -> tuple[np.ndarray, ...]:
    """The curvature terms of the lateral LQR's chained error dynamics at every step, for all plans at once.

    Over the look-ahead j = 0 .. H-1 from step n, the speeds are v_j = v + alpha j dt (v the ego's speed,
    alpha the longitudinal command) and the heading error gains -v_j kappa_{n+j} dt per step, which the lateral
    error then integrates. Both sums are polynomials in (v, alpha) whose coefficients depend on the curvature
    window only: `(s0, s1)` give sum_j v_j kappa_j dt = v s0 + alpha s1, and `(p0, p1, p2)` the lateral error's
    share v^2 p0 + v alpha p1 + alpha^2 p2. Each `(K, steps)` (one compiled pass, `_window_sums`)."""
    out = np.empty((5, curvature.shape[0], steps))
    _window_sums(np.ascontiguousarray(curvature, dtype=np.float64), horizon, dt, out)
    return out[0], out[1], out[2], out[3], out[4]


@jit
def _window_sums(curvature, horizon, dt, out):
    """_lookahead_sums into out (5, K, steps): per plan and step, the window kappa_{n+j}, j < H (the last
    value held beyond the plan's end), weighted by 1, j, the steps after j, and the index sums after j (a
    compiled loop; this function is also its reference)."""
    k_n, m = curvature.shape
    for k in range(k_n):
        for n in range(out.shape[2]):
            a0 = a1 = a2 = a3 = a4 = 0.0
            for j in range(horizon):
                kap = curvature[k, min(n + j, m - 1)]
                later = horizon - 1 - j                        # how many steps follow step j
                later_sum = 0.5 * (horizon - 1 - j) * (horizon + j)   # sum of the indices j+1 .. H-1
                a0 += kap
                a1 += kap * j
                a2 += kap * later
                a3 += kap * (later_sum + j * later)
                a4 += kap * (j * later_sum)
            out[0, k, n] = a0 * dt
            out[1, k, n] = a1 * dt ** 2
            out[2, k, n] = -a2 * dt ** 2
            out[3, k, n] = -a3 * dt ** 3
            out[4, k, n] = -a4 * dt ** 4


@jit
def _fit_curvatures(dheading, velocity, dt, w, out):
    """controller.fit_curvature_profile of each plan (K, M), into out: the same tridiagonal normal equations
    (diagonal (v dt)^2 + w * [1, 2, ..., 2, 1] + 1e-10 on the first, off-diagonal -w), solved by Gaussian
    elimination without pivoting (diagonally dominant) in one compiled pass instead of K LAPACK calls (a
    compiled loop; this function is also its reference)."""
    m = dheading.shape[1]
    diag = np.empty(m)
    rhs = np.empty(m)
    for k in range(dheading.shape[0]):
        for i in range(m):
            g = velocity[k, i] * dt
            lap = 1.0 if (m >= 2 and (i == 0 or i == m - 1)) else (2.0 if m >= 2 else 0.0)
            diag[i] = g * g + w * lap
            rhs[i] = g * dheading[k, i]
        diag[0] += 1e-10
        for i in range(1, m):          # forward elimination of the sub-diagonal (-w)
            f = -w / diag[i - 1]
            diag[i] -= f * -w
            rhs[i] -= f * rhs[i - 1]
        out[k, m - 1] = rhs[m - 1] / diag[m - 1]
        for i in range(m - 2, -1, -1):
            out[k, i] = (rhs[i] + w * out[k, i + 1]) / diag[i]


@jit
def _track_loop(x0, ref, sin_ref, cos_ref, v_ref, s0, s1, p0, p1, p2, coef, rec):
    """The tracker and bicycle, step by step for each plan, into `rec (K, steps + 1, 7)`: a sequential
    recurrence over a handful of plans, so a compiled scalar loop (numba; this function is also its reference)."""
    (gain_lon, c_a01_0, c_a01_1, c_a02_0, c_a02_1, c_a02_2, c_u0_0, c_u0_1, c_u0_2, c_u1_0, c_u1_1, q0, q1, q2, u2,
     r, c_acc, c_steer, smax, v_stop, k_stop, dt, length) = (coef[0], coef[1], coef[2], coef[3], coef[4], coef[5],
                                                              coef[6], coef[7], coef[8], coef[9], coef[10],
                                                              coef[11], coef[12], coef[13], coef[14], coef[15],
                                                              coef[16], coef[17], coef[18], coef[19], coef[20],
                                                              coef[21], coef[22])
    pi = math.pi
    two_pi = 2.0 * math.pi
    for c in range(rec.shape[0]):
        x, y, h, v, a, st = x0[0], x0[1], x0[2], x0[3], x0[4], x0[5]
        for col in range(7):
            rec[c, 0, col] = x0[col]
        for i in range(rec.shape[1] - 1):
            heading_err = (h - ref[c, i, 2] + pi) % two_pi - pi
            lateral = (y - ref[c, i, 1]) * cos_ref[c, i] - (x - ref[c, i, 0]) * sin_ref[c, i]
            vr = v_ref[c, i]
            if vr <= v_stop and v <= v_stop:
                accel, steering_rate = -k_stop * (v - vr), 0.0
            else:  # controller.LQRTracker.track
                accel = gain_lon * (vr - v)
                vv, va, aa = v * v, v * accel, accel * accel
                a01 = c_a01_0 * v + c_a01_1 * accel
                e0 = (lateral + a01 * heading_err + (c_a02_0 * vv + c_a02_1 * va + c_a02_2 * aa) * st
                      + p0[c, i] * vv + p1[c, i] * va + p2[c, i] * aa)
                e1 = (heading_err + a01 / length * st - s0[c, i] * v - s1[c, i] * accel + pi) % two_pi - pi
                u0 = c_u0_0 * vv + c_u0_1 * va + c_u0_2 * aa
                u1 = c_u1_0 * v + c_u1_1 * accel
                steering_rate = -(q0 * u0 * e0 + q1 * u1 * e1 + q2 * u2 * st) / (q0 * u0 * u0 + q1 * u1 * u1 + r)
            # kinematic bicycle with first-order actuator lags, forward Euler (KinematicBicycle.propagate)
            a += c_acc * (accel - a)
            rate = c_steer * steering_rate
            step = dt * v
            x += step * math.cos(h)
            y += step * math.sin(h)
            h = (h + step * math.tan(st) / length + pi) % two_pi - pi
            v += dt * a
            st = min(max(st + dt * rate, -smax), smax)
            row = rec[c, i + 1]
            row[0], row[1], row[2], row[3], row[4], row[5], row[6] = x, y, h, v, a, st, rate


def track_plans(state: np.ndarray, poses: np.ndarray, steps: int, lqr: LQRParameters | None = None,
                bicycle: BicycleParameters | None = None, vehicle: VehicleParameters = PACIFICA) -> np.ndarray:
    """States `(K, steps + 1, 11)` of the ego starting at `state (11,)` and tracking each of K plans
    `poses (K, T, 3)` (global rear-axle poses every `lqr.discretization_time` s from now, T > steps +
    tracking_horizon is best: beyond its end a plan's last values are held) for `steps` steps of that length."""
    p = lqr or LQRParameters()
    bp = bicycle or BicycleParameters()
    dt = p.discretization_time
    poses = np.asarray(poses, np.float64)
    k, t = poses.shape[:2]
    if poses.ndim != 3 or poses.shape[2] != 3 or t < 3:
        raise ValueError(f"track_plans: poses must be (K, T >= 3, 3), got shape {poses.shape}")
    length = vehicle.wheelbase
    horizon = p.tracking_horizon
    velocity = fit_velocity_profiles(poses, dt, p.jerk_penalty)                # (K, M), M = T - 1
    dheading = wrap_angle(np.diff(poses[..., 2], axis=1))
    curvature = np.empty(dheading.shape)                                      # (K, M)
    _fit_curvatures(np.ascontiguousarray(dheading), np.ascontiguousarray(velocity), dt,
                    p.curvature_rate_penalty / dt ** 2, curvature)
    s0, s1, p0, p1, p2 = _lookahead_sums(curvature, steps, horizon, dt)
    n = np.arange(steps)
    v_ref = velocity[:, np.minimum(n + horizon, t - 2)]
    ref = poses[:, np.minimum(n, t - 1)]
    sin_ref, cos_ref = np.sin(ref[..., 2]), np.cos(ref[..., 2])
    # The speed-only parts of the chained dynamics (lateral error <- heading error <- steering, and the
    # steering-rate input's reach), also polynomials in (v, alpha): see _lookahead_sums.
    j = np.arange(horizon, dtype=np.float64)
    before = np.cumsum(j) - j                                 # sum of the indices before step j
    before_sq = np.cumsum(j * j) - j * j
    c_a01 = (dt * horizon, dt ** 2 * j.sum())
    c_a02 = dt ** 2 / length * np.array([j.sum(), dt * (before + j * j).sum(), dt ** 2 * (j * before).sum()])
    c_u1 = dt ** 2 / length * np.array([j.sum(), dt * (j * j).sum()])
    c_u0 = dt ** 3 / length * np.array([before.sum(), dt * (before * j + before_sq).sum(),
                                        dt ** 2 * (j * before_sq).sum()])
    gain_lon = (horizon * dt * p.q_longitudinal) / ((horizon * dt) ** 2 * p.q_longitudinal + p.r_longitudinal)
    q0, q1, q2 = p.q_lateral
    u2 = horizon * dt
    r = p.r_lateral + q2 * u2 * u2
    c_acc = dt / (dt + bp.accel_time_constant)
    c_steer = dt / (dt + bp.steering_time_constant)
    smax, v_stop, k_stop = bp.max_steering_angle, p.stopping_velocity, p.stopping_proportional_gain
    x0 = np.array([state[i] for i in (EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING, EgoIndex.VELOCITY_X,
                                      EgoIndex.ACCELERATION_X, EgoIndex.STEERING_ANGLE, EgoIndex.STEERING_RATE)],
                  np.float64)
    coef = np.array([gain_lon, *c_a01, *c_a02, *c_u0, *c_u1, q0, q1, q2, u2, r, c_acc, c_steer, smax, v_stop,
                     k_stop, dt, length])
    rec = np.empty((k, steps + 1, 7))                         # x, y, heading, v, accel, steering, steering rate
    _track_loop(x0, np.ascontiguousarray(ref), sin_ref, cos_ref, v_ref, s0, s1, p0, p1, p2, coef, rec)
    out = np.zeros((k, steps + 1, EGO_STATE_DIM))
    for col, idx in enumerate((EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING, EgoIndex.VELOCITY_X,
                               EgoIndex.ACCELERATION_X, EgoIndex.STEERING_ANGLE, EgoIndex.STEERING_RATE)):
        out[..., idx] = rec[..., col]
    yaw_rate = out[..., EgoIndex.VELOCITY_X] * np.tan(out[..., EgoIndex.STEERING_ANGLE]) / length
    yaw_rate[:, 0] = state[EgoIndex.ANGULAR_VELOCITY]
    out[..., EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    out[:, 0, EgoIndex.ANGULAR_ACCELERATION] = state[EgoIndex.ANGULAR_ACCELERATION]
    out[:, 1:, EgoIndex.ANGULAR_ACCELERATION] = np.diff(yaw_rate, axis=1) / dt
    out[:, 0, [EgoIndex.VELOCITY_Y, EgoIndex.ACCELERATION_Y]] = state[[EgoIndex.VELOCITY_Y, EgoIndex.ACCELERATION_Y]]
    return out
