"""The batched forward simulation against the per-plan tracker + bicycle of the simulator."""

import numpy as np
import pytest

from align2act.planning import Plan
from align2act.sim.batch_tracking import track_plans
from align2act.sim.controller import TwoStageController, fit_velocity_profile, fit_velocity_profiles
from align2act.types import EGO_STATE_DIM, EgoIndex

DT = 0.1
TIMES = DT * np.arange(81)


def _arc_plan(x0, y0, h0, v, curvature, accel=0.0):
    """Poses (81, 3) of a constant-curvature path driven at v + accel t from (x0, y0, h0)."""
    s = np.maximum(v * TIMES + 0.5 * accel * TIMES ** 2, 0.0)
    if abs(curvature) < 1e-9:
        return np.column_stack([x0 + s * np.cos(h0), y0 + s * np.sin(h0), np.full_like(s, h0)])
    h = h0 + curvature * s
    return np.column_stack([x0 + (np.sin(h) - np.sin(h0)) / curvature,
                            y0 - (np.cos(h) - np.cos(h0)) / curvature, h])


def _state(x=0.0, y=0.0, h=0.0, v=5.0, steer=0.0, accel=0.0):
    s = np.zeros(EGO_STATE_DIM)
    s[EgoIndex.X], s[EgoIndex.Y], s[EgoIndex.HEADING] = x, y, h
    s[EgoIndex.VELOCITY_X], s[EgoIndex.STEERING_ANGLE], s[EgoIndex.ACCELERATION_X] = v, steer, accel
    return s


def _plans():
    return np.stack([_arc_plan(0.0, 0.0, 0.0, 5.0, 0.0),          # straight, on the ego
                     _arc_plan(0.0, 0.8, 0.0, 5.0, 0.0),          # straight, 0.8 m to the left of the ego
                     _arc_plan(0.0, 0.0, 0.0, 5.0, -0.08),        # right turn (radius 12.5 m)
                     _arc_plan(0.0, 0.0, 0.0, 5.0, 0.02, -1.0)])  # gentle left, braking


def _reference_rollout(state, poses, steps):
    """Step the simulator's controller, the plan re-cut at the current time each step (what it is handed
    when the same plan is executed open loop)."""
    ctrl = TwoStageController()
    out = [state]
    for n in range(steps):
        out.append(ctrl.step(out[-1], Plan(TIMES[n:] - TIMES[n], poses[n:]), n, DT))
    return np.stack(out)


def test_batched_velocity_fit_solves_the_regularised_least_squares_of_each_plan():
    plans = _plans()
    batched = fit_velocity_profiles(plans, DT, 1e-4)
    for i, p in enumerate(plans):
        d = np.diff(p[:, :2], axis=0)
        proj = np.cos(p[:-1, 2]) * d[:, 0] + np.sin(p[:-1, 2]) * d[:, 1]
        m = len(proj)
        d2 = np.diff(np.eye(m), n=2, axis=0)  # second differences of v
        a = np.vstack([DT * np.eye(m), np.sqrt(1e-4) / DT * d2])
        dense = np.linalg.lstsq(a, np.concatenate([proj, np.zeros(m - 2)]), rcond=None)[0]
        np.testing.assert_allclose(batched[i], dense, atol=1e-8)
        np.testing.assert_allclose(fit_velocity_profile(p, DT, 1e-4)[0], batched[i], atol=1e-12)


def test_first_step_equals_the_simulator_controller_exactly():
    state = _state(y=0.3, h=0.05, v=5.5, steer=0.02, accel=0.3)
    plans = _plans()
    out = track_plans(state, plans, 1)
    for i, p in enumerate(plans):
        ref = TwoStageController().step(state, Plan(TIMES, p), 0, DT)
        np.testing.assert_allclose(out[i, 1], ref, atol=1e-9, err_msg=f"plan {i}")


@pytest.mark.parametrize("steps", [40, 79])
def test_rollout_follows_the_simulator_controller(steps):
    """Over seconds, only the fit-once profiles differ from the per-step refit: centimetres at most."""
    state = _state(y=0.3, h=0.05, v=5.5, steer=0.02, accel=0.3)
    plans = _plans()
    out = track_plans(state, plans, steps)
    for i, p in enumerate(plans):
        ref = _reference_rollout(state, p, steps)
        err = np.hypot(*(out[i, :, :2] - ref[:, :2]).T)
        assert err.max() < 0.02, (i, err.max())
        assert np.abs(out[i, :, EgoIndex.VELOCITY_X] - ref[:, EgoIndex.VELOCITY_X]).max() < 0.02


def test_tracker_closes_a_lateral_error_and_lags_a_turn():
    state = _state(v=5.0)
    out = track_plans(state, _plans(), 60)
    # the offset plan pulls the ego over to it
    assert abs(out[1, -1, EgoIndex.Y] - 0.8) < 0.1 and out[1, 10, EgoIndex.Y] < 0.5
    # the turn is followed, but the ego lags outside it at first (it starts with the wheels straight)
    plan = _plans()[2]
    radius = np.hypot(out[2, :, 0] - 0.0, out[2, :, 1] + 12.5)
    assert radius[5:20].max() > 12.5 + 0.01
    assert abs(radius[-1] - 12.5) < 1.0
    turned = out[2, -1, EgoIndex.HEADING] - out[2, 0, EgoIndex.HEADING]
    assert abs(turned - plan[60, 2]) < 0.1


def test_stopping_plan_holds_the_ego():
    state = _state(v=0.1)
    plan = np.repeat(np.zeros((1, 3)), 81, axis=0)[None]
    out = track_plans(state, plan, 30)
    assert out[0, -1, EgoIndex.VELOCITY_X] < 0.05 and abs(out[0, -1, EgoIndex.X]) < 0.3


def test_too_short_a_plan_is_a_clear_error():
    with pytest.raises(ValueError, match=r"track_plans: poses must be \(K, T >= 3, 3\)"):
        track_plans(_state(), np.zeros((1, 2, 3)), 5)


def test_curvature_fits_equal_the_trackers_banded_solve():
    """The batch's compiled curvature fits equal controller.fit_curvature_profile (LAPACK's banded solve) on
    plans at speed, from standstill, and of two steps."""
    from align2act.sim.batch_tracking import _fit_curvatures
    from align2act.sim.controller import fit_curvature_profile

    rng = np.random.default_rng(6)
    for m in (2, 5, 79):      # track_plans needs T >= 3 poses: M >= 2
        dh = rng.normal(0, 0.02, (4, m))
        v = np.abs(rng.normal(8, 4, (4, m)))
        v[1] = 0.0                                   # standing: only the regularisers hold it
        out = np.empty((4, m))
        _fit_curvatures(dh, v, 0.1, 1e-2 / 0.01, out)
        py = np.empty((4, m))
        _fit_curvatures.py_func(dh, v, 0.1, 1e-2 / 0.01, py)
        for k in range(4):
            want = fit_curvature_profile(dh[k], v[k], 0.1, 1e-2)[0]
            np.testing.assert_allclose(out[k], want, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(py, out, rtol=1e-12, atol=1e-15)


def test_velocity_fits_equal_the_trackers_banded_solve():
    """The batch's compiled velocity fits (LDL^T of the pentadiagonal normal equations) equal
    controller.fit_velocity_profiles (LAPACK's banded Cholesky) on random plans of 2 .. 120 steps, compiled and
    as plain Python."""
    from align2act.sim.batch_tracking import _fit_velocities

    rng = np.random.default_rng(8)
    for m in (2, 3, 4, 5, 79, 120):
        plans = np.cumsum(rng.normal(0, 1.0, (3, m + 1, 3)), axis=1)
        plans[1, :, :2] = 0.0                        # standing: only the jerk regulariser and dt^2 hold it
        want = fit_velocity_profiles(plans, DT, 1e-4)
        out, py = np.empty((3, m)), np.empty((3, m))
        _fit_velocities(plans, DT, 1e-4 / DT ** 2, out)
        _fit_velocities.py_func(plans, DT, 1e-4 / DT ** 2, py)
        np.testing.assert_allclose(out, want, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(py, out, rtol=1e-12, atol=1e-13)


def test_track_poses_are_the_tracked_states_poses():
    from align2act.sim.batch_tracking import track_poses

    state = _state(v=6.0, steer=0.02)
    np.testing.assert_array_equal(track_poses(state, _plans(), 60), track_plans(state, _plans(), 60)[..., :3])


def test_window_sums_equal_the_windowed_numpy_sums():
    """The lateral LQR's curvature window sums, compiled, equal the same sums over numpy windows (the last
    curvature held beyond the plan's end)."""
    from align2act.sim.batch_tracking import _lookahead_sums, _window_sums

    rng = np.random.default_rng(3)
    curv = rng.normal(0, 0.05, (3, 79))
    steps, horizon, dt = 80, 10, 0.1
    got = _lookahead_sums(curv, steps, horizon, dt)
    j = np.arange(horizon, dtype=float)
    window = curv[:, np.minimum(np.arange(steps)[:, None] + np.arange(horizon)[None, :], 78)]
    later = horizon - 1 - j
    later_sum = np.cumsum(j[::-1])[::-1] - j
    want = (window.sum(-1) * dt, (window * j).sum(-1) * dt ** 2, -(window * later).sum(-1) * dt ** 2,
            -(window * (later_sum + j * later)).sum(-1) * dt ** 3, -(window * (j * later_sum)).sum(-1) * dt ** 4)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)
    py = np.empty((5, 3, steps))
    _window_sums.py_func(curv, horizon, dt, py)
    np.testing.assert_allclose(py, np.stack(got), rtol=1e-12, atol=1e-15)
