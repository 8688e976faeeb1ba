"""OLS terms, the CLS / OLS formulas, evaluate() and aggregate()."""

from __future__ import annotations

import json

import numpy as np
import pytest

from align2act.metrics import ScenarioMetrics, aggregate, cls_score, evaluate, ols_score
from align2act.metrics.open_loop import open_loop_metrics
from align2act.planning import Plan
from align2act.scenario import AgentTracks
from align2act.sim.history import PlannerFailure
from tests.builders import DT, expert_plans, history, poses_along_x, scenario, straight_map

S = 101  # 10 s
FUTURE = 100  # 10 s of log after the simulated frames


def _expert_scn(speed=10.0, agents=None, **kw):
    t = 20 + S + FUTURE
    x = -20 * speed * DT + speed * DT * np.arange(t)
    return scenario(straight_map(), poses_along_x(x), S, agents=agents, **kw)


def _replay(scn, mode="nonreactive", plans=None):
    ego = scn.ego_states[scn.start_index: scn.start_index + S].copy()
    return history(scn, ego[:, :3], mode=mode, ego_states=ego, plans=plans)


# --- open loop ------------------------------------------------------------------------------------------------

def test_perfect_plan_scores_one():
    scn = _expert_scn()
    h = _replay(scn, "open_loop", expert_plans(scn, S - 1))
    r = open_loop_metrics(h, scn)
    assert r.ols == 1.0 and all(v == 1.0 for v in r.scores.values())
    assert r.sampled_iterations == list(range(0, 100, 10))
    m = evaluate(h, scn)
    assert m.score_name == "ols" and m.ols == 1.0 and m.cls is None


def test_offset_plan_errors_and_miss_rate():
    scn = _expert_scn()
    r = open_loop_metrics(_replay(scn, "open_loop", expert_plans(scn, S - 1, offset=(0.0, 2.0))), scn)
    assert np.isclose(r.errors["ade"][3], 2.0) and np.isclose(r.errors["fde"][8], 2.0)
    assert np.isclose(r.scores["ade"], 1 - 2.0 / 8.0) and r.scores["ahe"] == 1.0
    assert r.scores["miss_rate"] == 1.0  # 2 m never exceeds 6 m
    assert np.isclose(r.ols, (0.75 + 0.75 + 2 + 2) / 6)
    r = open_loop_metrics(_replay(scn, "open_loop", expert_plans(scn, S - 1, offset=(0.0, 7.0))), scn)
    assert r.miss_rates == {3: 1.0, 5: 0.0, 8: 0.0} and r.ols == 0.0


def test_plan_that_stops_misses_long_horizons():
    scn = _expert_scn()
    plans = []
    for k in range(S - 1):
        pose = scn.ego_states[scn.start_index + k, :3]
        plans.append(Plan(np.arange(81) * DT, np.tile(pose, (81, 1))))
    r = open_loop_metrics(_replay(scn, "open_loop", plans), scn)
    # At 10 m/s the expert is 30 / 50 / 80 m ahead at 3 / 5 / 8 s.
    assert np.isclose(r.errors["fde"][3], 30.0) and np.isclose(r.errors["ade"][3], 20.0)
    assert r.scores["fde"] == 0.0 and r.ols == 0.0 and r.miss_rates[3] == 1.0


def test_failed_steps_use_the_last_plan_shifted_in_time():
    scn = _expert_scn()
    plans = expert_plans(scn, S - 1, horizon_s=12.0)
    plans[10] = plans[20] = None
    r = open_loop_metrics(_replay(scn, "open_loop", plans), scn)
    assert np.isclose(r.ols, 1.0)
    plans[0] = None
    r = open_loop_metrics(_replay(scn, "open_loop", plans), scn)
    assert r.scores["ade"] < 1.0 and r.miss_rates[3] == pytest.approx(0.1)  # step 0 has no plan at all


# --- formulas ------------------------------------------------------------------------------------------------

CLEAN = {"no_ego_at_fault_collisions": 1.0, "drivable_area_compliance": 1.0, "ego_is_making_progress": 1.0,
         "driving_direction_compliance": 1.0, "ego_progress_along_expert_route": 1.0,
         "time_to_collision_within_bound": 1.0, "speed_limit_compliance": 1.0, "ego_is_comfortable": 1.0}


def test_cls_formula():
    assert cls_score(CLEAN) == 1.0
    t = dict(CLEAN, ego_progress_along_expert_route=0.5, time_to_collision_within_bound=0.0,
             speed_limit_compliance=0.75, ego_is_comfortable=0.0)
    assert np.isclose(cls_score(t), (5 * 0.5 + 0 + 4 * 0.75 + 0) / 16)
    assert np.isclose(cls_score(dict(t, no_ego_at_fault_collisions=0.5, driving_direction_compliance=0.5)),
                      0.25 * (5 * 0.5 + 4 * 0.75) / 16)
    assert cls_score(dict(CLEAN, drivable_area_compliance=0.0)) == 0.0
    with pytest.raises(ValueError, match="missing terms"):
        cls_score({"ego_is_comfortable": 1.0})


def test_ols_formula():
    terms = {"planner_miss_rate_within_bound": 1.0, "planner_expert_ADE_within_bound": 0.5,
             "planner_expert_FDE_within_bound": 0.25, "planner_expert_AHE_within_bound": 1.0,
             "planner_expert_FHE_within_bound": 0.5}
    assert np.isclose(ols_score(terms), (0.5 + 0.25 + 2 + 1) / 6)
    assert ols_score(dict(terms, planner_miss_rate_within_bound=0.0)) == 0.0


# --- evaluate ------------------------------------------------------------------------------------------------

def _lead_car_scn():
    """A lead car 30 m ahead at 10 m/s that brakes to a stop from 3 s; the expert stops behind it."""
    t = 20 + S + FUTURE
    time = (np.arange(t) - 20) * DT

    def braking(x0, decel_from, decel):
        v = np.where(time < decel_from, 10.0, np.maximum(0.0, 10.0 - decel * (time - decel_from)))
        x = x0 + np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
        return x - x[20] + x0, v

    lead_x, lead_v = braking(30.0 + 1.461, 3.0, 3.0)
    ego_x, _ = braking(0.0, 3.0, 3.0)  # the expert brakes the same way and stops 30 m behind
    states = np.zeros((t, 1, 5))
    states[:, 0, 0], states[:, 0, 3] = lead_x, lead_v
    agents = AgentTracks(np.array([5]), np.array([0]), np.array([[4.6, 2.0]]), states, np.ones((t, 1), bool))
    return scenario(straight_map(), poses_along_x(ego_x), S, agents=agents, scenario_type="stopping_with_lead")


def test_log_replay_scores_full_cls_and_constant_velocity_scores_zero():
    scn = _lead_car_scn()
    replay = evaluate(_replay(scn), scn)
    assert replay.score_name == "cls" and replay.cls == 1.0, replay.terms
    ego_cv = poses_along_x(10.0 * DT * np.arange(S))
    cv = evaluate(history(scn, ego_cv, planner="constant_velocity"), scn)
    assert cv.terms["no_ego_at_fault_collisions"] == 0.0 and cv.cls == 0.0
    assert cv.values["collisions"][0]["collision_type"] == "stopped_track_collision"  # it stopped at 6.3 s
    assert cv.values["min_time_to_collision_s"] == 0.0


def test_to_dict_is_json_and_aggregate_means():
    scn = _lead_car_scn()
    h = _replay(scn)
    h.failures = [PlannerFailure(3, "raised")]
    good = evaluate(h, scn)
    d = json.loads(json.dumps(good.to_dict(), allow_nan=False))
    assert d["score"] == 1.0 and d["planner_failures"] == 1 and d["terms"]["ego_is_comfortable"] == 1.0
    bad = ScenarioMetrics("b", "other", "p", "nonreactive", S, dict(CLEAN, ego_is_comfortable=0.0), cls=14 / 16)
    ol = ScenarioMetrics("c", "other", "p", "open_loop", S, {"planner_miss_rate_within_bound": 1.0}, ols=0.5)
    agg = aggregate([good, bad, ol])
    cl = agg["modes"]["nonreactive"]
    assert np.isclose(cl["score"], 100 * (1 + 14 / 16) / 2) and cl["num_scenarios"] == 2
    assert np.isclose(cl["terms"]["ego_is_comfortable"], 50.0)
    assert cl["per_type"]["other"]["score"] == pytest.approx(100 * 14 / 16)
    assert agg["modes"]["open_loop"]["score"] == 50.0 and "score" not in agg
    assert aggregate([bad])["score"] == pytest.approx(87.5)
    json.dumps(agg, allow_nan=False)


def test_evaluate_rejects_bad_histories():
    scn = _expert_scn()
    h = _replay(scn)
    h.ego_states = h.ego_states[:, :5]
    with pytest.raises(ValueError, match=r"history.ego_states: expected shape \(101, 11\)"):
        evaluate(h, scn)
    h = _replay(scn)
    h.ego_states[4, 0] = np.nan
    with pytest.raises(ValueError, match=r"history.ego_states: non-finite value at index \(4, 0\)"):
        evaluate(h, scn)
    h = _replay(scn)
    h.scenario_token = "other"
    with pytest.raises(ValueError, match="history.scenario_token"):
        evaluate(h, scn)


def test_progress_without_expert_uses_the_goal():
    import numpy as np

    from align2act.map import Lane, MapData
    from align2act.metrics.progress import progress_from_states
    from align2act.scene import Route

    line = np.column_stack([np.linspace(0, 100, 11), np.zeros(11)])
    world = MapData(lanes={1: Lane(1, line, line + [0, 2], line - [0, 2])})
    ego = np.zeros((11, 11))
    ego[:, 0] = np.linspace(0, 20, 11)  # drives 20 m
    no_expert = np.zeros((0, 11))
    far_goal = Route((1,), line, goal=np.array([80.0, 0.0, 0.0]))
    near_goal = Route((1,), line, goal=np.array([10.0, 0.0, 0.0]))
    r_far = progress_from_states(world, far_goal, ego, no_expert)
    r_near = progress_from_states(world, near_goal, ego, no_expert)
    # progress is measured from the box centre, 1.461 m ahead of the rear axle
    assert np.isclose(r_far.expert_progress_m, 80.0 - 1.461) and np.isclose(r_far.score, 20.0 / (80.0 - 1.461))
    assert r_near.score == 1.0
    assert progress_from_states(world, Route((1,), line), ego, no_expert).score == 1.0
