"""Agents of the simulator: log replay (non-reactive) and reactive IDM vehicles (nuPlan semantics).

Reactive mode follows nuPlan's IDM agents: every vehicle present at the first simulated frame is snapped
to the centreline of its lane and driven by IDM along a lane path; its leading obstacle is the nearest
thing intersecting its path ahead (the ego, other agents, the stop line of a red light on its path, or the
path's end); pedestrians, bicycles, static objects — and vehicles that cannot be put on a lane — replay
the log. Differences from nuPlan: the lane path follows the lanes the agent's own log visits (then the
straightest successors), bicycles and off-map vehicles replay instead of being dropped.

Everything per step is vectorised over agents: paths are resampled at a fixed spacing into a padded
`(N, P, 3)` array so that a pose at progress s is an index lookup.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..core.frames import wrap_angle
from ..core.idm import IDMParams, idm_accel
from ..core.polyline import project_to_samples
from ..frames import box_corners, rear_axle_to_center
from ..map import MapData, polyline_arclength, polyline_headings
from ..scenario import Scenario
from ..types import AgentType, EgoIndex, LightState

# nuPlan's IDM agents (DESIGN §7); the lane's speed limit is the target where it has one
NUPLAN_AGENT_IDM = IDMParams(target_speed=10.0, min_gap=1.0, headway=1.5, accel_max=1.0, decel_max=2.0)


@dataclass(frozen=True)
class IDMParameters:
    """nuPlan's IDM agent defaults: the IDM itself and how the agents' paths and leaders are found."""

    idm: IDMParams = NUPLAN_AGENT_IDM
    path_spacing: float = 0.5  # m, resampling of the lane paths
    lookahead: float = 60.0  # m of path ahead searched for a leading obstacle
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


def _resample(points: np.ndarray, lane_of_point: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses `(K, 3)` every `spacing` m along a polyline and the lane id at each `(K,)`."""
    s = polyline_arclength(points)
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    points, lane_of_point, s = points[keep], lane_of_point[keep], s[keep]
    n = max(2, int(np.floor(s[-1] / spacing)) + 1)
    q = spacing * np.arange(n)
    x = np.interp(q, s, points[:, 0])
    y = np.interp(q, s, points[:, 1])
    h = np.unwrap(polyline_headings(points))
    heading = np.interp(q, s, h)
    idx = np.clip(np.searchsorted(s, q, side="right") - 1, 0, len(s) - 1)
    return np.column_stack([x, y, heading]), lane_of_point[idx]


def _boxes_overlap(c1: np.ndarray, c2: np.ndarray) -> bool:
    return shapely.Polygon(c1).intersects(shapely.Polygon(c2))


class IDMAgents:
    """Reactive agents: IDM vehicles on lane paths, everything else replayed. See the module docstring."""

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
        ego_box = box_corners(rear_axle_to_center(ego[:3], veh.rear_axle_to_center), veh.length, veh.width)

        self.idm_mask = np.zeros(n, bool)  # agents driven by IDM
        valid0 = tracks.valid[k0]
        open_loop = valid0 & (tracks.types != AgentType.VEHICLE)
        occupied = [ego_box] + [box_corners(tracks.states[k0, j, :3], *tracks.sizes[j])
                                for j in np.nonzero(open_loop)[0]]
        horizon = (scenario.num_frames - k0) * scenario.dt
        paths, path_lanes, starts = {}, {}, {}
        lanes_geo = _LaneSegments(map_)
        # vehicles the scenario marks as parked (a stalled car, a double-parked truck) replay their log, as
        # vehicles off the lanes do, instead of being driven off by IDM (a departure from nuPlan's agents)
        parked = {int(i) for i in (scenario.metadata or {}).get("parked_agent_ids", ())}
        for j in np.nonzero(valid0 & (tracks.types == AgentType.VEHICLE))[0]:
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
            pts, lane_ids = _chain_polyline(map_, chain)
            poses, lane_at = _resample(pts, lane_ids, p.path_spacing)
            # Progress of the agent along its path; snapped onto the centreline.
            d = np.linalg.norm(poses[:, :2] - pose[:2], axis=1)
            i0 = int(np.argmin(d[: max(2, int(map_.lanes[lane].length / p.path_spacing) + 2)]))
            box = box_corners(poses[i0], *tracks.sizes[j])
            if any(_boxes_overlap(box, o) for o in occupied):
                continue  # nuPlan drops agents whose snapped box collides at the start; we replay them
            occupied.append(box)
            self.idm_mask[j] = True
            paths[j], path_lanes[j], starts[j] = poses, lane_at, i0 * p.path_spacing

        self.idm_index = np.nonzero(self.idm_mask)[0]
        m = len(self.idm_index)
        plen = max((len(paths[j]) for j in self.idm_index), default=2)
        self.paths = np.zeros((m, plen, 3))
        self.path_lane = np.full((m, plen), -1, dtype=np.int64)
        self.path_end = np.zeros(m)  # m of path
        for r, j in enumerate(self.idm_index):
            k = len(paths[j])
            self.paths[r, :k] = paths[j]
            self.paths[r, k:] = paths[j][-1]
            self.path_lane[r, :k] = path_lanes[j]
            self.path_lane[r, k:] = path_lanes[j][-1]
            self.path_end[r] = (k - 1) * p.path_spacing
        self.progress = np.array([starts[j] for j in self.idm_index], dtype=np.float64).reshape(m)
        self.speed = np.array([np.hypot(*tracks.states[k0, j, 3:5]) for j in self.idm_index]).reshape(m)
        self.active = np.ones(m, bool)
        self.lengths = tracks.sizes[self.idm_index, 0]
        self.widths = tracks.sizes[self.idm_index, 1]
        self.speed_limits = np.array([[map_.lanes[int(lid)].speed_limit for lid in row]
                                      for row in self.path_lane[:, ::20]]) if m else np.zeros((0, 1))
        self.speed_limits = np.where(np.isfinite(self.speed_limits), self.speed_limits, p.idm.target_speed)
        self._build_stops(scenario)
        # Vehicles valid at the start that could not be put on a lane: they replay.
        is_vehicle = tracks.types == AgentType.VEHICLE
        self._replay_veh = is_vehicle & valid0 & ~self.idm_mask
        # Tracks that replay the log each step (nuPlan keeps only initial vehicles: late ones never appear).
        self._log_mask = ~self.idm_mask & ~(is_vehicle & ~self.idm_mask & ~self._replay_veh)
        # Obstacle sizes (ego first, then every track) and their bounding radii: fixed for the run.
        self._obs_size = np.empty((1 + n, 2))
        self._obs_size[0] = veh.length, veh.width
        self._obs_size[1:] = tracks.sizes
        self._obs_radii = 0.5 * np.hypot(self._obs_size[:, 0], self._obs_size[:, 1])
        self._search_spacing = max(p.path_spacing, 1.0)
        self._k = int(np.ceil(p.lookahead / self._search_spacing)) + 1

    # --- red lights -------------------------------------------------------------------------------
    def _build_stops(self, scenario: Scenario) -> None:
        """Per agent, the path progress of each light-controlled lane's stop (its stop line, else the lane
        entry) and the light column that governs it: `stop_s (M, S)`, `stop_col (M, S)` (-1 = padding)."""
        map_ = scenario.map
        light_cols = {int(l): c for c, l in enumerate(scenario.traffic_lights.lane_ids)}
        stop_line_of: dict[int, np.ndarray] = {}
        for sl in map_.stop_lines:
            for lid in sl.lane_ids:
                stop_line_of.setdefault(lid, sl.line.mean(axis=0))
        rows = []
        for r in range(len(self.idm_index)):
            lanes = self.path_lane[r]
            entries = []
            uniq, first_at = np.unique(lanes, return_index=True)
            for lid in (int(x) for x in uniq[np.argsort(first_at)]):
                if lid not in light_cols:
                    continue
                first = int(np.argmax(lanes == lid))
                s_entry = first * self.p.path_spacing
                s_stop = s_entry
                if lid in stop_line_of:
                    mid = stop_line_of[lid]
                    lo = max(0, first - int(30 / self.p.path_spacing))
                    d = np.linalg.norm(self.paths[r, lo:first + 1, :2] - mid, axis=1)
                    if len(d) and d.min() < 4.0:
                        s_stop = (lo + int(np.argmin(d))) * self.p.path_spacing
                entries.append((s_stop, light_cols[lid]))
            rows.append(entries)
        width = max((len(e) for e in rows), default=0)
        self.stop_s = np.full((len(rows), max(width, 1)), np.inf)
        self.stop_col = np.full((len(rows), max(width, 1)), -1, dtype=np.int64)
        for r, entries in enumerate(rows):
            for c, (s, col) in enumerate(entries):
                self.stop_s[r, c], self.stop_col[r, c] = s, col

    # --- geometry ---------------------------------------------------------------------------------
    def _poses_at(self, s: np.ndarray) -> np.ndarray:
        """Poses `(M, 3)` of each agent's path at progress `s (M,)` (clamped to the path)."""
        sp = self.p.path_spacing
        s = np.clip(s, 0.0, self.path_end)
        f = s / sp
        i = np.minimum(np.floor(f).astype(np.int64), self.paths.shape[1] - 2)
        w = (f - i)[:, None]
        r = np.arange(len(s))
        a, b = self.paths[r, i], self.paths[r, i + 1]
        return a + w * (b - a)

    def current_states(self) -> np.ndarray:
        """IDM agents' states `(M, 5)` (box centre pose, global velocity)."""
        pose = self._poses_at(self.progress)
        out = np.empty((len(pose), 5))
        out[:, :3] = pose
        out[:, 2] = wrap_angle(pose[:, 2])
        out[:, 3] = self.speed * np.cos(pose[:, 2])
        out[:, 4] = self.speed * np.sin(pose[:, 2])
        return out

    def _lead(self, obstacles: np.ndarray, radii: np.ndarray, obstacle_speed: np.ndarray,
              obstacle_valid: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gap to, speed of and rear-length of the leading obstacle for every IDM agent.

        obstacles: (K, Q, 2) centre (first) and boundary points of the obstacles (ego first, then every
        track); radii: (K,) their bounding radius; obstacle_speed: (M, K) their speed along each agent's
        heading; obstacle_valid: (M, K) which obstacles count for which agent (not itself).
        """
        p = self.p
        m = len(self.progress)
        sp = self._search_spacing
        # Path samples ahead of each agent's centre: (M, Kp, 3).
        offs = sp * np.arange(self._k)
        s_samples = np.minimum(self.progress[:, None] + offs[None, :], self.path_end[:, None])
        idx = np.minimum(np.round(s_samples / p.path_spacing).astype(np.int64), self.paths.shape[1] - 1)
        samples = self.paths[np.arange(m)[:, None], idx]  # (M, Kp, 3)
        ahead_len = np.minimum(self.path_end - self.progress, p.lookahead)  # m of path really ahead

        gap = np.maximum(self.path_end - self.progress, 0.0)  # free road: the end of the path
        lead_v = np.zeros(m)
        lead_lr = self.lengths / 2.0

        centres = obstacles[:, 0]  # (K, 2)
        dist = np.linalg.norm(centres[None] - samples[:, 0, None, :2], axis=-1)
        ai, oi = np.nonzero(obstacle_valid & (dist < p.lookahead + radii[None, :] + sp))
        if len(ai):
            # Pass 1: centres only; keep obstacles whose bounding circle can touch the corridor ahead.
            along_c, lat_c = project_to_samples(centres[oi][:, None], samples[ai], sp)
            along_c, lat_c = along_c[:, 0], lat_c[:, 0]
            r = radii[oi]
            keep = (np.abs(lat_c) < self.widths[ai] / 2.0 + r) & (along_c > -r) & (along_c - r <= ahead_len[ai] + sp)
            ai, oi, along_c, r = ai[keep], oi[keep], along_c[keep], r[keep]
            if len(ai):
                # Only the nearest few per agent can lead: drop those starting beyond the best upper bound.
                upper = np.full(m, np.inf)
                np.minimum.at(upper, ai, along_c + r)
                keep = along_c - r <= upper[ai]
                ai, oi = ai[keep], oi[keep]
                # Pass 2: boundary points of the remaining candidates.
                along, lat = project_to_samples(obstacles[oi], samples[ai], sp)
                inside = ((np.abs(lat) < self.widths[ai, None] / 2.0) & (along > 0.0)
                          & (along <= ahead_len[ai, None] + sp))
                hit = np.any(inside, axis=1)
                if np.any(hit):
                    ai, oi, inside, along = ai[hit], oi[hit], inside[hit], along[hit]
                    first = np.where(inside, along, np.inf).min(axis=1)
                    # nuPlan measures from the agent's projected footprint (extended by v * headway).
                    g = np.maximum(first - self.lengths[ai] / 2.0 - self.speed[ai] * p.idm.headway, 0.0)
                    order = np.lexsort((g, ai))
                    agents_hit, first_idx = np.unique(ai[order], return_index=True)
                    best = order[first_idx]
                    closer = g[best] < gap[agents_hit] - lead_lr[agents_hit]
                    a_sel, c_sel = agents_hit[closer], best[closer]
                    gap[a_sel] = g[c_sel]
                    lead_v[a_sel] = obstacle_speed[a_sel, oi[c_sel]]
                    lead_lr[a_sel] = 0.0

        # Red lights on the path ahead: a standing obstacle at the stop.
        if self.stop_col.size and self.scenario.traffic_lights.states.shape[1]:
            states = self.scenario.traffic_lights.states[frame]
            red = (self.stop_col >= 0) & (states[np.maximum(self.stop_col, 0)] == LightState.RED)
            ahead = self.stop_s - self.progress[:, None]
            ok = red & (ahead > 0)
            if np.any(ok):
                d = np.where(ok, ahead, np.inf).min(axis=1)
                g = np.maximum(d - self.lengths / 2.0 - self.speed * p.idm.headway, 0.0)
                closer = np.isfinite(d) & (g < gap - lead_lr)
                gap = np.where(closer, g, gap)
                lead_v = np.where(closer, 0.0, lead_v)
                lead_lr = np.where(closer, 0.0, lead_lr)
        return gap, lead_v, lead_lr

    def step(self, frame: int, ego_state: np.ndarray, now_states: np.ndarray, now_valid: np.ndarray,
             out_states: np.ndarray, out_valid: np.ndarray) -> None:
        """Advance every agent from `frame` to `frame + 1` given the ego and the agents (N, 5) / (N,) as
        simulated at `frame`; write frame + 1 into `out_states` / `out_valid`."""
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

        # Obstacles: ego, then every track (its state at `frame`): (1 + N, 9, 2) boundary points + centre.
        n = len(tracks.ids)
        obs_pose = np.empty((1 + n, 3))
        obs_size = self._obs_size
        obs_pose[0] = ego_center
        obs_pose[1:] = np.where(now_valid[:, None], now_states[:, :3], 0.0)  # log gaps may hold NaN
        corners = box_corners(obs_pose, obs_size[:, 0], obs_size[:, 1])  # (K, 4, 2)
        mids = 0.5 * (corners + np.roll(corners, -1, axis=1))
        pts = np.concatenate([obs_pose[:, None, :2], corners, mids], axis=1)

        valid = np.zeros((m, 1 + n), bool)
        valid[:, 0] = True
        valid[:, 1:] = now_valid[None, :]
        valid[np.arange(m), 1 + self.idm_index] = False  # not itself
        valid &= self.active[:, None]
        # Speed of each obstacle along each agent's heading: ego and IDM agents, 0 for replayed ones (nuPlan).
        speed = np.zeros((m, 1 + n))
        ego_speed = float(np.hypot(ego_state[EgoIndex.VELOCITY_X], ego_state[EgoIndex.VELOCITY_Y]))
        speed[:, 0] = ego_speed * np.cos(ego_state[EgoIndex.HEADING] - cur[:, 2])
        idm_h = cur[:, 2]
        speed[:, 1 + self.idm_index] = self.speed[None, :] * np.cos(idm_h[None, :] - idm_h[:, None])

        gap, lead_v, lead_lr = self._lead(pts, self._obs_radii, speed, valid, frame)

        # IDM (nuPlan's forward Euler, velocity clipped to >= 0).
        seg = np.minimum((self.progress / (20 * p.path_spacing)).astype(np.int64), self.speed_limits.shape[1] - 1)
        v0 = self.speed_limits[np.arange(m), seg]
        accel = idm_accel(self.speed, v0, gap - lead_lr, lead_v, p.idm)
        v = self.speed
        move = self.active
        self.progress = np.where(move, np.minimum(self.progress + dt * v, self.path_end), self.progress)
        self.speed = np.where(move, np.maximum(v + dt * accel, 0.0), self.speed)
        new = self.current_states()
        out_states[self.idm_index] = new
        out_valid[self.idm_index] = self.active

    def initial(self, out_states: np.ndarray, out_valid: np.ndarray) -> None:
        """Write the agents at the first simulated frame (IDM ones snapped to their lanes)."""
        k0 = self.scenario.start_index
        t = self.scenario.agents
        out_states[:] = t.states[k0]
        out_valid[:] = t.valid[k0] & ((t.types != AgentType.VEHICLE) | self.idm_mask | self._replay_veh)
        if len(self.idm_index):
            out_states[self.idm_index] = self.current_states()


def make_agents(scenario: Scenario, mode: str, idm: IDMParameters | None = None):
    """`ReplayAgents` for nonreactive / open_loop, `IDMAgents` for reactive."""
    if mode == "reactive":
        return IDMAgents(scenario, idm)
    return ReplayAgents(scenario)
