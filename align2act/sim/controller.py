"""Ego controllers of the simulator (nuPlan semantics, DESIGN §7).

- `TwoStageController`: nuPlan's LQR tracker (decoupled longitudinal / lateral one-step LQR over a 1 s
  look-ahead, with velocity and curvature re-estimated from the plan's poses by regularised least squares)
  feeding a kinematic bicycle with first-order actuator lags, forward Euler, rear-axle reference.
- `PerfectTrackingController`: the ego is placed on the plan at t + dt.
- `LogPlaybackController`: the ego follows the expert log (open loop).

States are `(11,)` arrays with columns `EgoIndex` (rear axle, body-frame velocity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solveh_banded

from ..core.frames import wrap_angle
from ..planning import Plan
from ..scene import ego_state_array_from_poses
from ..types import EGO_STATE_DIM, EgoIndex
from ..vehicle import PACIFICA, VehicleParameters


@dataclass(frozen=True)
class LQRParameters:
    """nuPlan's default LQR tracker configuration."""

    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)  # lateral error, heading error, steering
    r_lateral: float = 1.0
    discretization_time: float = 0.1
    tracking_horizon: int = 10
    jerk_penalty: float = 1e-4
    curvature_rate_penalty: float = 1e-2
    stopping_proportional_gain: float = 0.5
    stopping_velocity: float = 0.2

    def __post_init__(self) -> None:
        if self.tracking_horizon < 2:
            raise ValueError(f"lqr.tracking_horizon: must be > 1, got {self.tracking_horizon!r}")
        for name in ("discretization_time", "jerk_penalty", "curvature_rate_penalty", "r_longitudinal",
                     "r_lateral", "stopping_proportional_gain", "stopping_velocity"):
            if not getattr(self, name) > 0:
                raise ValueError(f"lqr.{name}: must be > 0, got {getattr(self, name)!r}")
        if len(self.q_lateral) != 3 or min(self.q_lateral) < 0 or self.q_longitudinal < 0:
            raise ValueError(f"lqr.q_lateral / q_longitudinal: must be >= 0 (3 lateral weights), "
                             f"got {self.q_lateral!r} / {self.q_longitudinal!r}")


@dataclass(frozen=True)
class BicycleParameters:
    """nuPlan's kinematic bicycle motion model."""

    max_steering_angle: float = math.pi / 3.0
    accel_time_constant: float = 0.2
    steering_time_constant: float = 0.05


# --------------------------------------------------------------------------------------------------
# Velocity / curvature re-estimation from poses (nuPlan's tracker_utils, rewritten over arrays)
# --------------------------------------------------------------------------------------------------

# Both least-squares problems are solved in an equivalent parametrisation — the profile values themselves
# (v_k, kappa_k) instead of (initial value, rates) — which is a bijective linear change of variables, so
# the minimiser is the same as nuPlan's. In those variables the normal matrices are banded (penta- and
# tri-diagonal), so each fit is an O(M) banded Cholesky solve instead of a dense pseudo-inverse.

def _solve_banded_spd(diagonals: list[np.ndarray], rhs: np.ndarray) -> np.ndarray:
    """Solve a symmetric positive definite banded system; `diagonals[d]` is the d-th super-diagonal."""
    m = len(rhs)
    ab = np.zeros((len(diagonals), m))
    u = len(diagonals) - 1
    for d, diag in enumerate(diagonals):
        ab[u - d, d:] = diag  # scipy's upper storage
    return solveh_banded(ab, rhs, check_finite=False)


def fit_velocity_profile(poses: np.ndarray, dt: float, jerk_penalty: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity `(M,)` and acceleration `(M-1,)` profiles fitted to poses `(M+1, 3)` sampled every `dt`.

    nuPlan's model: displacement k = heading unit vector_k * dt * v_k, v_k = v_0 + dt * sum_{j<k} a_j, with
    `jerk_penalty * sum (a_{j+1} - a_j)^2` as regulariser (`fit_velocity_profiles` of one plan).
    """
    velocity = fit_velocity_profiles(np.asarray(poses)[None], dt, jerk_penalty)[0]
    return velocity, np.diff(velocity) / dt


def fit_velocity_profiles(poses: np.ndarray, dt: float, jerk_penalty: float) -> np.ndarray:
    """Velocity profiles `(K, M)` fitted to poses `(K, M+1, 3)` sampled every `dt` (`fit_velocity_profile`'s
    model). The normal matrix depends only on M, so all K fits are one banded solve."""
    d = np.diff(poses[..., :2], axis=1)
    h = poses[:, :-1, 2]
    proj = np.cos(h) * d[..., 0] + np.sin(h) * d[..., 1]  # (K, M) displacement along the heading
    m = proj.shape[1]
    w = jerk_penalty / dt**2  # penalty on second differences of v
    main = np.full(m, dt * dt)
    off1 = np.zeros(m - 1)
    off2 = np.zeros(max(m - 2, 0))
    if m >= 3:  # D2^T D2 of the second-difference operator (rows [1, -2, 1])
        c = np.zeros(m)
        c[: m - 2] += 1.0
        c[1: m - 1] += 4.0
        c[2:] += 1.0
        o1 = np.zeros(m - 1)
        o1[: m - 2] -= 2.0
        o1[1: m - 1] -= 2.0
        main, off1, off2 = main + w * c, w * o1, np.full(m - 2, w)
    return _solve_banded_spd([main, off1, off2], dt * proj.T).T


def fit_curvature_profile(heading_displacements: np.ndarray, velocity: np.ndarray, dt: float,
                          curvature_rate_penalty: float, initial_curvature_penalty: float = 1e-10
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Curvature `(M,)` and curvature-rate `(M-1,)` profiles fitted to heading changes `(M,)` at speeds `(M,)`.

    nuPlan's model: heading change k = v_k dt kappa_k with kappa_k = kappa_0 + dt sum_{j<k} rate_j,
    regularised by `curvature_rate_penalty * sum rate^2` and a tiny weight on kappa_0 (standing start).
    """
    m = len(heading_displacements)
    w = curvature_rate_penalty / dt**2  # penalty on first differences of kappa
    g = velocity * dt
    main = g * g
    if m >= 2:
        lap = np.full(m, 2.0)
        lap[0] = lap[-1] = 1.0
        main = main + w * lap
    main[0] += initial_curvature_penalty
    curvature = _solve_banded_spd([main, np.full(m - 1, -w)], g * heading_displacements)
    return curvature, np.diff(curvature) / dt


def resample_plan(plan: Plan, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Times `(K,)` from 0 every `dt` up to the plan's end and the plan's poses `(K, 3)` there."""
    n = int(math.floor(plan.horizon_s / dt + 1e-6)) + 1
    times = dt * np.arange(n)
    if len(plan.times) >= n and np.allclose(plan.times[:n], times, atol=1e-9):
        return times, plan.poses[:n]
    return times, plan.interpolate(times)


# --------------------------------------------------------------------------------------------------
# LQR tracker
# --------------------------------------------------------------------------------------------------

class LQRTracker:
    """nuPlan's decoupled LQR tracker: returns (acceleration, steering rate) commands."""

    def __init__(self, params: LQRParameters | None = None, vehicle: VehicleParameters = PACIFICA):
        self.params = params or LQRParameters()
        self.wheelbase = vehicle.wheelbase
        p = self.params
        self._q_lat = np.diag(np.asarray(p.q_lateral, dtype=np.float64))
        self._h_times = p.discretization_time * np.arange(p.tracking_horizon)

    def reference(self, plan: Plan) -> tuple[np.ndarray, float, np.ndarray]:
        """Plan pose at t=0 `(3,)`, reference velocity at the look-ahead, curvature profile `(H,)`."""
        p = self.params
        dt = p.discretization_time
        times, poses = resample_plan(plan, dt)
        velocity, _ = fit_velocity_profile(poses, dt, p.jerk_penalty)
        dheading = np.diff(poses[:, 2])
        dheading = wrap_angle(dheading)
        curvature, _ = fit_curvature_profile(dheading, velocity, dt, p.curvature_rate_penalty)
        t = times[:-1]
        v_ref = float(np.interp(p.tracking_horizon * dt, t, velocity))
        kappa = np.interp(self._h_times, t, curvature)
        return poses[0], v_ref, kappa

    def track(self, state: np.ndarray, plan: Plan) -> tuple[float, float]:
        """Commands `(acceleration m/s^2, steering rate rad/s)` for the current state `(11,)`."""
        p = self.params
        dt = p.discretization_time
        ref0, v_ref, kappa = self.reference(plan)
        ex = state[EgoIndex.X] - ref0[0]
        ey = state[EgoIndex.Y] - ref0[1]
        sh, ch = math.sin(ref0[2]), math.cos(ref0[2])
        lateral = -ex * sh + ey * ch
        heading_err = wrap_angle(state[EgoIndex.HEADING] - ref0[2])
        v0 = float(state[EgoIndex.VELOCITY_X])
        steer = float(state[EgoIndex.STEERING_ANGLE])

        if v_ref <= p.stopping_velocity and v0 <= p.stopping_velocity:
            return -p.stopping_proportional_gain * (v0 - v_ref), 0.0

        # Longitudinal: v_N = v_0 + (N dt) a, one-step LQR on the velocity error.
        b = p.tracking_horizon * dt
        accel = -(b * p.q_longitudinal) / (b * b * p.q_longitudinal + p.r_longitudinal) * (v0 - v_ref)

        # Lateral: chain the Euler-discretised error dynamics over the horizon (time-varying in v, kappa).
        speeds = v0 + accel * dt * np.arange(p.tracking_horizon)
        a_mat = np.eye(3)
        b_vec = np.zeros(3)
        g_vec = np.zeros(3)
        inp = np.array([0.0, 0.0, dt])
        for v, k in zip(speeds, kappa):
            step = np.array([[1.0, v * dt, 0.0], [0.0, 1.0, v * dt / self.wheelbase], [0.0, 0.0, 1.0]])
            a_mat = step @ a_mat
            b_vec = step @ b_vec + inp
            g_vec = step @ g_vec
            g_vec[1] -= v * k * dt
        err = a_mat @ np.array([lateral, heading_err, steer]) + g_vec
        err[1] = wrap_angle(err[1])
        err[2] = wrap_angle(err[2])
        qb = self._q_lat @ b_vec
        steering_rate = -float(qb @ err) / (float(b_vec @ qb) + p.r_lateral)
        return float(accel), steering_rate


# --------------------------------------------------------------------------------------------------
# Kinematic bicycle
# --------------------------------------------------------------------------------------------------

class KinematicBicycle:
    """nuPlan's rear-axle kinematic bicycle with first-order lags on acceleration and steering."""

    def __init__(self, params: BicycleParameters | None = None, vehicle: VehicleParameters = PACIFICA):
        self.params = params or BicycleParameters()
        self.wheelbase = vehicle.wheelbase

    def propagate(self, state: np.ndarray, accel_cmd: float, steering_rate_cmd: float, dt: float) -> np.ndarray:
        """Next state `(11,)` after `dt` s under the commanded acceleration and steering rate."""
        p = self.params
        accel = float(state[EgoIndex.ACCELERATION_X])
        steer = float(state[EgoIndex.STEERING_ANGLE])
        # Actuator lags (low-pass filters on the commands).
        accel_new = accel + dt / (dt + p.accel_time_constant) * (accel_cmd - accel)
        ideal_steer = steer + dt * steering_rate_cmd
        steer_filtered = steer + dt / (dt + p.steering_time_constant) * (ideal_steer - steer)
        steer_rate = (steer_filtered - steer) / dt
        # Forward Euler on pose with the current speed and steering.
        v = float(state[EgoIndex.VELOCITY_X])
        h = float(state[EgoIndex.HEADING])
        out = np.zeros(EGO_STATE_DIM)
        out[EgoIndex.X] = state[EgoIndex.X] + dt * v * math.cos(h)
        out[EgoIndex.Y] = state[EgoIndex.Y] + dt * v * math.sin(h)
        out[EgoIndex.HEADING] = wrap_angle(h + dt * v * math.tan(steer) / self.wheelbase)
        v_new = v + dt * accel_new
        steer_new = min(max(steer + dt * steer_rate, -p.max_steering_angle), p.max_steering_angle)
        yaw_rate = v_new * math.tan(steer_new) / self.wheelbase
        out[EgoIndex.VELOCITY_X] = v_new
        out[EgoIndex.ACCELERATION_X] = accel_new
        out[EgoIndex.STEERING_ANGLE] = steer_new
        out[EgoIndex.STEERING_RATE] = steer_rate
        out[EgoIndex.ANGULAR_VELOCITY] = yaw_rate
        out[EgoIndex.ANGULAR_ACCELERATION] = (yaw_rate - state[EgoIndex.ANGULAR_VELOCITY]) / dt
        return out


# --------------------------------------------------------------------------------------------------
# Controllers
# --------------------------------------------------------------------------------------------------

class EgoController:
    """Moves the ego one step: `step(state (11,), plan, frame) -> next state (11,)`."""

    name = "controller"

    def step(self, state: np.ndarray, plan: Plan, frame: int, dt: float) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class TwoStageController(EgoController):
    """LQR tracker + kinematic bicycle (nuPlan's two-stage controller)."""

    name = "two_stage"

    def __init__(self, lqr: LQRParameters | None = None, bicycle: BicycleParameters | None = None,
                 vehicle: VehicleParameters = PACIFICA):
        self.tracker = LQRTracker(lqr, vehicle)
        self.motion = KinematicBicycle(bicycle, vehicle)

    def step(self, state: np.ndarray, plan: Plan, frame: int, dt: float) -> np.ndarray:
        accel, steering_rate = self.tracker.track(state, plan)
        return self.motion.propagate(state, accel, steering_rate, dt)


class PerfectTrackingController(EgoController):
    """The ego lands exactly on the plan at t + dt, with speed, acceleration and yaw rate from the plan."""

    name = "perfect"

    def __init__(self, vehicle: VehicleParameters = PACIFICA):
        self.wheelbase = vehicle.wheelbase

    def step(self, state: np.ndarray, plan: Plan, frame: int, dt: float) -> np.ndarray:
        times = dt * np.arange(4)
        poses = plan.interpolate(times)
        states = ego_state_array_from_poses(poses, dt)
        out = states[1].copy()
        out[EgoIndex.VELOCITY_Y] = 0.0
        if plan.speeds is not None:
            out[EgoIndex.VELOCITY_X] = float(np.interp(dt, plan.times, plan.speeds))
            out[EgoIndex.ACCELERATION_X] = float(np.interp(dt, plan.times, np.gradient(plan.speeds, plan.times)))
        v = out[EgoIndex.VELOCITY_X]
        yaw_rate = out[EgoIndex.ANGULAR_VELOCITY]
        out[EgoIndex.STEERING_ANGLE] = math.atan(self.wheelbase * yaw_rate / v) if abs(v) > 0.1 else 0.0
        out[EgoIndex.STEERING_RATE] = (out[EgoIndex.STEERING_ANGLE] - state[EgoIndex.STEERING_ANGLE]) / dt
        out[EgoIndex.ANGULAR_ACCELERATION] = (yaw_rate - state[EgoIndex.ANGULAR_VELOCITY]) / dt
        return out


class LogPlaybackController(EgoController):
    """The ego replays the expert log (open loop); the plan is ignored."""

    name = "log_playback"

    def __init__(self, ego_states: np.ndarray):
        self.ego_states = ego_states

    def step(self, state: np.ndarray, plan: Plan | None, frame: int, dt: float) -> np.ndarray:
        return self.ego_states[frame + 1].copy()


CONTROLLERS = ("two_stage", "perfect")


def make_controller(name: str, vehicle: VehicleParameters = PACIFICA) -> EgoController:
    """A closed-loop controller by name: `two_stage` (nuPlan's default) or `perfect`."""
    if name == "two_stage":
        return TwoStageController(vehicle=vehicle)
    if name == "perfect":
        return PerfectTrackingController(vehicle=vehicle)
    raise ValueError(f"controller: unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
