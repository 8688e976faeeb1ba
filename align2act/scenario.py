"""A scenario: map + logged ego (the expert) + logged agent tracks + light states over time at 0.1 s."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .map import MapData
from .scene import Agents, EgoState, Predictor, Route, Scene, TrafficLights, predict
from .types import AGENT_STATE_DIM, EGO_STATE_DIM, AgentType
from .validation import (
    as_array,
    as_count,
    as_positive_number,
    check_increasing,
    check_positive,
    check_vehicle,
    finite_mask_error,
    light_arrays,
)
from .vehicle import PACIFICA, VehicleParameters

DT = 0.1
HISTORY_S = 2.0


@dataclass
class AgentTracks:
    """Logged agents over the scenario's frames.

    ids: (N,); types: (N,) AgentType; sizes: (N, 2) [length, width];
    states: (T, N, 5) AgentIndex (box centre, global velocity); valid: (T, N) bool.
    """

    ids: np.ndarray
    types: np.ndarray
    sizes: np.ndarray
    states: np.ndarray
    valid: np.ndarray

    def __post_init__(self) -> None:
        self.ids = as_array("agents.ids", self.ids, (None,), dtype=np.int64)
        n = len(self.ids)
        if len(np.unique(self.ids)) != n:
            raise ValueError("agents.ids: duplicate track ids")
        types = list(self.types) if isinstance(self.types, (list, tuple)) else list(np.asarray(self.types).reshape(-1))
        if len(types) != n:
            raise ValueError(f"agents.types: expected {n} entries, got {len(types)}")
        self.types = np.array([AgentType.parse(t, f"agents.types[{i}]") for i, t in enumerate(types)], dtype=np.int64)
        self.sizes = as_array("agents.sizes", self.sizes, (n, 2))
        check_positive("agents.sizes", self.sizes)
        self.states = as_array("agents.states", self.states, (None, n, AGENT_STATE_DIM), finite=False)
        self.valid = as_array("agents.valid", self.valid, (self.states.shape[0], n), dtype=bool)
        finite_mask_error("agents.states", self.states, self.valid)

    @classmethod
    def empty(cls, num_frames: int) -> AgentTracks:
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                   np.zeros((num_frames, 0, AGENT_STATE_DIM)), np.zeros((num_frames, 0), bool))


@dataclass
class LightTimeline:
    """Traffic-light state per controlled lane over the frames: lane_ids (L,), states (T, L) LightState."""

    lane_ids: np.ndarray
    states: np.ndarray

    def __post_init__(self) -> None:
        self.lane_ids, self.states = light_arrays(self.lane_ids, self.states, per_frame=True)

    def at(self, frame: int) -> TrafficLights:
        return TrafficLights(self.lane_ids, self.states[frame])


@dataclass
class Scenario:
    """A logged scenario at `dt` = 0.1 s.

    Frames `0 .. T-1` at `timestamps (T,)`; the simulation starts at frame `start_index` (>= 20 frames,
    2 s, of history) and runs `num_iterations` frames; frames after that are the log's future, used by the
    open-loop metrics. `ego_states (T, 11)` is the expert (EgoIndex, rear axle).
    """

    token: str
    scenario_type: str
    map: MapData
    timestamps: np.ndarray
    ego_states: np.ndarray
    agents: AgentTracks
    traffic_lights: LightTimeline
    route: Route
    start_index: int
    num_iterations: int
    dt: float = DT
    vehicle: VehicleParameters = field(default_factory=lambda: PACIFICA)
    ego_valid: np.ndarray | None = None  # (T,) False where a real log has no expert ego (CommonRoad)
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_vehicle(self.vehicle, "scenario.vehicle")
        self.dt = as_positive_number("scenario.dt", self.dt)
        self.start_index = as_count("scenario.start_index", self.start_index)
        self.num_iterations = as_count("scenario.num_iterations", self.num_iterations)
        self.timestamps = as_array("scenario.timestamps", self.timestamps, (None,))
        check_increasing("scenario.timestamps", self.timestamps)
        t = len(self.timestamps)
        steps = np.diff(self.timestamps)
        if t > 1 and not np.allclose(steps, self.dt, atol=1e-6):
            i = int(np.argmax(~np.isclose(steps, self.dt, atol=1e-6)))
            raise ValueError(f"scenario.timestamps: frames must be {self.dt} s apart; step {i} is {steps[i]!r} s")
        self.ego_valid = np.ones(t, bool) if self.ego_valid is None else as_array(
            "scenario.ego_valid", self.ego_valid, (t,), dtype=bool)
        self.ego_states = as_array("scenario.ego_states", self.ego_states, (t, EGO_STATE_DIM), finite=False)
        finite_mask_error("scenario.ego_states", self.ego_states, self.ego_valid)
        if not 0 <= self.start_index < t:
            raise ValueError(f"scenario.start_index: {self.start_index} outside 0..{t - 1}")
        if not self.ego_valid[self.start_index]:
            raise ValueError(f"scenario.ego_valid: the ego must be known at start_index {self.start_index}")
        if self.agents.states.shape[0] != t:
            raise ValueError(f"agents.states: {self.agents.states.shape[0]} frames, scenario has {t}")
        if self.traffic_lights.states.shape[0] != t:
            raise ValueError(f"traffic_lights.states: {self.traffic_lights.states.shape[0]} frames, scenario has {t}")
        for lane_id in self.traffic_lights.lane_ids:
            if int(lane_id) not in self.map.lanes:
                raise ValueError(f"traffic_lights.lane_ids: unknown lane id {int(lane_id)}")
        for lane_id in self.route.lane_ids:
            if lane_id not in self.map.lanes:
                raise ValueError(f"route.lane_ids: unknown lane id {lane_id}")
        if self.num_iterations < 2 or self.start_index + self.num_iterations > t:
            raise ValueError(f"scenario.num_iterations: {self.num_iterations} frames from {self.start_index} "
                             f"exceed the log's {t} frames")

    @property
    def num_frames(self) -> int:
        return len(self.timestamps)

    @property
    def history_frames(self) -> int:
        return int(round(HISTORY_S / self.dt))

    @property
    def end_index(self) -> int:
        """Index of the last simulated frame."""
        return self.start_index + self.num_iterations - 1

    @property
    def duration_s(self) -> float:
        return (self.num_iterations - 1) * self.dt

    def expert_states(self) -> np.ndarray:
        """The expert ego over the simulated frames `(num_iterations, 11)`."""
        return self.ego_states[self.start_index: self.end_index + 1]

    def logs_expert(self, lo: int | None = None, hi: int | None = None) -> bool:
        """Whether the scenario logs the expert ego at frames lo .. hi-1 (default: the simulated frames); a
        CommonRoad planning problem does not (metadata `expert: False`)."""
        lo = self.start_index if lo is None else lo
        hi = self.end_index + 1 if hi is None else hi
        return self.metadata.get("expert", True) is not False and bool(np.all(self.ego_valid[lo:hi]))

    def speed_limit_at(self, pose: np.ndarray) -> float:
        """Speed limit of the route lane nearest the pose (map default where unknown)."""
        lanes = [i for i in self.map.lanes_containing(pose[:2]) if i in self.route.lane_ids]
        candidates = lanes or self.map.lanes_containing(pose[:2])
        if not candidates:
            return self.map.default_speed_limit
        limits = [self.map.speed_limit(i) for i in candidates]
        return float(max(limits))

    def agents_at(self, frame: int, reference: np.ndarray, max_agents: int = 32,
                  history_frames: int | None = None, agent_states: np.ndarray | None = None,
                  agent_valid: np.ndarray | None = None) -> Agents:
        """The valid agents at a frame, nearest to `reference (2,)` first, at most `max_agents`.

        `agent_states (N, 5)` / `agent_valid (N,)` override the log (reactive agents)."""
        hist = self.history_frames if history_frames is None else history_frames
        states = self.agents.states[frame] if agent_states is None else agent_states
        valid = self.agents.valid[frame] if agent_valid is None else agent_valid
        idx = np.nonzero(valid)[0]
        if len(idx) == 0:
            return Agents.empty()
        d = np.linalg.norm(states[idx, :2] - reference[:2], axis=1)
        idx = idx[np.argsort(d, kind="stable")][:max_agents]
        lo = max(0, frame - hist)
        hist_states = np.transpose(self.agents.states[lo: frame + 1, idx], (1, 0, 2)).copy()
        hist_valid = self.agents.valid[lo: frame + 1, idx].T.copy()
        hist_states[:, -1] = states[idx]
        hist_valid[:, -1] = True
        hist_times = (np.arange(lo, frame + 1) - frame) * self.dt
        return Agents(self.agents.ids[idx], self.agents.types[idx], self.agents.sizes[idx], states[idx],
                      np.where(hist_valid[..., None], hist_states, 0.0), hist_times, hist_valid)

    def scene_at(self, frame: int, ego_state: np.ndarray | None = None, ego_history: np.ndarray | None = None,
                 agent_states: np.ndarray | None = None, agent_valid: np.ndarray | None = None,
                 predictor: Predictor | None = None, max_agents: int = 32) -> Scene:
        """Build the planner's Scene at a frame: the log's ego unless `ego_state (11,)` and
        `ego_history (H, 11)` (oldest first, ending with the current state) come from a simulation."""
        if ego_state is None:
            lo = max(0, frame - self.history_frames)
            ego_history = self.ego_states[lo: frame + 1]
            ego_state = self.ego_states[frame]
        elif ego_history is None:
            ego_history = ego_state[None]
        h = len(ego_history)
        history_times = (np.arange(h) - (h - 1)) * self.dt
        agents = self.agents_at(frame, ego_state[:2], max_agents, agent_states=agent_states, agent_valid=agent_valid)
        agents = predict(agents, predictor)
        time_s = (frame - self.start_index) * self.dt
        return Scene(
            ego=EgoState(ego_state, time_s), ego_history=ego_history, history_times=history_times,
            agents=agents, map=self.map, traffic_lights=self.traffic_lights.at(frame), route=self.route,
            speed_limit=self.speed_limit_at(ego_state[:3]), iteration=frame - self.start_index, time_s=time_s,
            vehicle=self.vehicle, scenario_token=self.token, scenario_type=self.scenario_type)
