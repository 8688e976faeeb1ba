"""Run every enabled rule on one trajectory against a prepared scene."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .blockage import Blockage, find_blockage, straddle_offsets
from .config import ShieldConfig
from .geometry import (
    FAST_PROJECTION_BUDGET,
    box_footprints,
    ego_footprints,
    polyline_arclength,
    project_to_polyline,
)
from .motion import Motion, interp_predictions
from .rules import (
    ParallelTraffic,
    collision_rule,
    drivable_area_rule,
    kinematics_rule,
    lane_boundary_rule,
    limits_at,
    prepare_boundaries,
    prepare_drivable_area,
    speed_limit_rule,
    traffic_light_rule,
)
from .rules.occlusion import OccluderCaps, find_occluders, occlusion_rule
from .types import (
    AgentPredictions,
    AgentType,
    CollisionReport,
    EgoSpec,
    Level,
    LightState,
    Maneuver,
    Map,
    TrafficLights,
    Violation,
)

_DEFAULT_TIMES = 0.1 * np.arange(1, 81)
# plain ints: an array compared with an IntEnum member takes numpy's slow path (several us a comparison)
_YELLOW, _RED = int(LightState.YELLOW), int(LightState.RED)
_EMPTY_MAP = Map()


def _times_key(times: np.ndarray) -> bytes:
    """A query time grid's key in the per-step caches (its values, as float64 bytes)."""
    return np.asarray(times, dtype=np.float64).tobytes()


class PreparedScene:
    """The scene in array form, with per-call caches (interpolated predictions, prepared geometry).
    Build one per planning step; it is cheap to build and reused by every rule and correction."""

    def __init__(self, ego: EgoSpec, agents: AgentPredictions | None, lights: TrafficLights | None,
                 map_: Map | None):
        self.ego = ego
        self.pose0 = np.asarray(ego.pose, float).reshape(3)
        self.v0 = float(ego.speed)
        self.a0 = float(ego.acceleration)
        if agents is None or len(agents) == 0:
            h = 80 if agents is None else np.asarray(agents.times).reshape(-1).size
            self.agent_ids = self.agent_types = np.zeros(0, int)
            self.agent_sizes = np.zeros((0, 2))
            self.agent_boxes = np.zeros((0, h, 3))
            self.agent_times = _DEFAULT_TIMES if agents is None else np.asarray(agents.times, float).reshape(-1)
            self.agent_valid = np.zeros((0, h), bool)
        else:
            self.agent_ids = np.asarray(agents.ids).astype(int).reshape(-1)
            self.agent_types = np.asarray(agents.types).astype(int).reshape(-1)
            sizes = np.abs(np.asarray(agents.sizes, float).reshape(-1, 2))
            boxes = np.asarray(agents.boxes, float)
            self.agent_times = np.asarray(agents.times, float).reshape(-1)
            n = self.agent_ids.size
            h = self.agent_times.size
            valid = np.ones((n, h), bool) if agents.valid is None else np.asarray(agents.valid, bool)
            # inconsistent shapes are a caller's bug: say which field, never guess (the shield's main call
            # turns this into its fallback level)
            for name, arr, shape in (("boxes", boxes, (n, h, 3)), ("types", self.agent_types, (n,)),
                                     ("sizes", sizes, (n, 2)), ("valid", valid, (n, h))):
                if arr.shape != shape:
                    raise ValueError(f"AgentPredictions.{name}: shape {arr.shape}, expected {shape} "
                                     f"({n} agents, {h} prediction times)")
            # non-finite predictions are treated as missing samples (one pass when everything is finite)
            fin_b, fin_s = np.isfinite(boxes), np.isfinite(sizes)
            if fin_b.all() and fin_s.all():
                self.agent_valid = valid
            else:
                self.agent_valid = valid & fin_b.all(axis=2) & fin_s.all(axis=1)[:, None]
                boxes = np.where(fin_b, boxes, 0.0)
                sizes = np.where(fin_s, sizes, 0.0)
            self.agent_boxes, self.agent_sizes = boxes, sizes
        if lights is None or len(lights) == 0:
            self.stop_lines = np.zeros((0, 2, 2))
            self.light_times = _DEFAULT_TIMES if lights is None else np.asarray(lights.times, float).reshape(-1)
            self.light_states = np.zeros((0, self.light_times.size), int)
            self.on_route = np.zeros(0, bool)
            self.lights_matter = False
        else:
            self.stop_lines = np.asarray(lights.stop_lines, float).reshape(-1, 2, 2)
            self.light_times = np.asarray(lights.times, float).reshape(-1)
            m = self.stop_lines.shape[0]
            self.light_states = np.asarray(lights.states).astype(int).reshape(m, -1)
            self.on_route = np.ones(m, bool) if lights.on_route is None else np.asarray(lights.on_route, bool)
            # only lines that are red or yellow at some time can be violated
            st = self.light_states[self.on_route]
            self.lights_matter = bool(((st == _YELLOW) | (st == _RED)).any())
        map_ = map_ if map_ is not None else _EMPTY_MAP
        self.route_xy = self.route_limits = None
        self._route_s = None
        self._uniform_limit: bool | None = None
        if map_.route is not None and np.asarray(map_.route.centerline).shape[0] >= 2:
            self.route_xy = np.asarray(map_.route.centerline, float)
            self.route_limits = np.asarray(map_.route.speed_limits, float).reshape(-1)
        self.lane_change_offsets = tuple(float(o) for o in map_.lane_change_offsets if np.isfinite(o) and o != 0)
        edges = map_.lane_edges
        self.lane_edges = None if edges is None or not (np.isfinite(edges).all() and edges[0] > 0 > edges[1]) else \
            (float(edges[0]), float(edges[1]))
        self.area = prepare_drivable_area(map_.drivable_area)
        self.segments, self.crossable, self.boundary_index = prepare_boundaries(map_.boundaries)
        t = self.agent_types
        self.agent_static = t == int(AgentType.STATIC_OBJECT)                       # (N,) masks read per call
        self.agent_vru = (t == int(AgentType.PEDESTRIAN)) | (t == int(AgentType.BICYCLE))
        self._agents_cache: dict = {}
        self._found: dict = {}  # (what, settings) -> the blockage or occluders found (see _once)
        self._ego_route_s: tuple[float, float] | None = None

    @property
    def route_s(self) -> np.ndarray | None:
        """Route centreline arc length (P,), computed on first use."""
        if self._route_s is None and self.route_xy is not None:
            self._route_s = polyline_arclength(self.route_xy)
        return self._route_s

    def agents_at(self, times: np.ndarray):
        """Agent box centres (N, T, 3) and validity (N, T) at the given times (cached per times array)."""
        key = _times_key(times)
        hit = self._agents_cache.get(key)
        if hit is None:
            hit = interp_predictions(self.agent_boxes, self.agent_valid, self.agent_times, times)
            self._agents_cache[key] = hit
        return hit

    def agent_footprints(self, times: np.ndarray):
        """At the given times (cached per times array, as agents_at): the agents' footprint corners (N, T, 4, 2)
        and the cosine and sine of their headings (N, T)."""
        key = ("footprints", _times_key(times))
        hit = self._agents_cache.get(key)
        if hit is None:
            ac, _ = self.agents_at(times)
            hit = box_footprints(ac, self.agent_sizes[:, 0], self.agent_sizes[:, 1])
            self._agents_cache[key] = hit
        return hit

    def blockage(self, cfg: ShieldConfig) -> Blockage | None:
        """The blockage of the ego's lane (shield.blockage) when `cfg` passes blocked lanes and there is room to
        pass (a parallel lane, or the ego lane's edges known), else None; computed once per step and setting."""
        pc = cfg.proposals
        if not pc.pass_blocked or not (self.lane_change_offsets or self.lane_edges):
            return None
        return self._once(_passable_blockage, cfg, pc.blocker_max_motion, pc.blocker_lookahead,
                          pc.blocker_clearance, pc.blocker_skew, pc.blocker_offcentre, pc.corridor_margin,
                          pc.straddle_margin, pc.pass_gap, cfg.parallel_min_lateral_gap)

    def occluders(self, cfg: ShieldConfig) -> OccluderCaps | None:
        """The occluders beside the ego's path (shield.rules.occlusion) when `cfg` is cautious of them, else
        None; computed once per step and setting."""
        pc = cfg.proposals
        if not pc.occluder_caution:
            return None
        return self._once(find_occluders, cfg, pc.occluder_speed, pc.occluder_min_length, pc.occluder_lateral,
                          pc.vru_caution_decel, pc.blocker_max_motion, pc.corridor_margin)

    def _once(self, find, cfg: ShieldConfig, *settings):
        """find(self, cfg), computed once per step for the settings it reads."""
        return self.memo((find, settings), lambda: find(self, cfg))

    def memo(self, key, make):
        """make(), computed once per step (this scene) for `key`."""
        if key not in self._found:
            self._found[key] = make()
        return self._found[key]

    @property
    def ego_route_s(self) -> float:
        """Arc length of the ego's rear axle projected on the route centreline (a route must be there)."""
        return self.ego_route_projection[0]

    @property
    def ego_route_projection(self) -> tuple[float, float]:
        """Arc length and lateral offset (+ left) of the ego's rear axle on the route centreline (a route must
        be there), projected once per step."""
        if self._ego_route_s is None:
            s, lat, _ = project_to_polyline(self.pose0[None, :2], self.route_xy, self.route_s)
            self._ego_route_s = (float(s[0]), float(lat[0]))
        return self._ego_route_s

    def route_progress(self, xy: np.ndarray) -> np.ndarray:
        """Arc length (...) along the route centreline of points (..., 2), from the ego's projection."""
        s, _, _ = project_to_polyline(xy.reshape(-1, 2), self.route_xy, self.route_s, budget=FAST_PROJECTION_BUDGET)
        return (s - self.ego_route_s).reshape(xy.shape[:-1])

    def speed_limits_at(self, xy: np.ndarray) -> np.ndarray:
        if self.route_xy is None:
            return np.full(xy.shape[0], np.nan)
        if self._uniform_limit is None:  # one limit along the whole route: known once per step, not per call
            lim = self.route_limits
            self._uniform_limit = bool(lim.size and (lim == lim[0]).all())
        if self._uniform_limit:
            return np.full(xy.shape[0], self.route_limits[0])
        return limits_at(xy, self.route_xy, self.route_limits)


def is_advisory(v: Violation) -> bool:
    """Reported but not requiring a correction: collision hazards, rear-side collision findings, jerk, and findings a
    rule marked advisory (critical side-by-side parallel traffic, see rules.collision.parallel_traffic)."""
    return (v.advisory or (v.rule == "collision" and (v.level == Level.HAZARD or v.detail == "rear"))
            # Jerk is a comfort bound, not a safety one (DESIGN §5 lists none): the MPC enforces it exactly,
            # and re-timing a proposal for it only costs progress.
            or (v.rule == "kinematics" and v.detail == "jerk"))


@dataclass
class CheckResult:
    violations: list                         # list[Violation]
    motion: Motion | None                 # None when the trajectory is structurally unusable
    collision: CollisionReport | None
    skipped: list                            # rules that could not run (missing context)

    @cached_property
    def blocking(self) -> list:
        """Violations that require a correction: everything except the advisory ones — collision hazards, any
        collision-rule finding on the ego's rear (an agent closing in from behind: not the ego's fault in
        nuPlan, and braking or swerving for it would only make things worse), and a car driving parallel in
        the next lane closer than the critical distance with a lateral gap that does not close. Found once (a
        result's violations are not changed after the check)."""
        return [v for v in self.violations if not is_advisory(v)]

    @property
    def passes(self) -> bool:
        return not self.blocking

    def count(self, level: Level, blocking_only: bool = False) -> int:
        vs = self.blocking if blocking_only else self.violations
        return sum(1 for v in vs if v.level == level)

    @property
    def severity_key(self) -> tuple:
        """Lower is better: (#collision, #critical, #blocking, summed relative excess of the blocking ones)."""
        excess = 0.0
        for v in self.blocking:
            if np.isfinite(v.value) and np.isfinite(v.threshold) and v.threshold >= 0 and v.rule != "lane_boundary":
                excess += abs(v.value - v.threshold) / max(abs(v.threshold), 1.0)
        return (self.count(Level.COLLISION, True), self.count(Level.CRITICAL, True), len(self.blocking),
                round(excess, 6))


def _passable_blockage(prep: PreparedScene, cfg: ShieldConfig) -> Blockage | None:
    """find_blockage, kept only where the ego can pass it: in a parallel lane, or inside its own lane
    (straddle_offsets). A blockage that cannot be passed is queued behind like any other standing vehicle."""
    b = find_blockage(prep, cfg)
    if b is None or prep.lane_change_offsets:
        return b
    pc = cfg.proposals
    return b if straddle_offsets(b, prep.lane_edges, 0.5 * prep.ego.width, pc.straddle_margin, pc.pass_gap,
                                 cfg.parallel_min_lateral_gap) else None


def check_trajectory(prep: PreparedScene, times, poses, maneuver=Maneuver.FOLLOW_LANE,
                     cfg: ShieldConfig | None = None) -> CheckResult:
    """All enabled rules on (times (T,), poses (T, 3) rear axle). Never raises on malformed trajectories:
    those give a CRITICAL kinematics violation and stop the other rules."""
    cfg = cfg or ShieldConfig()
    sw = cfg.rules
    viol, motion = kinematics_rule(prep.pose0, prep.v0, prep.a0, times, poses, cfg)
    if motion is None:
        return CheckResult(viol, None, None, ["collision", "traffic_light", "speed_limit", "drivable_area",
                                              "lane_boundary"])
    if not sw.kinematics:
        viol = []
    times = np.asarray(times, float)
    poses = np.asarray(poses, float)
    ego = prep.ego
    skipped = []
    # the box centres and corners at the current pose and along the trajectory, in one compiled pass
    c_all, corners, _, _ = ego_footprints(np.concatenate([prep.pose0[None], poses])[None], ego.rear_axle_to_center,
                                          ego.length, ego.width)
    c_all, centers, corners = c_all[0], c_all[0, 1:], corners[0, 1:]
    report = None
    if sw.collision:
        ac, av = prep.agents_at(times)
        par = (ParallelTraffic(cfg.parallel_heading_tolerance, cfg.parallel_min_lateral_gap, cfg.parallel_min_speed)
               if cfg.parallel_advisory else None)
        blocked = prep.blockage(cfg)
        passable = None if blocked is None else np.isin(prep.agent_ids, blocked.passable_ids)
        report = collision_rule(times, centers, ego.length, ego.width, prep.agent_ids, prep.agent_sizes, ac, av,
                                cfg.hazard_distance, cfg.critical_distance, ego_corners=corners,
                                agent_types=prep.agent_types, parallel=par, ego_speed=motion.speed,
                                passable=passable)   # the agents' corners where needed only
        viol += report.violations
    if sw.traffic_light and prep.lights_matter:
        viol += traffic_light_rule(prep.pose0, times, poses, motion.speed, prep.v0, ego.front_offset,
                                   0.5 * ego.width, prep.stop_lines, prep.light_states, prep.light_times,
                                   prep.on_route, cfg.comfort_decel, cfg.stop_line_margin)
    if sw.speed_limit:
        if prep.route_xy is None:
            skipped.append("speed_limit")
        else:
            lim = prep.speed_limits_at(poses[:, :2])
            viol += speed_limit_rule(times, motion.speed, motion.accel, lim, cfg.speed_tolerance,
                                     cfg.at_limit_band, cfg.accel_at_limit_tolerance, prep.v0,
                                     cfg.overspeed_slowdown_decel, cfg.overspeed_slowdown_delay)
    caps = prep.occluders(cfg)
    if caps is not None:
        viol += occlusion_rule(times, motion.speed, prep.route_progress(poses[:, :2]), caps)
    if sw.drivable_area:
        if prep.area is None:
            skipped.append("drivable_area")
        else:
            viol += drivable_area_rule(times, corners, prep.area, cfg.drivable_tolerance)
    if sw.lane_boundary and prep.segments.shape[0]:
        viol += lane_boundary_rule(times, c_all, prep.segments, prep.crossable, prep.boundary_index,
                                   Maneuver.parse(maneuver), prep.route_xy)
    return CheckResult(viol, motion, report, skipped)
