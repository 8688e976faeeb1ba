"""Procedural scenario generator: seed + type -> a checked Scenario (nuPlan's 14 Test14 types).

A type module fills a `Draft` (map, ego route, lights, traffic, driver); `finalize` turns the draft into
the logged expert (expert.plan_speed along the route with the draft's stop/lead/yield constraints), builds
the Scenario and runs every check (checks.check_scenario). A draft that fails is retried with the next
attempt's random stream; all randomness comes from `numpy.random.default_rng([type index, seed, attempt])`
(PCG64, the same on every machine) and arrays are rounded to 1e-9 so the saved bytes are reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import shapely

from ..importers.common import chain_centerline
from ..map import MapData
from ..scenario import AgentTracks, LightTimeline, Scenario
from ..scene import Route
from ..types import LightState
from ..vehicle import PACIFICA
from .agents import AgentLog
from .checks import check_scenario
from .expert import Driver, ScenarioGenerationError, ego_states_along, plan_speed
from .paths import ArcPath
from .roads import MapBuilder, join_paths

DT = 0.1
N_PAST = 20  # 2 s of history before the first simulated frame
N_ITER = 150  # 15 s simulated
N_FUTURE = 81  # > 8 s of log after the last simulated frame (open-loop horizon)
N_FRAMES = N_PAST + N_ITER + N_FUTURE
MAX_ATTEMPTS = 12

SCENARIO_TYPES = (
    "starting_left_turn", "starting_right_turn", "starting_straight_traffic_light_intersection_traversal",
    "stopping_with_lead", "high_lateral_acceleration", "high_magnitude_speed", "low_magnitude_speed",
    "traversing_pickup_dropoff", "waiting_for_pedestrian_to_cross", "behind_long_vehicle",
    "stationary_in_traffic", "near_multiple_vehicles", "changing_lane", "following_lane_with_lead",
)


@dataclass
class Draft:
    """What a type module builds; `finalize` derives the expert from it."""

    rng: np.random.Generator
    scenario_type: str
    builder: MapBuilder = field(default_factory=MapBuilder)
    route_lanes: list[int] = field(default_factory=list)
    ego_path: np.ndarray | None = None  # (P, 3) rear-axle path; default: the route lanes' centerlines
    ego_s0: float = 0.0  # where on the path the ego is at frame 0
    ego_v0: float = 10.0
    driver: Driver | None = None
    v_desired: float | np.ndarray | None = None
    agents: list[AgentLog] = field(default_factory=list)
    lights: dict[int, np.ndarray] = field(default_factory=dict)  # lane id -> (T,) LightState
    s_upper: np.ndarray = field(default_factory=lambda: np.full(N_FRAMES, np.inf))  # extra bounds on s
    yield_margin: float = 2.0  # m, front bumper to a yield zone
    yield_post_s: float = 1.0  # s the expert waits after a yielded agent has left its path
    yield_hold_s: float | None = None  # where the expert waits for yielded agents (e.g. its stop line)
    yield_full_stop: bool = True  # the expert comes to rest for a yielded pedestrian (not just slows)
    rest_windows: list[tuple[int, int]] = field(default_factory=list)  # frames in which the expert is at rest
    # v(last simulated frame) <= v(first) - end_speed_drop: nuPlan's LQR tracks speed with ~0.1 s of lag and
    # never corrects position, so log replay of a window that ends faster than it began falls behind the
    # log (progress < 1). None: the type needs the speed-up (e.g. a start from rest).
    end_speed_drop: float | None = 0.3
    # the route the planner is given, when it is not the expert's own path (the long-tail types: the route
    # follows the blocked lane, the expert leaves it); None: the expert's path, as the Test14 types have it
    route_path: np.ndarray | None = None
    stop_on_yellow: bool = True  # False: the expert drives on through the yellow (too close to stop comfortably)
    speed_caps: list[tuple[float, float, float]] = field(default_factory=list)  # (s_lo, s_hi, v) on the path
    instruction: str = "follow the route"
    metadata: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return N_FRAMES

    @property
    def times(self) -> np.ndarray:
        return np.arange(N_FRAMES) * DT

    def add(self, agent: AgentLog) -> AgentLog:
        self.agents.append(agent)
        return agent


def signal_states(t_green: list[tuple[float, float]], yellow_s: float = 3.0) -> np.ndarray:
    """(T,) LightState: green during each [start, end) (s since frame 0), yellow for `yellow_s` after, red else."""
    t = np.arange(N_FRAMES) * DT
    out = np.full(N_FRAMES, int(LightState.RED), np.int64)
    for start, end in t_green:
        out[(t >= start - 1e-9) & (t < end - 1e-9)] = int(LightState.GREEN)
        out[(t >= end - 1e-9) & (t < end + yellow_s - 1e-9)] = int(LightState.YELLOW)
    return out


def _route_limits(m: MapData, lanes: list[int], path: ArcPath) -> np.ndarray:
    """Speed limit `(P,)` on the path grid: the lowest limit of the route lanes near each point."""
    limits = np.full(len(path.s), np.inf)
    for lane_id in lanes:
        c = m.lanes[lane_id].centerline
        s, lat = path.project(c)
        lo, hi = float(s.min()), float(s.max())
        mask = (path.s >= lo - 0.5) & (path.s <= hi + 0.5)
        limits[mask] = np.minimum(limits[mask], m.speed_limit(lane_id))
    limits[np.isinf(limits)] = m.default_speed_limit
    return limits


def finalize(d: Draft, token: str) -> Scenario:
    m = d.builder.build()
    veh = PACIFICA
    raw = d.ego_path if d.ego_path is not None else join_paths([d.builder.lane_path(i) for i in d.route_lanes])
    path = ArcPath(raw, resample=0.5)
    legal = _route_limits(m, d.route_lanes, path)
    limits = legal.copy()
    for s_lo, s_hi, v_cap in d.speed_caps:  # where a careful driver goes slower than the limit (not a law)
        mask = (path.s >= s_lo) & (path.s <= s_hi)
        limits[mask] = np.minimum(limits[mask], v_cap)
    driver = d.driver or Driver.sample(d.rng)
    n = d.n
    front = veh.front_length
    s_up = d.s_upper.copy()
    # red and yellow lights on the route: stop before the line (the types never turn a light yellow while
    # the expert is too close to stop comfortably)
    for sl in m.stop_lines:
        lanes = [i for i in sl.lane_ids if i in d.route_lanes]
        if not lanes or lanes[0] not in d.lights:
            continue
        s_line = float(path.project(sl.line.mean(axis=0, keepdims=True))[0][0])
        stop = d.lights[lanes[0]] != int(LightState.GREEN)
        if not d.stop_on_yellow:
            # it drives on through the yellow, so the red after it is behind it (the checks verify it)
            states = d.lights[lanes[0]]
            stop = states == int(LightState.RED)
            yellow = np.nonzero(states == int(LightState.YELLOW))[0]
            if len(yellow):
                stop[yellow[0]:] = False
        s_up[stop] = np.minimum(s_up[stop], s_line - front - driver.stop_margin)
    lead_up = np.full(n, np.inf)
    rest = list(d.rest_windows)
    ped_holds: list[tuple[int, int, float]] = []
    for ag in d.agents:
        if ag.role == "lead":
            s, lat = path.project(ag.states[:, :2])
            ok = ag.valid & (np.abs(lat) < 2.5)
            bound = s - ag.size[0] / 2 - front - driver.min_gap
            lead_up[ok] = np.minimum(lead_up[ok], bound[ok])
        elif ag.role == "yield":
            corners = _corners(ag)
            s, lat = path.project(corners.reshape(-1, 2))
            s, lat = s.reshape(n, 4), lat.reshape(n, 4)
            occ = ag.valid & (np.abs(lat).min(axis=1) < veh.width / 2 + 0.9) & (s.max(axis=1) > 0)
            if not np.any(occ):
                continue
            s_occ = float(s[occ].min())
            k_in, k_out = np.nonzero(occ)[0][[0, -1]]
            lo = max(0, k_in - 10)
            hi = min(n, k_out + 1 + int(round(d.yield_post_s / DT)))
            bound = s_occ - front - d.yield_margin
            if d.yield_hold_s is not None:
                bound = min(bound, d.yield_hold_s - front - driver.stop_margin)
            if d.yield_full_stop and ag.kind == "pedestrian":
                # stop, not creep: held before the crosswalk from when the pedestrian comes near the ego's
                # path until it has left the crosswalk (+ the post time), at rest from when it steps into
                # the ego's lane until it is off the crosswalk
                near = ag.valid & (np.abs(lat).min(axis=1) < veh.width / 2 + 2.5) & (s.max(axis=1) > 0)
                lo = max(0, int(np.nonzero(near)[0][0]) - 10)
                if m.crosswalks:
                    cw = shapely.union_all([shapely.Polygon(c.polygon).buffer(0.5) for c in m.crosswalks])
                    walking = np.hypot(ag.states[:, 3], ag.states[:, 4]) > 0.1  # not once standing at the kerb
                    on = ag.valid & walking & shapely.contains_xy(cw, ag.states[:, 0], ag.states[:, 1])
                    on[:k_in] = False
                    if np.any(on):
                        k_out = max(int(k_out), int(np.nonzero(on)[0][-1]))
                hi = min(n, k_out + 1 + int(round(d.yield_post_s / DT)))
                ped_holds.append((int(k_in), int(k_out), bound))
            s_up[lo:hi] = np.minimum(s_up[lo:hi], bound)
    end_speed = None
    if d.end_speed_drop is not None and d.ego_v0 > 0.5:
        end_speed = (N_PAST, N_PAST + N_ITER - 1, float(d.end_speed_drop))
    s, v, a = plan_speed(path, limits, n, DT, d.ego_v0, driver, s_up, lead_up, s0=d.ego_s0,
                         v_desired=d.v_desired, end_speed=end_speed, rest=rest)
    if ped_holds:
        # a full stop, not a creep: from when the expert (as first planned) has come up to its hold point
        # while the pedestrian is in its lane until the pedestrian is off the crosswalk, it is at rest
        extra = []
        for k_in, k_out, bound in ped_holds:
            if s[k_out] < bound - 8.0:
                continue  # still well back when the pedestrian is off the crosswalk: no need to stop
            # where the first plan is slowest (it creeps up to the crosswalk, timed to the pedestrian)
            k_slow = k_in + int(np.argmin(v[k_in:k_out + 1]))
            extra.append((min(k_slow, k_out), k_out))
        if extra:
            s, v, a = plan_speed(path, limits, n, DT, d.ego_v0, driver, s_up, lead_up, s0=d.ego_s0,
                                 v_desired=d.v_desired, end_speed=end_speed, rest=sorted(rest + extra))
    if s[-1] > path.length - 2.0:
        raise ScenarioGenerationError("expert drove off the end of its route path")
    ego = ego_states_along(path, s, v, a, DT, veh.wheelbase)
    lane_ids = sorted(d.lights)
    lights = LightTimeline(np.array(lane_ids, np.int64),
                           np.stack([d.lights[i] for i in lane_ids], axis=1) if lane_ids
                           else np.zeros((n, 0), np.int64))
    agents = _tracks(d.agents, n)
    # The route centerline: where the route is a chain of successive lanes, their centerlines joined (what the
    # importers build from a log, and what a nuPlan planner rebuilds from the route's roadblocks: the same
    # scenario then gives the planner the same route in our simulator and in nuPlan's, docs/nuplan.md);
    # else (a lane change within a roadblock, a long-tail detour) the drawn route path from a little behind
    # the ego, about 1 m apart.
    chained = len(d.route_lanes) > 0 and all(b in m.lanes[a].successors
                                             for a, b in zip(d.route_lanes, d.route_lanes[1:]))
    if d.route_path is None and chained:
        route = Route(tuple(d.route_lanes), chain_centerline(m, list(d.route_lanes)), d.instruction)
    elif d.route_path is None:
        grid = np.arange(max(0.0, d.ego_s0 - 10.0), path.length, 1.0)
        route = Route(tuple(d.route_lanes), path.poses(grid), d.instruction)
    else:
        rp = ArcPath(d.route_path, resample=0.5)
        r0 = float(rp.project(ego[:1, :2])[0][0])
        route = Route(tuple(d.route_lanes), rp.poses(np.arange(max(0.0, r0 - 10.0), rp.length, 1.0)), d.instruction)
    meta = dict(d.metadata)
    meta.update(generator="align2act.scenarios.generator",
                driver={k: round(float(v_), 4) for k, v_ in driver.__dict__.items()})
    scenario = Scenario(token=token, scenario_type=d.scenario_type, map=m, timestamps=_round(np.arange(n) * DT),
                        ego_states=_round(ego), agents=agents, traffic_lights=lights, route=route, start_index=N_PAST,
                        num_iterations=N_ITER, dt=DT, metadata=meta)
    report = check_scenario(scenario, path, legal)
    if not report.ok:
        raise ScenarioGenerationError(f"{token}: " + "; ".join(report.failures[:3]))
    return scenario


def _corners(ag: AgentLog) -> np.ndarray:
    from ..frames import box_corners
    return box_corners(ag.states[:, :3], ag.size[0], ag.size[1])


def _round(x: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(x, np.float64), 9) + 0.0  # + 0.0 turns -0.0 into 0.0


def _tracks(agents: list[AgentLog], n: int) -> AgentTracks:
    if not agents:
        return AgentTracks.empty(n)
    states = np.stack([a.states for a in agents], axis=1)
    valid = np.stack([a.valid for a in agents], axis=1)
    states = np.where(valid[..., None], _round(states), np.nan)
    return AgentTracks(ids=np.arange(1, len(agents) + 1, dtype=np.int64) + 100,
                       types=np.array([int(a.agent_type) for a in agents], np.int64),
                       sizes=_round(np.array([a.size for a in agents], float)), states=states, valid=valid)


def _builders() -> dict[str, Callable[[Draft], None]]:
    from .kinds import BUILDERS
    return BUILDERS


LONGTAIL_INDEX_BASE = 1000  # the long-tail types' random streams never meet the Test14 types'


def type_index(scenario_type: str) -> int:
    from .kinds.longtail import LONGTAIL_TYPES
    if scenario_type in SCENARIO_TYPES:
        return SCENARIO_TYPES.index(scenario_type)
    if scenario_type in LONGTAIL_TYPES:
        return LONGTAIL_INDEX_BASE + LONGTAIL_TYPES.index(scenario_type)
    raise ValueError(f"scenario_type: unknown type {scenario_type!r} "
                     f"(known: {', '.join(SCENARIO_TYPES + LONGTAIL_TYPES)})")


def generate(scenario_type: str, seed: int) -> Scenario:
    """The built-in scenario `builtin/<scenario_type>/<seed>` (deterministic)."""
    ti = type_index(scenario_type)
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    build = _builders()[scenario_type]
    errors = []
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([ti, seed, attempt])
        d = Draft(rng=rng, scenario_type=scenario_type)
        try:
            build(d)
            d.metadata.update(seed=seed, attempt=attempt)
            return finalize(d, f"builtin-{scenario_type}-{seed}")
        except ScenarioGenerationError as exc:
            errors.append(str(exc))
    raise ScenarioGenerationError(f"builtin/{scenario_type}/{seed}: no clean scenario in {MAX_ATTEMPTS} attempts; "
                                  f"last: {errors[-1]}")
