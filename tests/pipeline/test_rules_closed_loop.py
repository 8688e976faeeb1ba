"""The `rules` planner in closed loop (issue 4, "Done when"): the real simulator (two-stage controller,
non-reactive agents) on the three hand-built scenarios, judged by the nuPlan metrics."""

import numpy as np
import pytest

import align2act.pipeline  # noqa: F401  (registers the `rules` planner)
from align2act.frames import box_corners, rear_axle_to_center
from align2act.metrics import evaluate
from align2act.scenarios.registry import get_scenario
from align2act.sim.planners import get_planner
from align2act.sim.simulator import simulate
from align2act.types import AgentType, LightState

_RUNS: dict = {}


def run(name):
    """(scenario, history, metrics) of the rules planner on handbuilt/<name>, simulated once per session."""
    if name not in _RUNS:
        sc = get_scenario(f"handbuilt/{name}")
        h = simulate(sc, get_planner("rules"), mode="nonreactive", controller="two_stage")
        _RUNS[name] = (sc, h, evaluate(h, sc))
    return _RUNS[name]


def ego_boxes(sc, h):
    """Ego footprint corners (S, 4, 2) over the history."""
    c = rear_axle_to_center(h.ego_states[:, :3], sc.vehicle.rear_axle_to_center)
    return box_corners(c, sc.vehicle.length, sc.vehicle.width)


def min_distance_to(sc, h, agent_index):
    """Footprint-to-footprint distance (S,) between the ego and one agent (inf where it is not valid)."""
    import shapely
    ego = shapely.polygons(ego_boxes(sc, h))
    st = h.agent_states[:, agent_index]
    ln, wd = h.agent_sizes[agent_index]
    ag = shapely.polygons(box_corners(st[:, :3], ln, wd))
    d = shapely.distance(ego, ag)
    return np.where(h.agent_valid[:, agent_index], d, np.inf)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["straight_lead_car", "red_light_intersection", "pedestrian_crossing"])
def test_no_failures_no_at_fault_collision_high_score(name):
    sc, h, m = run(name)
    assert h.failures == []
    assert m.terms["no_ego_at_fault_collisions"] == 1.0
    assert m.terms["drivable_area_compliance"] == 1.0 and m.terms["driving_direction_compliance"] == 1.0
    assert m.cls >= 0.8, m.terms


@pytest.mark.slow
def test_stops_behind_the_braking_lead_car():
    sc, h, m = run("straight_lead_car")
    lead = int(np.argmax([(t == AgentType.VEHICLE) for t in h.agent_types]))
    d = min_distance_to(sc, h, lead)
    assert m.values["collisions"] == [] and d.min() > 1.0       # never touches it, keeps a real gap
    assert h.ego_states[-1, 3] < 0.5                            # standing behind it at the end
    assert d[-1] < 8.0                                          # ... close behind, not far back


@pytest.mark.slow
def test_stops_at_the_red_light_line():
    sc, h, m = run("red_light_intersection")
    # the ego's route stop line and its light state over the run
    route = set(sc.route.lane_ids)
    lines = [sl for sl in sc.map.stop_lines if route & set(sl.lane_ids)]
    assert lines, "the scenario has a stop line on the route"
    line = lines[0]
    lane = next(i for i in line.lane_ids if i in route)
    k = list(h.light_lane_ids).index(lane)
    red = h.light_states[:, k] == LightState.RED
    assert red.all()
    # signed distance of the front bumper to the line along the ego's heading (> 0: before the line)
    e = h.ego_states
    mid = line.line.mean(axis=0)
    front = e[:, :2] + (sc.vehicle.rear_axle_to_center + 0.5 * sc.vehicle.length) * \
        np.column_stack([np.cos(e[:, 2]), np.sin(e[:, 2])])
    ahead = np.sum((mid - front) * np.column_stack([np.cos(e[:, 2]), np.sin(e[:, 2])]), axis=1)
    assert ahead.min() > 0.0                                    # never crosses while red
    assert ahead[-1] < 6.0 and e[-1, 3] < 0.5                   # and stops at the line, not far before it


@pytest.mark.slow
def test_yields_to_the_pedestrian():
    sc, h, m = run("pedestrian_crossing")
    ped = [i for i, t in enumerate(h.agent_types) if t == AgentType.PEDESTRIAN]
    assert ped
    d = min(min_distance_to(sc, h, i).min() for i in ped)
    assert d > 1.5                                              # never a near miss (the shield's critical distance)
    # yielding: while the pedestrian is on the ego's lane (within 2.5 m of the route centerline), the ego's
    # front bumper never gets level with it along the route
    front = sc.vehicle.rear_axle_to_center + 0.5 * sc.vehicle.length
    s_ego = np.array([sc.route.project(e[:2])[0] for e in h.ego_states]) + front
    on_lane = False
    for i in ped:
        sl = np.array([sc.route.project(p[:2]) for p in h.agent_states[:, i]])
        in_lane = h.agent_valid[:, i] & (np.abs(sl[:, 1]) < 2.5)
        on_lane |= in_lane.any()
        assert (s_ego[in_lane] < sl[in_lane, 0]).all()
    assert on_lane                                              # the pedestrian did cross the ego's lane
    assert h.ego_states[:, 3].min() < 0.5 * h.ego_states[0, 3]  # it slowed down for it
    assert m.terms["ego_progress_along_expert_route"] > 0.7     # and went on afterwards
