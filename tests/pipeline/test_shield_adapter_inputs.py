"""Scene -> shield inputs (align2act.pipeline.shield_adapter): lights, route limits, boundary crop, agents."""

import numpy as np
import pytest

from align2act.map import Lane, MapData, StopLine
from align2act.pipeline.shield_adapter import ROUTE_SPACING_M, scene_to_shield
from align2act.scene import Agents, EgoState, Route, Scene, TrafficLights, predict
from align2act.types import AgentType, BoundaryType, LightState

HALF_W = 1.75


def lane(lane_id, x0, x1, y=0.0, limit=15.0, **kw):
    x = np.linspace(x0, x1, max(2, int((x1 - x0) / 5.0) + 1))
    c = np.column_stack([x, np.full_like(x, y)])
    return Lane(lane_id, c, c + [0, HALF_W], c - [0, HALF_W], speed_limit=limit, **kw)


def corridor_map(far_lane=False):
    """Approach lane 1 (limit 10) to x = 50, connector 2 (limit 12) to x = 70, exit lane 3 (limit 15).
    Stop line A at x = 50 controls connector 2 (on the route); stop line B, at a side road, controls lane 5
    (not on the route); stop line C controls lane 3 but no light reports for it."""
    lanes = [lane(1, -100, 50, limit=10.0, successors=(2,)), lane(2, 50, 70, limit=12.0, predecessors=(1,),
             successors=(3,), is_intersection=True), lane(3, 70, 600, limit=15.0, predecessors=(2,)),
             lane(5, 60, 100, y=20.0, limit=8.0, right_boundary_type=BoundaryType.ROAD_EDGE)]
    if far_lane:
        lanes.append(lane(9, 1000, 1100, y=300.0))
    lines = [StopLine(1, [[50, -HALF_W], [50, HALF_W]], (2,)), StopLine(2, [[60, 18], [60, 22]], (5,)),
             StopLine(3, [[300, -HALF_W], [300, HALF_W]], (3,))]
    return MapData({l.id: l for l in lanes}, stop_lines=lines)


_ROUTES: dict = {}


def route_of(map_data):
    """One Route object per map, as a scenario has (the adapter caches static arrays per map and route)."""
    if id(map_data) not in _ROUTES or _ROUTES[id(map_data)][0] is not map_data:
        centre = np.concatenate([map_data.lanes[1].centerline, map_data.lanes[2].centerline[1:],
                                 map_data.lanes[3].centerline[1:]])
        _ROUTES[id(map_data)] = (map_data, Route((1, 2, 3), centre))
    return _ROUTES[id(map_data)][1]


def make_scene(map_data, x=0.0, lights=None, agents=None, speed=8.0):
    route = route_of(map_data)
    ego = EgoState.from_values(x, 0.0, 0.0, speed=speed)
    hist = np.repeat(ego.state[None], 21, axis=0)
    lights = lights if lights is not None else TrafficLights([2, 5], [LightState.RED, LightState.GREEN])
    return Scene(ego, hist, -0.1 * np.arange(20, -1, -1), agents if agents is not None else Agents.empty(),
                 map_data, lights, route, speed_limit=10.0)


def test_lights_mapped_to_stop_lines_on_route():
    inp = scene_to_shield(make_scene(corridor_map()))
    lights = inp.lights
    # line C has no reported light: dropped; A is on the route, B (side road) is not
    assert len(lights) == 2
    np.testing.assert_allclose(lights.stop_lines[0], [[50, -HALF_W], [50, HALF_W]])
    assert lights.on_route.tolist() == [True, False]
    assert (lights.states[0] == LightState.RED).all() and (lights.states[1] == LightState.GREEN).all()
    assert lights.states.shape == (2, lights.times.size) and lights.times[0] == 0.0


def test_stop_line_state_is_the_most_restrictive_of_its_route_lanes():
    m = corridor_map()
    m.stop_lines[0] = StopLine(1, [[50, -HALF_W], [50, HALF_W]], (2, 5))    # controls a route and a side lane
    inp = scene_to_shield(make_scene(m, lights=TrafficLights([2, 5], [LightState.GREEN, LightState.RED])))
    # only the route lane's state counts for the ego: green, not the side lane's red
    assert inp.lights.on_route[0] and (inp.lights.states[0] == LightState.GREEN).all()
    inp = scene_to_shield(make_scene(m, lights=TrafficLights([2], [LightState.UNKNOWN])))
    assert (inp.lights.states[0] == LightState.UNKNOWN).all()


def test_no_lights_gives_empty_lights():
    inp = scene_to_shield(make_scene(corridor_map(), lights=TrafficLights.empty()))
    assert len(inp.lights) == 0


def test_route_limits_per_point_and_spacing():
    inp = scene_to_shield(make_scene(corridor_map(), x=30.0))
    r = inp.map.route
    step = np.hypot(*np.diff(r.centerline, axis=0).T)
    assert np.allclose(step, ROUTE_SPACING_M, atol=1e-6)
    x = r.centerline[:, 0]
    assert x[0] == pytest.approx(10.0, abs=1.01) and x[-1] == pytest.approx(280.0, abs=1.01)  # 20 m back, 250 ahead
    lim = r.speed_limits
    assert (lim[x < 49] == 10.0).all() and (lim[(x > 51) & (x < 69)] == 12.0).all() and (lim[x > 71] == 15.0).all()


def test_boundaries_cropped_and_reused_while_the_crop_is_unchanged():
    m = corridor_map(far_lane=True)
    a = scene_to_shield(make_scene(m, x=0.0))
    b = scene_to_shield(make_scene(m, x=0.5))
    far = [bd for bd in a.map.boundaries if bd.points[:, 1].min() > 100]
    assert far == []                                           # the lane 300 m away is cropped out
    assert len(a.map.boundaries) == 2 * 4                      # both boundaries of lanes 1, 2, 3, 5
    assert b.map.boundaries is a.map.boundaries                # same crop -> the same list (shield caches it)
    edges = [bd.crossable for bd in a.map.boundaries]
    assert edges.count(False) == 1                             # lane 5's road edge is not crossable


def _agents(n=2, with_predictions=True):
    states = np.array([[20.0, 0.0, 0.0, 5.0, 0.0], [40.0, 3.5, np.pi, 3.0, 0.0]])[:n]
    ag = Agents(np.arange(10, 10 + n), [AgentType.VEHICLE, AgentType.PEDESTRIAN][:n], np.tile([4.5, 1.9], (n, 1)),
                states)
    return predict(ag) if with_predictions else ag


def test_agents_have_t0_prepended_to_predictions():
    ag = _agents()
    inp = scene_to_shield(make_scene(corridor_map(), agents=ag))
    a = inp.agents
    p = ag.prediction_times.size
    assert a.boxes.shape == (2, p + 1, 3) and a.times.shape == (p + 1,) and a.times[0] == 0.0
    np.testing.assert_allclose(a.times[1:], ag.prediction_times)
    np.testing.assert_allclose(a.boxes[:, 0], ag.states[:, :3])
    np.testing.assert_allclose(a.boxes[:, 1:], ag.predictions)
    assert a.valid[:, 0].all() and a.ids.tolist() == [10, 11] and a.types.tolist() == [0, 1]


def test_agents_without_predictions_get_constant_velocity():
    inp = scene_to_shield(make_scene(corridor_map(), agents=_agents(1, with_predictions=False)))
    a = inp.agents
    assert a.boxes.shape[1] > 1 and a.times[0] == 0.0
    # 5 m/s along +x: 4 m further after 0.8 s
    i = int(np.argmin(np.abs(a.times - 0.8)))
    assert a.boxes[0, i, 0] == pytest.approx(20.0 + 5.0 * a.times[i], abs=1e-6)


def test_static_cache_is_per_map_object():
    # two maps built one after the other (the first freed) must not share cached arrays
    x1 = scene_to_shield(make_scene(corridor_map())).map.route.speed_limits.copy()
    m2 = corridor_map()
    m2.lanes[1].speed_limit = 7.0
    x2 = scene_to_shield(make_scene(m2)).map.route.speed_limits
    assert x1.max() == 15.0 and 7.0 in x2 and 7.0 not in x1
