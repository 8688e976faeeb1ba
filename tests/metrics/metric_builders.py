"""Small hand-built maps, scenarios and histories for the metric tests (contract dataclasses only)."""

from __future__ import annotations

import numpy as np

from align2act.map import Lane, MapData
from align2act.planning import Plan
from align2act.scenario import AgentTracks, LightTimeline, Scenario
from align2act.scene import Route, ego_state_array_from_poses
from align2act.sim.history import SimulationHistory
from align2act.types import AgentType

DT = 0.1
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
