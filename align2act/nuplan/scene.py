"""nuPlan's planner input (history buffer, tracked objects, traffic lights, map API) -> our Scene.

The per-object conversions (ego state, tracked object, light status, the map near a point) are the
importer's (`align2act.importers.nuplan`): one conversion of nuPlan objects to ours for both.

Choices:
- Map: the content within `map_radius` m of the ego, converted once and kept while the ego stays within
  `rebuild_m` of where it was converted (the map is static; converting it is the adapter's largest cost).
- Agents: by track token, given stable int ids for the planner's life (1, 2, ... in order of first
  sight); history from the observation buffer; the `max_agents` nearest; predictions by
  `align2act.scene.predict` (a turn in progress kept and fading, else constant velocity), as our simulator
  gives the planner.
- Route: the lanes of the route's roadblocks that lead on along the route from the ego's lane
  (`route_lanes`), chosen at the first step and then kept, start and all, while the ego stays within
  `route_keep_m` of it (extended at its end; chosen anew, counted in `route_changes`, only when the ego
  leaves it): our simulator's route is fixed for the whole run, and a chain re-chosen each step would jump
  to a neighbour lane of the same roadblock whenever the ego cuts a turn; the same Route object while it is
  unchanged. With no usable route roadblock near the ego, the ego's lane extended by its best-aligned
  successors (a counted, logged fallback).
- History: the last `history_s` (2 s, 21 states) of nuPlan's buffer, which holds one interval more (2.1 s).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from ..frames import wrap_angle
from ..importers.common import ScenarioImportError, chain_centerline, extend_chain
from ..importers.nuplan import NuplanMap, agent_record, ego_state_row, light_state, map_from_nuplan
from ..map import MapData, polyline_headings
from ..scene import Agents, EgoState, Route, Scene, TrafficLights, predict
from ..types import AGENT_STATE_DIM
from ..vehicle import PACIFICA

log = logging.getLogger(__name__)


def route_lanes(map_data: MapData, roadblock_of: dict[int, str], route_ids: list[str], pose: np.ndarray,
                extra_m: float = 300.0, start: int | None = None) -> list[int]:
    """Our lane ids of the route from the ego's pose `(3,)`: a chain along successors through the route's
    roadblocks (in route order), starting at the ego's lane when that lane leads on along the route, else
    at the nearest lane of the ego's roadblock that does (the route then asks for a lane change). Empty
    when no lane of the route's roadblocks is in the map. `start`: a route lane to start the chain at
    instead (to extend a kept chain from its last lane)."""
    order: dict[str, int] = {}
    for rb in route_ids:
        order.setdefault(str(rb), len(order))
    lanes = {i: ln for i, ln in map_data.lanes.items() if roadblock_of.get(i) in order}
    if not lanes:
        return []
    rank = {i: order[roadblock_of[i]] for i in lanes}
    last = max(rank.values())
    good: dict[int, bool] = {}

    def leads_on(i: int, depth: int = 0) -> bool:
        """The lane reaches the farthest route roadblock in the map along successors on the route."""
        if i in good:
            return good[i]
        good[i] = rank[i] == last  # provisional: breaks cycles
        if not good[i] and depth < 200:
            good[i] = any(leads_on(s, depth + 1) for s in lanes[i].successors if s in lanes and rank[s] >= rank[i])
        return good[i]

    def cost(i: int) -> float:
        c = lanes[i].centerline
        d = np.linalg.norm(c - pose[:2], axis=1)
        k = int(np.argmin(d))
        return float(d[k] + 2.0 * abs(wrap_angle(pose[2] - polyline_headings(c)[k])))

    given = start is not None and start in lanes
    if not given:
        containing = [i for i in map_data.lanes_containing(pose[:2]) if i in lanes]
        start = min(containing or lanes, key=cost)
    if not given and not leads_on(start):  # a lane change: the nearest neighbour (either side) that leads on
        best, best_steps = None, 99
        for side in ("left_neighbor", "right_neighbor"):
            cur, steps = start, 0
            while True:
                cur = getattr(map_data.lanes[cur], side)
                steps += 1
                if cur is None or cur not in lanes or steps > 6:
                    break
                if leads_on(cur) and steps < best_steps:
                    best, best_steps = cur, steps
                    break
        if best is not None:
            start = best
    chain, run = [start], 0.0
    while run < extra_m:
        cur = map_data.lanes[chain[-1]]
        succ = [s for s in cur.successors if s in lanes and s not in chain and rank[s] >= rank[chain[-1]]]
        if not succ:
            break
        end_h = polyline_headings(cur.centerline)[-1]
        nxt = min(succ, key=lambda s: (not leads_on(s), rank[s],
                                       abs(wrap_angle(polyline_headings(lanes[s].centerline)[0] - end_h))))
        chain.append(nxt)
        run += lanes[nxt].length
    return chain


@dataclass
class SceneBuilder:
    """Builds our Scene from nuPlan's PlannerInput, one per step; keeps the converted map and the agent ids."""

    map_api: Any
    route_roadblock_ids: list[str]
    mission_goal: Any = None
    map_radius: float = 120.0
    rebuild_m: float = 30.0
    max_agents: int = 32
    history_s: float = 2.0
    route_keep_m: float = 5.0
    route_ahead_m: float = 150.0
    stats: dict[str, int] = field(default_factory=lambda: {"route_fallbacks": 0, "route_changes": 0,
                                                           "map_builds": 0})
    _nmap: NuplanMap | None = None
    _map_center: np.ndarray | None = None
    _stop_cache: tuple | None = None
    _agent_ids: dict[str, int] = field(default_factory=dict)
    _t0_us: int | None = None
    _route_keys: tuple | None = None
    _route_obj: Route | None = None

    # -- pieces ----------------------------------------------------------------------------------

    def nuplan_map(self, xy: np.ndarray) -> NuplanMap:
        if self._nmap is None or np.linalg.norm(xy - self._map_center) > self.rebuild_m:
            self._nmap = map_from_nuplan(self.map_api, xy[None], self.map_radius,
                                         f"nuplan map {getattr(self.map_api, 'map_name', '?')}")
            self._map_center = np.array(xy, dtype=np.float64)
            self._stop_cache = None
            self.stats["map_builds"] += 1
        return self._nmap

    def lights(self, nmap: NuplanMap, traffic_light_data) -> tuple[TrafficLights, MapData]:
        ids, states = [], []
        for st in traffic_light_data or ():
            lane = nmap.lane_id(st.lane_connector_id)
            if lane is not None and lane not in ids:
                ids.append(lane)
                states.append(int(light_state(st.status)))
        controlled = frozenset(nmap.has_lights | set(ids))
        if self._stop_cache is None or self._stop_cache[0] != controlled:
            self._stop_cache = (controlled, nmap.with_stop_lines(set(controlled))[0])
        return TrafficLights(np.array(ids, np.int64), np.array(states, np.int64)), self._stop_cache[1]

    def route(self, nmap: NuplanMap, map_data: MapData, pose: np.ndarray, history_poses: np.ndarray) -> Route:
        """The route: the lane chain chosen at the first step, kept while the ego stays within `route_keep_m`
        of it (its start fixed, extended at its end as the ego nears it), chosen anew by `route_lanes` only
        when the ego leaves it or a lane of it leaves the converted map. The same Route object while the
        chain and its lanes' geometry do not change."""
        chain = self._kept_chain(nmap, map_data, pose)
        if chain is None:
            chain = route_lanes(map_data, nmap.roadblock_of, self.route_roadblock_ids, pose)
            if self._route_keys is not None and chain:
                self.stats["route_changes"] += 1
        self._route_keys = None
        if not chain:
            self.stats["route_fallbacks"] += 1
            if self.stats["route_fallbacks"] == 1:
                log.warning("align2act: no lane of the route's %d roadblocks lies within %.0f m of the ego; "
                            "following the ego's lane instead (counted in route_fallbacks)",
                            len(self.route_roadblock_ids), self.map_radius)
            chain = extend_chain(map_data, [map_data.nearest_lane(pose)], 300.0)
        else:  # kept (by nuPlan's lane keys: our ids may differ after the map is converted anew)
            key_of = {v: k for k, v in nmap.id_of.items()}
            self._route_keys = tuple(key_of.get(i, i) for i in chain)
        goal = None
        if self.mission_goal is not None:
            g = self.mission_goal
            goal = np.array([float(g.x), float(g.y), float(g.heading)])
        line = chain_centerline(map_data, chain)
        if len(line) < 2:
            line = history_poses[:, :2] if len(history_poses) >= 2 else np.array([pose[:2], pose[:2] + 1.0])
        last = self._route_obj
        if (last is not None and last.lane_ids == tuple(chain) and last.centerline.shape[0] == len(line)
                and np.array_equal(last.centerline[:, :2], line[:, :2])
                and ((goal is None and last.goal is None) or (goal is not None and last.goal is not None
                                                               and np.array_equal(goal, last.goal)))):
            return last  # the same object: the planner's per-route caches stay valid
        self._route_obj = Route(lane_ids=tuple(chain), centerline=line, goal=goal)
        return self._route_obj

    def _kept_chain(self, nmap: NuplanMap, map_data: MapData, pose: np.ndarray) -> list[int] | None:
        """The previous step's chain in this map's lane ids when the ego is still on it (within
        `route_keep_m` of its centerline, not past its end), extended when less than `route_ahead_m` of it
        is left ahead; None when it has to be chosen anew."""
        if self._route_keys is None:
            return None
        ids = [nmap.id_of.get(k) if isinstance(k, str) else k for k in self._route_keys]
        while ids and (ids[0] is None or ids[0] not in map_data.lanes):  # behind the ego, out of the crop
            ids.pop(0)
        if not ids or any(i is None or i not in map_data.lanes for i in ids):
            return None
        line = shapely.LineString(chain_centerline(map_data, ids)[:, :2])
        ego = shapely.Point(float(pose[0]), float(pose[1]))
        s = line.project(ego)
        if line.distance(ego) > self.route_keep_m or s >= line.length - 1e-6:
            return None
        if line.length - s < self.route_ahead_m:  # extend from the last lane (the chain's start stays)
            more = route_lanes(map_data, nmap.roadblock_of, self.route_roadblock_ids, pose, extra_m=300.0,
                               start=ids[-1])
            ids += [i for i in more[1:] if i not in ids]
        return ids

    def agents(self, observations: list, times: np.ndarray, reference: np.ndarray) -> Agents:
        """Tracked objects of the buffer's observations -> Agents, the `max_agents` nearest `reference`."""
        frames = []
        for obs in observations:
            objs = getattr(getattr(obs, "tracked_objects", None), "tracked_objects", None)
            frames.append(list(objs) if objs is not None else [])
        current: dict[str, tuple] = {}
        for obj in frames[-1]:
            try:
                token, kind, state, size = agent_record(obj)
            except (AttributeError, TypeError, ValueError):
                continue
            if kind is None or not (np.all(np.isfinite(state)) and np.all(np.isfinite(size)) and np.all(size > 0)):
                continue
            current[token] = (kind, state, size)
        if not current:
            return Agents.empty()
        tokens = sorted(current, key=lambda t: float(np.hypot(*(current[t][1][:2] - reference[:2]))))
        tokens = tokens[: self.max_agents]
        for t in tokens:
            self._agent_ids.setdefault(t, len(self._agent_ids) + 1)
        col = {t: j for j, t in enumerate(tokens)}
        hist = np.zeros((len(tokens), len(frames), AGENT_STATE_DIM))
        valid = np.zeros((len(tokens), len(frames)), bool)
        for s, objs in enumerate(frames):
            for obj in objs:
                j = col.get(str(getattr(obj, "track_token", "")))
                if j is None:
                    continue
                try:
                    _, _, state, _ = agent_record(obj)
                except (AttributeError, TypeError, ValueError):
                    continue
                if np.all(np.isfinite(state)):
                    hist[j, s], valid[j, s] = state, True
        hist[:, -1] = [current[t][1] for t in tokens]
        valid[:, -1] = True
        return Agents(np.array([self._agent_ids[t] for t in tokens], np.int64),
                      np.array([int(current[t][0]) for t in tokens], np.int64),
                      np.array([current[t][2] for t in tokens]), hist[:, -1].copy(),
                      np.where(valid[..., None], hist, 0.0), times, valid)

    # -- the scene -------------------------------------------------------------------------------

    def build(self, current_input: Any) -> Scene:
        history = current_input.history
        egos = list(history.ego_states)
        if not egos:
            raise ScenarioImportError("nuplan planner input: field 'history.ego_states' is empty")
        rows = np.array([ego_state_row(e) for e in egos])
        if not np.all(np.isfinite(rows[-1])):
            raise ScenarioImportError(f"nuplan planner input: field 'history.ego_states[-1]' is not finite: "
                                      f"{rows[-1].tolist()}")
        stamps = np.array([int(e.time_point.time_us) for e in egos], dtype=np.int64)
        # nuPlan's buffer holds one interval more than its duration (2.1 s for 2 s): the Scene gets the last
        # `history_s`, as our simulator gives it
        keep = np.all(np.isfinite(rows), axis=1) & (stamps >= stamps[-1] - int(round(self.history_s * 1e6)) - 1000)
        keep[-1] = True
        rows, stamps = rows[keep], stamps[keep]
        times = (stamps - stamps[-1]) * 1e-6
        now_us = int(current_input.iteration.time_point.time_us)
        if self._t0_us is None:
            self._t0_us = now_us
        time_s = (now_us - self._t0_us) * 1e-6
        ego = rows[-1]
        nmap = self.nuplan_map(ego[:2])
        lights, map_data = self.lights(nmap, current_input.traffic_light_data)
        route = self.route(nmap, map_data, ego[:3], rows[:, :3])
        obs = list(history.observations)
        if len(obs) == len(keep):  # the buffer holds one observation per ego state
            obs = [o for o, k in zip(obs, keep) if k]
            agent_times = times
        else:
            obs, agent_times = obs[-1:], times[-1:]
        agents = predict(self.agents(obs, agent_times, ego) if obs else Agents.empty())
        return Scene(ego=EgoState(ego, time_s), ego_history=rows, history_times=times, agents=agents, map=map_data,
                     traffic_lights=lights, route=route, speed_limit=speed_limit_at(map_data, route, ego),
                     iteration=int(current_input.iteration.index), time_s=time_s, vehicle=PACIFICA,
                     scenario_token="nuplan", scenario_type="nuplan")


def speed_limit_at(map_data: MapData, route: Route, pose: np.ndarray) -> float:
    """As Scenario.speed_limit_at: the highest limit of the route lanes containing the ego (else of any lane
    containing it, else the map default)."""
    containing = map_data.lanes_containing(pose[:2])
    candidates = [i for i in containing if i in route.lane_ids] or containing
    if not candidates:
        return map_data.default_speed_limit
    return float(max(map_data.speed_limit(i) for i in candidates))
