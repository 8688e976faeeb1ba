"""The `rules` planner as a Planner: registered, valid plans from the current state, config overrides."""

import numpy as np
import pytest

import align2act.pipeline  # noqa: F401  (registers `rules`)
from align2act.map import Lane, MapData, StopLine
from align2act.pipeline.rules_planner import RulesPlanner
from align2act.planning import PLAN_HORIZON_S
from align2act.scene import Agents, EgoState, Route, Scene, TrafficLights, predict
from align2act.sim.planners import get_planner
from align2act.types import AgentType, LightState

_MAP = {}


def straight_scene(speed=10.0, lead_x=None, red_at=None):
    if "m" not in _MAP:
        x = np.linspace(-50, 400, 91)
        c = np.column_stack([x, np.zeros_like(x)])
        lanes = {1: Lane(1, c, c + [0, 1.75], c - [0, 1.75], speed_limit=13.0)}
        _MAP["m"] = MapData(lanes, stop_lines=[StopLine(1, [[60, -1.75], [60, 1.75]], (1,))])
        _MAP["r"] = Route((1,), c)
    ego = EgoState.from_values(0.0, 0.0, 0.0, speed=speed)
    hist = np.repeat(ego.state[None], 21, axis=0)
    agents = Agents.empty()
    if lead_x is not None:
        agents = predict(Agents([3], [AgentType.VEHICLE], [[4.6, 1.9]], [[lead_x, 0.0, 0.0, 0.0, 0.0]]))
    lights = TrafficLights([1], [LightState.RED]) if red_at else TrafficLights.empty()
    return Scene(ego, hist, -0.1 * np.arange(20, -1, -1), agents, _MAP["m"], lights, _MAP["r"], speed_limit=13.0)


def test_registered_and_plans_from_the_current_state():
    pl = get_planner("rules")
    assert isinstance(pl, RulesPlanner)
    scene = straight_scene()
    plan = pl.plan(scene)
    plan.validate(PLAN_HORIZON_S)
    assert plan.times[0] == 0.0 and plan.times[-1] == pytest.approx(8.0) and len(plan.times) == 81
    np.testing.assert_allclose(plan.poses[0], scene.ego.pose)
    assert np.all(np.diff(plan.poses[:, 0]) >= -1e-9) and np.all(plan.speeds >= 0)
    assert plan.info["score"] > 0.9 and plan.info["lateral_offset"] == 0.0


def test_stops_for_a_stopped_car_and_a_red_light():
    plan = get_planner("rules").plan(straight_scene(lead_x=40.0))
    front = plan.poses[:, 0] + 3.049 + 1.0                      # rear axle -> front bumper (Pacifica)
    assert front.max() < 40.0 - 2.3 - 1.0 and plan.speeds[-1] < 0.5
    plan = get_planner("rules").plan(straight_scene(red_at=True))
    front = plan.poses[:, 0] + 4.049
    assert front.max() < 60.0 - 0.9 and plan.speeds[-1] < 1.5   # stop_line_margin 1 m; the IDM's last metres are slow
    assert front.max() > 60.0 - 5.0                             # ... but it does come up to the line


def test_config_override_changes_the_candidates():
    fast = RulesPlanner().plan(straight_scene(speed=5.0))
    slow = RulesPlanner({"proposals": {"speed_fractions": [0.3]}}).plan(straight_scene(speed=5.0))
    assert slow.info["speed_fraction"] == 0.3 and slow.poses[-1, 0] < fast.poses[-1, 0]
