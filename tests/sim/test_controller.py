import math

import numpy as np
import pytest

from align2act.planning import Plan
from align2act.sim.controller import (
    BicycleParameters,
    KinematicBicycle,
    LQRParameters,
    LQRTracker,
    PerfectTrackingController,
    TwoStageController,
    fit_curvature_profile,
    fit_velocity_profile,
    make_controller,
)
from align2act.sim.simulator import retime_plan
from align2act.types import EgoIndex

DT = 0.1


def _direct_velocity_fit(poses, dt, penalty):
    """The regularised least squares written out as nuPlan states it (explicit design matrix)."""
    d = np.diff(poses[:, :2], axis=0)
    m = len(d)
    a = np.zeros((2 * m, m))
    for k in range(m):
        c = np.array([math.cos(poses[k, 2]), math.sin(poses[k, 2])])
        a[2 * k:2 * k + 2, 0] = c * dt
        if k:
            a[2 * k:2 * k + 2, 1:k + 1] = c[:, None] * dt**2
    band = np.zeros((m - 2, m))
    for r in range(m - 2):
        band[r, r + 1], band[r, r + 2] = -1.0, 1.0
    x = np.linalg.pinv(a.T @ a + penalty * band.T @ band) @ a.T @ d.reshape(-1)
    return x


def test_velocity_fit_matches_the_explicit_least_squares():
    rng = np.random.default_rng(0)
    t = DT * np.arange(41)
    s = 5 * t + 0.4 * t**2 + 0.02 * rng.standard_normal(41)
    h = 0.3 * np.sin(0.5 * t)
    poses = np.column_stack([s * np.cos(h), s * np.sin(h), h])
    v, a = fit_velocity_profile(poses, DT, 1e-4)
    x = _direct_velocity_fit(poses, DT, 1e-4)
    assert v.shape == (40,) and a.shape == (39,)
    np.testing.assert_allclose(v[0], x[0], atol=1e-6)
    np.testing.assert_allclose(a, x[1:], atol=1e-4)


def test_curvature_fit_matches_the_explicit_least_squares():
    rng = np.random.default_rng(1)
    m = 60
    v = np.linspace(0.0, 9.0, m)  # a standing start: the tiny kappa_0 weight keeps it well posed
    dh = 0.01 * np.sin(np.arange(m) / 7.0) + 1e-4 * rng.standard_normal(m)
    a = np.tri(m)
    a[:, 0] = v * DT
    for k in range(1, m):
        a[k, 1:] *= v[k] * DT**2
    q = 1e-2 * np.eye(m)
    q[0, 0] = 1e-10
    x = np.linalg.pinv(a.T @ a + q) @ a.T @ dh
    kappa, rate = fit_curvature_profile(dh, v, DT, 1e-2)
    np.testing.assert_allclose(rate, x[1:], atol=1e-6)
    np.testing.assert_allclose(kappa[1:], x[0] + np.cumsum(x[1:] * DT), atol=1e-6)


def test_curvature_fit_recovers_a_circle():
    r, v = 25.0, 8.0
    t = DT * np.arange(81)
    ang = v * t / r
    dh = np.diff(ang)
    kappa, rate = fit_curvature_profile(dh, np.full(80, v), DT, 1e-2)
    np.testing.assert_allclose(kappa, 1.0 / r, atol=1e-3)
    assert np.all(np.abs(rate) < 1e-2)


def _state(x=0.0, y=0.0, h=0.0, v=0.0, steer=0.0, accel=0.0):
    s = np.zeros(11)
    s[[EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING, EgoIndex.VELOCITY_X, EgoIndex.STEERING_ANGLE,
       EgoIndex.ACCELERATION_X]] = x, y, h, v, steer, accel
    return s


def _track(controller, reference: Plan, state, steps):
    """Track one long reference, re-timed from each step (like a planner repeating its plan)."""
    out = [state]
    for i in range(steps):
        plan = retime_plan(reference, i * DT)
        out.append(controller.step(out[-1], plan, 0, DT))
    return np.array(out)


def test_two_stage_tracks_a_straight_plan():
    t = DT * np.arange(301)
    ref = Plan(t, np.column_stack([10.0 * t, np.zeros_like(t), np.zeros_like(t)]))
    # Start 0.5 m to the side and 2 m/s slow: the tracker converges.
    states = _track(TwoStageController(), ref, _state(y=0.5, v=8.0), 200)
    expected_x = 10.0 * DT * np.arange(201)
    assert abs(states[-1, EgoIndex.Y]) < 0.05
    assert abs(states[-1, EgoIndex.VELOCITY_X] - 10.0) < 0.1
    assert abs(states[-1, 0] - expected_x[-1]) < 3.0  # the initial speed deficit costs some distance only
    assert np.all(np.isfinite(states))


def test_two_stage_tracks_a_curved_plan():
    r, v = 30.0, 8.0
    t = DT * np.arange(301)
    a = v * t / r
    ref = Plan(t, np.column_stack([r * np.sin(a), r * (1 - np.cos(a)), a]))
    steer0 = math.atan(3.089 / r)
    states = _track(TwoStageController(), ref, _state(v=v, steer=steer0), 150)
    radius = np.hypot(states[:, 0], states[:, 1] - r)  # distance to the circle's centre
    lateral_error = np.abs(radius - r)
    assert lateral_error.max() < 0.25, lateral_error.max()
    # And it keeps pace with the reference along the arc.
    expected = ref.interpolate(DT * np.arange(151))
    assert np.hypot(*(states[:, :2] - expected[:, :2]).T).max() < 1.0


def test_stopping_controller_near_standstill():
    t = DT * np.arange(81)
    ref = Plan(t, np.zeros((81, 3)))
    accel, rate = LQRTracker().track(_state(v=0.1), ref)
    assert accel == pytest.approx(-0.5 * 0.1, rel=1e-3) and rate == 0.0


def test_bicycle_lags_and_limits():
    model = KinematicBicycle()
    s = _state(v=5.0)
    nxt = model.propagate(s, 1.0, 0.0, DT)
    assert nxt[EgoIndex.ACCELERATION_X] == pytest.approx(0.1 / 0.3)  # first-order lag, tau 0.2 s
    assert nxt[EgoIndex.VELOCITY_X] == pytest.approx(5.0 + DT * 0.1 / 0.3)
    assert nxt[EgoIndex.X] == pytest.approx(0.5)  # forward Euler uses the current speed
    for _ in range(30):
        s = model.propagate(s, 1.0, 0.0, DT)
    assert s[EgoIndex.ACCELERATION_X] == pytest.approx(1.0, abs=1e-3)
    # Steering: lag with tau 0.05 s on the commanded angle, clipped at pi / 3.
    s = _state(v=5.0)
    nxt = model.propagate(s, 0.0, 1.0, DT)
    assert nxt[EgoIndex.STEERING_ANGLE] == pytest.approx(DT * 1.0 * 0.1 / 0.15)
    for _ in range(100):
        s = model.propagate(s, 0.0, 5.0, DT)
    assert s[EgoIndex.STEERING_ANGLE] == pytest.approx(BicycleParameters().max_steering_angle)
    assert s[EgoIndex.ANGULAR_VELOCITY] == pytest.approx(s[EgoIndex.VELOCITY_X] * math.tan(math.pi / 3) / 3.089)


def test_perfect_tracking_lands_on_the_plan():
    t = DT * np.arange(81)
    poses = np.column_stack([5.0 * t, 0.1 * t, np.full(81, math.atan2(0.1, 5.0))])
    nxt = PerfectTrackingController().step(_state(v=5.0), Plan(t, poses), 0, DT)
    np.testing.assert_allclose(nxt[:3], poses[1], atol=1e-12)
    assert nxt[EgoIndex.VELOCITY_X] == pytest.approx(math.hypot(5.0, 0.1), rel=1e-6)


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="tracking_horizon"):
        LQRParameters(tracking_horizon=1)
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        make_controller("pid")
