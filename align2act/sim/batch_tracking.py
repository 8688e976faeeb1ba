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

import functools
import math

import numpy as np

from ..core.frames import wrap_angle
from ..core.jit import jit
from ..types import EGO_STATE_DIM, EgoIndex
from ..vehicle import PACIFICA, VehicleParameters
from .controller import BicycleParameters, LQRParameters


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
def _fit_velocities(poses, dt, w, out):
    """controller.fit_velocity_profiles of each plan (K, M + 1, 3), into out (K, M): the same pentadiagonal
    normal equations (diagonal dt^2 + w * [1, 5, 6, ..., 6, 5, 1], first off-diagonal w * [-2, -4, ..., -4,
    -2], second w; w = jerk_penalty / dt^2; right-hand side dt * the displacement along each pose's heading),
    solved by an LDL^T factorisation (positive definite: no pivoting) in one compiled pass instead of LAPACK
    through scipy (a compiled loop; this function is also its reference)."""
    m = poses.shape[1] - 1
    d = np.empty(m)      # D of L D L^T
    l1 = np.zeros(m)     # L[i, i - 1]
    l2 = np.zeros(m)     # L[i, i - 2]
    for i in range(m):
        a = dt * dt
        e1 = 0.0
        if m >= 3:
            a += w * ((1.0 if i <= m - 3 else 0.0) + (4.0 if 1 <= i <= m - 2 else 0.0) + (1.0 if i >= 2 else 0.0))
            if i >= 1:
                e1 = w * (-(2.0 if i - 1 <= m - 3 else 0.0) - (2.0 if 1 <= i - 1 <= m - 2 else 0.0))
        if i >= 2 and m >= 3:
            l2[i] = w / d[i - 2]
        if i >= 1:
            l1[i] = (e1 - (l2[i] * d[i - 2] * l1[i - 1] if i >= 2 else 0.0)) / d[i - 1]
        d[i] = a - l1[i] * l1[i] * d[i - 1] - (l2[i] * l2[i] * d[i - 2] if i >= 2 else 0.0) if i >= 1 else a
    z = np.empty(m)
    for k in range(poses.shape[0]):
        for i in range(m):
            h = poses[k, i, 2]
            b = dt * (np.cos(h) * (poses[k, i + 1, 0] - poses[k, i, 0]) + np.sin(h) * (poses[k, i + 1, 1] -
                                                                                     poses[k, i, 1]))
            if i >= 1:
                b -= l1[i] * z[i - 1]
            if i >= 2:
                b -= l2[i] * z[i - 2]
            z[i] = b
        for i in range(m - 1, -1, -1):
            x = z[i] / d[i]
            if i + 1 < m:
                x -= l1[i + 1] * out[k, i + 1]
            if i + 2 < m:
                x -= l2[i + 2] * out[k, i + 2]
            out[k, i] = x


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
    rec = _track(state, poses, steps, p, bicycle or BicycleParameters(), vehicle)
    k = rec.shape[0]
    length = vehicle.wheelbase
    dt = p.discretization_time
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


def track_poses(state: np.ndarray, poses: np.ndarray, steps: int, lqr: LQRParameters | None = None,
                bicycle: BicycleParameters | None = None, vehicle: VehicleParameters = PACIFICA) -> np.ndarray:
    """track_plans(...)[..., :3]: the rear-axle poses `(K, steps + 1, 3)` alone (what the selection scores),
    without assembling the other state columns."""
    return _track(state, poses, steps, lqr or LQRParameters(), bicycle or BicycleParameters(), vehicle)[..., :3]


@functools.lru_cache(maxsize=8)
def _coefficients(p: LQRParameters, bp: BicycleParameters, length: float) -> np.ndarray:
    """The tracker's and bicycle's constants for _track_loop (they depend on the parameters only)."""
    dt = p.discretization_time
    horizon = p.tracking_horizon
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
    coef = np.array([gain_lon, *c_a01, *c_a02, *c_u0, *c_u1, q0, q1, q2, u2, r, c_acc, c_steer, smax, v_stop,
                     k_stop, dt, length])
    coef.flags.writeable = False
    return coef


_STATE_COLUMNS = np.array([EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING, EgoIndex.VELOCITY_X, EgoIndex.ACCELERATION_X,
                           EgoIndex.STEERING_ANGLE, EgoIndex.STEERING_RATE])


def _track(state, poses, steps: int, p: LQRParameters, bp: BicycleParameters, vehicle: VehicleParameters):
    """(K, steps + 1, 7): x, y, heading, v, accel, steering, steering rate of the ego tracking each plan."""
    dt = p.discretization_time
    poses = np.ascontiguousarray(poses, np.float64)
    if poses.ndim != 3 or poses.shape[2] != 3 or poses.shape[1] < 3:
        raise ValueError(f"track_plans: poses must be (K, T >= 3, 3), got shape {poses.shape}")
    k, t = poses.shape[:2]
    horizon = p.tracking_horizon
    velocity = np.empty((k, t - 1))                                           # (K, M), M = T - 1
    _fit_velocities(poses, dt, p.jerk_penalty / dt ** 2, velocity)
    dheading = wrap_angle(np.diff(poses[..., 2], axis=1))
    curvature = np.empty(dheading.shape)                                      # (K, M)
    _fit_curvatures(dheading, velocity, dt, p.curvature_rate_penalty / dt ** 2, curvature)
    s0, s1, p0, p1, p2 = _lookahead_sums(curvature, steps, horizon, dt)
    n = np.arange(steps)
    v_ref = velocity[:, np.minimum(n + horizon, t - 2)]
    ref = poses[:, np.minimum(n, t - 1)]
    sin_ref, cos_ref = np.sin(ref[..., 2]), np.cos(ref[..., 2])
    x0 = np.asarray(state, np.float64)[_STATE_COLUMNS]
    coef = _coefficients(p, bp, float(vehicle.wheelbase))
    rec = np.empty((k, steps + 1, 7))                         # x, y, heading, v, accel, steering, steering rate
    _track_loop(x0, np.ascontiguousarray(ref), sin_ref, cos_ref, v_ref, s0, s1, p0, p1, p2, coef, rec)
    return rec
