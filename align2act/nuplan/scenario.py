"""Our Scenario as a nuPlan `AbstractScenario` (iteration i = our frame start_index + i, at our 0.1 s).

The expert ego, the agents (as nuPlan Agents / StaticObjects, track token = our agent id), the light
timeline (TrafficLightStatusData per controlled lane connector), the route (the roadblocks of our route lanes) and
our map (`map_api.NuplanMapAdapter`), so that nuPlan's simulation, observations and metrics run on it.
Past / future queries sample every `database_interval` back / ahead, oldest first, anchor excluded, and
return what the scenario holds (shorter near its ends), as nuPlan's database scenarios do.
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np
from nuplan.common.actor_state.agent import Agent
from nuplan.common.actor_state.ego_state import EgoState
from nuplan.common.actor_state.oriented_box import OrientedBox
from nuplan.common.actor_state.scene_object import SceneObjectMetadata
from nuplan.common.actor_state.state_representation import StateSE2, StateVector2D, TimeDuration, TimePoint
from nuplan.common.actor_state.static_object import StaticObject
from nuplan.common.actor_state.tracked_objects import TrackedObjects
from nuplan.common.actor_state.tracked_objects_types import TrackedObjectType
from nuplan.common.actor_state.vehicle_parameters import VehicleParameters
from nuplan.common.maps.maps_datatypes import TrafficLightStatusData, TrafficLightStatusType
from nuplan.planning.scenario_builder.abstract_scenario import AbstractScenario
from nuplan.planning.simulation.observation.observation_type import DetectionsTracks

from ..scenario import Scenario
from ..types import AgentType, EgoIndex, LightState
from ..vehicle import PACIFICA
from .map_api import NuplanMapAdapter

START_US = 1_000_000_000  # the scenario's frame 0 in microseconds (any fixed origin; nuPlan's are log times)
TRACKED_TYPES = {AgentType.VEHICLE: TrackedObjectType.VEHICLE, AgentType.PEDESTRIAN: TrackedObjectType.PEDESTRIAN,
                 AgentType.BICYCLE: TrackedObjectType.BICYCLE,
                 AgentType.STATIC_OBJECT: TrackedObjectType.GENERIC_OBJECT}
LIGHTS = {LightState.GREEN: TrafficLightStatusType.GREEN, LightState.YELLOW: TrafficLightStatusType.YELLOW,
          LightState.RED: TrafficLightStatusType.RED, LightState.UNKNOWN: TrafficLightStatusType.UNKNOWN}


def vehicle_parameters(scenario: Scenario) -> VehicleParameters:
    """nuPlan's parameters of our vehicle: nuPlan's own Pacifica for ours (the same car), else built from ours
    (centre of gravity at the Pacifica's fraction of the wheelbase)."""
    from nuplan.common.actor_state.vehicle_parameters import get_pacifica_parameters

    v, pacifica = scenario.vehicle, get_pacifica_parameters()
    if v == PACIFICA:
        return pacifica
    return VehicleParameters(width=v.width, front_length=v.front_length, rear_length=v.rear_axle_to_rear_bumper,
                             cog_position_from_rear_axle=v.wheelbase * pacifica.cog_position_from_rear_axle
                             / pacifica.wheel_base, wheel_base=v.wheelbase, vehicle_name="align2act",
                             vehicle_type="gen1", height=v.height)


def ego_state(row: np.ndarray, time_us: int, params: VehicleParameters) -> EgoState:
    """An EgoIndex row `(11,)` (rear axle, body-frame velocity) -> nuPlan EgoState."""
    return EgoState.build_from_rear_axle(
        rear_axle_pose=StateSE2(float(row[EgoIndex.X]), float(row[EgoIndex.Y]), float(row[EgoIndex.HEADING])),
        rear_axle_velocity_2d=StateVector2D(float(row[EgoIndex.VELOCITY_X]), float(row[EgoIndex.VELOCITY_Y])),
        rear_axle_acceleration_2d=StateVector2D(float(row[EgoIndex.ACCELERATION_X]),
                                                float(row[EgoIndex.ACCELERATION_Y])),
        tire_steering_angle=float(row[EgoIndex.STEERING_ANGLE]), time_point=TimePoint(int(time_us)),
        vehicle_parameters=params, angular_vel=float(row[EgoIndex.ANGULAR_VELOCITY]),
        angular_accel=float(row[EgoIndex.ANGULAR_ACCELERATION]), tire_steering_rate=float(row[EgoIndex.STEERING_RATE]))


def tracked_objects(ids: np.ndarray, types: np.ndarray, sizes: np.ndarray, states: np.ndarray, valid: np.ndarray,
                    time_us: int, tag: int) -> DetectionsTracks:
    """Our agents at one instant (ids (N,), AgentType values (N,), sizes (N, 2) [length, width], states (N, 5)
    AgentIndex box centres with global velocity, valid (N,)) as nuPlan's DetectionsTracks: Agents, static
    objects as GENERIC_OBJECT StaticObjects, track token `agent-<id>`, the object token tagged with `tag` (a
    frame index: unique per instant)."""
    objs = []
    for j in np.nonzero(valid)[0]:
        s = states[j]
        kind = AgentType(int(types[j]))
        box = OrientedBox(StateSE2(float(s[0]), float(s[1]), float(s[2])), float(sizes[j, 0]), float(sizes[j, 1]),
                          1.5 if kind == AgentType.VEHICLE else 1.8)
        token = f"agent-{int(ids[j])}"
        meta = SceneObjectMetadata(timestamp_us=int(time_us), token=f"{token}-{int(tag)}", track_id=int(ids[j]),
                                   track_token=token, category_name=kind.name.lower())
        if kind == AgentType.STATIC_OBJECT:
            objs.append(StaticObject(TRACKED_TYPES[kind], box, meta))
        else:
            objs.append(Agent(TRACKED_TYPES[kind], box, StateVector2D(float(s[3]), float(s[4])), meta))
    return DetectionsTracks(TrackedObjects(objs))


def light_statuses(lane_ids: np.ndarray, states: np.ndarray, lanes: dict, time_us: int) -> list[TrafficLightStatusData]:
    """Our light states of lanes (L,) at one instant as nuPlan's TrafficLightStatusData. nuPlan gives lights to
    lane connectors only: ours on approach lanes (which their connectors carry too) are left out."""
    return [TrafficLightStatusData(LIGHTS[LightState(int(s))], int(lane), int(time_us))
            for lane, s in zip(lane_ids, states) if lanes[int(lane)].is_intersection]


class NuplanScenarioAdapter(AbstractScenario):
    """Our Scenario as a nuPlan AbstractScenario (see the module doc)."""

    def __init__(self, scenario: Scenario, map_api: NuplanMapAdapter | None = None):
        self.scenario = scenario
        self._map = map_api or NuplanMapAdapter(scenario.map, name=scenario.metadata.get("map_name", "align2act")
                                                if isinstance(scenario.metadata, dict) else "align2act",
                                                light_lane_ids=scenario.traffic_lights.lane_ids)
        self._params = vehicle_parameters(scenario)

    def __reduce__(self):
        return NuplanScenarioAdapter, (self.scenario,)

    # -- identity --------------------------------------------------------------------------------

    @property
    def token(self) -> str:
        return self.scenario.token

    @property
    def log_name(self) -> str:
        return f"align2act-{self.scenario.token}"

    @property
    def scenario_name(self) -> str:
        return self.scenario.token

    @property
    def ego_vehicle_parameters(self) -> VehicleParameters:
        return self._params

    @property
    def scenario_type(self) -> str:
        return self.scenario.scenario_type

    @property
    def map_api(self) -> NuplanMapAdapter:
        return self._map

    @property
    def database_interval(self) -> float:
        return float(self.scenario.dt)

    # -- time ------------------------------------------------------------------------------------

    def _frame(self, iteration: int) -> int:
        if not 0 <= iteration < self.scenario.num_iterations:
            raise IndexError(f"scenario {self.token}: iteration {iteration} is outside "
                             f"0..{self.scenario.num_iterations - 1}")
        return self.scenario.start_index + iteration

    def _time_us(self, frame: int) -> int:
        return START_US + int(round(frame * self.scenario.dt * 1e6))

    def get_number_of_iterations(self) -> int:
        return int(self.scenario.num_iterations)

    def get_time_point(self, iteration: int) -> TimePoint:
        return TimePoint(self._time_us(self._frame(iteration)))

    def _window(self, iteration: int, time_horizon: float, num_samples: int | None, future: bool) -> list[int]:
        """Frames `num_samples` (default: horizon / interval) back or ahead, oldest first, anchor excluded."""
        f = self._frame(iteration)
        n = int(num_samples) if num_samples is not None else int(round(time_horizon / self.scenario.dt))
        step = max(int(round(time_horizon / self.scenario.dt / max(n, 1))), 1)
        frames = [f + step * k for k in range(1, n + 1)] if future else [f - step * k for k in range(n, 0, -1)]
        return [k for k in frames if 0 <= k < self.scenario.num_frames]

    def get_future_timestamps(self, iteration, time_horizon, num_samples=None) -> Generator[TimePoint, None, None]:
        return (TimePoint(self._time_us(k)) for k in self._window(iteration, time_horizon, num_samples, True))

    def get_past_timestamps(self, iteration, time_horizon=1.0, num_samples=None) -> Generator[TimePoint, None, None]:
        return (TimePoint(self._time_us(k)) for k in self._window(iteration, time_horizon, num_samples, False))

    # -- mission -----------------------------------------------------------------------------------

    def get_lidar_to_ego_transform(self):
        return np.eye(4)

    def get_mission_goal(self) -> StateSE2 | None:
        goal = self.scenario.route.goal
        return None if goal is None else StateSE2(*map(float, goal))

    def get_route_roadblock_ids(self) -> list[str]:
        return self._map.roadblock_ids(self.scenario.route.lane_ids)

    def get_expert_goal_state(self) -> StateSE2:
        row = self.scenario.ego_states[self.scenario.end_index]
        return StateSE2(float(row[0]), float(row[1]), float(row[2]))

    # -- ego -------------------------------------------------------------------------------------

    def _ego(self, frame: int) -> EgoState:
        return ego_state(self.scenario.ego_states[frame], self._time_us(frame), self._params)

    def get_ego_state_at_iteration(self, iteration: int) -> EgoState:
        return self._ego(self._frame(iteration))

    def get_ego_future_trajectory(self, iteration, time_horizon, num_samples=None) -> Generator[EgoState, None, None]:
        return (self._ego(k) for k in self._window(iteration, time_horizon, num_samples, True))

    def get_ego_past_trajectory(self, iteration, time_horizon, num_samples=None) -> Generator[EgoState, None, None]:
        return (self._ego(k) for k in self._window(iteration, time_horizon, num_samples, False))

    # -- agents ----------------------------------------------------------------------------------

    def _tracked(self, frame: int) -> DetectionsTracks:
        a = self.scenario.agents
        return tracked_objects(a.ids, a.types, a.sizes, a.states[frame], a.valid[frame], self._time_us(frame), frame)

    def get_tracked_objects_at_iteration(self, iteration: int, future_trajectory_sampling=None) -> DetectionsTracks:
        return self._tracked(self._frame(iteration))

    def get_tracked_objects_within_time_window_at_iteration(self, iteration, past_time_horizon, future_time_horizon,
                                                            filter_track_tokens=None,
                                                            future_trajectory_sampling=None) -> DetectionsTracks:
        f = self._frame(iteration)
        lo = max(0, f - int(round(past_time_horizon / self.scenario.dt)))
        hi = min(self.scenario.num_frames - 1, f + int(round(future_time_horizon / self.scenario.dt)))
        objs = [o for k in range(lo, hi + 1) for o in self._tracked(k).tracked_objects
                if filter_track_tokens is None or o.track_token in filter_track_tokens]
        return DetectionsTracks(TrackedObjects(objs))

    def get_past_tracked_objects(self, iteration, time_horizon, num_samples=None,
                                 future_trajectory_sampling=None) -> Generator[DetectionsTracks, None, None]:
        return (self._tracked(k) for k in self._window(iteration, time_horizon, num_samples, False))

    def get_future_tracked_objects(self, iteration, time_horizon, num_samples=None,
                                   future_trajectory_sampling=None) -> Generator[DetectionsTracks, None, None]:
        return (self._tracked(k) for k in self._window(iteration, time_horizon, num_samples, True))

    # -- sensors (none) --------------------------------------------------------------------------

    def get_sensors_at_iteration(self, iteration, channels=None):
        raise NotImplementedError(f"scenario {self.token}: our scenarios have no sensor data")

    def get_past_sensors(self, iteration, time_horizon, num_samples=None, channels=None):
        raise NotImplementedError(f"scenario {self.token}: our scenarios have no sensor data")

    # -- traffic lights --------------------------------------------------------------------------

    def _lights(self, frame: int) -> list[TrafficLightStatusData]:
        tl = self.scenario.traffic_lights
        return light_statuses(tl.lane_ids, tl.states[frame], self.scenario.map.lanes, self._time_us(frame))

    def get_traffic_light_status_at_iteration(self, iteration: int) -> Generator[TrafficLightStatusData, None, None]:
        return (x for x in self._lights(self._frame(iteration)))

    def get_past_traffic_light_status_history(self, iteration, time_horizon, num_samples=None):
        from nuplan.common.maps.maps_datatypes import TrafficLightStatuses

        return (TrafficLightStatuses(self._lights(k)) for k in self._window(iteration, time_horizon, num_samples,
                                                                              False))

    def get_future_traffic_light_status_history(self, iteration, time_horizon, num_samples=None):
        from nuplan.common.maps.maps_datatypes import TrafficLightStatuses

        return (TrafficLightStatuses(self._lights(k)) for k in self._window(iteration, time_horizon, num_samples,
                                                                              True))

    @property
    def duration_s(self) -> TimeDuration:
        return TimeDuration.from_s(self.scenario.duration_s)
