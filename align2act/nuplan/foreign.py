"""nuPlan's own planners inside our simulator: `align2act evaluate --planners nuplan:idm_planner`.

The other direction of `planner.py` (ours inside nuPlan's loop): a nuPlan `AbstractPlanner`, built from one of
nuPlan's planner configs (`nuplan/planning/script/config/simulation/planner/<name>.yaml`, or a YAML path with the
same layout), runs as one of our planners. Each step our Scene becomes nuPlan's `PlannerInput` (the ego history
as EgoStates, the agents of each history sample as DetectionsTracks, the lights as TrafficLightStatusData, with
the conversions of `scenario.py`: the objects nuPlan's own loop would hand it on our scenarios), and its
trajectory is sampled where nuPlan's LQR tracker samples it (every 0.1 s from its start) into our Plan. The same
planner then runs under both engines, which is what the fidelity comparison of `docs/nuplan.md` needs.

Planners that need the scenario (`requires_scenario`, e.g. `log_future_planner`) get it as nuPlan sees it
(`NuplanScenarioAdapter`). The planner sees what our simulator gives every planner: the 32 agents nearest the
ego (nuPlan's own loop: all of them).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
from nuplan.common.actor_state.state_representation import StateSE2, TimePoint
from nuplan.planning.simulation.history.simulation_history_buffer import SimulationHistoryBuffer
from nuplan.planning.simulation.planner.abstract_planner import AbstractPlanner, PlannerInput
from nuplan.planning.simulation.planner.abstract_planner import PlannerInitialization as NuplanInitialization
from nuplan.planning.simulation.simulation_time_controller.simulation_iteration import SimulationIteration

from ..planning import PLAN_DT, PLAN_HORIZON_S, Plan, Planner, PlannerInitialization
from ..scene import Scene
from .map_api import NuplanMapAdapter
from .scenario import START_US, NuplanScenarioAdapter, ego_state, light_statuses, tracked_objects, vehicle_parameters

_CONFIG_PACKAGE = "nuplan.planning.script.config.simulation.planner"


def nuplan_planner_config(config: str | Path):
    """The OmegaConf node of a nuPlan planner config: a name of nuPlan's own (`idm_planner`, ...) or a YAML
    file holding one planner under its name, as nuPlan's are."""
    from omegaconf import OmegaConf

    path = Path(config)
    if path.suffix not in (".yaml", ".yml"):
        path = Path(str(importlib.resources.files(_CONFIG_PACKAGE).joinpath(f"{config}.yaml")))
        if not path.is_file():
            known = sorted(p.name[:-5] for p in importlib.resources.files(_CONFIG_PACKAGE).iterdir()
                           if p.name.endswith(".yaml"))
            raise ValueError(f"nuplan planner: no config {config!r} in nuPlan's planner configs (known: "
                             f"{', '.join(known)}), and not a .yaml path")
    elif not path.is_file():
        raise ValueError(f"nuplan planner: config file {str(path)!r} not found")
    cfg = OmegaConf.load(path)
    if len(cfg) != 1 or "_target_" not in next(iter(cfg.values())):
        raise ValueError(f"nuplan planner: {str(path)!r} must hold one planner (a name with a _target_), "
                         f"got the keys {list(cfg)}")
    return next(iter(cfg.values()))


class NuplanPlanner(Planner):
    """A nuPlan planner (`config`: see nuplan_planner_config) as one of ours. `scenario`: ours, for planners
    that require it (given by `align2act evaluate` to every planner that takes it)."""

    name = "nuplan"

    def __init__(self, config: str | Path = "idm_planner", scenario=None):
        from hydra.utils import get_class, instantiate

        node = nuplan_planner_config(config)
        cls = get_class(node._target_)
        if not issubclass(cls, AbstractPlanner):
            raise ValueError(f"nuplan planner: {node._target_} is not a nuPlan AbstractPlanner")
        self._adapter = None
        if cls.requires_scenario:
            if scenario is None:
                raise ValueError(f"nuplan planner: {node._target_} requires the scenario; none was given")
            self._adapter = NuplanScenarioAdapter(scenario)
            self.planner: AbstractPlanner = instantiate(node, scenario=self._adapter)
        else:
            self.planner = instantiate(node)
        self.config = str(config)
        self._init: PlannerInitialization | None = None
        self._started = False

    def initialize(self, initialization: PlannerInitialization) -> None:
        self._init = initialization
        self._started = False

    def _start(self, scene: Scene) -> None:
        """nuPlan's initialize, at the first step: the map adapter needs the lanes that carry lights, which our
        PlannerInitialization does not hold (the first scene does)."""
        init = self._init
        if init is None:
            raise RuntimeError("nuplan planner: plan() before initialize()")
        if self._adapter is not None:
            map_api = self._adapter.map_api
        else:
            map_api = NuplanMapAdapter(init.map, light_lane_ids=scene.traffic_lights.lane_ids)
        goal = init.route.goal
        self.planner.initialize(NuplanInitialization(
            route_roadblock_ids=map_api.roadblock_ids(init.route.lane_ids),
            mission_goal=None if goal is None else StateSE2(*map(float, goal)), map_api=map_api))
        self._params = vehicle_parameters(init)
        self._started = True

    def planner_input(self, scene: Scene) -> PlannerInput:
        """Our Scene as nuPlan's PlannerInput (see the module doc)."""
        now_us = START_US + int(round(scene.time_s * 1e6))
        ego_states, observations = [], []
        a = scene.agents
        hist_t = np.asarray(scene.history_times, float)
        for k, (row, t) in enumerate(zip(scene.ego_history, hist_t)):
            t_us = now_us + int(round(t * 1e6))
            ego_states.append(ego_state(row, t_us, self._params))
            if k == len(hist_t) - 1 or a.history is None:
                states, valid = a.states, np.ones(len(a.ids), bool)
            else:  # the agents' history sample at this time (their history grid is the ego's)
                j = int(np.argmin(np.abs(np.asarray(a.history_times, float) - t)))
                states, valid = a.history[:, j], np.asarray(a.history_valid[:, j], bool)
            observations.append(tracked_objects(a.ids, a.types, a.sizes, states, valid, t_us,
                                                scene.iteration * 1000 + k))
        buffer = SimulationHistoryBuffer.initialize_from_list(len(ego_states), ego_states, observations,
                                                              sample_interval=PLAN_DT)
        lights = light_statuses(scene.traffic_lights.lane_ids, scene.traffic_lights.states, scene.map.lanes, now_us)
        return PlannerInput(SimulationIteration(TimePoint(now_us), int(scene.iteration)), buffer, lights)

    def plan(self, scene: Scene) -> Plan:
        if not self._started:
            self._start(scene)
        trajectory = self.planner.compute_trajectory(self.planner_input(scene))
        # where nuPlan's tracker reads it: every 0.1 s from its start, up to its end
        t0, t1 = trajectory.start_time.time_us, trajectory.end_time.time_us
        step = int(round(PLAN_DT * 1e6))
        n = min(int((t1 - t0) // step) + 1, int(round(PLAN_HORIZON_S / PLAN_DT)) + 1)
        states = trajectory.get_state_at_times([TimePoint(t0 + k * step) for k in range(n)])
        poses = np.array([[s.rear_axle.x, s.rear_axle.y, s.rear_axle.heading] for s in states])
        speeds = np.array([s.dynamic_car_state.rear_axle_velocity_2d.x for s in states])
        info = {"planner": f"nuplan:{self.config}"}
        missing = int(round(PLAN_HORIZON_S / PLAN_DT)) + 1 - n
        if missing > 0:  # a trajectory shorter than our 8 s: held at its last pose (nuPlan's tracker stops there)
            poses = np.vstack([poses, np.repeat(poses[-1:], missing, axis=0)])
            speeds = np.concatenate([speeds, np.zeros(missing)])
            info["held_s"] = missing * PLAN_DT
        return Plan(PLAN_DT * np.arange(poses.shape[0]), poses, speeds, info=info)
