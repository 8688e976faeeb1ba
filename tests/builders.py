"""Builders of the tests: small scenarios, maps, histories and shield inputs made in code.

One module for every test folder (import as `from tests.builders import ...`), in sections:
- closed-loop scenarios for the simulator and planners (`straight_lane`, `make_scenario`, ...);
- maps, scenarios and histories for the metrics (`straight_map`, `scenario`, `history`, ...);
- synthetic scenarios for the LLM prompt, labels and model (`synthetic_scenario`);
- the shield's own contracts (`H`, `straight`, `one_agent`, `road_map`, `red_light`).
"""

from __future__ import annotations

import numpy as np
import shapely

from align2act.map import Lane, MapData, StopLine
from align2act.planning import Plan
from align2act.scenario import AgentTracks, LightTimeline, Scenario
from align2act.scene import Agents, EgoState, Route, Scene, TrafficLights, ego_state_array_from_poses
from align2act.sim.history import SimulationHistory
from align2act.types import AgentType, BoundaryType, LightState
from shield import AgentPredictions, LaneBoundary, Map, RouteCenterline
from shield import LightState as ShieldLightState
from shield import TrafficLights as ShieldTrafficLights

DT = 0.1  # s, the scenarios' frame step

# ------------------------------------------------------------------------------ closed-loop scenarios

START = 20
HALF_W = 1.75


def straight_lane(lane_id: int, x0: float, x1: float, y: float = 0.0, speed_limit: float = 15.0, **kw) -> Lane:
    x = np.linspace(x0, x1, max(2, int((x1 - x0) / 5.0) + 1))
    c = np.column_stack([x, np.full_like(x, y)])
    return Lane(lane_id, c, c + [0, HALF_W], c - [0, HALF_W], speed_limit=speed_limit, **kw)


def arc_lane(lane_id: int, radius: float, angle: float, speed_limit: float = 15.0) -> Lane:
    """A left-turning arc from the origin heading +x."""
    a = np.linspace(0.0, angle, 60)
    c = np.column_stack([radius * np.sin(a), radius * (1 - np.cos(a))])
    n = np.column_stack([-np.sin(a), np.cos(a)])
    return Lane(lane_id, c, c + HALF_W * n, c - HALF_W * n, speed_limit=speed_limit, turn="left")


def ego_log_from_speeds(x0: float, speeds: np.ndarray, y: float = 0.0) -> np.ndarray:
    """Expert states (T, 11) driving along +x with the given per-frame speeds."""
    x = x0 + np.concatenate([[0.0], np.cumsum(speeds[:-1] * DT)])
    poses = np.column_stack([x, np.full_like(x, y), np.zeros_like(x)])
    return ego_state_array_from_poses(poses, DT)


def make_scenario(lanes: list[Lane], ego_states: np.ndarray, route_ids: tuple[int, ...],
                  agents: list[dict] | None = None, stop_lines: list[StopLine] | None = None,
                  lights: dict[int, np.ndarray] | None = None, num_iterations: int = 100,
                  token: str = "test") -> Scenario:
    """agents: dicts with `type`, `size` (2,), `states` (T, 5), optional `valid` (T,)."""
    t = len(ego_states)
    map_ = MapData({l.id: l for l in lanes}, stop_lines=stop_lines or [])
    agents = agents or []
    ids = np.arange(1, len(agents) + 1)
    if agents:
        states = np.stack([a["states"] for a in agents], axis=1)
        valid = np.stack([a.get("valid", np.ones(t, bool)) for a in agents], axis=1)
        tracks = AgentTracks(ids, [a.get("type", AgentType.VEHICLE) for a in agents],
                             np.array([a.get("size", (4.6, 1.9)) for a in agents], float), states, valid)
    else:
        tracks = AgentTracks.empty(t)
    lights = lights or {}
    timeline = LightTimeline(np.array(list(lights), np.int64),
                             np.stack([lights[k] for k in lights], axis=1) if lights else np.zeros((t, 0), np.int64))
    centre = np.concatenate([map_.lanes[i].centerline if k == 0 else map_.lanes[i].centerline[1:]
                             for k, i in enumerate(route_ids)])
    route = Route(route_ids, centre)
    return Scenario(token, "test", map_, DT * np.arange(t), ego_states, tracks, timeline, route,
                    START, num_iterations)


def constant_track(x0: float, v: float, t: int, y: float = 0.0, heading: float = 0.0) -> np.ndarray:
    k = np.arange(t) * DT
    return np.column_stack([x0 + v * np.cos(heading) * k, y + v * np.sin(heading) * k, np.full(t, heading),
                            np.full(t, v * np.cos(heading)), np.full(t, v * np.sin(heading))])


def straight_lead_scenario(ego_speed: float = 10.0, lead_gap: float = 30.0, lead_speed: float = 0.0,
                           num_iterations: int = 150) -> Scenario:
    """One straight lane; the ego at x = 0 (at the start frame) and a lead car `lead_gap` m ahead."""
    t = START + num_iterations + 90
    speeds = np.full(t, ego_speed)
    ego = ego_log_from_speeds(-ego_speed * START * DT, speeds)
    lead = constant_track(lead_gap - lead_speed * START * DT, lead_speed, t)
    return make_scenario([straight_lane(1, -100.0, 600.0)], ego, (1,),
                         agents=[{"states": lead}], num_iterations=num_iterations, token="straight_lead")


def red_light_scenario(ego_speed: float = 10.0, stop_x: float = 40.0, num_iterations: int = 150) -> Scenario:
    """Approach lane to x = stop_x, a light-controlled connector, an exit lane; the light stays red.
    The expert brakes to stand 2 m before the stop line."""
    t = START + num_iterations + 90
    # Expert: constant speed, then a constant deceleration to stop at stop_x - 2 (front bumper ~ +3.9 m).
    stop_at = stop_x - 2.0 - 3.9
    speeds = np.zeros(t)
    x, v = -ego_speed * START * DT, ego_speed
    decel = ego_speed**2 / (2 * 30.0)
    for k in range(t):
        speeds[k] = v
        if stop_at - x <= v * v / (2 * decel) + 0.5:
            v = max(v - decel * DT, 0.0)
        x += v * DT
    ego = ego_log_from_speeds(-ego_speed * START * DT, speeds)
    lanes = [straight_lane(1, -100.0, stop_x), straight_lane(2, stop_x, stop_x + 20.0, is_intersection=True),
             straight_lane(3, stop_x + 20.0, 400.0)]
    lanes = [Lane(l.id, l.centerline, l.left_boundary, l.right_boundary, l.speed_limit,
                  predecessors=(() if l.id == 1 else (l.id - 1,)), successors=(() if l.id == 3 else (l.id + 1,)),
                  is_intersection=l.is_intersection) for l in lanes]
    sl = StopLine(1, [[stop_x, -HALF_W], [stop_x, HALF_W]], lane_ids=(2,))
    lights = {2: np.full(t, int(LightState.RED))}
    return make_scenario(lanes, ego, (1, 2, 3), stop_lines=[sl], lights=lights, num_iterations=num_iterations,
                         token="red_light")


def turn_lane(lane_id: int, start: tuple[float, float], radius: float, angle: float, turn: str = "left",
              speed_limit: float = 10.0) -> Lane:
    """A circular connector from `start` heading +x, turning by `angle` rad to the left (`turn` "left" or
    "u_turn") or to the right ("right")."""
    sign = -1.0 if turn == "right" else 1.0
    a = np.linspace(0.0, angle, 40)
    c = np.column_stack([start[0] + radius * np.sin(a), start[1] + sign * radius * (1 - np.cos(a))])
    n = np.column_stack([-sign * np.sin(a), np.cos(a)])  # left of the travel direction
    return Lane(lane_id, c, c + HALF_W * n, c - HALF_W * n, speed_limit=speed_limit, turn=turn)


def route_scene(lanes: list[Lane], route_ids: tuple[int, ...], x: float = 0.0, y: float = 0.0,
                speed: float = 8.0) -> Scene:
    """A planner Scene: the ego at (x, y) heading +x at `speed`, standing history, no agents or lights;
    the route centerline runs through `route_ids` in order."""
    map_ = MapData({lane.id: lane for lane in lanes})
    centre = np.concatenate([map_.lanes[i].centerline if k == 0 else map_.lanes[i].centerline[1:]
                             for k, i in enumerate(route_ids)])
    ego = EgoState.from_values(x, y, 0.0, speed=speed)
    hist = np.repeat(ego.state[None], 21, axis=0)
    return Scene(ego, hist, -DT * np.arange(20, -1, -1), Agents.empty(), map_, TrafficLights.empty(),
                 Route(route_ids, centre), speed_limit=10.0)

# ------------------------------------------------------------------------- metric maps and histories

LANE_WIDTH = 3.5
X0, X1 = -100.0, 400.0


def straight_map(speed_limit: float = 15.0, two_lanes: bool = True, drivable=None) -> MapData:
    """Lane 1 along +x centred on y = 0; lane 2 its left neighbour centred on y = 3.5."""
    x = np.linspace(X0, X1, 51)

    def lane(i, y, left=None, right=None):
        c = np.column_stack([x, np.full_like(x, y)])
        return Lane(i, c, c + [0, LANE_WIDTH / 2], c - [0, LANE_WIDTH / 2], speed_limit=speed_limit,
                    left_neighbor=left, right_neighbor=right)

    lanes = {1: lane(1, 0.0, left=2 if two_lanes else None)}
    if two_lanes:
        lanes[2] = lane(2, LANE_WIDTH, right=1)
    return MapData(lanes=lanes, drivable_area=drivable or [])


def poses_along_x(xs: np.ndarray, y: float = 0.0, heading: float = 0.0) -> np.ndarray:
    return np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, heading)])


def scenario(map_data: MapData, expert_poses: np.ndarray, num_iterations: int, start_index: int = 20,
             agents: AgentTracks | None = None, token: str = "test", scenario_type: str = "test_type") -> Scenario:
    """A scenario whose logged ego follows `expert_poses (T, 3)` (rear axle)."""
    t = len(expert_poses)
    route = Route(lane_ids=(1,), centerline=np.column_stack([np.linspace(X0, X1, 51), np.zeros(51)]))
    return Scenario(token=token, scenario_type=scenario_type, map=map_data, timestamps=np.arange(t) * DT,
                    ego_states=ego_state_array_from_poses(expert_poses, DT),
                    agents=agents or AgentTracks.empty(t), traffic_lights=LightTimeline(np.zeros(0), np.zeros((t, 0))),
                    route=route, start_index=start_index, num_iterations=num_iterations)


def history(scn: Scenario, ego_poses: np.ndarray, mode: str = "nonreactive", agents: dict | None = None,
            ego_states: np.ndarray | None = None, plans=None, planner: str = "test") -> SimulationHistory:
    """A history whose ego drives `ego_poses (S, 3)`; agents default to the scenario's log replay."""
    s = len(ego_poses)
    ego = ego_state_array_from_poses(ego_poses, DT) if ego_states is None else ego_states
    lo = scn.start_index
    a = scn.agents
    agents = agents or dict(ids=a.ids, types=a.types, sizes=a.sizes, states=a.states[lo:lo + s],
                            valid=a.valid[lo:lo + s])
    return SimulationHistory(
        scenario_token=scn.token, scenario_type=scn.scenario_type, planner_name=planner, mode=mode,
        times=np.arange(s) * DT, ego_states=ego, agent_ids=np.asarray(agents["ids"]),
        agent_types=np.asarray(agents["types"]), agent_sizes=np.asarray(agents["sizes"], dtype=float).reshape(-1, 2),
        agent_states=np.asarray(agents["states"], dtype=float), agent_valid=np.asarray(agents["valid"], bool),
        light_lane_ids=np.zeros(0, np.int64), light_states=np.zeros((s, 0), np.int64),
        plans=plans if plans is not None else [], planner_runtimes_s=np.zeros(max(s - 1, 0)))


def single_agent(states: np.ndarray, agent_type=AgentType.VEHICLE, size=(4.5, 2.0), agent_id: int = 7) -> dict:
    """History agent arrays for one track `states (S, 5)`, valid throughout."""
    states = np.asarray(states, dtype=float)
    return dict(ids=np.array([agent_id]), types=np.array([int(agent_type)]), sizes=np.array([size], dtype=float),
                states=states[:, None, :], valid=np.ones((len(states), 1), bool))


def expert_plans(scn: Scenario, num_plans: int, horizon_s: float = 8.0, offset=(0.0, 0.0)) -> list[Plan]:
    """Plans that replay the logged expert from each iteration (shifted by `offset` m)."""
    n = int(round(horizon_s / DT)) + 1
    plans = []
    for k in range(num_plans):
        f = scn.start_index + k
        poses = scn.ego_states[f:f + n, :3].copy()
        poses[:, :2] += offset
        plans.append(Plan(times=np.arange(len(poses)) * DT, poses=poses))
    return plans


# ------------------------------------------------------------------------- LLM synthetic scenarios

def _synthetic_lane(lane_id, y, left=None, right=None, **kw):
    x = np.linspace(-100, 400, 51)
    c = np.column_stack([x, np.full_like(x, y)])
    return Lane(lane_id, c, c + [0, 1.75], c - [0, 1.75], speed_limit=13.4, left_neighbor=left,
                right_neighbor=right, left_boundary_type=BoundaryType.DASHED,
                right_boundary_type=BoundaryType.ROAD_EDGE if y == 0 else BoundaryType.DASHED, **kw)


def synthetic_scenario(kind: str = "stop_red", frames: int = 200, seed: int = 0) -> Scenario:
    """kind: 'stop_red' (expert brakes for a red light with a lead car), 'cruise' (free road),
    'lane_change' (expert moves to the left lane)."""
    rng = np.random.default_rng(seed)
    lanes = {1: _synthetic_lane(1, 0.0, left=2), 2: _synthetic_lane(2, 3.5, right=1)}
    stop = StopLine(10, np.array([[80.0, -1.75], [80.0, 1.75]]), (1,))
    mp = MapData(lanes, [stop])
    t = np.arange(frames) * 0.1
    v0 = 8.0 + rng.uniform(-0.5, 0.5)
    if kind == "stop_red":
        # brake so that the front bumper stops ~2 m before the line
        x_stop = 80.0 - 4.049 - 2.0
        x0 = 10.0
        decel = v0**2 / (2 * (x_stop - x0 - v0 * 2.0))
        x, v = np.empty(frames), np.empty(frames)
        xi, vi = x0 - v0 * 2.0, v0
        for i in range(frames):
            x[i], v[i] = xi, vi
            a = -decel if t[i] > 4.0 else 0.0
            vi = max(0.0, vi + a * 0.1)
            xi += vi * 0.1
        y = np.zeros(frames)
        lights = np.full((frames, 1), LightState.RED)
    elif kind == "lane_change":
        x = v0 * t
        y = 3.5 / (1 + np.exp(-(t - 6.0) * 1.5))
        lights = np.full((frames, 1), LightState.GREEN)
    else:
        x = v0 * t + 0.3 * t**2 / 2
        y = np.zeros(frames)
        lights = np.full((frames, 1), LightState.GREEN)
    h = np.arctan2(np.gradient(y), np.gradient(x))
    ego = ego_state_array_from_poses(np.column_stack([x, y, h]), 0.1)
    # agents: a lead car in lane 1, a car in lane 2, a parked object
    n = 3
    states = np.zeros((frames, n, 5))
    lead_v = 5.0
    states[:, 0, 0] = x[0] + 22.0 + lead_v * t
    states[:, 0, 3] = lead_v
    if kind == "stop_red":
        states[:, 0, 0] = np.minimum(states[:, 0, 0], 80 - 3.0)
        states[:, 0, 3] = np.where(states[:, 0, 0] < 77, lead_v, 0.0)
    states[:, 1, :2] = np.column_stack([x[0] - 10 + 9.0 * t, np.full(frames, 3.5)])
    states[:, 1, 3] = 9.0
    states[:, 2, :2] = [60.0, -4.0]
    tracks = AgentTracks(np.array([101, 102, 103]), [AgentType.VEHICLE, AgentType.VEHICLE, AgentType.STATIC_OBJECT],
                         np.array([[4.8, 2.0], [4.5, 1.9], [1.0, 1.0]]), states, np.ones((frames, n), bool))
    route_lanes = (2,) if kind == "lane_change" else (1,)
    route = Route(route_lanes, lanes[route_lanes[0]].centerline)
    return Scenario(f"synthetic-{kind}-{seed}", {"stop_red": "stopping_with_lead", "cruise": "high_magnitude_speed",
                                                "lane_change": "changing_lane"}[kind],
                    mp, t, ego, tracks, LightTimeline(np.array([1]), lights), route, start_index=20,
                    num_iterations=100)


# ----------------------------------------------------------------------------- shield contracts

H = 0.1 * np.arange(1, 81)


def straight(v=10.0, n=16, dt=0.5, y=0.0):
    t = dt * np.arange(1, n + 1)
    return t, np.stack([v * t, np.full(n, y), np.zeros(n)], axis=1)


def one_agent(x, y=0.0, vx=0.0, size=(4.5, 2.0), typ=0, heading=0.0):
    boxes = np.zeros((1, H.size, 3))
    boxes[0, :, 0] = x + vx * H
    boxes[0, :, 1] = y
    boxes[0, :, 2] = heading
    return AgentPredictions(np.array([7]), np.array([typ]), np.array([size], float), boxes, H)


def ego_spec(x=0.0, v=10.0, y=0.0):
    """The shield's ego at (x, y) heading +x at v."""
    from shield import EgoSpec

    return EgoSpec(np.array([x, y, 0.0]), v, 0.0)


def moving_agents(rows):
    """The shield's agent predictions, t = 0 first, then H: rows (x, y, heading, vx, type, (length, width)),
    each at constant velocity vx along +x; ids 1, 2, ..."""
    times = np.concatenate([[0.0], H])
    boxes = np.zeros((len(rows), times.size, 3))
    for i, (x, y, h, vx, _, _) in enumerate(rows):
        boxes[i, :, 0] = x + vx * times
        boxes[i, :, 1] = y
        boxes[i, :, 2] = h
    return AgentPredictions(np.arange(1, len(rows) + 1), np.array([r[4] for r in rows]),
                            np.array([r[5] for r in rows], float), boxes, times)


def road_map(limit=13.0):
    cl = np.stack([np.linspace(-50, 250, 301), np.zeros(301)], axis=1)
    bnds = [LaneBoundary(cl + [0, 1.75], True), LaneBoundary(cl - [0, 1.75], True),
            LaneBoundary(cl + [0, 5.25], False), LaneBoundary(cl - [0, 1.75 + 0.0 + 3.5], False)]
    return Map(RouteCenterline(cl, np.full(301, limit)), bnds, shapely.box(-50, -5.25, 250, 5.25))


def red_light(x=60.0, states=None):
    st = np.full((1, H.size), ShieldLightState.RED) if states is None else np.asarray(states)[None]
    return ShieldTrafficLights(np.array([[[x, -1.75], [x, 1.75]]]), st, H, np.array([True]))


# -- scenario archives (.a2a.npz) taken apart, for tests that hand-edit them ------------------------------


def archive_members(path) -> dict[str, bytes]:
    """Every member of a zip archive by name."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def npy_bytes(arr: np.ndarray) -> bytes:
    """`arr` as the bytes of a .npy member (no pickles)."""
    import io

    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=False)
    return buf.getvalue()


def rules_and_no_llm_runs(sc, mode: str = "nonreactive"):
    """(sc, {"rules": history, "no_llm": history}): the centre-line baseline and the pipeline without the LLM,
    each simulated on `sc` (the comparison the long-tail pipeline tests make)."""
    import align2act.pipeline  # noqa: F401  (registers the planners)
    from align2act.pipeline import Align2ActPlanner
    from align2act.sim.planners import get_planner
    from align2act.sim.simulator import simulate

    return sc, {name: simulate(sc, planner, mode=mode) for name, planner in
                (("rules", get_planner("rules")), ("no_llm", Align2ActPlanner("no_llm")))}
