"""align2act.core.comfort on known signals, and the MPC's self-check reading the same definition."""

from __future__ import annotations

import numpy as np
import pytest

from align2act.core.comfort import COMFORT_BOUNDS, comfort_from_states, comfort_signals, phase_unwrap
from align2act.core.types import EGO_STATE_DIM, EgoIndex
from align2act.core.vehicle import PACIFICA
from mpc import comfort_check
from mpc.comfort import plan_ego_states

DT = 0.1


def circle_plan(v: float, delta: float, a: float = 0.0, n: int = 81) -> tuple[np.ndarray, np.ndarray]:
    """Plan states (n, 6) [x, y, psi, v, a, delta]: constant steering, speed v + a t (exact kinematics)."""
    t = DT * np.arange(n)
    speed = v + a * t
    w = speed * np.tan(delta) / PACIFICA.wheelbase
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * DT)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] * np.cos(psi[1:]) + speed[:-1] * np.cos(psi[:-1])) * DT)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] * np.sin(psi[1:]) + speed[:-1] * np.sin(psi[:-1])) * DT)])
    return t, np.column_stack([x, y, psi, speed, np.full(n, a), np.full(n, delta)])


def test_constant_acceleration_straight_line_signals():
    n = 50
    t = DT * np.arange(n)
    states = np.zeros((n, EGO_STATE_DIM))
    states[:, EgoIndex.X] = 5.0 * t + 0.75 * t * t
    states[:, EgoIndex.VELOCITY_X] = 5.0 + 1.5 * t
    states[:, EgoIndex.ACCELERATION_X] = 1.5
    sig = comfort_signals(states, t, PACIFICA)
    np.testing.assert_allclose(sig["lon_acceleration"], 1.5, atol=1e-8)
    np.testing.assert_allclose(sig["jerk"], 0.0, atol=1e-8)
    np.testing.assert_allclose(sig["yaw_rate"], 0.0, atol=1e-8)
    assert comfort_from_states(states, t).score == 1.0
    states[:, EgoIndex.ACCELERATION_X] = -4.5  # harder than nuPlan's -4.05 m/s^2
    r = comfort_from_states(states, t)
    assert r.score == 0.0 and not r.within["lon_acceleration"] and r.within["yaw_rate"]


def test_yaw_rate_of_a_known_heading_signal():
    t = DT * np.arange(60)
    states = np.zeros((60, EGO_STATE_DIM))
    heading = 0.3 * np.sin(0.5 * t) + 0.2 * t
    states[:, EgoIndex.HEADING] = (heading + np.pi) % (2 * np.pi) - np.pi  # wrapped, as logged
    sig = comfort_signals(states, t, PACIFICA)
    inner = slice(5, -5)  # the Savitzky-Golay ends are one-sided
    np.testing.assert_allclose(sig["yaw_rate"][inner], (0.15 * np.cos(0.5 * t) + 0.2)[inner], atol=2e-3)
    np.testing.assert_allclose(sig["yaw_acceleration"][inner], (-0.075 * np.sin(0.5 * t))[inner], atol=5e-3)
    np.testing.assert_allclose(phase_unwrap(states[:, EgoIndex.HEADING]), heading, atol=1e-12)


def test_mpc_self_check_is_the_scores_definition():
    for v, delta, a in ((10.0, 0.02, 0.0), (8.0, 0.08, 0.0), (12.0, 0.0, -4.6), (6.0, 0.0, 1.0)):
        t, plan = circle_plan(v, delta, a)
        out = comfort_check(t, plan, PACIFICA)
        score = comfort_from_states(plan_ego_states(t, plan, PACIFICA), t, PACIFICA)
        assert out["comfortable"] == (score.score == 1.0)
        assert out["lon_accel_ok"] == score.within["lon_acceleration"]
        assert out["lat_accel_ok"] == score.within["lat_acceleration"]
        assert out["yaw_rate"] == pytest.approx(max(abs(score.statistics["yaw_rate"]["max"]),
                                                    abs(score.statistics["yaw_rate"]["min"])))
    # the circle's known values: yaw rate v tan(delta) / L, lateral acceleration v * yaw rate
    t, plan = circle_plan(8.0, 0.08)
    out = comfort_check(t, plan, PACIFICA)
    w = 8.0 * np.tan(0.08) / PACIFICA.wheelbase
    assert out["yaw_rate"] == pytest.approx(w, rel=1e-6) and out["lat_accel"] == pytest.approx(8.0 * w, rel=1e-6)
    assert out["lat_accel_ok"] == (8.0 * w < COMFORT_BOUNDS["lat_acceleration"][1])
    _, hard = circle_plan(12.0, 0.0, -4.6)
    assert not comfort_check(t, hard)["lon_accel_ok"]


def test_bad_input_is_named():
    t, plan = circle_plan(5.0, 0.0)
    with pytest.raises(ValueError, match="states must be"):
        comfort_check(t, plan[:, :3])
    with pytest.raises(ValueError, match="at least 4"):
        comfort_check(t[:3], plan[:3])
    bad_t = t.copy()
    bad_t[10] = bad_t[9]
    states = plan_ego_states(t, plan, PACIFICA)
    with pytest.raises(ValueError, match="strictly increasing"):
        comfort_from_states(states, bad_t)
