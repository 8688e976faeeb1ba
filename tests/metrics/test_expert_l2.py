"""ego_expert_l2_error and ego_expert_l2_error_with_yaw on hand-computed cases (values worked out by hand)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from align2act.metrics import cls_score, evaluate
from align2act.metrics.expert_l2 import (
    ego_expert_l2_error,
    ego_expert_l2_error_with_yaw,
    ego_expert_l2_metrics,
    expert_l2_errors,
)
from align2act.scene import ego_state_array_from_poses
from align2act.vehicle import PACIFICA
from tests.builders import DT, history, poses_along_x, scenario, straight_map

S = 51


def _expert(n=S, speed=10.0):
    return poses_along_x(speed * DT * np.arange(n))


def test_identical_trajectories_give_zero():
    ex = ego_state_array_from_poses(_expert(), DT)
    for r in (ego_expert_l2_error(ex, ex), ego_expert_l2_error_with_yaw(ex, ex)):
        assert (r.max, r.mean, r.p90) == (0.0, 0.0, 0.0) and r.errors.shape == (S,)


def test_constant_lateral_offset():
    ex = _expert()
    ego = ex + [0.0, 1.5, 0.0]
    r = ego_expert_l2_error(ego, ex)
    np.testing.assert_allclose(r.errors, 1.5, atol=1e-12)
    assert r.max == pytest.approx(1.5) and r.mean == pytest.approx(1.5) and r.p90 == pytest.approx(1.5)
    # the heading is the same: the yaw variant adds nothing
    assert ego_expert_l2_error_with_yaw(ego, ex).mean == pytest.approx(1.5)


def test_centres_not_rear_axles_are_compared():
    # Same rear axle, heading turned by 90 deg: the centres are rear_axle_to_center * sqrt(2) apart.
    ex = np.array([[0.0, 0.0, 0.0]])
    ego = np.array([[0.0, 0.0, math.pi / 2]])
    d = PACIFICA.rear_axle_to_center * math.sqrt(2)
    assert ego_expert_l2_error(ego, ex).max == pytest.approx(d, abs=1e-12)
    assert ego_expert_l2_error_with_yaw(ego, ex).max == pytest.approx(d + 2.5 * math.pi / 2, abs=1e-12)


def test_heading_error_weighted_by_2_5_and_wrapped():
    c = np.zeros((4, 3))
    ego = c.copy()
    ego[:, 2] = [0.2, -0.2, math.pi - 0.1, 2 * math.pi + 0.3]
    expert = c.copy()
    expert[:, 2] = [0.0, 0.0, -math.pi + 0.1, 0.0]  # step 2: 0.2 rad apart across +-pi; step 3: 0.3 rad
    e = expert_l2_errors(ego, expert, heading_diff_weight=2.5)
    np.testing.assert_allclose(e, [0.5, 0.5, 0.5, 0.75], atol=1e-12)
    assert expert_l2_errors(ego, expert, heading_diff_weight=1.0)[3] == pytest.approx(0.3)
    np.testing.assert_array_equal(expert_l2_errors(ego, expert), 0.0)  # weight 0: positions only (equal)


def test_position_and_heading_add_up():
    ego = np.array([[3.0, 4.0, 0.1]])
    expert = np.array([[0.0, 0.0, -0.1]])
    assert expert_l2_errors(ego, expert, heading_diff_weight=2.5)[0] == pytest.approx(5.0 + 2.5 * 0.2)


def test_discounting_by_step():
    ego = np.column_stack([np.zeros(4), np.full(4, 2.0)])
    expert = np.zeros((4, 2))
    np.testing.assert_allclose(expert_l2_errors(ego, expert, discount_factor=0.5), [2.0, 1.0, 0.5, 0.25])
    r = ego_expert_l2_error(np.column_stack([ego, np.zeros(4)]), np.zeros((4, 3)), discount_factor=0.5)
    assert (r.max, r.mean) == (pytest.approx(2.0), pytest.approx(3.75 / 4))


def test_statistics_max_mean_p90():
    # errors 1 .. 10: p90 is the closest observation (numpy < 2.1's rule, nuPlan's): the 9th value
    expert = np.zeros((10, 2))
    ego = np.column_stack([np.arange(1.0, 11.0), np.zeros(10)])
    r = ego_expert_l2_error(np.column_stack([ego, np.zeros(10)]), np.zeros((10, 3)))
    assert (r.max, r.mean, r.p90) == (pytest.approx(10.0), pytest.approx(5.5), pytest.approx(9.0))
    assert expert_l2_errors(ego, expert).tolist() == pytest.approx(list(range(1, 11)))


def test_expert_one_state_longer_drops_its_last():
    # nuPlan's history holds N-1 ego states against the expert's N
    expert = _expert(5)
    ego = expert[:4].copy()
    ego[:, 1] += 1.0
    expert[4, 1] = 100.0
    r = ego_expert_l2_error(ego, expert)
    assert r.errors.shape == (4,) and r.max == pytest.approx(1.0)


@pytest.mark.parametrize("ego, expert, what", [
    (np.zeros((0, 3)), np.zeros((0, 3)), "at least one state"),
    (np.zeros((4, 3)), np.zeros((3, 3)), "expected 4 or 5 states"),
    (np.zeros((4, 3)), np.zeros((6, 3)), "expected 4 or 5 states"),
    (np.zeros((4, 2)), np.zeros((4, 3)), r"expected shape \(S, >=3\)"),
    (np.zeros(3), np.zeros((1, 3)), r"expected shape \(S, >=3\)"),
    (np.array([[0.0, np.nan, 0.0]]), np.zeros((1, 3)), r"non-finite value at index \(0, 1\)"),
])
def test_bad_input_raises(ego, expert, what):
    with pytest.raises(ValueError, match=what):
        ego_expert_l2_error_with_yaw(ego, expert)


def test_bad_parameters_raise():
    z = np.zeros((3, 3))
    with pytest.raises(ValueError, match="discount_factor"):
        expert_l2_errors(z, z, discount_factor=0.0)
    with pytest.raises(ValueError, match="heading_diff_weight"):
        expert_l2_errors(z, z, heading_diff_weight=-1.0)
    with pytest.raises(ValueError, match=r"expert_centers: expected shape \(S, >=3\)"):
        expert_l2_errors(z, z[:, :2], heading_diff_weight=2.5)  # headings needed


def _scn():
    speed, t = 10.0, 20 + S + 100
    return scenario(straight_map(), poses_along_x(-20 * speed * DT + speed * DT * np.arange(t)), S)


def test_evaluate_reports_them_per_scenario_outside_the_cls():
    scn = _scn()
    lo = scn.start_index
    ego = scn.ego_states[lo:lo + S].copy()
    ego[:, 1] += 0.5  # half a metre left of the expert, same heading and speed
    m = evaluate(history(scn, ego[:, :3], ego_states=ego), scn)
    for name in ("ego_expert_l2_error", "ego_expert_l2_error_with_yaw"):
        v = m.values[name]
        assert set(v) == {"max", "mean", "p90"} and all(x == pytest.approx(0.5) for x in v.values())
        assert name not in m.terms
    assert m.cls == cls_score(m.terms)
    assert json.loads(json.dumps(m.to_dict()))["values"]["ego_expert_l2_error"]["mean"] == pytest.approx(0.5)


def test_no_logged_expert_gives_none():
    scn = _scn()
    lo = scn.start_index
    ego = scn.ego_states[lo:lo + S].copy()
    scn.ego_valid[lo + 10] = False
    r = ego_expert_l2_metrics(history(scn, ego[:, :3], ego_states=ego), scn)
    assert r == {"ego_expert_l2_error": None, "ego_expert_l2_error_with_yaw": None}
