"""Agents of the simulator: log replay (non-reactive) and reactive IDM vehicles (nuPlan semantics).

Reactive mode follows nuPlan's IDM agents: every vehicle present at the first simulated frame is snapped
to the centreline of its lane and driven by IDM along a lane path; its leading obstacle is the nearest
thing intersecting its path ahead (the ego, other agents, the stop line of a red light on its path, or the
path's end); pedestrians, bicycles, static objects — and vehicles that cannot be put on a lane — replay
the log. Agreement with nuPlan's agents is exact (docs/nuplan.md, "Reactive mode"): its route horizon, gap
by polygon distance from the projected footprint, update order and timing. Differences from nuPlan: the lane
path follows the lanes the agent's own log visits (then the straightest successors), bicycles and off-map
vehicles replay instead of being dropped (and the IDM agents treat them as obstacles).

Everything per step is vectorised over agents: paths are padded `(M, P)` vertex arrays searched with one
sorted key, the footprints, corridors and distances are shapely array operations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..core.frames import wrap_angle
from ..core.idm import IDMParams, idm_accel
from ..frames import box_corners, rear_axle_to_center
from ..map import MapData, polyline_arclength, polyline_headings
from ..scenario import Scenario
from ..types import AgentType, EgoIndex, LightState

# plain ints: an array (or its element) compared with an IntEnum member takes numpy's slow path for the
# member, several us a comparison at every simulation step
_VEHICLE, _GREEN, _RED = int(AgentType.VEHICLE), int(LightState.GREEN), int(LightState.RED)

# nuPlan's IDM agents (DESIGN §7); the lane's speed limit is the target where it has one
NUPLAN_AGENT_IDM = IDMParams(target_speed=10.0, min_gap=1.0, headway=1.5, accel_max=1.0, decel_max=2.0)


@dataclass(frozen=True)
class IDMParameters:
    """nuPlan's IDM agent defaults: the IDM itself and how the agents' paths and leaders are found."""

    idm: IDMParams = NUPLAN_AGENT_IDM
    min_path_length: float = 20.0  # m: the route is extended while less than this + target * headway is left
    range_radius: float = 100.0  # m: agents farther than this from the ego are removed (nuPlan)


class ReplayAgents:
    """Non-reactive agents: the log, frame by frame."""

    reactive = False

    def __init__(self, scenario: Scenario):
        self.scenario = scenario

    def initial(self, out_states: np.ndarray, out_valid: np.ndarray) -> None:
        """Write the agents at the first simulated frame."""
        k0 = self.scenario.start_index
        out_states[:] = self.scenario.agents.states[k0]
        out_valid[:] = self.scenario.agents.valid[k0]

    def step(self, frame: int, ego_state: np.ndarray, now_states: np.ndarray, now_valid: np.ndarray,
             out_states: np.ndarray, out_valid: np.ndarray) -> None:
        """Write the agents of `frame + 1` into `out_states (N, 5)` / `out_valid (N,)`."""
        out_states[:] = self.scenario.agents.states[frame + 1]
        out_valid[:] = self.scenario.agents.valid[frame + 1]


class _LaneSegments:
    """Per-lane centreline segments, computed once, for nearest-lane matching."""

    def __init__(self, map_: MapData):
        self.map = map_
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    def _get(self, lane_id: int):
        hit = self._cache.get(lane_id)
        if hit is None:
            c = self.map.lanes[lane_id].centerline
            seg = np.diff(c, axis=0)
            hit = (c[:-1], seg, np.maximum(np.sum(seg**2, axis=1), 1e-12), np.arctan2(seg[:, 1], seg[:, 0]))
            self._cache[lane_id] = hit
        return hit

    def distance_heading(self, lane_id: int, point: np.ndarray) -> tuple[float, float]:
        """Distance from a point (2,) to the lane's centreline and the centreline heading there."""
        start, seg, seg_len2, heading = self._get(lane_id)
        rel = point[None] - start
        u = np.clip((rel[:, 0] * seg[:, 0] + rel[:, 1] * seg[:, 1]) / seg_len2, 0.0, 1.0)
        dx = rel[:, 0] - u * seg[:, 0]
        dy = rel[:, 1] - u * seg[:, 1]
        d2 = dx * dx + dy * dy
        i = int(np.argmin(d2))
        return float(np.sqrt(d2[i])), float(heading[i])

    def match(self, pose: np.ndarray, max_heading_diff: float = np.pi / 3) -> int | None:
        """The lane containing the point whose direction best matches the heading (None if none fits)."""
        best, best_cost = None, np.inf
        for lane_id in self.map.lanes_containing(pose[:2]):
            d, h = self.distance_heading(lane_id, pose[:2])
            diff = abs(np.arctan2(np.sin(pose[2] - h), np.cos(pose[2] - h)))
            if diff > max_heading_diff:
                continue
            cost = diff + 0.1 * d
            if cost < best_cost:
                best, best_cost = lane_id, cost
        return best


def _straightest_successor(map_: MapData, lane_id: int) -> int | None:
    succ = map_.lanes[lane_id].successors
    if not succ:
        return None

    def bend(i: int) -> float:
        h = polyline_headings(map_.lanes[i].centerline)
        return abs(float(np.arctan2(np.sin(h[-1] - h[0]), np.cos(h[-1] - h[0]))))
    return min(succ, key=bend)


def _lane_chain(map_: MapData, start: int, visited: list[int], min_length: float) -> list[int]:
    """Lanes from `start` through the logged lanes `visited` (graph-consistent), then straightest successors."""
    chain = [start]
    for lane_id in visited:
        if lane_id in chain:
            continue
        end = chain[-1]
        succ = map_.lanes[end].successors
        if lane_id in succ:
            chain.append(lane_id)
            continue
        # One intermediate lane (a short connector the sampling skipped).
        via = [s for s in succ if lane_id in map_.lanes[s].successors]
        if via:
            chain.extend([via[0], lane_id])
        # Otherwise a lane change or a mismatch: IDM agents keep their lane.
    length = sum(map_.lanes[i].length for i in chain)
    while length < min_length and len(chain) < 64:
        nxt = _straightest_successor(map_, chain[-1])
        if nxt is None or nxt in chain:
            break
        chain.append(nxt)
        length += map_.lanes[nxt].length
    return chain


def _chain_polyline(map_: MapData, chain: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated centreline `(P, 2)` and the lane id of each vertex `(P,)`."""
    pts, ids = [], []
    for k, lane_id in enumerate(chain):
        c = map_.lanes[lane_id].centerline
        if k > 0 and np.linalg.norm(c[0] - pts[-1][-1]) < 1e-6:
            c = c[1:]
        pts.append(c)
        ids.append(np.full(len(c), lane_id, dtype=np.int64))
    return np.concatenate(pts), np.concatenate(ids)


def _box(pose: np.ndarray, length: float, width: float) -> shapely.Polygon:
    return shapely.Polygon(box_corners(pose, length, width))


def _boxes(poses: np.ndarray, lengths: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Oriented boxes `(K,)` of shapely polygons from centre poses `(K, 3)`."""
    if not len(poses):
        return np.empty(0, dtype=object)
    return shapely.polygons(box_corners(poses, lengths, widths))


class IDMAgents:
    """Reactive agents: IDM vehicles on lane paths, everything else replayed. See the module docstring.

    Per IDM agent (rows, in track order, which is nuPlan's update order) the path is the centreline of its
    lane chain, kept as its vertices: a pose at progress s interpolates position and heading linearly between
    the vertices around s, as nuPlan's interpolated path does. nuPlan's agent knows only a route of lanes
    that it extends as it drives; what it sees of its path ends there. `_route_c` is the chain index of that
    route's last lane, `_end` the path's end (that lane's second-to-last vertex: nuPlan's path drops the last
    one), `_start` where nuPlan last rebuilt the path (it clamps to it)."""

    reactive = True

    def __init__(self, scenario: Scenario, params: IDMParameters | None = None):
        self.scenario = scenario
        self.p = p = params or IDMParameters()
        map_ = scenario.map
        k0 = scenario.start_index
        tracks = scenario.agents
        n = len(tracks.ids)
        ego = scenario.ego_states[k0]
        veh = scenario.vehicle
        ego_box = _box(rear_axle_to_center(ego[:3], veh.rear_axle_to_center), veh.length, veh.width)

        self.idm_mask = np.zeros(n, bool)  # agents driven by IDM
        valid0 = tracks.valid[k0]
        open_loop = valid0 & (tracks.types != _VEHICLE)
        occupied = [ego_box] + [_box(tracks.states[k0, j, :3], *tracks.sizes[j]) for j in np.nonzero(open_loop)[0]]
        horizon = (scenario.num_frames - k0) * scenario.dt
        chains, starts = {}, {}
        lanes_geo = _LaneSegments(map_)
        # vehicles the scenario marks as parked (a stalled car, a double-parked truck) replay their log, as
        # vehicles off the lanes do, instead of being driven off by IDM (a departure from nuPlan's agents)
        parked = {int(i) for i in (scenario.metadata or {}).get("parked_agent_ids", ())}
        for j in np.nonzero(valid0 & (tracks.types == _VEHICLE))[0]:
            if int(tracks.ids[j]) in parked:
                continue
            pose = tracks.states[k0, j, :3]
            lane = lanes_geo.match(pose)
            if lane is None:
                continue
            end = min(scenario.num_frames, k0 + scenario.num_iterations + 80)
            later = np.nonzero(tracks.valid[k0:end, j])[0][::10] + k0
            visited = []
            for f in later:
                lid = lanes_geo.match(tracks.states[f, j, :3])
                if lid is not None and (not visited or visited[-1] != lid):
                    visited.append(lid)
            speed0 = float(np.hypot(*tracks.states[k0, j, 3:5]))
            chain = _lane_chain(map_, lane, visited, min_length=60.0 + horizon * max(speed0, 15.0))
            # Snapped onto the start lane's centreline at the nearest point (nuPlan's projection); the box
            # takes the heading of the segment there.
            c = map_.lanes[lane].centerline
            line = shapely.LineString(c)
            s0 = float(line.project(shapely.Point(pose[:2])))
            at = line.interpolate(s0)
            cs = polyline_arclength(c)
            k = int(np.clip(np.searchsorted(cs, s0, side="right") - 1, 0, len(c) - 2))
            d = c[k + 1] - c[k]
            box = _box(np.array([at.x, at.y, np.arctan2(d[1], d[0])]), *tracks.sizes[j])
            if any(box.intersects(o) for o in occupied):
                continue  # nuPlan drops agents whose snapped box collides at the start; we replay them
            occupied.append(box)
            self.idm_mask[j] = True
            chains[j], starts[j] = chain, s0

        self.idm_index = np.nonzero(self.idm_mask)[0]
        m = len(self.idm_index)
        self._build_paths(map_, [chains[j] for j in self.idm_index])
        self._build_lights(scenario)
        self.progress = np.array([starts[j] for j in self.idm_index], dtype=np.float64).reshape(m)
        self.speed = np.array([np.hypot(*tracks.states[k0, j, 3:5]) for j in self.idm_index]).reshape(m)
        self.active = np.ones(m, bool)
        self.lengths = tracks.sizes[self.idm_index, 0]
        self.widths = tracks.sizes[self.idm_index, 1]
        self._route_c = np.zeros(m, dtype=np.int64)
        self._end = self._lane_end[np.arange(m), 0]
        self._start = np.zeros(m)
        # nuPlan's policy starts at the start lane's speed limit (else the default) and keeps its last one
        lim0 = self._limit[:, 0] if m else np.zeros(0)
        self._target = np.where(np.isfinite(lim0) & (lim0 > 0), lim0, p.idm.target_speed)
        # What the others see of each agent: its box at the start, then its projected footprint.
        self._geom = _boxes(self.current_states()[:, :3], self.lengths, self.widths)
        # Vehicles valid at the start that could not be put on a lane: they replay.
        is_vehicle = tracks.types == _VEHICLE
        self._replay_veh = is_vehicle & valid0 & ~self.idm_mask
        # Tracks that replay the log each step (nuPlan keeps only initial vehicles: late ones never appear).
        self._log_mask = ~self.idm_mask & ~(is_vehicle & ~self.idm_mask & ~self._replay_veh)

    # --- paths ------------------------------------------------------------------------------------
    def _build_paths(self, map_: MapData, chains: list[list[int]]) -> None:
        """Padded per-agent vertices `_xy (M, P, 2)`, unwrapped vertex headings `_h`, arc lengths `_s`, vertex
        counts `_nv`; per chain lane `(M, C)`: its id `_chain` (-1 padding), speed limit `_limit` and the path's
        end when the route ends with it `_lane_end`."""
        m = len(chains)
        polys = [_chain_polyline(map_, ch) for ch in chains]
        nv = np.array([len(pts) for pts, _ in polys], dtype=np.int64).reshape(m)
        pmax = int(nv.max()) if m else 2
        cmax = max((len(ch) for ch in chains), default=1)
        self._xy = np.zeros((m, pmax, 2))
        self._h = np.zeros((m, pmax))
        self._s = np.zeros((m, pmax))
        self._nv = nv
        self._chain = np.full((m, cmax), -1, dtype=np.int64)
        self._limit = np.full((m, cmax), np.nan)
        self._lane_end = np.full((m, cmax), np.inf)
        for r, ((pts, ids), ch) in enumerate(zip(polys, chains)):
            k = len(pts)
            s = polyline_arclength(pts)
            self._xy[r, :k], self._xy[r, k:] = pts, pts[-1]
            self._h[r, :k] = np.unwrap(polyline_headings(pts))
            self._h[r, k:] = self._h[r, k - 1]
            self._s[r, :k], self._s[r, k:] = s, s[-1]
            for c, lid in enumerate(ch):
                last = int(np.nonzero(ids == lid)[0][-1])
                self._chain[r, c] = lid
                self._limit[r, c] = map_.lanes[lid].speed_limit
                self._lane_end[r, c] = s[max(last - 1, 0)]
        # One sorted key for every row's vertices: row r's arc lengths shifted by r * span.
        self._span = float(self._s.max()) + 1.0 if m else 1.0
        self._keys = (self._s + self._span * np.arange(m)[:, None]).ravel()

    def _segment(self, s: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Index of the vertex starting the path segment that holds progress `s` of each row."""
        i = np.searchsorted(self._keys, s + self._span * rows, side="right") - 1 - rows * self._xy.shape[1]
        return np.clip(i, 0, self._nv[rows] - 2)

    def _poses_at(self, s: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Poses `(K, 3)` (heading unwrapped) on the paths of `rows` (default: all) at progress `s (K,)`."""
        rows = np.arange(len(s)) if rows is None else rows
        i = self._segment(s, rows)
        s_a, s_b = self._s[rows, i], self._s[rows, i + 1]
        w = np.where(s_b > s_a, (s - s_a) / np.where(s_b > s_a, s_b - s_a, 1.0), 0.0)
        out = np.empty((len(s), 3))
        out[:, :2] = self._xy[rows, i] + w[:, None] * (self._xy[rows, i + 1] - self._xy[rows, i])
        out[:, 2] = self._h[rows, i] + w * (self._h[rows, i + 1] - self._h[rows, i])
        return out

    def _bounded(self, s: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Progress clamped to the path nuPlan's agent has (from its last rebuild to its end)."""
        return np.maximum(self._start[rows], np.minimum(s, self._end[rows]))

    def _stretches(self, a: np.ndarray, b: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Linestrings `(K,)` along each row's path from progress a to b (a <= b): the poses at both ends and
        the vertices strictly between (nuPlan's trimmed path)."""
        pa, pb = self._poses_at(a, rows)[:, :2], self._poses_at(b, rows)[:, :2]
        ia = self._segment(a, rows) + 1  # first vertex beyond a (if before b)
        ib = self._segment(b, rows)       # last vertex at or before b
        counts = np.maximum(ib - ia + 1 - (self._s[rows, ib] >= b), 0)
        total = 2 * len(rows) + int(counts.sum())
        coords = np.empty((total, 2))
        owner = np.repeat(np.arange(len(rows)), counts + 2)
        first = np.concatenate([[0], np.cumsum(counts + 2)[:-1]])
        coords[first] = pa
        coords[first + counts + 1] = pb
        if counts.sum():
            r_in = np.repeat(np.arange(len(rows)), counts)
            k_in = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
            coords[np.repeat(first + 1, counts) + k_in] = self._xy[rows[r_in], ia[r_in] + k_in]
        return shapely.linestrings(coords, indices=owner)

    def _footprints(self, rows: np.ndarray, progress: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """nuPlan's projected footprint: the path from the rear to `speed * headway` beyond the front,
        buffered by half the width (flat ends), with the box."""
        half = self.lengths[rows] / 2.0
        a = self._bounded(progress - half, rows)
        b = self._bounded(progress + half + speed * self.p.idm.headway, rows)
        strip = shapely.buffer(self._stretches(a, b, rows), self.widths[rows] / 2.0, cap_style="flat")
        pose = self._poses_at(self._bounded(progress, rows), rows)
        return shapely.union(strip, _boxes(pose, self.lengths[rows], self.widths[rows]))

    def current_states(self) -> np.ndarray:
        """IDM agents' states `(M, 5)` (box centre pose, global velocity)."""
        pose = self._poses_at(self._bounded(self.progress)) if len(self.progress) else np.zeros((0, 3))
        out = np.empty((len(pose), 5))
        out[:, :3] = pose
        out[:, 2] = wrap_angle(pose[:, 2])
        out[:, 3] = self.speed * np.cos(pose[:, 2])
        out[:, 4] = self.speed * np.sin(pose[:, 2])
        return out

    # --- red lights -------------------------------------------------------------------------------
    def _build_lights(self, scenario: Scenario) -> None:
        """Per chain lane `(M, C)`: the light column of a light-controlled connector (-1: none), and the stop
        line polygons of connectors (those naming the connector or one of its predecessors, 0.5 m strips, as
        our nuPlan map gives them)."""
        map_ = scenario.map
        cols = {int(l): c for c, l in enumerate(scenario.traffic_lights.lane_ids)
                if int(l) in map_.lanes and map_.lanes[int(l)].is_intersection}
        self._light_col = np.vectorize(lambda lid: cols.get(int(lid), -1), otypes=[np.int64])(self._chain) \
            if self._chain.size else np.full(self._chain.shape, -1, dtype=np.int64)
        strips = [(set(sl.lane_ids), shapely.buffer(shapely.LineString(sl.line), 0.25, cap_style="flat"))
                  for sl in map_.stop_lines]
        self._stop_polys: dict[int, list] = {}
        for lid in {int(x) for x in self._chain.ravel() if x >= 0 and int(x) in cols}:
            ids = {lid, *map_.lanes[lid].predecessors}
            self._stop_polys[lid] = [poly for named, poly in strips if ids & named]

    def _light_states(self, frame: int) -> np.ndarray:
        tl = self.scenario.traffic_lights
        if not tl.states.shape[1]:
            return np.zeros(0, dtype=np.int64)
        return tl.states[min(frame, len(tl.states) - 1)]

    # --- one step ---------------------------------------------------------------------------------
    def _plan_routes(self, lights: np.ndarray) -> None:
        """nuPlan's route planning: while less than min_path_length + target * headway of path is left, take
        the next lane of the chain, unless it is a light-controlled connector whose light is not green."""
        m = len(self.progress)
        rows = np.arange(m)
        cmax = self._chain.shape[1]
        thr = self.p.min_path_length + self._target * self.p.idm.headway
        while True:
            nxt = np.minimum(self._route_c + 1, cmax - 1)
            col = self._light_col[rows, nxt]
            ok = (col < 0) | (lights[np.maximum(col, 0)] == _GREEN) if len(lights) else col < 0
            grow = (self.active & (self._end - self.progress < thr) & (self._route_c + 1 < cmax)
                    & (self._chain[rows, nxt] >= 0) & ok)
            if not grow.any():
                return
            # nuPlan rebuilds the path from where the agent stands: it clamps to that point from now on. An
            # agent at its path's end (no vertex beyond it) is the exception: nuPlan's trimmed path
            # (`trim_path_up_to_progress`) is then the path's last two points, so the agent restarts at the
            # second-to-last one, behind where it stood (reproduced: it is what nuPlan's agents do).
            start = np.where(grow, self._bounded(self.progress), self._start)
            for r in np.nonzero(grow & (start >= self._end))[0]:
                s = self._s[r, :self._nv[r]]
                inside = s[(s > self._start[r]) & (s < self._end[r])]
                start[r] = self.progress[r] = inside[-1] if inside.size else self._start[r]
            self._start = start
            self._route_c = np.where(grow, nxt, self._route_c)
            self._end = self._lane_end[rows, self._route_c]

    def step(self, frame: int, ego_state: np.ndarray, now_states: np.ndarray, now_valid: np.ndarray,
             out_states: np.ndarray, out_valid: np.ndarray) -> None:
        """Advance every agent from `frame` to `frame + 1` given the ego and the agents (N, 5) / (N,) as
        simulated at `frame`; write frame + 1 into `out_states` / `out_valid`.

        As nuPlan: agents move one after the other in track order, each seeing the ones before it where they
        have just moved to; the replayed objects are seen where the log puts them at `frame + 1`, and so are
        the lights."""
        p = self.p
        sc = self.scenario
        dt = sc.dt
        tracks = sc.agents
        veh = sc.vehicle
        # Everything that is not IDM replays the log.
        out_states[:] = tracks.states[frame + 1]
        out_valid[:] = tracks.valid[frame + 1] & self._log_mask
        m = len(self.idm_index)
        if m == 0:
            return
        cur = self.current_states()
        ego_center = rear_axle_to_center(ego_state[:3], veh.rear_axle_to_center)
        # Agents out of range of the ego leave for good (nuPlan's radius filter).
        self.active &= np.linalg.norm(cur[:, :2] - ego_center[:2], axis=1) <= p.range_radius
        lights = self._light_states(frame + 1)
        self._plan_routes(lights)
        rows = np.nonzero(self.active)[0]
        if not len(rows):
            out_valid[self.idm_index] = False
            return
        cur = self.current_states()

        # Fixed obstacles: the ego, the replayed objects at frame + 1, and the stop lines of the red connectors
        # on each agent's route (its last five lanes, as nuPlan's route deque).
        ego_speed = float(np.hypot(ego_state[EgoIndex.VELOCITY_X], ego_state[EgoIndex.VELOCITY_Y]))
        shown = np.nonzero(out_valid)[0]
        fixed = np.concatenate([[_box(ego_center, veh.length, veh.width)],
                                _boxes(out_states[shown, :3], tracks.sizes[shown, 0], tracks.sizes[shown, 1])])
        fixed_speed = np.zeros(len(fixed))  # along each agent's heading: the ego's, 0 for replayed objects
        fixed_owner = np.full(len(fixed), -1)  # -1: seen by all; r: only by agent r (its stop lines)
        if self._stop_polys and len(lights):
            extra, owner = [], []
            for r in rows:
                for c in range(max(0, int(self._route_c[r]) - 4), int(self._route_c[r]) + 1):
                    col = self._light_col[r, c]
                    if col >= 0 and lights[col] == _RED:
                        polys = self._stop_polys.get(int(self._chain[r, c]), [])
                        extra += polys
                        owner += [r] * len(polys)
            if extra:
                fixed = np.concatenate([fixed, np.array(extra, dtype=object)])
                fixed_speed = np.concatenate([fixed_speed, np.zeros(len(extra))])
                fixed_owner = np.concatenate([fixed_owner, owner])

        # What each agent looks along: its path from where it stands to the end, as wide as it is.
        corridor = shapely.buffer(self._stretches(self._bounded(self.progress[rows], rows), self._end[rows], rows),
                                  self.widths[rows] / 2.0, cap_style="flat")
        tree = shapely.STRtree(fixed)
        ci, fk = tree.query(corridor, predicate="intersects")
        keep = (fixed_owner[fk] < 0) | (fixed_owner[fk] == rows[ci])
        ci, fk = ci[keep], fk[keep]
        fixed_d = shapely.distance(self._geom[rows[ci]], fixed[fk])
        heading = cur[:, 2]
        ego_along = ego_speed * np.cos(ego_state[EgoIndex.HEADING] - heading)

        old_geom, old_speed, old_heading = self._geom.copy(), self.speed.copy(), heading.copy()
        old_tree = shapely.STRtree(old_geom[rows])
        oi, oj = old_tree.query(corridor, predicate="intersects")
        oj = rows[oj]
        old_d = shapely.distance(self._geom[rows[oi]], old_geom[oj])

        # Each round moves every agent seeing the others before it where the last round moved them: after
        # round k the first k agents are final, and it stops as soon as a round changes nothing.
        new_prog, new_speed = self.progress.copy(), self.speed.copy()
        new_geom, new_heading = old_geom.copy(), old_heading.copy()
        target = np.where(np.isfinite(self._limit[rows, self._route_c[rows]])
                          & (self._limit[rows, self._route_c[rows]] > 0),
                          self._limit[rows, self._route_c[rows]], self._target[rows])
        for rnd in range(len(rows) + 1):
            # candidates: (agent row, distance, lead speed along its heading, rank for ties)
            a_idx = [rows[ci]]
            dist = [fixed_d]
            lv = [np.where(fk == 0, ego_along[rows[ci]], fixed_speed[fk])]
            rank = [len(self.progress) + fk]
            later = oj > rows[oi]  # agents after it in the order: as they were
            a_idx.append(rows[oi[later]])
            dist.append(old_d[later])
            lv.append(old_speed[oj[later]] * np.cos(old_heading[oj[later]] - heading[rows[oi[later]]]))
            rank.append(oj[later])
            if len(rows) > 1:
                new_tree = shapely.STRtree(new_geom[rows])
                ni, nj = new_tree.query(corridor, predicate="intersects")
                nj = rows[nj]
                before = nj < rows[ni]
                ni, nj = ni[before], nj[before]
                a_idx.append(rows[ni])
                dist.append(shapely.distance(self._geom[rows[ni]], new_geom[nj]))
                lv.append(new_speed[nj] * np.cos(new_heading[nj] - heading[rows[ni]]))
                rank.append(nj)
            a_idx, dist, lv, rank = (np.concatenate(x) for x in (a_idx, dist, lv, rank))
            gap = self._end - self.progress  # free road: the end of the path, less the agent's half length
            lead_v = np.zeros(len(self.progress))
            lead_lr = self.lengths / 2.0
            if len(a_idx):
                order = np.lexsort((rank, dist, a_idx))
                hit, first = np.unique(a_idx[order], return_index=True)
                best = order[first]
                gap[hit], lead_v[hit], lead_lr[hit] = dist[best], lv[best], 0.0
            v = self.speed[rows]
            accel = idm_accel(v, target, gap[rows] - lead_lr[rows], lead_v[rows], p.idm)
            prog = self.progress[rows] + dt * v
            spd = np.maximum(v + dt * accel, 0.0)
            if np.array_equal(prog, new_prog[rows]) and np.array_equal(spd, new_speed[rows]) and rnd > 0:
                break
            new_prog[rows], new_speed[rows] = prog, spd
            new_geom[rows] = self._footprints(rows, prog, spd)
            new_heading[rows] = self._poses_at(self._bounded(prog, rows), rows)[:, 2]
            if len(rows) == 1:
                break
        self._target[rows] = target
        self.progress, self.speed, self._geom = new_prog, new_speed, new_geom
        new = self.current_states()
        out_states[self.idm_index] = new
        out_valid[self.idm_index] = self.active

    def initial(self, out_states: np.ndarray, out_valid: np.ndarray) -> None:
        """Write the agents at the first simulated frame (IDM ones snapped to their lanes)."""
        k0 = self.scenario.start_index
        t = self.scenario.agents
        out_states[:] = t.states[k0]
        out_valid[:] = t.valid[k0] & ((t.types != _VEHICLE) | self.idm_mask | self._replay_veh)
        if len(self.idm_index):
            out_states[self.idm_index] = self.current_states()


def make_agents(scenario: Scenario, mode: str, idm: IDMParameters | None = None):
    """`ReplayAgents` for nonreactive / open_loop, `IDMAgents` for reactive."""
    if mode == "reactive":
        return IDMAgents(scenario, idm)
    return ReplayAgents(scenario)
