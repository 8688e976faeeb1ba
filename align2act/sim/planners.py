"""Baseline planners and the planner registry.

- `log_replay`: the expert (an oracle: it reads the scenario's logged future).
- `constant_velocity`: keeps the current speed and heading.
- `idm`: IDM along the route centreline, stopping for red lights at their stop line and for the agent
  leading in its path; target speed = the lane's limit.

`get_planner(name, **kwargs)` builds one by name from the registry at the end of this module, which also
names the pipeline's `rules` and `align2act` planners by import path; `register_planner(name, factory)` adds
more. Keyword arguments a factory does not accept are dropped, so the CLI may pass `scenario=` to every
factory.
"""

from __future__ import annotations

import importlib
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..core.frames import wrap_angle
from ..core.idm import IDMParams, idm_rollout
from ..core.polyline import project_to_samples
from ..frames import box_corners
from ..map import polyline_arclength
from ..planning import PLAN_DT, PLAN_TIMES, Plan, PlanError, Planner, PlannerInitialization
from ..scenario import Scenario
from ..scene import Scene
from ..types import EgoIndex, LightState

NUM_POSES = len(PLAN_TIMES)


class LogReplayPlanner(Planner):
    """The expert: the log's current state followed by its next 8 s (extrapolated at constant velocity
    where the log ends). Needs the scenario: pass it to the constructor, or the simulator binds it.
    A scenario without a logged expert (CommonRoad: a planning problem) has no log to replay:
    `unavailable(scenario)` says why, and evaluate skips such scenarios instead of scoring failures."""

    name = "log_replay"

    def __init__(self, scenario: Scenario | None = None):
        self.scenario = scenario

    @staticmethod
    def unavailable(scenario: Scenario) -> str | None:
        """Why log replay is undefined on this scenario (no logged expert over its simulated frames), else None."""
        if not scenario.logs_expert():
            return f"scenario {scenario.token} has no logged expert ego to replay"
        return None

    def bind_scenario(self, scenario: Scenario) -> None:
        """Oracle hook the simulator calls before the first step."""
        self.scenario = scenario

    def plan(self, scene: Scene) -> Plan:
        sc = self.scenario
        if sc is None:
            raise PlanError("log_replay: no scenario bound (pass scenario= or run it through simulate)")
        frame = sc.start_index + scene.iteration
        last = min(frame + NUM_POSES - 1, sc.num_frames - 1)
        while last > frame and not sc.ego_valid[last]:
            last -= 1
        if last <= frame or not np.all(sc.ego_valid[frame:last + 1]):
            raise PlanError(f"log_replay: the log has no expert ego after frame {frame}")
        poses = np.empty((NUM_POSES, 3))
        # As nuPlan's LogFuturePlanner: the plan starts at the expert's current state, not the simulated
        # ego's, so the tracker corrects any drift from the log.
        poses[0] = sc.ego_states[frame, :3]
        k = last - frame
        poses[1:k + 1] = sc.ego_states[frame + 1:last + 1, :3]
        if k < NUM_POSES - 1:  # the log ends: continue at the last logged velocity
            end = sc.ego_states[last]
            v = end[EgoIndex.VELOCITY_X]
            t = PLAN_DT * np.arange(1, NUM_POSES - k)
            poses[k + 1:, 0] = end[0] + v * math.cos(end[2]) * t
            poses[k + 1:, 1] = end[1] + v * math.sin(end[2]) * t
            poses[k + 1:, 2] = end[2]
        return Plan(PLAN_TIMES.copy(), poses, info={"planner": self.name})


class ConstantVelocityPlanner(Planner):
    """Straight ahead along the current heading at the current speed."""

    name = "constant_velocity"

    def plan(self, scene: Scene) -> Plan:
        x, y, h = scene.ego.pose
        v = scene.ego.state[EgoIndex.VELOCITY_X]
        poses = np.column_stack([x + v * math.cos(h) * PLAN_TIMES, y + v * math.sin(h) * PLAN_TIMES,
                                 np.full(NUM_POSES, h)])
        return Plan(PLAN_TIMES.copy(), poses, speeds=np.full(NUM_POSES, v), info={"planner": self.name})


# nuPlan's IDM planner: like its agents but braking harder (decel_max 3); the lane's limit is its target
NUPLAN_PLANNER_IDM = IDMParams(target_speed=10.0, min_gap=1.0, headway=1.5, accel_max=1.0, decel_max=3.0)


@dataclass(frozen=True)
class IDMPlannerParameters:
    """nuPlan's IDM planner defaults, with the lane's speed limit as target (idm.target_speed where the route
    and the scene have none)."""

    idm: IDMParams = NUPLAN_PLANNER_IDM
    corridor_margin: float = 0.3  # m added to the ego half-width when testing what is in the path
    sample_spacing: float = 1.0  # m between route samples of the path ahead
    offset_decay_s: float = 2.0  # the plan pulls a lateral offset back onto the centreline over this time
    crossing_horizon_s: float = 3.0  # look this far along the agents' predictions for crossing agents


class IDMPlanner(Planner):
    """IDM along the route centreline; see the module docstring."""

    name = "idm"

    def __init__(self, params: IDMPlannerParameters | None = None):
        self.p = params or IDMPlannerParameters()
        self._route_key = None
        self._hint = None

    def initialize(self, initialization: PlannerInitialization) -> None:
        super().initialize(initialization)
        self._prepare(initialization.route, initialization.map)

    def _prepare(self, route, map_) -> None:
        """Resample the route centreline and locate the light stops along it."""
        p = self.p
        c = route.centerline
        s = polyline_arclength(c[:, :2])
        n = max(2, int(s[-1] / p.sample_spacing) + 1)
        q = p.sample_spacing * np.arange(n)
        head = np.unwrap(c[:, 2])
        self._path = np.column_stack([np.interp(q, s, c[:, 0]), np.interp(q, s, c[:, 1]), np.interp(q, s, head)])
        self._length = float(q[-1])
        self._route = route
        # Route lane of each sample, for speed limits and lights.
        lane_at = np.full(n, route.lane_ids[0] if route.lane_ids else -1, dtype=np.int64)
        best = np.full(n, np.inf)
        for lid in route.lane_ids:
            cl = map_.lanes[lid].centerline
            d = np.min(np.linalg.norm(self._path[:, None, :2] - cl[None], axis=-1), axis=1)
            better = d < best - 1e-6
            lane_at[better], best[better] = lid, d[better]
        limits = {lid: map_.lanes[lid].speed_limit for lid in route.lane_ids}
        self._limit_at = np.array([limits.get(int(l), np.nan) for l in lane_at])
        # Stops: per route lane, its stop line projected on the route (else the lane's entry).
        stop_mid: dict[int, np.ndarray] = {}
        for sl in map_.stop_lines:
            for lid in sl.lane_ids:
                stop_mid.setdefault(lid, sl.line.mean(axis=0))
        self._stops: list[tuple[int, float]] = []
        for lid in dict.fromkeys(route.lane_ids):
            hits = np.nonzero(lane_at == lid)[0]
            if not len(hits):
                continue
            s_stop = float(hits[0] * p.sample_spacing)
            if lid in stop_mid:
                lon, lat = project_to_samples(stop_mid[lid], self._path, p.sample_spacing)
                if abs(float(lat)) < 4.0:
                    s_stop = float(lon)
            self._stops.append((lid, s_stop))
        self._route_key = id(route)
        self._hint: float | None = None

    def _crossing_obstacles(self, agents, window: np.ndarray, lo: int, s0: float, half_w: float,
                            front: float) -> list[tuple[float, float]]:
        """Agents not moving along the route (crossing pedestrians, cross traffic) whose predicted centre
        enters the corridor ahead within `crossing_horizon_s`: a standing obstacle where they enter."""
        p = self.p
        if agents.predictions is None or not len(agents):
            return []
        use = agents.prediction_times <= p.crossing_horizon_s + 1e-9
        if not np.any(use):
            return []
        step = max(1, int(round(0.5 / PLAN_DT)))
        cols = np.nonzero(use)[0][step - 1::step]
        pred = agents.predictions[:, cols, :2]  # (N, P, 2)
        ok = agents.prediction_valid[:, cols]
        radius = 0.5 * agents.sizes[:, 1]
        lon, lat = project_to_samples(pred, window, p.sample_spacing)
        lon = lon + lo * p.sample_spacing - s0
        inside = ok & (np.abs(lat) < half_w + radius[:, None]) & (lon > front)
        out = []
        for j in np.nonzero(np.any(inside, axis=1))[0]:
            k = int(np.clip(round(float(np.min(lon[j][inside[j]])) / p.sample_spacing) + lo, 0, len(self._path) - 1))
            hp = self._path[k, 2]
            vx, vy = agents.states[j, 3], agents.states[j, 4]
            speed = math.hypot(vx, vy)
            if speed > 0.3 and abs(vx * math.cos(hp) + vy * math.sin(hp)) > 0.7 * speed:
                continue  # moving along the route: handled as a lead when it is in the corridor
            out.append((float(np.min(lon[j][inside[j]])) - radius[j] - front, 0.0))
        return out

    def _locate(self, point: np.ndarray) -> tuple[float, float]:
        """Arc length and lateral offset of a point on the route; searched near the last answer first."""
        sp = self.p.sample_spacing
        if self._hint is not None:
            lo = max(0, int((self._hint - 20.0) / sp))
            hi = min(len(self._path), int((self._hint + 60.0) / sp) + 1)
            lon, lat = project_to_samples(point, self._path[lo:hi], sp)
            lon = float(lon) + lo * sp
            if abs(float(lat)) < 5.0 and lo * sp < lon < (hi - 1) * sp:
                self._hint = lon
                return lon, float(lat)
        lon, lat = project_to_samples(point, self._path, sp)
        self._hint = float(lon)
        return float(lon), float(lat)

    def plan(self, scene: Scene) -> Plan:
        p = self.p
        if self._route_key != id(scene.route):
            self._prepare(scene.route, scene.map)
        veh = scene.vehicle
        ego = scene.ego.state
        v0 = max(float(ego[EgoIndex.VELOCITY_X]), 0.0)
        s0, lat0 = self._locate(ego[:2])
        front = veh.front_length  # rear axle to front bumper
        half_w = veh.width / 2.0 + p.corridor_margin

        # The leading obstacle along the path: (distance from the ego's front bumper, speed).
        obstacles: list[tuple[float, float]] = [(self._length - s0 - front, 0.0)]  # end of the route
        agents = scene.agents
        if len(agents):
            st = agents.states
            lo = max(0, int(s0 / p.sample_spacing) - 5)
            hi = min(len(self._path), lo + int((v0 * 8.0 + 50.0) / p.sample_spacing))
            window = self._path[lo:hi]
            # Pass 1: centres; keep agents whose bounding circle can reach the corridor ahead.
            radius = 0.5 * np.hypot(agents.sizes[:, 0], agents.sizes[:, 1])
            lon_c, lat_c = project_to_samples(st[:, :2], window, p.sample_spacing)
            lon_c = lon_c + lo * p.sample_spacing - s0
            cand = np.nonzero((np.abs(lat_c) < half_w + radius) & (lon_c > -radius))[0]
            if len(cand):
                sub = st[cand]
                corners = box_corners(sub[:, :3], agents.sizes[cand, 0], agents.sizes[cand, 1])
                pts = np.concatenate([sub[:, None, :2], corners, 0.5 * (corners + np.roll(corners, -1, axis=1))],
                                     axis=1)
                lon, lat = project_to_samples(pts, window, p.sample_spacing)
                lon = lon + lo * p.sample_spacing - s0  # relative to the ego's rear axle
                inside = (np.abs(lat) < half_w) & (lon > 0.0)
                for c in np.nonzero(np.any(inside, axis=1))[0]:
                    j = cand[c]
                    d = float(np.min(lon[c][inside[c]])) - front
                    k = int(np.clip(round((s0 + d) / p.sample_spacing), 0, len(self._path) - 1))
                    hp = self._path[k, 2]
                    v_along = st[j, 3] * math.cos(hp) + st[j, 4] * math.sin(hp)
                    obstacles.append((d, max(v_along, 0.0)))
            obstacles.extend(self._crossing_obstacles(agents, window, lo, s0, half_w, front))
        for lid, s_stop in self._stops:
            if scene.traffic_lights.state_of(lid) == LightState.RED and s_stop - s0 > front - 0.5:
                obstacles.append((s_stop - s0 - front, 0.0))
        gap0, lead_v = min(obstacles, key=lambda o: o[0])

        # Target: the lane's limit (the scene's where the route sample has none).
        k0 = int(np.clip(round(s0 / p.sample_spacing), 0, len(self._path) - 1))
        target = self._limit_at[k0]
        if not np.isfinite(target):
            target = scene.speed_limit if np.isfinite(scene.speed_limit) else p.idm.target_speed

        # Roll IDM forward; the lead keeps its speed along the path.
        s, v = idm_rollout(v0, float(target), float(gap0), float(lead_v), p.idm, PLAN_DT, NUM_POSES - 1)
        s, v = s[0], v[0]

        # Poses on the centreline, with the current lateral / heading offset decaying smoothly.
        arc = np.clip(s0 + s, 0.0, self._length)
        q = arc / p.sample_spacing
        x = np.interp(q, np.arange(len(self._path)), self._path[:, 0])
        y = np.interp(q, np.arange(len(self._path)), self._path[:, 1])
        h = np.interp(q, np.arange(len(self._path)), self._path[:, 2])
        w = 0.5 * (1.0 + np.cos(np.pi * np.clip(PLAN_TIMES / p.offset_decay_s, 0.0, 1.0)))
        x = x - np.sin(h) * lat0 * w
        y = y + np.cos(h) * lat0 * w
        dh = ego[EgoIndex.HEADING] - h[0]
        dh = math.atan2(math.sin(dh), math.cos(dh))
        h = h + dh * w
        poses = np.column_stack([x, y, wrap_angle(h)])
        poses[0] = ego[:3]
        return Plan(PLAN_TIMES.copy(), poses, speeds=v,
                    info={"planner": self.name, "lead_gap_m": float(gap0), "lead_speed": float(lead_v),
                          "target_speed": float(target)})


# --------------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------------

PlannerFactory = Callable[..., Planner]
# name -> factory, or "package.module:attribute" of one, imported when the planner is first built (the
# pipeline's planners import the shield and the MPC, which the baselines do not need).
_REGISTRY: dict[str, PlannerFactory | str] = {}


def register_planner(name: str, factory: PlannerFactory | str, overwrite: bool = False) -> None:
    """Make `get_planner(name, ...)` build a planner with `factory(**kwargs)`; `factory` may be a dotted path
    "package.module:attribute", imported on first use (an import error there propagates unchanged)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"planner name: must be a non-empty string, got {name!r}")
    if isinstance(factory, str):
        if factory.count(":") != 1 or not all(factory.split(":")):
            raise ValueError(f"planner {name!r}: factory path must be 'package.module:attribute', got {factory!r}")
    elif not callable(factory):
        raise ValueError(f"planner {name!r}: factory must be callable or a 'module:attribute' path, got {factory!r}")
    if name in _REGISTRY and not overwrite and _REGISTRY[name] != factory:
        raise ValueError(f"planner name: {name!r} is already registered")
    _REGISTRY[name] = factory


def planner_names() -> list[str]:
    return sorted(_REGISTRY)


def _resolve(name: str) -> PlannerFactory:
    factory = _REGISTRY[name]
    if isinstance(factory, str):
        module_name, attribute = factory.split(":")
        module = importlib.import_module(module_name)  # errors propagate: a broken planner must show as broken
        try:
            factory = getattr(module, attribute)
        except AttributeError:
            raise ImportError(f"planner {name!r}: module {module_name!r} has no attribute {attribute!r}") from None
        _REGISTRY[name] = factory
    return factory


def get_planner(name: str, **kwargs) -> Planner:
    """Build the planner registered as `name`; keyword arguments it does not accept are dropped."""
    if name not in _REGISTRY:
        raise ValueError(f"planner: unknown planner {name!r} (known: {', '.join(sorted(_REGISTRY))})")
    factory = _resolve(name)
    try:
        sig = inspect.signature(factory)
        if not any(prm.kind is inspect.Parameter.VAR_KEYWORD for prm in sig.parameters.values()):
            kwargs = {k: v for k, v in kwargs.items() if k in sig.parameters}
    except (TypeError, ValueError):
        pass
    return factory(**kwargs)


register_planner("log_replay", LogReplayPlanner)
register_planner("constant_velocity", ConstantVelocityPlanner)
register_planner("idm", IDMPlanner)
register_planner("rules", "align2act.pipeline.rules_planner:RulesPlanner")
register_planner("align2act", "align2act.pipeline.planner:Align2ActPlanner")


def _nuplan_planner(**kwargs) -> Planner:
    """nuPlan's own planners (`align2act.nuplan.foreign.NuplanPlanner`); without nuplan-devkit, a one-line
    error that says how to install it (a missing optional dependency is bad input, not a bug)."""
    import importlib.util

    try:
        found = importlib.util.find_spec("nuplan") is not None
    except (ImportError, ValueError, AttributeError):  # e.g. sys.modules["nuplan"] = None
        found = False
    if not found:
        raise ValueError("planner 'nuplan' runs nuPlan's own planners and needs nuplan-devkit, which is not on "
                         "PyPI (README, 'Use with nuPlan')")
    factory = importlib.import_module("align2act.nuplan.foreign").NuplanPlanner
    return factory(**kwargs)


register_planner("nuplan", _nuplan_planner)   # nuPlan's own planners (needs nuplan-devkit)
