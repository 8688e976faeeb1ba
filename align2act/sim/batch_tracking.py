"""Forward simulation of several plans at once through nuPlan's LQR tracker and kinematic bicycle.

What the selection scores is what the ego would do, not what the plan says (PDM-Closed's forward simulation):
a plan that starts at the ego's pose but asks for a turn the lagging tracker cannot follow, or one that
corrects a lateral error too sharply and overshoots, shows it here.

The tracker is `controller.LQRTracker`'s, written over a batch `(K,)` of candidates: the velocity and
curvature profiles are fitted once to each whole plan (the per-step refit over the plan's remaining poses
differs only near its first pose, the fits being nearly local), and the lateral LQR's chained error dynamics
are summed in closed form over the look-ahead instead of multiplied out step by step. The kinematic bicycle
is `controller.KinematicBicycle`'s, vectorised.
"""

from __future__ import annotations

import numpy as np

from ..core.frames import wrap_angle
from ..types import EGO_STATE_DIM, EgoIndex
from ..vehicle import PACIFICA, VehicleParameters
from .controller import BicycleParameters, LQRParameters, _solve_banded_spd, fit_curvature_profile


def fit_velocity_profiles(poses: np.ndarray, dt: float, jerk_penalty: float) -> np.ndarray:
    """Velocity profiles `(K, M)` fitted to poses `(K, M+1, 3)` sampled every `dt` (`fit_velocity_profile`'s
    model). The normal matrix depends only on M, so all K fits are one banded solve."""
    d = np.diff(poses[..., :2], axis=1)
    h = poses[:, :-1, 2]
    proj = np.cos(h) * d[..., 0] + np.sin(h) * d[..., 1]  # (K, M) displacement along the heading
    m = proj.shape[1]
    w = jerk_penalty / dt**2
    main = np.full(m, dt * dt)
    off1 = np.zeros(m - 1)
    off2 = np.zeros(max(m - 2, 0))
    if m >= 3:
        c = np.zeros(m)
        c[: m - 2] += 1.0
        c[1: m - 1] += 4.0
        c[2:] += 1.0
        o1 = np.zeros(m - 1)
        o1[: m - 2] -= 2.0
        o1[1: m - 1] -= 2.0
        main, off1, off2 = main + w * c, w * o1, np.full(m - 2, w)
    return _solve_banded_spd([main, off1, off2], dt * proj.T).T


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
    if t < 3:
        raise ValueError(f"track_plans: poses need at least 3 samples per plan, got shape {poses.shape}")
    length = vehicle.wheelbase
    velocity = fit_velocity_profiles(poses, dt, p.jerk_penalty)               # (K, M), M = T - 1
    dheading = wrap_angle(np.diff(poses[..., 2], axis=1))
    curvature = np.stack([fit_curvature_profile(dheading[i], velocity[i], dt, p.curvature_rate_penalty)[0]
                          for i in range(k)])                                  # (K, M)
    m = t - 1
    horizon = p.tracking_horizon
    j = np.arange(horizon)
    jdt = j * dt
    gain_lon = (horizon * dt * p.q_longitudinal) / ((horizon * dt) ** 2 * p.q_longitudinal + p.r_longitudinal)
    q0, q1, q2 = p.q_lateral
    states = np.empty((k, steps + 1, EGO_STATE_DIM))
    s = np.repeat(np.asarray(state, np.float64)[None, :EGO_STATE_DIM], k, axis=0)
    states[:, 0] = s
    rows = np.arange(k)
    for n in range(steps):
        ref = poses[:, min(n, t - 1)]
        v_ref = velocity[:, min(n + horizon, m - 1)]
        kappa = curvature[rows[:, None], np.minimum(n + j, m - 1)[None, :]]    # (K, H)
        x, y, h = s[:, EgoIndex.X], s[:, EgoIndex.Y], s[:, EgoIndex.HEADING]
        v0, steer = s[:, EgoIndex.VELOCITY_X], s[:, EgoIndex.STEERING_ANGLE]
        sh, ch = np.sin(ref[:, 2]), np.cos(ref[:, 2])
        lateral = -(x - ref[:, 0]) * sh + (y - ref[:, 1]) * ch
        heading_err = wrap_angle(h - ref[:, 2])
        accel = -gain_lon * (v0 - v_ref)
        # lateral error dynamics e' = S_j e + (0, 0, dt) u + (0, -v k dt, 0) chained over the look-ahead:
        # S_j = [[1, a_j, 0], [0, 1, b_j], [0, 0, 1]] with a_j = v_j dt, b_j = v_j dt / L, in closed form
        speeds = v0[:, None] + accel[:, None] * jdt[None, :]                    # (K, H)
        a = speeds * dt
        b = a / length
        kd = a * kappa
        b_before = np.cumsum(b, axis=1) - b                                     # sum_{i<j} b_i
        a01, a12 = a.sum(axis=1), b.sum(axis=1)
        a02 = (a * b_before).sum(axis=1)
        bb = b * jdt[None, :]                                                   # b_j * (input part of e2 before j)
        b1_before = np.cumsum(bb, axis=1) - bb
        g1_before = -(np.cumsum(kd, axis=1) - kd)
        u0, u1, u2 = (a * b1_before).sum(axis=1), bb.sum(axis=1), horizon * dt
        e0 = lateral + a01 * heading_err + a02 * steer + (a * g1_before).sum(axis=1)
        e1 = wrap_angle(heading_err + a12 * steer - kd.sum(axis=1))
        e2 = wrap_angle(steer)
        steering_rate = -(q0 * u0 * e0 + q1 * u1 * e1 + q2 * u2 * e2) / (q0 * u0 * u0 + q1 * u1 * u1
                                                                          + q2 * u2 * u2 + p.r_lateral)
        stopping = (v_ref <= p.stopping_velocity) & (v0 <= p.stopping_velocity)
        accel = np.where(stopping, -p.stopping_proportional_gain * (v0 - v_ref), accel)
        steering_rate = np.where(stopping, 0.0, steering_rate)
        s = _propagate(s, accel, steering_rate, dt, bp, length)
        states[:, n + 1] = s
    return states


def _propagate(s: np.ndarray, accel_cmd: np.ndarray, steering_rate_cmd: np.ndarray, dt: float,
               bp: BicycleParameters, length: float) -> np.ndarray:
    """`KinematicBicycle.propagate` over a batch of states `(K, 11)`."""
    acc0, steer = s[:, EgoIndex.ACCELERATION_X], s[:, EgoIndex.STEERING_ANGLE]
    accel_new = acc0 + dt / (dt + bp.accel_time_constant) * (accel_cmd - acc0)
    ideal = steer + dt * steering_rate_cmd
    steer_rate = (steer + dt / (dt + bp.steering_time_constant) * (ideal - steer) - steer) / dt
    v, h = s[:, EgoIndex.VELOCITY_X], s[:, EgoIndex.HEADING]
    out = np.zeros_like(s)
    out[:, EgoIndex.X] = s[:, EgoIndex.X] + dt * v * np.cos(h)
    out[:, EgoIndex.Y] = s[:, EgoIndex.Y] + dt * v * np.sin(h)
    out[:, EgoIndex.HEADING] = wrap_angle(h + dt * v * np.tan(steer) / length)
    v_new = v + dt * accel_new
    steer_new = np.clip(steer + dt * steer_rate, -bp.max_steering_angle, bp.max_steering_angle)
    yaw_rate = v_new * np.tan(steer_new) / length
    out[:, EgoIndex.VELOCITY_X] = v_new
    out[:, EgoIndex.ACCELERATION_X] = accel_new
    out[:, EgoIndex.STEERING_ANGLE] = steer_new
    out[:, EgoIndex.STEERING_RATE] = steer_rate
    out[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    out[:, EgoIndex.ANGULAR_ACCELERATION] = (yaw_rate - s[:, EgoIndex.ANGULAR_VELOCITY]) / dt
    return out
