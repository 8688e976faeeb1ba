"""nuPlan importer: pure helpers (no nuplan-devkit), the whole converter on duck-typed stand-ins of the
devkit's scenario / map API, and, where nuplan-devkit is installed, on the devkit's own
MockAbstractScenario with real EgoState / Agent / StaticObject / TrafficLightStatusData objects and a
small map implementing the devkit's abstract Lane / LaneConnector / RoadBlock / StopLine classes."""

from __future__ import annotations

import enum
import importlib.util
import sys
import types
from types import SimpleNamespace as NS

import numpy as np
import pytest
import shapely

from align2act.importers.common import ScenarioImportError
from align2act.importers.nuplan import (
    agent_tracks,
    agent_type,
    ego_state_row,
    fill_steering,
    light_matrix,
    light_state,
    nuplan_scenarios,
    query_points,
    scenario_from_nuplan,
    source_to_grid,
    stop_line_segment,
)
from align2act.scenario_io import load_scenario, save_scenario
from align2act.types import AgentType, BoundaryType, EgoIndex, LightState

HAS_NUPLAN = importlib.util.find_spec("nuplan") is not None
EGO_X0, EGO_V = -60.0, 5.0  # the ego drives along +x on lane 1 (y = 0) at 5 m/s
RED_UNTIL_S = 7.0  # connector 11's light: red for the first 7 s of the log, then green


# ---- pure helpers --------------------------------------------------------------------------------

def test_type_and_light_mapping():
    assert agent_type("VEHICLE") == AgentType.VEHICLE
    assert agent_type(NS(name="PEDESTRIAN")) == AgentType.PEDESTRIAN
    assert agent_type("bicycle") == AgentType.BICYCLE
    for static in ("TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT", "SOMETHING_NEW"):
        assert agent_type(static) == AgentType.STATIC_OBJECT
    assert agent_type("EGO") is None
    assert [light_state(s) for s in ("GREEN", "YELLOW", "RED", "UNKNOWN", "FLASHING")] == [
        LightState.GREEN, LightState.YELLOW, LightState.RED, LightState.UNKNOWN, LightState.UNKNOWN]
    assert light_state(NS(name="RED")) == LightState.RED and light_state(2) == LightState.RED
    assert light_state(9) == LightState.UNKNOWN


def duck_ego(x, y, h, vx, vy=0.0, ax=0.0, ay=0.0, yaw_rate=0.0, yaw_acc=0.0, steer=0.0, t_us=0):
    dyn = NS(rear_axle_velocity_2d=NS(x=vx, y=vy), rear_axle_acceleration_2d=NS(x=ax, y=ay),
             angular_velocity=yaw_rate, angular_acceleration=yaw_acc, tire_steering_rate=0.0)
    return NS(rear_axle=NS(x=x, y=y, heading=h), dynamic_car_state=dyn, tire_steering_angle=steer,
              time_point=NS(time_us=t_us))


def test_ego_state_row_is_rear_axle_body_frame():
    row = ego_state_row(duck_ego(3.0, -2.0, 3.5, 4.0, 0.2, -1.0, 0.5, 0.3, 0.05, 0.1))
    assert row.shape == (11,)
    assert row[EgoIndex.X] == 3.0 and row[EgoIndex.Y] == -2.0
    assert row[EgoIndex.HEADING] == pytest.approx(3.5 - 2 * np.pi)  # wrapped to (-pi, pi]
    assert (row[EgoIndex.VELOCITY_X], row[EgoIndex.VELOCITY_Y]) == (4.0, 0.2)
    assert (row[EgoIndex.ACCELERATION_X], row[EgoIndex.ACCELERATION_Y]) == (-1.0, 0.5)
    assert row[EgoIndex.ANGULAR_VELOCITY] == 0.3 and row[EgoIndex.ANGULAR_ACCELERATION] == 0.05
    assert row[EgoIndex.STEERING_ANGLE] == 0.1


def test_fill_steering_from_yaw_rate_when_log_has_none():
    rows = np.zeros((30, 11))
    rows[:, EgoIndex.VELOCITY_X] = 5.0
    rows[:, EgoIndex.ANGULAR_VELOCITY] = np.linspace(0.0, 0.3, 30)
    out, source = fill_steering(rows, 0.1, wheelbase=3.089)
    assert source == "estimated_from_yaw_rate"
    assert out[-1, EgoIndex.STEERING_ANGLE] == pytest.approx(np.arctan(3.089 * 0.3 / 5.0))
    assert out[15, EgoIndex.STEERING_RATE] == pytest.approx(np.arctan(3.089 * np.linspace(0, 0.3, 30) / 5.0)[16] * 5
                                                             - np.arctan(3.089 * np.linspace(0, 0.3, 30) / 5.0)[14] * 5)
    logged = rows.copy()
    logged[:, EgoIndex.STEERING_ANGLE] = 0.02
    out2, source2 = fill_steering(logged, 0.1)
    assert source2 == "logged" and np.all(out2[:, EgoIndex.STEERING_ANGLE] == 0.02)


def duck_object(kind, token, x, y, h=0.0, vx=None, vy=0.0, length=4.5, width=2.0):
    obj = NS(track_token=token, tracked_object_type=kind, center=NS(x=x, y=y, heading=h),
             box=NS(length=length, width=width))
    if vx is not None:
        obj.velocity = NS(x=vx, y=vy)
    return obj


def test_agent_tracks_by_token_and_bad_track_dropped():
    frames = [[duck_object("VEHICLE", "a", 1.0 + s, 2.0, 0.1, 1.0), duck_object("EGO", "ego", 0, 0, vx=0.0),
               duck_object("BARRIER", "b", 5.0, 5.0, length=1.0, width=0.5),
               duck_object("PEDESTRIAN", "bad", np.nan if s == 1 else 0.0, 0.0, vx=0.0)]
              + ([duck_object("BICYCLE", "c", 9.0, 9.0, vx=2.0, vy=1.0, length=1.8, width=0.7)] if s >= 2 else [])
              for s in range(4)]
    with pytest.warns(UserWarning, match=r"track bad: non-finite 'center.x' at frame 1"):
        tokens, kinds, sizes, states, valid, dropped = agent_tracks(frames, "test")
    assert tokens == ["a", "b", "c"] and dropped == ["bad"]
    assert kinds == [AgentType.VEHICLE, AgentType.STATIC_OBJECT, AgentType.BICYCLE]
    assert states.shape == (4, 3, 5) and valid[:, 0].all() and valid[:, 1].all()
    assert valid[:, 2].tolist() == [False, False, True, True]
    np.testing.assert_allclose(states[3, 0], [4.0, 2.0, 0.1, 1.0, 0.0])
    np.testing.assert_allclose(states[2, 1, 3:], 0.0)  # a static object has no velocity
    np.testing.assert_allclose(sizes, [[4.5, 2.0], [1.0, 0.5], [1.8, 0.7]])


def test_light_matrix_and_grid():
    frames = [[NS(lane_connector_id=11, status="RED"), NS(lane_connector_id=99, status="GREEN")],
              None, [NS(lane_connector_id=11, status=NS(name="GREEN")), NS(lane_connector_id=12, status="YELLOW")]]
    ids, states, skipped = light_matrix(frames, lambda k: {"11": 11, "12": 12}.get(k))
    assert ids.tolist() == [11, 12] and skipped == 1
    assert states.tolist() == [[LightState.RED, LightState.UNKNOWN], [LightState.UNKNOWN] * 2,
                               [LightState.GREEN, LightState.YELLOW]]
    ts = 100.0 + 0.05 * np.arange(41)  # 20 Hz for 2 s
    grid, interp, nearest = source_to_grid(ts, "t")
    assert interp and len(grid) == 21 and np.allclose(np.diff(grid), 0.1)
    assert nearest.tolist() == list(range(0, 41, 2))
    _, interp10, nearest10 = source_to_grid(0.1 * np.arange(5) + 0.001 * np.array([0, 1, -1, 0, 1]), "t")
    assert not interp10 and nearest10.tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(ScenarioImportError, match="strictly increasing"):
        source_to_grid(np.array([0.0, 0.1, 0.1]), "nuplan scenario x: field 'ego time stamps'")


def test_stop_line_segment_and_query_points():
    seg = stop_line_segment(shapely.box(-0.25, -1.75, 0.25, 5.25))
    assert seg.shape == (2, 2)
    np.testing.assert_allclose(sorted(seg[:, 1]), [-1.75, 5.25], atol=1e-9)
    np.testing.assert_allclose(seg[:, 0], 0.0, atol=1e-9)
    assert stop_line_segment(shapely.box(0, 0, 0.1, 0.1)) is None
    q = query_points(np.column_stack([np.linspace(0, 130, 50), np.zeros(50)]), 60.0)
    np.testing.assert_allclose(q[:, 0], [0, 60, 120, 130])


def test_module_imports_without_nuplan_or_torch():
    import align2act.importers.nuplan  # noqa: F401
    assert "torch" not in sys.modules or "align2act.llm" in " ".join(sys.modules)
    if not HAS_NUPLAN:
        assert "nuplan" not in sys.modules


@pytest.mark.skipif(HAS_NUPLAN, reason="nuplan-devkit is installed")
def test_nuplan_scenarios_without_devkit_says_how_to_install(tmp_path):
    with pytest.raises(ScenarioImportError, match=r"not on PyPI: install it from .*nuplan-devkit"):
        nuplan_scenarios(tmp_path, tmp_path)


# ---- a small world: the map (devkit interfaces, duck-typed) and the log --------------------------

class Line:
    def __init__(self, pts):
        self.id = "line"
        self._ls = shapely.LineString(pts)

    @property
    def linestring(self):
        return self._ls


class LaneObj:
    """Follows nuPlan's LaneGraphEdgeMapObject interface (the members the importer reads)."""

    def __init__(self, lane_id, center, roadblock, speed=None, lights=False, half=1.75):
        c = np.asarray(center, float)
        d = np.diff(c, axis=0)
        h = np.arctan2(d[:, 1], d[:, 0])
        h = np.concatenate([h, h[-1:]])
        n = np.column_stack([-np.sin(h), np.cos(h)])
        self.id = str(lane_id)
        self._base, self._left, self._right = Line(c), Line(c + half * n), Line((c - half * n)[::-1])  # right reversed
        self._poly = shapely.Polygon(np.concatenate([c + half * n, (c - half * n)[::-1]]))
        self._rb, self._speed, self._lights = str(roadblock), speed, lights
        self.incoming, self.outgoing, self.adjacent, self.stops = [], [], (None, None), []

    @property
    def baseline_path(self):
        return self._base

    @property
    def left_boundary(self):
        return self._left

    @property
    def right_boundary(self):
        return self._right

    @property
    def speed_limit_mps(self):
        return self._speed

    @property
    def polygon(self):
        return self._poly

    @property
    def incoming_edges(self):
        return self.incoming

    @property
    def outgoing_edges(self):
        return self.outgoing

    @property
    def adjacent_edges(self):
        return self.adjacent

    @property
    def stop_lines(self):
        return self.stops

    def get_roadblock_id(self):
        return self._rb

    def has_traffic_lights(self):
        return self._lights


class PolyObj:
    def __init__(self, obj_id, polygon, stop_line_type=None):
        self.id, self._poly = str(obj_id), polygon
        if stop_line_type is not None:
            self.stop_line_type = stop_line_type

    @property
    def polygon(self):
        return self._poly


class WorldMap:
    """`get_proximal_map_objects` / `get_map_object` over a fixed set of objects by layer name."""

    def __init__(self, objects: dict[str, list]):
        self.objects = objects

    @property
    def map_name(self):
        return "test-town"

    def get_proximal_map_objects(self, point, radius, layers):
        p = shapely.Point(point.x, point.y)
        return {layer: [o for o in self.objects.get(layer.name, []) if o.polygon.distance(p) <= radius]
                for layer in layers}

    def get_map_object(self, object_id, layer):
        return next((o for o in self.objects.get(layer.name, []) if o.id == str(object_id)), None)


def build_world(classes=None) -> WorldMap:
    """Two lanes east (1 right, 2 left) to a signalled junction at x = 0, connectors 11/12 across it,
    lanes 3/4 beyond; lane 5 runs west; crosswalk at x 22..26; a stop sign's stop line far away."""
    c = classes or {}
    lane_cls, conn_cls, poly_cls, stop_cls, block_cls = (c.get(k, d) for k, d in (
        ("lane", LaneObj), ("connector", LaneObj), ("poly", PolyObj), ("stop", PolyObj), ("block", PolyObj)))
    xs_in, xs_out, xs_c = np.linspace(-150, 0, 31), np.linspace(20, 200, 37), np.linspace(0, 20, 5)
    row = lambda xs, y: np.column_stack([xs, np.full(len(xs), y)])
    l1, l2 = lane_cls(1, row(xs_in, 0.0), 100, 15.0), lane_cls(2, row(xs_in, 3.5), 100, 15.0)
    l3, l4 = lane_cls(3, row(xs_out, 0.0), 300, 15.0), lane_cls(4, row(xs_out, 3.5), 300, 15.0)
    l5 = lane_cls(5, row(xs_out[::-1], -3.5), 400, None)
    c11, c12 = conn_cls(11, row(xs_c, 0.0), 200, None, True), conn_cls(12, row(xs_c, 3.5), 200, None, True)
    l1.adjacent, l2.adjacent, l3.adjacent, l4.adjacent = (l2, None), (None, l1), (l4, None), (None, l3)
    l1.outgoing, c11.incoming, c11.outgoing, l3.incoming = [c11], [l1], [l3], [c11]
    l2.outgoing, c12.incoming, c12.outgoing, l4.incoming = [c12], [l2], [l4], [c12]
    stop = stop_cls(900, shapely.box(-0.25, -1.75, 0.25, 5.25), "TRAFFIC_LIGHT")
    c11.stops, c12.stops = [stop], [stop]
    box = shapely.box
    return WorldMap({
        "LANE": [l1, l2, l3, l4, l5], "LANE_CONNECTOR": [c11, c12],
        "ROADBLOCK": [block_cls(100, box(-150, -1.75, 0, 5.25)), block_cls(300, box(20, -1.75, 200, 5.25)),
                      block_cls(400, box(20, -5.25, 200, -1.75))],
        "ROADBLOCK_CONNECTOR": [block_cls(200, box(0, -1.75, 20, 5.25))],
        "CROSSWALK": [poly_cls(700, box(22, -5.25, 26, 5.25))],
        "INTERSECTION": [poly_cls(800, box(0, -5.25, 20, 5.25))],
        "STOP_LINE": [stop, stop_cls(901, box(150, 5, 150.5, 8), "STOP_SIGN")],
        "WALKWAYS": [], "CARPARK_AREA": [poly_cls(600, box(-40, 6, -20, 20))],
    })


def world_agents(t: float, ego_x: float) -> list[tuple]:
    """(kind, token, x, y, heading, vx, vy, length, width) at log time t; vx None = static object."""
    out = [("VEHICLE", "lead", ego_x + 20.0, 0.0, 0.0, EGO_V, 0.0, 4.5, 2.0),
           ("TRAFFIC_CONE", "cone", 10.0, 6.0, 0.0, None, 0.0, 0.5, 0.5),
           ("EGO", "ego", ego_x, 0.0, 0.0, EGO_V, 0.0, 5.2, 2.3)]
    if t >= 5.0 - 1e-9:
        out.append(("PEDESTRIAN", "ped", 24.0, -5.0 + 1.0 * (t - 5.0), np.pi / 2, 0.0, 1.0, 0.7, 0.7))
    out.append(("BICYCLE", "broken", np.nan if abs(t - 3.0) < 1e-6 else 30.0, 3.5, 0.0, 3.0, 0.0, 1.8, 0.7))
    return out


def world_lights(t: float) -> list[tuple]:
    return [("RED" if t < RED_UNTIL_S - 1e-9 else "GREEN", 11), ("GREEN", 12), ("GREEN", 999)]


class DuckScenario:
    """The AbstractScenario members the importer uses, over a straight ego log (database semantics:
    history / future queries return what the log holds)."""

    def __init__(self, dt=0.1, n_past=20, n_iter=150, n_future=80, map_api=None):
        self.dt, self.n_past, self.n_iter, self.total = dt, n_past, n_iter, n_past + n_iter + n_future
        self._map = map_api if map_api is not None else build_world()
        self.token, self.log_name, self.scenario_name, self.scenario_type = "duck01", "log-x", "s", "following_lane"

    @property
    def map_api(self):
        return self._map

    @property
    def database_interval(self):
        return self.dt

    def get_number_of_iterations(self):
        return self.n_iter

    def ego(self, k):
        return duck_ego(EGO_X0 + EGO_V * k * self.dt, 0.0, 0.0, EGO_V, t_us=int(round(1e6 * (1000.0 + k * self.dt))))

    def objects(self, k):
        t = k * self.dt
        return NS(tracked_objects=[duck_object(kind, tok, x, y, h, vx, vy, ln, w)
                                   for kind, tok, x, y, h, vx, vy, ln, w in world_agents(t, EGO_X0 + EGO_V * t)])

    def lights(self, k):
        return [NS(status=s, lane_connector_id=i, timestamp=0) for s, i in world_lights(k * self.dt)]

    def _indices(self, iteration, horizon, num_samples, future):
        step = max(1, int(round(horizon / num_samples / self.dt)))
        k0 = self.n_past + iteration
        ks = ([k0 + j * step for j in range(1, num_samples + 1)] if future
              else [k0 - j * step for j in range(num_samples, 0, -1)])
        return [k for k in ks if 0 <= k < self.total]

    def get_ego_state_at_iteration(self, i):
        return self.ego(self.n_past + i)

    def get_tracked_objects_at_iteration(self, i):
        return self.objects(self.n_past + i)

    def get_traffic_light_status_at_iteration(self, i):
        yield from self.lights(self.n_past + i)

    def get_ego_past_trajectory(self, iteration, time_horizon, num_samples=None):
        return (self.ego(k) for k in self._indices(iteration, time_horizon, num_samples, False))

    def get_ego_future_trajectory(self, iteration, time_horizon, num_samples=None):
        return (self.ego(k) for k in self._indices(iteration, time_horizon, num_samples, True))

    def get_past_tracked_objects(self, iteration, time_horizon, num_samples=None):
        return (self.objects(k) for k in self._indices(iteration, time_horizon, num_samples, False))

    def get_future_tracked_objects(self, iteration, time_horizon, num_samples=None):
        return (self.objects(k) for k in self._indices(iteration, time_horizon, num_samples, True))

    def get_past_traffic_light_status_history(self, iteration, time_horizon, num_samples=None):
        return (NS(traffic_lights=self.lights(k)) for k in self._indices(iteration, time_horizon, num_samples, False))

    def get_future_traffic_light_status_history(self, iteration, time_horizon, num_samples=None):
        return (NS(traffic_lights=self.lights(k)) for k in self._indices(iteration, time_horizon, num_samples, True))

    def get_route_roadblock_ids(self):
        return ["100", "200", "300"]

    def get_mission_goal(self):
        return NS(x=60.0, y=0.0, heading=0.0)


@pytest.fixture
def fake_nuplan_types(monkeypatch):
    """Where nuplan-devkit is absent, stand-ins for the two devkit types the converter imports."""
    if HAS_NUPLAN:
        return
    layer = enum.IntEnum("SemanticMapLayer", {n: i for i, n in enumerate(
        ("LANE", "INTERSECTION", "STOP_LINE", "CROSSWALK", "WALKWAYS", "CARPARK_AREA", "LANE_CONNECTOR",
         "ROADBLOCK", "ROADBLOCK_CONNECTOR"))})
    mods = {name: types.ModuleType(name) for name in (
        "nuplan", "nuplan.common", "nuplan.common.actor_state", "nuplan.common.actor_state.state_representation",
        "nuplan.common.maps", "nuplan.common.maps.maps_datatypes")}
    mods["nuplan.common.actor_state.state_representation"].Point2D = lambda x, y: NS(x=x, y=y)
    mods["nuplan.common.maps.maps_datatypes"].SemanticMapLayer = layer
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)


def check_world_scenario(sc, scenario, ego_x_at_start: float, source_dt: float):
    """What a converted world scenario must hold (shared by the duck and the devkit runs)."""
    t = sc.num_frames
    assert sc.token == f"nuplan-{scenario.token}" and sc.metadata["source"] == "nuplan"
    assert np.allclose(np.diff(sc.timestamps), 0.1) and sc.start_index == 20
    assert sc.metadata["resampled"] == (abs(source_dt - 0.1) > 1e-9)
    assert sc.metadata["future_frames_after_end"] == 80 and sc.end_index == t - 81
    # expert: rear axle, body-frame velocity
    assert sc.ego_states[sc.start_index, EgoIndex.X] == pytest.approx(ego_x_at_start, abs=1e-6)
    np.testing.assert_allclose(np.diff(sc.ego_states[:, EgoIndex.X]), EGO_V * 0.1, atol=1e-6)
    np.testing.assert_allclose(sc.ego_states[:, EgoIndex.VELOCITY_X], EGO_V, atol=1e-6)
    np.testing.assert_allclose(sc.ego_states[:, [EgoIndex.Y, EgoIndex.HEADING]], 0.0, atol=1e-9)
    # agents: the broken bicycle dropped, the ego's own box skipped
    assert sc.metadata["dropped_tracks"] == ["broken"]
    by_token = dict(zip(sc.metadata["agent_source_ids"], range(len(sc.agents.ids))))
    assert set(by_token) == {"lead", "cone", "ped"}
    lead, cone, ped = by_token["lead"], by_token["cone"], by_token["ped"]
    assert [sc.agents.types[i] for i in (lead, cone, ped)] == [AgentType.VEHICLE, AgentType.STATIC_OBJECT,
                                                               AgentType.PEDESTRIAN]
    f = sc.start_index + 10
    np.testing.assert_allclose(sc.agents.states[f, lead], [sc.ego_states[f, 0] + 20.0, 0, 0, EGO_V, 0], atol=1e-6)
    np.testing.assert_allclose(sc.agents.states[f, cone], [10.0, 6.0, 0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(sc.agents.sizes[[lead, cone, ped]], [[4.5, 2.0], [0.5, 0.5], [0.7, 0.7]])
    assert not sc.agents.valid[:49, ped].any() and sc.agents.valid[50:, ped].all()
    np.testing.assert_allclose(sc.agents.states[60, ped, :2], [24.0, -4.0], atol=1e-6)  # t = 6 s
    # map
    m = sc.map
    assert set(m.lanes) == {1, 2, 3, 4, 5, 11, 12}
    assert m.lanes[1].successors == (11,) and m.lanes[11].predecessors == (1,) and m.lanes[11].successors == (3,)
    assert m.lanes[1].left_neighbor == 2 and m.lanes[2].right_neighbor == 1 and m.lanes[1].right_neighbor is None
    assert m.lanes[1].left_boundary_type == BoundaryType.DASHED and m.lanes[1].right_boundary_type == BoundaryType.SOLID
    assert m.lanes[11].is_intersection and m.lanes[11].left_boundary_type == BoundaryType.VIRTUAL
    assert not m.lanes[1].is_intersection and m.lanes[5].turn == "straight"
    np.testing.assert_allclose(m.lanes[1].left_boundary[:, 1], 1.75, atol=1e-6)
    np.testing.assert_allclose(m.lanes[1].right_boundary[:, 1], -1.75, atol=1e-6)
    assert m.lanes[1].speed_limit == 15.0 and m.lanes[11].speed_limit == 15.0  # connector inherits
    assert np.isnan(m.lanes[5].speed_limit) and m.speed_limit(5) == pytest.approx(13.41)
    assert [a.kind for a in m.areas].count("crosswalk") == 1 and [a.kind for a in m.areas].count("intersection") == 1
    geom = m.drivable_geometry
    assert geom.contains(shapely.Point(-50, 0)) and geom.contains(shapely.Point(10, 4)) and geom.contains(
        shapely.Point(-30, 10))  # carpark
    assert not geom.contains(shapely.Point(0, 30))
    # lights and stop lines
    assert sc.traffic_lights.lane_ids.tolist() == [11, 12] and sc.metadata["lights_skipped"] > 0
    red_frames = np.nonzero(sc.traffic_lights.states[:, 0] == LightState.RED)[0]
    assert red_frames[0] == 0 and red_frames[-1] == int(round(RED_UNTIL_S / 0.1)) - 1
    assert (sc.traffic_lights.states[:, 1] == LightState.GREEN).all()
    assert len(m.stop_lines) == 1 and m.stop_lines[0].id == 900 and m.stop_lines[0].lane_ids == (11, 12)
    np.testing.assert_allclose(sorted(m.stop_lines[0].line[:, 1]), [-1.75, 5.25], atol=1e-6)
    assert sc.metadata["stop_lines_unmapped"] == {"STOP_SIGN": 1}
    # route: the route roadblocks' lanes the expert drives through
    assert sc.route.lane_ids[:3] == (1, 11, 3) and sc.metadata["route_lanes_from"] == "route_roadblocks"
    assert np.abs(sc.route.centerline[:, 1]).max() < 1e-6 and sc.route.project(np.array([0.0, 0.0]))[1] == 0.0
    scene = sc.scene_at(sc.start_index)
    assert scene.speed_limit == 15.0 and len(scene.agents.ids) == 2  # the pedestrian appears at t = 5 s


def test_duck_scenario_converts(fake_nuplan_types, tmp_path):
    scenario = DuckScenario()
    with pytest.warns(UserWarning, match="dropped track.*broken"):
        sc = scenario_from_nuplan(scenario)
    assert sc.num_frames == 250 and sc.num_iterations == 150 and sc.scenario_type == "following_lane"
    assert sc.metadata["steering"] == "logged" and sc.metadata["mission_goal"] == [60.0, 0.0, 0.0]
    check_world_scenario(sc, scenario, EGO_X0 + EGO_V * 2.0, 0.1)
    back = load_scenario(save_scenario(sc, tmp_path / "nuplan_duck"))
    np.testing.assert_allclose(back.ego_states, sc.ego_states)
    assert back.traffic_lights.lane_ids.tolist() == [11, 12] and back.route.lane_ids == sc.route.lane_ids


def test_duck_scenario_20hz_is_resampled(fake_nuplan_types):
    scenario = DuckScenario(dt=0.05, n_past=40, n_iter=301, n_future=160)
    with pytest.warns(UserWarning, match="dropped track"):
        sc = scenario_from_nuplan(scenario)
    assert sc.num_frames == 251 and sc.num_iterations == 151 and sc.metadata["source_dt"] == 0.05
    check_world_scenario(sc, scenario, EGO_X0 + EGO_V * 2.0, 0.05)


def test_short_past_takes_history_from_iterations(fake_nuplan_types):
    scenario = DuckScenario(n_past=5, n_iter=60, n_future=0)
    with pytest.warns(UserWarning):
        sc = scenario_from_nuplan(scenario)
    assert sc.start_index == 20 and sc.metadata["past_frames"] == 5
    assert sc.metadata["history_taken_from_iterations"] == 15 and sc.num_iterations == 60 - 15
    assert sc.metadata["future_frames_after_end"] == 0


def test_connector_fid_colliding_with_a_lane_fid(fake_nuplan_types):
    world = build_world()
    world.objects["LANE_CONNECTOR"][0].id = "2"  # connector 11 now shares lane 2's fid

    class Colliding(DuckScenario):
        def lights(self, k):
            return [NS(status=s, lane_connector_id=2 if i == 11 else i, timestamp=0)
                    for s, i in world_lights(k * self.dt)]

    with pytest.warns(UserWarning, match="dropped track"):
        sc = scenario_from_nuplan(Colliding(map_api=world))
    src = {int(k): v for k, v in sc.metadata["lane_source_ids"].items()}
    ours = {v: k for k, v in src.items()}
    assert sc.metadata["lane_ids_remapped"] and len(sc.map.lanes) == 7 and "c:2" in ours
    conn, lane1, lane2, lane3 = ours["c:2"], ours["1"], ours["2"], ours["3"]
    assert sc.map.lanes[lane1].successors == (conn,) and sc.map.lanes[conn].successors == (lane3,)
    assert sc.map.lanes[lane1].left_neighbor == lane2 and sc.map.lanes[conn].is_intersection
    red = sc.traffic_lights.states[0, sc.traffic_lights.lane_ids.tolist().index(conn)]
    assert red == LightState.RED and lane2 not in sc.traffic_lights.lane_ids.tolist()
    assert sc.route.lane_ids[:3] == (lane1, conn, lane3)


@pytest.mark.filterwarnings("ignore:dropped track")
def test_bad_input_names_token_and_field(fake_nuplan_types):
    class Broken(DuckScenario):
        def get_ego_state_at_iteration(self, i):
            if i == 3:
                raise KeyError("no ego_pose row")
            return super().get_ego_state_at_iteration(i)

    with pytest.raises(ScenarioImportError, match=r"nuplan scenario duck01: field 'get_ego_state_at_iteration\(3\)'"):
        scenario_from_nuplan(Broken())

    class NanEgo(DuckScenario):
        def ego(self, k):
            e = super().ego(k)
            if k == 30:
                e.dynamic_car_state.rear_axle_velocity_2d.x = float("nan")
            return e

    with pytest.raises(ScenarioImportError,
                       match=r"duck01: field 'ego state at source frame 30': non-finite velocity_x"):
        scenario_from_nuplan(NanEgo())
    with pytest.raises(ScenarioImportError, match=r"duck01: field 'map_api': no lanes"):
        scenario_from_nuplan(DuckScenario(map_api=WorldMap({})))


# ---- the devkit's own objects (skipped without nuplan-devkit) ------------------------------------

def devkit_world():
    """The same world with the devkit's abstract map classes as bases (instantiation proves every
    abstract member is implemented) and its mock map's AbstractMap implementation."""
    pytest.importorskip("nuplan")
    from nuplan.common.maps import abstract_map_objects as amo
    from nuplan.planning.scenario_builder.test.mock_abstract_scenario import (
        MockAbstractMap,
    )

    class Stubs:
        def index(self):
            return 0

        def is_left_of(self, other):
            raise NotImplementedError

        def is_right_of(self, other):
            raise NotImplementedError

        def get_width_left_right(self, point, include_outside=False):
            raise NotImplementedError

        def oriented_distance(self, point):
            raise NotImplementedError

        def parent(self):
            raise NotImplementedError

        @property
        def parallel_edges(self):
            raise NotImplementedError

        @property
        def turn_type(self):
            raise NotImplementedError  # as NuPlanLaneConnector

    class DevLane(LaneObj, Stubs, amo.Lane):
        pass

    class DevConnector(LaneObj, Stubs, amo.LaneConnector):
        @property
        def adjacent_edges(self):
            return None, None

    class DevPoly(PolyObj, amo.PolygonMapObject):
        pass

    class DevStop(PolyObj, amo.StopLine):
        def __init__(self, obj_id, polygon, stop_line_type):
            from nuplan.common.maps.maps_datatypes import StopLineType
            PolyObj.__init__(self, obj_id, polygon)
            self.stop_line_type = StopLineType[stop_line_type]

        @property
        def intersection_from(self):
            raise NotImplementedError

        @property
        def layer_type(self):
            return self.stop_line_type

        @property
        def parent(self):
            raise NotImplementedError

    class DevMap(WorldMap, MockAbstractMap):
        pass

    world = build_world({"lane": DevLane, "connector": DevConnector, "poly": DevPoly, "stop": DevStop,
                         "block": DevPoly})
    return DevMap(world.objects)


def devkit_scenario(time_step: float, n_past: int, n_iter: int, n_future: int):
    pytest.importorskip("nuplan")
    from nuplan.common.actor_state.agent import Agent
    from nuplan.common.actor_state.oriented_box import OrientedBox
    from nuplan.common.actor_state.scene_object import SceneObjectMetadata
    from nuplan.common.actor_state.state_representation import StateSE2, StateVector2D
    from nuplan.common.actor_state.static_object import StaticObject
    from nuplan.common.actor_state.tracked_objects import TrackedObjects
    from nuplan.common.actor_state.tracked_objects_types import TrackedObjectType
    from nuplan.common.maps.maps_datatypes import (
        TrafficLightStatusData,
        TrafficLightStatuses,
        TrafficLightStatusType,
    )
    from nuplan.planning.scenario_builder.test.mock_abstract_scenario import (
        MockAbstractScenario,
    )
    from nuplan.planning.simulation.observation.observation_type import DetectionsTracks

    world_map = devkit_world()

    class WorldScenario(MockAbstractScenario):
        def __init__(self):
            super().__init__(time_step=time_step, number_of_past_iterations=n_past,
                             number_of_future_iterations=n_iter + n_future - 1,
                             initial_velocity=StateVector2D(EGO_V, 0.0), initial_ego_state=StateSE2(EGO_X0, 0.0, 0.0),
                             number_of_detections=0)
            self._n_iter = n_iter
            self._tracked_objects = [DetectionsTracks(self._objects(k)) for k in range(len(self._ego_states))]

        def _objects(self, k):
            t, ego = k * time_step, self._ego_states[k]
            objs = []
            for kind, tok, x, y, h, vx, vy, ln, w in world_agents(t, ego.rear_axle.x):
                box = OrientedBox(StateSE2(x, y, h), ln, w, 1.5)
                meta = SceneObjectMetadata(timestamp_us=ego.time_us, token=f"{tok}-{k}", track_id=None, track_token=tok)
                kind_enum = TrackedObjectType[kind]
                objs.append(StaticObject(kind_enum, box, meta) if vx is None
                            else Agent(kind_enum, box, StateVector2D(vx, vy), meta))
            return TrackedObjects(objs)

        def _lights(self, k):
            return [TrafficLightStatusData(TrafficLightStatusType[s], i, self._ego_states[k].time_us)
                    for s, i in world_lights(k * time_step)]

        @property
        def map_api(self):
            return world_map

        def get_number_of_iterations(self):
            return self._n_iter

        def get_route_roadblock_ids(self):
            return ["100", "200", "300"]

        def get_traffic_light_status_at_iteration(self, iteration):
            yield from self._lights(self._current_iteration + iteration)

        def _window(self, iteration, time_horizon, num_samples, future):
            k0, step = self._current_iteration + iteration, max(1, int(round(time_horizon / num_samples / time_step)))
            ks = range(k0 + step, k0 + step * num_samples + 1, step) if future else range(
                k0 - step * num_samples, k0, step)
            assert all(0 <= k < len(self._ego_states) for k in ks), "horizon too long"  # as the mock does
            return ks

        def get_past_traffic_light_status_history(self, iteration, time_horizon, num_samples=None):
            for k in self._window(iteration, time_horizon, num_samples, False):
                yield TrafficLightStatuses(self._lights(k))

        def get_future_traffic_light_status_history(self, iteration, time_horizon, num_samples=None):
            for k in self._window(iteration, time_horizon, num_samples, True):
                yield TrafficLightStatuses(self._lights(k))

    return WorldScenario()


def test_devkit_mock_scenario_converts():
    scenario = devkit_scenario(0.1, 20, 150, 81)
    with pytest.warns(UserWarning, match="dropped track.*broken"):
        sc = scenario_from_nuplan(scenario)
    assert sc.num_frames == 250 and sc.num_iterations == 150
    ego0 = scenario.get_ego_state_at_iteration(0)
    row = sc.ego_states[sc.start_index]
    assert row[EgoIndex.X] == pytest.approx(ego0.rear_axle.x)
    assert row[EgoIndex.HEADING] == pytest.approx(ego0.rear_axle.heading)
    assert row[EgoIndex.VELOCITY_X] == pytest.approx(ego0.dynamic_car_state.rear_axle_velocity_2d.x)
    check_world_scenario(sc, scenario, ego0.rear_axle.x, 0.1)


def test_devkit_mock_scenario_20hz():
    scenario = devkit_scenario(0.05, 40, 301, 161)
    with pytest.warns(UserWarning, match="dropped track"):
        sc = scenario_from_nuplan(scenario)
    assert sc.metadata["resampled"] and sc.num_iterations == 151
    check_world_scenario(sc, scenario, scenario.get_ego_state_at_iteration(0).rear_axle.x, 0.05)


def test_devkit_plain_mock_has_no_map():
    pytest.importorskip("nuplan")
    from nuplan.planning.scenario_builder.test.mock_abstract_scenario import (
        MockAbstractScenario,
    )

    mock = MockAbstractScenario(time_step=0.1, number_of_past_iterations=20, number_of_future_iterations=40)
    with pytest.raises(ScenarioImportError, match=rf"nuplan scenario {mock.token}: field 'map_api': no lanes"):
        scenario_from_nuplan(mock)


def test_devkit_nuplan_scenarios_builder(tmp_path):
    pytest.importorskip("nuplan")
    try:
        import nuplan.planning.scenario_builder.nuplan_db.nuplan_scenario_builder  # noqa: F401
    except ImportError as exc:  # the builder needs more of the devkit's requirements than the mock does
        pytest.skip(f"nuplan scenario builder not importable here: {exc}")
    with pytest.raises(ScenarioImportError, match=r"nuplan database .*nothing.*Expected db load path"):
        nuplan_scenarios(tmp_path / "nothing", tmp_path / "maps")
    with pytest.raises(ScenarioImportError, match=r"unknown ScenarioFilter field\(s\) \['bogus'\]"):
        nuplan_scenarios(tmp_path, tmp_path, bogus=1)
    assert list(nuplan_scenarios(tmp_path, tmp_path / "maps")) == []  # a folder without logs: nothing


def test_nuplan_from_paths_and_cli_name_what_is_wrong(tmp_path, capsys):
    from align2act.cli import main
    from align2act.importers import ScenarioImportError, nuplan_from_paths
    with pytest.raises(ScenarioImportError, match="maps folder is required"):
        nuplan_from_paths([tmp_path], None)
    with pytest.raises(ScenarioImportError, match="not found: .*nope"):
        nuplan_from_paths([tmp_path / "nope"], tmp_path)
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(ScenarioImportError, match="one data folder or .db files"):
        nuplan_from_paths([tmp_path / "a.txt"], tmp_path)
    rc = main(["scenarios", "import", "--source", "nuplan", str(tmp_path / "nope"), "--nuplan-map-root",
               str(tmp_path), "--out", str(tmp_path / "out")])
    assert rc == 2 and "not found" in capsys.readouterr().err
    if importlib.util.find_spec("nuplan") is None:
        with pytest.raises(ScenarioImportError, match="not on PyPI"):
            nuplan_from_paths([tmp_path], tmp_path)
