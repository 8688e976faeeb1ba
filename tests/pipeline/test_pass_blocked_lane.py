"""Through the whole pipeline (simulator, shield, MPC, selection): a car stalled across the ego's lane with
a free parallel lane beside it, and a truck double-parked half in the lane of a road with one lane each way.
The pipeline passes both (the truck inside its own lane, over the centre line with part of the car) and comes
back; the `rules` planner, the centre-line baseline, waits behind them (issue 16, "the shield's rule
proposals gain the maneuvers")."""

import numpy as np
import pytest

import align2act.pipeline  # noqa: F401  (registers the planners)
from align2act.map import BoundaryType, Lane
from align2act.metrics import evaluate
from align2act.pipeline import Align2ActPlanner
from align2act.pipeline.shield_adapter import scene_to_shield
from align2act.types import AgentType
from tests.builders import (
    START,
    ego_log_from_speeds,
    make_scenario,
    rules_and_no_llm_runs,
    straight_lane,
    straight_lead_scenario,
)

pytestmark = pytest.mark.slow

STALLED_X = 70.0


def stalled_car_scenario(num_iterations: int = 150):
    t = START + num_iterations + 90
    ego = ego_log_from_speeds(-10.0 * START * 0.1, np.full(t, 10.0))
    lanes = [straight_lane(1, -100.0, 600.0, left_neighbor=2), straight_lane(2, -100.0, 600.0, y=3.5, right_neighbor=1)]
    # skewed 69 degrees across the kerb side of lane 1: passed in lane 2 with 0.66 m to spare
    car = np.tile([STALLED_X, -0.8, 1.2, 0.0, 0.0], (t, 1))
    return make_scenario(lanes, ego, (1,), agents=[{"states": car, "type": AgentType.VEHICLE, "size": (4.6, 1.9)}],
                         num_iterations=num_iterations, token="stalled_car")


@pytest.fixture(scope="module")
def runs():
    return rules_and_no_llm_runs(stalled_car_scenario())


def test_the_pipeline_passes_the_stalled_car_and_comes_back(runs):
    sc, h = runs[0], runs[1]["no_llm"]
    x, y = h.ego_states[:, 0], h.ego_states[:, 1]
    assert x[-1] > STALLED_X + 30.0                        # past it
    assert y[np.argmin(np.abs(x - STALLED_X))] > 2.5      # beside it, in the parallel lane
    # and back in its own lane (its centre; the rule proposals may keep a 1 m offset they reach comfortably)
    assert abs(y[-1]) < 1.2
    m = evaluate(h, sc)
    assert m.terms["no_ego_at_fault_collisions"] == 1.0 and m.terms["drivable_area_compliance"] == 1.0
    lane_changes = [p.info["shield_step"] for p in h.plans if p is not None and "unannounced" in p.info["shield_step"]]
    assert not lane_changes  # every crossing of the lane line was announced to the shield


def test_the_rules_baseline_waits_behind_it(runs):
    h = runs[1]["rules"]
    assert h.ego_states[:, 1].max() < 1.2 and h.ego_states[-1, 0] < STALLED_X - 2.0


TRUCK_X = 70.0


def double_parked_truck_scenario(num_iterations: int = 150):
    """One lane each way (the oncoming lane at y = 3.5, heading -x); a 10 m truck standing 1.4 m into the ego's
    lane from its kerb edge (y = -1.75), no oncoming traffic."""
    t = START + num_iterations + 90
    ego = ego_log_from_speeds(-10.0 * START * 0.1, np.full(t, 8.0))
    own = straight_lane(1, -100.0, 600.0, left_boundary_type=BoundaryType.DASHED)
    back = straight_lane(2, -100.0, 600.0, y=3.5)
    oncoming = Lane(2, back.centerline[::-1].copy(), back.right_boundary[::-1].copy(),
                    back.left_boundary[::-1].copy(), speed_limit=15.0)
    truck = np.tile([TRUCK_X, -1.75 + 1.4 - 1.25, 0.0, 0.0, 0.0], (t, 1))
    return make_scenario([own, oncoming], ego, (1,),
                         agents=[{"states": truck, "type": AgentType.VEHICLE, "size": (10.0, 2.5)}],
                         num_iterations=num_iterations, token="double_parked_truck")


@pytest.fixture(scope="module")
def truck_runs():
    return rules_and_no_llm_runs(double_parked_truck_scenario())


def test_the_pipeline_passes_the_double_parked_truck_inside_its_lane(truck_runs):
    sc, h = truck_runs[0], truck_runs[1]["no_llm"]
    x, y = h.ego_states[:, 0], h.ego_states[:, 1]
    assert x[-1] > TRUCK_X + 30.0                          # past it
    assert y[np.argmin(np.abs(x - TRUCK_X))] > 1.0        # beside it, swung out over the centre line...
    assert y.max() < 1.75                                  # ... with its centre never in the oncoming lane
    assert abs(y[-1]) < 1.2                                # and back
    m = evaluate(h, sc)
    for term in ("no_ego_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance"):
        assert m.terms[term] == 1.0, term


def test_the_rules_baseline_waits_behind_the_truck(truck_runs):
    h = truck_runs[1]["rules"]
    assert h.ego_states[:, 1].max() < 1.0 and h.ego_states[-1, 0] < TRUCK_X - 5.0


def test_each_proposal_source_warm_starts_its_own_mpc():
    """The LLM's and the rule proposal are smoothed at every step; each MPC warm-starts from its own plan of
    the step before. A planner that also smooths another path in between gets the rule proposal's MPC plan of
    one that smooths only the rule proposal."""
    sc = straight_lead_scenario(lead_gap=40.0, lead_speed=5.0)
    both, rules_only = Align2ActPlanner("no_llm"), Align2ActPlanner("no_llm")
    out = []
    for it in (sc.start_index, sc.start_index + 1):
        scene = sc.scene_at(it)
        plan = both._rule_plans(scene_to_shield(scene))[0]
        times, poses = plan.times, plan.poses
        other = poses + np.array([0.0, 1.0, 0.0])  # another path: one metre to the left
        both._mpc(scene, times, other, {}, "llm")
        a = both._mpc(scene, times, poses, {}, "rules")
        b = rules_only._mpc(scene, times, poses, {}, "rules")
        out.append((a, b))
    assert both._smoothers["llm"] is not both._smoothers["rules"]
    for a, b in out:
        np.testing.assert_allclose(a[0], b[0], atol=1e-9)
        np.testing.assert_allclose(a[1], b[1], atol=1e-9)
