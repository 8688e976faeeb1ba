"""Our planners as nuPlan `AbstractPlanner`s: `Align2ActPlanner` (the pipeline) and `Align2ActRulesPlanner`.

Each step: PlannerInput -> our Scene (`scene.SceneBuilder`) -> our planner's Plan -> an
`InterpolatedTrajectory` of `EgoState`s from the current state over 8 s at 0.1 s. No privileged
information (`requires_scenario = False`). Picklable for nuPlan's Ray workers: only the construction
arguments are pickled; the pipeline (and the LLM) is built in `initialize`, once per scenario in the
worker's process (the model itself once per process, see `_MODELS`).

A step whose conversion or planning raises does not end nuPlan's simulation (nuPlan would fail the whole
scenario): the error is logged, counted in `stats["planner_exceptions"]`, and a comfortable braking
trajectory along the heading is returned.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from nuplan.common.actor_state.ego_state import EgoState as NuplanEgoState
from nuplan.common.actor_state.state_representation import StateSE2, StateVector2D, TimePoint
from nuplan.common.actor_state.vehicle_parameters import get_pacifica_parameters
from nuplan.planning.simulation.observation.observation_type import DetectionsTracks
from nuplan.planning.simulation.planner.abstract_planner import (
    AbstractPlanner,
    PlannerInitialization,
    PlannerInput,
)
from nuplan.planning.simulation.planner.planner_report import PlannerReport
from nuplan.planning.simulation.trajectory.interpolated_trajectory import InterpolatedTrajectory

from ..core.config import from_mapping
from ..planning import PLAN_DT, PLAN_HORIZON_S, Plan
from ..planning import PlannerInitialization as OurInitialization
from ..sim.simulator import braking_plan
from ..sim.warmup import warm_up_kernels
from ..types import EgoIndex
from .scene import SceneBuilder

log = logging.getLogger(__name__)
STAGES = ("adapter", "llm", "shield", "mpc", "select")
_MODELS: dict[tuple, Any] = {}  # (model, adapter, dtype) -> the loaded proposer, once per process


@dataclass(frozen=True)
class Align2ActPlannerReport(PlannerReport):
    """nuPlan's report plus our per-stage runtimes (s per step; 0 where a stage did not run). `adapter` is
    the nuPlan -> Scene conversion and our shield-input preparation, `llm` the proposal stage."""

    adapter_runtimes: list[float]
    llm_runtimes: list[float]
    shield_runtimes: list[float]
    mpc_runtimes: list[float]
    select_runtimes: list[float]


def plan_to_trajectory(plan: Plan, current: Any, wheelbase: float | None = None) -> InterpolatedTrajectory:
    """Our Plan (global frame, rear axle, t = 0 now) -> nuPlan EgoStates on the plan's grid, the first being
    `current` itself. Speeds from the plan (else from the poses), accelerations and yaw rates by finite
    differences, steering from the yaw rate (kinematic bicycle)."""
    params = current.car_footprint.vehicle_parameters if hasattr(current, "car_footprint") else \
        get_pacifica_parameters()
    wb = float(wheelbase if wheelbase is not None else params.wheel_base)
    t = np.asarray(plan.times, dtype=np.float64)
    poses = np.asarray(plan.poses, dtype=np.float64)
    heading = np.unwrap(poses[:, 2])
    if plan.speeds is not None:
        speed = np.asarray(plan.speeds, dtype=np.float64)
    else:
        speed = np.hypot(np.gradient(poses[:, 0], t), np.gradient(poses[:, 1], t))
    accel = np.gradient(speed, t)
    yaw_rate = np.gradient(heading, t)
    steering = np.arctan(wb * yaw_rate / np.maximum(speed, 0.5))
    t0 = int(current.time_point.time_us)
    states = [current]
    for k in range(1, len(t)):
        states.append(NuplanEgoState.build_from_rear_axle(
            rear_axle_pose=StateSE2(float(poses[k, 0]), float(poses[k, 1]), float(poses[k, 2])),
            rear_axle_velocity_2d=StateVector2D(float(speed[k]), 0.0),
            rear_axle_acceleration_2d=StateVector2D(float(accel[k]), 0.0),
            tire_steering_angle=float(steering[k]), time_point=TimePoint(t0 + int(round(t[k] * 1e6))),
            vehicle_parameters=params, angular_vel=float(yaw_rate[k])))
    return InterpolatedTrajectory(states)


class _AdapterPlanner(AbstractPlanner):
    """What both planners share: the scene builder, the trajectory, the report, failure handling, pickling."""

    requires_scenario = False
    _name = "align2act"

    def __init__(self, map_radius: float = 120.0, max_agents: int = 32, **kwargs: Any):
        if not (isinstance(map_radius, (int, float)) and math.isfinite(map_radius) and map_radius > 0):
            raise ValueError(f"map_radius: must be a positive number of metres, got {map_radius!r}")
        if not (isinstance(max_agents, int) and max_agents >= 0):
            raise ValueError(f"max_agents: must be an integer >= 0, got {max_agents!r}")
        self._args = {"map_radius": float(map_radius), "max_agents": int(max_agents), **kwargs}
        self._reset()

    def _reset(self) -> None:
        self._inner = None
        self._builder: SceneBuilder | None = None
        self._inner_initialized = False
        self._stage_runtimes: dict[str, list[float]] = {k: [] for k in STAGES}
        self.stats: dict[str, int] = {"planner_exceptions": 0}

    # pickling: the construction arguments only (nuPlan ships planners to Ray workers before initialize)
    def __reduce__(self):
        return _rebuild, (type(self), self._args)

    def name(self) -> str:
        return self._name

    def observation_type(self):
        return DetectionsTracks

    def _build_inner(self):  # pragma: no cover - overridden
        raise NotImplementedError

    def initialize(self, initialization: PlannerInitialization) -> None:
        if getattr(initialization, "map_api", None) is None:
            raise ValueError("planner initialization: field 'map_api' is missing")
        self._reset()
        self._builder = SceneBuilder(initialization.map_api, [str(r) for r in initialization.route_roadblock_ids or []],
                                     initialization.mission_goal, map_radius=self._args["map_radius"],
                                     max_agents=self._args["max_agents"])
        if not self._builder.route_roadblock_ids:
            log.warning("align2act: the scenario gives no route roadblock ids; the ego's lane is followed")
        self._inner = self._build_inner()
        warm_up_kernels()  # numba's compile or cache load here, not in the first timed step (sim/warmup.py)

    def compute_planner_trajectory(self, current_input: PlannerInput) -> InterpolatedTrajectory:
        if self._builder is None:
            raise RuntimeError(f"{self._name}: compute_planner_trajectory called before initialize")
        current = current_input.history.current_state[0]
        t0 = time.perf_counter()
        try:
            scene = self._builder.build(current_input)
            if not self._inner_initialized:
                self._inner.initialize(OurInitialization(scene.map, scene.route, vehicle=scene.vehicle))
                self._inner_initialized = True
            t1 = time.perf_counter()
            plan = self._inner.plan(scene).validate(PLAN_HORIZON_S)
            stage = dict(plan.info.get("stage_s", {}))
            self._record(t1 - t0 + stage.get("adapter", 0.0), stage)
            return plan_to_trajectory(plan, current)
        except Exception as exc:  # noqa: BLE001 - one bad step must not end nuPlan's whole simulation
            self.stats["planner_exceptions"] += 1
            log.warning("align2act: step %s: %s: %s; braking along the heading (planner_exceptions = %d)",
                        getattr(current_input.iteration, "index", "?"), type(exc).__name__, exc,
                        self.stats["planner_exceptions"])
            self._record(time.perf_counter() - t0, {})
            row = np.zeros(11)
            ra = current.rear_axle
            row[[EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING]] = ra.x, ra.y, ra.heading
            row[EgoIndex.VELOCITY_X] = current.dynamic_car_state.rear_axle_velocity_2d.x
            return plan_to_trajectory(braking_plan(row, horizon_s=PLAN_HORIZON_S, dt=PLAN_DT), current)

    def _record(self, adapter_s: float, stage: dict) -> None:
        self._stage_runtimes["adapter"].append(float(adapter_s))
        self._stage_runtimes["llm"].append(float(stage.get("proposal", 0.0)))
        for k in ("shield", "mpc", "select"):
            self._stage_runtimes[k].append(float(stage.get(k, 0.0)))

    def generate_planner_report(self, clear_stats: bool = True) -> Align2ActPlannerReport:
        report = Align2ActPlannerReport(compute_trajectory_runtimes=list(self._compute_trajectory_runtimes),
                                        **{f"{k}_runtimes": list(v) for k, v in self._stage_runtimes.items()})
        if clear_stats:
            self._compute_trajectory_runtimes = []
            self._stage_runtimes = {k: [] for k in STAGES}
        return report

    @property
    def planner_stats(self) -> dict[str, int]:
        """Our planner's counters (fallbacks among them), the adapter's, and the scene builder's."""
        out = dict(self.stats)
        for src in (getattr(self._inner, "stats", None), getattr(self._builder, "stats", None)):
            if isinstance(src, dict):
                out.update({k: int(v) for k, v in src.items() if isinstance(v, (int, np.integer))})
        return out


def _rebuild(cls, args):
    return cls(**args)


class Align2ActPlanner(_AdapterPlanner):
    """The Align2Act pipeline (align2act.pipeline.planner.Align2ActPlanner) as a nuPlan planner.

    config: a pipeline config name (align2act/configs/pipeline/) or YAML path; shield / mpc: the stages on or
    off; mpc_backend, model, adapter, replan_every: override the config's values where given."""

    _name = "align2act"

    def __init__(self, config: str = "default", shield: bool = True, mpc: bool = True, mpc_backend: str | None = None,
                 model: str | None = None, adapter: str | None = None, replan_every: int | None = None,
                 map_radius: float = 120.0, max_agents: int = 32):
        super().__init__(map_radius=map_radius, max_agents=max_agents, config=config, shield=bool(shield),
                         mpc=bool(mpc), mpc_backend=mpc_backend, model=model, adapter=adapter,
                         replan_every=replan_every)
        self.pipeline_config()  # a bad config fails at construction (in the main process), not in a worker

    def pipeline_config(self):
        from ..pipeline.config import PipelineConfig, load_pipeline_config

        a = self._args
        overlay: dict = {"shield": {"enabled": a["shield"]}, "mpc": {"enabled": a["mpc"]}}
        if a["mpc_backend"] is not None:
            overlay["mpc"]["backend"] = a["mpc_backend"]
        llm = {k: a[k] for k in ("model", "adapter", "replan_every") if a[k] is not None}
        if llm:
            overlay["llm"] = llm
        base = load_pipeline_config(a["config"])
        return from_mapping(PipelineConfig, overlay, base=base, source=f"nuplan planner {self._name}")

    def _build_inner(self):
        from ..pipeline.planner import Align2ActPlanner as Pipeline

        cfg = self.pipeline_config()
        proposer = None
        if cfg.llm.enabled:  # loaded here (not in the first step), once per process
            key = (cfg.llm.model, cfg.llm.adapter, cfg.llm.dtype)
            if key not in _MODELS:
                _MODELS[key] = Pipeline(dataclasses.replace(cfg))._get_proposer()
            proposer = _MODELS[key]
        return Pipeline(cfg, proposer=proposer)


class Align2ActRulesPlanner(_AdapterPlanner):
    """Our `rules` planner (the shield's rule proposals scored by its rules) as a nuPlan planner."""

    _name = "align2act_rules"

    def __init__(self, config: str | None = None, map_radius: float = 120.0, max_agents: int = 32):
        super().__init__(map_radius=map_radius, max_agents=max_agents, config=config)
        self._build_inner()  # a bad config fails at construction

    def _build_inner(self):
        from ..pipeline.rules_planner import RulesPlanner

        return RulesPlanner(self._args["config"])
