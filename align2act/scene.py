"""The Scene: what a planner sees at one simulation step. The contract between every stage.

Everything here is in the **global (map) frame**; `align2act.frames` converts to the ego frame
(origin at the rear axle, x forward, y left) where a stage needs it (prompt, shield).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Protocol

import numpy as np

from .core.polyline import polyline_arclength, polyline_headings, project_to_polyline
from .frames import wrap_angle
from .map import MapData
from .types import AGENT_STATE_DIM, EGO_STATE_DIM, AgentIndex, AgentType, EgoIndex, LightState
from .validation import as_array, check_increasing, check_positive, finite_mask_error, light_arrays
from .vehicle import PACIFICA, VehicleParameters

if TYPE_CHECKING:
    from .route_maneuver import RouteManeuver


@dataclass
class EgoState:
    """The ego at one instant: `state (11,)` with columns `EgoIndex` (rear axle, body-frame velocity)."""

    state: np.ndarray
    time: float = 0.0

    def __post_init__(self) -> None:
        self.state = as_array("ego.state", self.state, (EGO_STATE_DIM,))

    @classmethod
    def from_values(cls, x: float, y: float, heading: float, speed: float = 0.0, acceleration: float = 0.0,
                    steering: float = 0.0, yaw_rate: float = 0.0, time: float = 0.0) -> EgoState:
        s = np.zeros(EGO_STATE_DIM)
        s[[EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING]] = x, y, heading
        s[EgoIndex.VELOCITY_X] = speed
        s[EgoIndex.ACCELERATION_X] = acceleration
        s[EgoIndex.STEERING_ANGLE] = steering
        s[EgoIndex.ANGULAR_VELOCITY] = yaw_rate
        return cls(s, time)

    @property
    def pose(self) -> np.ndarray:
        return self.state[: EgoIndex.HEADING + 1]

    @property
    def speed(self) -> float:
        return float(np.hypot(self.state[EgoIndex.VELOCITY_X], self.state[EgoIndex.VELOCITY_Y]))

    @property
    def acceleration(self) -> float:
        return float(self.state[EgoIndex.ACCELERATION_X])

    @property
    def steering(self) -> float:
        return float(self.state[EgoIndex.STEERING_ANGLE])


@dataclass
class Agents:
    """The other road users at one instant, nearest first.

    ids: (N,) int; types: (N,) AgentType values; sizes: (N, 2) [length, width];
    states: (N, 5) `AgentIndex` (box centre pose, global velocity);
    history: (N, H, 5) at `history_times (H,)` (s, <= 0, increasing) with `history_valid (N, H)`;
    predictions: (N, P, 3) box centre poses at `prediction_times (P,)` (s, > 0) with `prediction_valid (N, P)`.
    """

    ids: np.ndarray
    types: np.ndarray
    sizes: np.ndarray
    states: np.ndarray
    history: np.ndarray | None = None
    history_times: np.ndarray | None = None
    history_valid: np.ndarray | None = None
    predictions: np.ndarray | None = None
    prediction_times: np.ndarray | None = None
    prediction_valid: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.ids = as_array("agents.ids", self.ids, (None,), dtype=np.int64)
        n = len(self.ids)
        types = list(self.types) if isinstance(self.types, (list, tuple)) else list(np.asarray(self.types).reshape(-1))
        if len(types) != n:
            raise ValueError(f"agents.types: expected {n} entries, got {len(types)}")
        self.types = np.array([AgentType.parse(t, f"agents.types[{i}]") for i, t in enumerate(types)], dtype=np.int64)
        self.sizes = as_array("agents.sizes", self.sizes, (n, 2))
        check_positive("agents.sizes", self.sizes)
        self.states = as_array("agents.states", self.states, (n, AGENT_STATE_DIM))
        if self.history is not None:
            self.history_times = as_array("agents.history_times", self.history_times, (None,))
            check_increasing("agents.history_times", self.history_times)
            h = len(self.history_times)
            self.history = as_array("agents.history", self.history, (n, h, AGENT_STATE_DIM), finite=False)
            self.history_valid = (np.ones((n, h), bool) if self.history_valid is None
                                  else as_array("agents.history_valid", self.history_valid, (n, h), dtype=bool))
            finite_mask_error("agents.history", self.history, self.history_valid)
        if self.predictions is not None:
            self.prediction_times = as_array("agents.prediction_times", self.prediction_times, (None,))
            check_increasing("agents.prediction_times", self.prediction_times)
            p = len(self.prediction_times)
            self.predictions = as_array("agents.predictions", self.predictions, (n, p, 3), finite=False)
            self.prediction_valid = (
                np.ones((n, p), bool) if self.prediction_valid is None
                else as_array("agents.prediction_valid", self.prediction_valid, (n, p), dtype=bool))
            finite_mask_error("agents.predictions", self.predictions, self.prediction_valid)

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls) -> Agents:
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, AGENT_STATE_DIM)))

    @property
    def speeds(self) -> np.ndarray:
        return np.hypot(self.states[:, AgentIndex.VELOCITY_X], self.states[:, AgentIndex.VELOCITY_Y])

    def select(self, index: np.ndarray) -> Agents:
        """A subset (e.g. the k nearest) keeping every per-agent array aligned."""
        def take(a):
            return None if a is None else a[index]
        return Agents(self.ids[index], self.types[index], self.sizes[index], self.states[index],
                      take(self.history), self.history_times, take(self.history_valid),
                      take(self.predictions), self.prediction_times, take(self.prediction_valid))


class Predictor(Protocol):
    """Pluggable agent prediction: fills `predictions` for the given times."""

    def __call__(self, agents: Agents, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return predicted box centre poses `(N, P, 3)` and validity `(N, P)`."""


@dataclass(frozen=True)
class ConstantVelocityPredictor:
    """Each agent keeps its current velocity vector; heading follows the velocity when moving."""

    min_speed_for_heading: float = 0.5

    def __call__(self, agents: Agents, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = agents.states
        t = np.asarray(times, dtype=np.float64)[None, :]
        x = s[:, None, AgentIndex.X] + s[:, None, AgentIndex.VELOCITY_X] * t
        y = s[:, None, AgentIndex.Y] + s[:, None, AgentIndex.VELOCITY_Y] * t
        speed = agents.speeds
        heading = np.where(speed > self.min_speed_for_heading,
                           np.arctan2(s[:, AgentIndex.VELOCITY_Y], s[:, AgentIndex.VELOCITY_X]),
                           s[:, AgentIndex.HEADING])
        h = np.broadcast_to(heading[:, None], x.shape)
        return np.stack([x, y, h], axis=-1), np.ones(x.shape, dtype=bool)


@dataclass(frozen=True)
class TurnRatePredictor:
    """Constant speed along a turn that fades out: each agent's yaw rate is its velocity heading's change
    over the last `window_s` of its history, dropped below `deadband` and capped at `max_rate`, and it
    decays with time constant `tau_s`, so a turn in progress ends after at most max_rate * tau_s of heading.

    Why not constant velocity alone: a car turning in from a side road is predicted by it to cross the
    ego's lane straight, so that stopping short of it looks like a collision and passing in front of it
    looks safe, the wrong way round (nuscenes-scene-0103, reactive; docs/real_logs.md). Why the deadband:
    the heading of a real track wanders by a few hundredths of a rad/s, and a 15 m/s car turning at
    0.04 rad/s for 2 s is predicted 7 m into the next lane after 8 s. Agents without a usable history
    sample at -window_s (invalid, or slower than `min_speed`) keep constant velocity."""

    window_s: float = 1.0
    deadband: float = 0.1  # rad/s
    max_rate: float = 0.6  # rad/s
    tau_s: float = 2.0
    min_speed: float = 1.0  # m/s, now and at -window_s: below it a heading is too noisy for a rate
    min_speed_for_heading: float = 0.5
    dt: float = 0.05  # s, integration step

    def yaw_rates(self, agents: Agents) -> np.ndarray:
        """(N,) rad/s, counter-clockwise positive."""
        n = len(agents)
        rate = np.zeros(n)
        if agents.history is None or n == 0 or len(agents.history_times) < 2:
            return rate
        ht = agents.history_times
        j = min(int(np.argmin(np.abs(ht + self.window_s))), len(ht) - 2)  # the sample nearest -window_s
        span = -float(ht[j])
        if span < 0.2:
            return rate
        s, past = agents.states, agents.history[:, j]
        v_now = agents.speeds
        v_past = np.hypot(past[:, AgentIndex.VELOCITY_X], past[:, AgentIndex.VELOCITY_Y])
        h_now = np.arctan2(s[:, AgentIndex.VELOCITY_Y], s[:, AgentIndex.VELOCITY_X])
        h_past = np.arctan2(past[:, AgentIndex.VELOCITY_Y], past[:, AgentIndex.VELOCITY_X])
        rate = wrap_angle(h_now - h_past) / span
        usable = agents.history_valid[:, j] & (v_now > self.min_speed) & (v_past > self.min_speed)
        rate = np.where(usable & (np.abs(rate) >= self.deadband), np.clip(rate, -self.max_rate, self.max_rate), 0.0)
        return rate

    def __call__(self, agents: Agents, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # constant velocity for all (exact), then the turning ones integrated on a fine grid
        poses, valid = ConstantVelocityPredictor(self.min_speed_for_heading)(agents, times)
        rate = self.yaw_rates(agents)
        turn = np.flatnonzero(rate)
        t = np.asarray(times, dtype=np.float64)
        if len(turn) and len(t):
            s, speed, rate = agents.states[turn], agents.speeds[turn], rate[turn]
            # a turning agent is moving (its rate needs speed > min_speed): its heading is its velocity's
            h0 = np.arctan2(s[:, AgentIndex.VELOCITY_Y], s[:, AgentIndex.VELOCITY_X])
            grid = np.arange(0.0, float(t[-1]) + self.dt, self.dt)
            heading = h0[:, None] + rate[:, None] * self.tau_s * (1.0 - np.exp(-grid[None, :] / self.tau_s))
            # positions: the velocity integrated over the grid (trapezoid), then sampled at `times`
            vx, vy = speed[:, None] * np.cos(heading), speed[:, None] * np.sin(heading)
            zero = np.zeros((len(turn), 1))
            dx = np.concatenate([zero, np.cumsum(0.5 * (vx[:, 1:] + vx[:, :-1]) * self.dt, axis=1)], axis=1)
            dy = np.concatenate([zero, np.cumsum(0.5 * (vy[:, 1:] + vy[:, :-1]) * self.dt, axis=1)], axis=1)
            i = np.clip(np.searchsorted(grid, t) - 1, 0, len(grid) - 2)
            w = np.clip((t - grid[i]) / self.dt, 0.0, 1.0)

            def at(a):
                return a[:, i] * (1.0 - w) + a[:, i + 1] * w

            poses[turn] = np.stack([s[:, None, AgentIndex.X] + at(dx), s[:, None, AgentIndex.Y] + at(dy),
                                    wrap_angle(at(heading))], axis=-1)
        return poses, valid


def predict(agents: Agents, predictor: Predictor | None = None, horizon_s: float = 8.0, dt: float = 0.1) -> Agents:
    """Return `agents` with predictions at dt..horizon_s filled in by `predictor` (TurnRatePredictor: constant
    velocity for an agent that is not turning)."""
    predictor = predictor or TurnRatePredictor()
    times = dt * np.arange(1, int(round(horizon_s / dt)) + 1)
    preds, valid = predictor(agents, times)
    return Agents(agents.ids, agents.types, agents.sizes, agents.states, agents.history, agents.history_times,
                  agents.history_valid, preds, times, valid)


@dataclass
class TrafficLights:
    """Light state of each controlled lane at one instant: `lane_ids (L,)`, `states (L,)` LightState."""

    lane_ids: np.ndarray
    states: np.ndarray

    def __post_init__(self) -> None:
        self.lane_ids, self.states = light_arrays(self.lane_ids, self.states, per_frame=False)

    def state_of(self, lane_id: int) -> LightState | None:
        hit = np.nonzero(self.lane_ids == lane_id)[0]
        return LightState(int(self.states[hit[0]])) if len(hit) else None

    @classmethod
    def empty(cls) -> TrafficLights:
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64))


@dataclass
class Route:
    """The ego's route: lane ids in travel order and the route centerline `(P, 3)` [x, y, heading]
    through them, plus the mission as text. `goal` is an optional target pose `(3,)`."""

    lane_ids: tuple[int, ...]
    centerline: np.ndarray
    instruction: str = "follow the route"
    goal: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.lane_ids = tuple(int(i) for i in self.lane_ids)
        c = np.asarray(self.centerline, dtype=np.float64)
        if c.ndim == 2 and c.shape[1] == 2:
            c = np.column_stack([c, polyline_headings(c)])
        self.centerline = as_array("route.centerline", c, (None, 3))
        if len(self.centerline) < 2:
            raise ValueError(f"route.centerline: needs at least 2 points, got {len(self.centerline)}")
        if self.goal is not None:
            self.goal = as_array("route.goal", self.goal, (3,))

    @cached_property
    def arclength(self) -> np.ndarray:
        """(P,) cumulative arc length; computed once (project() runs at every planner step)."""
        return polyline_arclength(self.centerline[:, :2])

    def project(self, point: np.ndarray) -> tuple[float, float]:
        """Arc length along the route and signed lateral offset (left positive) of a point `(2,)`: the nearest
        point of the centerline itself (no extension past its ends), the offset measured to that point."""
        p = np.asarray(point, dtype=np.float64)[:2]
        key = p.tobytes()
        last = self.__dict__.get("_last_projection")
        if last is not None and last[0] == key:   # the ego's own position: asked by several stages per step
            return last[1]
        s, lat, _ = project_to_polyline(p[None], self.centerline[:, :2], self.arclength, ends="clamp",
                                        lateral="foot")
        out = (float(s[0]), float(lat[0]))
        self.__dict__["_last_projection"] = (key, out)
        return out


@dataclass
class Scene:
    """What the planner sees at one step (global frame; times relative to now, t = 0)."""

    ego: EgoState
    ego_history: np.ndarray  # (H, 11) EgoIndex, oldest first, ending with the current state
    history_times: np.ndarray  # (H,) s, <= 0, increasing, last = 0
    agents: Agents
    map: MapData
    traffic_lights: TrafficLights
    route: Route
    speed_limit: float  # m/s, of the lane the ego is in
    iteration: int = 0
    time_s: float = 0.0  # since the scenario's first simulated step
    vehicle: VehicleParameters = field(default_factory=lambda: PACIFICA)
    scenario_token: str = ""
    scenario_type: str = ""

    def __post_init__(self) -> None:
        self.history_times = as_array("scene.history_times", self.history_times, (None,))
        check_increasing("scene.history_times", self.history_times)
        self.ego_history = as_array("scene.ego_history", self.ego_history, (len(self.history_times), EGO_STATE_DIM))
        check_positive("scene.speed_limit", np.array([self.speed_limit]))

    @property
    def ego_pose(self) -> np.ndarray:
        return self.ego.pose

    @cached_property
    def route_maneuver(self) -> RouteManeuver:
        """What the route asks of the ego here (lane change, turn, or follow lane), computed once."""
        from .route_maneuver import route_maneuver  # imported here: it needs the shield's Maneuver enum

        return route_maneuver(self.route, self.map, self.ego_pose)


def ego_state_array_from_poses(poses: np.ndarray, dt: float) -> np.ndarray:
    """Ego states `(T, 11)` from rear-axle poses `(T, 3)` at a fixed step, by finite differences.

    Used to turn logged or planned poses into full states (speed, acceleration, yaw rate)."""
    poses = np.asarray(poses, dtype=np.float64)
    n = len(poses)
    out = np.zeros((n, EGO_STATE_DIM))
    out[:, :3] = poses
    if n < 2:
        return out
    heading = np.unwrap(poses[:, 2])
    vx_g = np.gradient(poses[:, 0], dt)
    vy_g = np.gradient(poses[:, 1], dt)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    out[:, EgoIndex.VELOCITY_X] = c * vx_g + s * vy_g
    out[:, EgoIndex.VELOCITY_Y] = -s * vx_g + c * vy_g
    out[:, EgoIndex.ACCELERATION_X] = np.gradient(out[:, EgoIndex.VELOCITY_X], dt)
    out[:, EgoIndex.ANGULAR_VELOCITY] = np.gradient(heading, dt)
    out[:, EgoIndex.ANGULAR_ACCELERATION] = np.gradient(out[:, EgoIndex.ANGULAR_VELOCITY], dt)
    out[:, 2] = wrap_angle(poses[:, 2])
    return out
