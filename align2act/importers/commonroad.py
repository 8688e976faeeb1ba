"""CommonRoad XML (via `commonroad-io`, tested with 2026.1) -> one Scenario per planning problem.

Choices (documented):
- Lanes: one per lanelet; left/right bounds as given, centerline = their mean (resampled so both bounds
  have the same count), successors/predecessors as given, neighbours only where the adjacent lanelet
  runs in the same direction. Speed limit: the lanelet's MAX_SPEED traffic sign (CommonRoad stores
  m/s) where present, else inherited along successors/predecessors, else the default of the lanelet's road
  class (its lanelet types, else the scenario's tags: interstate/highway -> motorway; see speed_limits),
  recorded in `metadata['speed_limits']`. Boundary types: the line marking where it
  is solid/dashed; unknown markings are DASHED towards a same-direction neighbour and ROAD_EDGE where
  there is none. Drivable area: the union of the lanelet surfaces.
- Traffic lights (see commonroad_lights): each active light with its cycle, on the lanelets that reference
  it (a turn-specific light on the referencing lanelet's successors that turn that way), with the lanelet's
  stop line (else its end); `metadata['traffic_lights']` lists what was imported and what was not, and why.
- Obstacles -> AgentTracks: positions are the shape centre (shifted by `origin_x_shift` where the
  shape has one), velocity = speed along the orientation; sampled at the file's dt (0.2 s highD,
  0.1 s NGSIM) and linearly interpolated to 0.1 s. Static obstacles are valid in every frame.
- No logged ego. The planning problem's initial state is the ego's state at `start_index`
  (position taken as the box centre and shifted back to the rear axle by 1.461 m). Where the
  recording has less than 2 s before the initial state, the ego's history is padded by extrapolating
  the initial state backwards at constant speed along its heading (agents are invalid in padded
  frames). An obstacle whose box overlaps the ego's initial box is dropped (see overlap), listed in
  `metadata['start_overlaps_dropped']`. `ego_valid` is True for the history and the start frame only; later rows
  repeat the start
  state (finite, never used as an expert). `metadata['expert'] = False`.
- Goal: the goal region goes to `metadata['goal']` as JSON (polygons as [[x, y], ...], centre, time
  interval in s from the start frame, velocity/orientation intervals where given, goal lanelets);
  `route.goal` = the goal centre with the route's heading there. The progress metric should measure
  progress towards / into that region for scenarios without an expert.
- Route: the lanelet holding the initial position, then successors, preferring a path that reaches a
  goal lanelet (BFS over successors), extended to the network's end; centerline through them.
- num_iterations: min(150, frames the recording holds after the start, frames until the ego at its
  initial speed reaches the end of the route centerline) — the ego cannot drive past the map.
"""

from __future__ import annotations

import warnings
from collections import deque
from pathlib import Path

import numpy as np
import shapely

from ..frames import center_to_rear_axle, wrap_angle
from ..map import Lane, MapData, polyline_arclength, polyline_headings
from ..scenario import DT, HISTORY_S, AgentTracks, Scenario
from ..scene import Route
from ..types import AGENT_STATE_DIM, EGO_STATE_DIM, AgentType, BoundaryType, EgoIndex
from ..vehicle import PACIFICA
from .common import ScenarioImportError, chain_centerline, hole_free_parts, resample
from .commonroad_lights import light_timeline, traffic_lights
from .overlap import drop_start_overlaps
from .speed_limits import assign_speed_limits, warn_text

MAX_ITERATIONS = 150
VEHICLE_KINDS = {"car", "truck", "bus", "motorcycle", "taxi", "priorityvehicle", "parkedvehicle", "train", "unknown"}


def _reader():
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError as exc:  # pragma: no cover - the venv has commonroad-io
        raise ScenarioImportError(f"commonroad-io is not installed ({exc})") from None
    return CommonRoadFileReader


def _geometry(obj) -> shapely.Geometry | None:
    """A shapely geometry from a CommonRoad shape / occupancy / group (any nesting), else None."""
    if obj is None:
        return None
    if isinstance(obj, shapely.Geometry):
        return obj
    for attr in ("occupancies", "shapes"):
        parts = getattr(obj, attr, None)
        if parts is not None:
            geoms = [g for g in (_geometry(p) for p in parts) if g is not None]
            return shapely.union_all(geoms) if geoms else None
    for attr in ("shapely_object", "polygon", "shape"):
        inner = getattr(obj, attr, None)
        if inner is not None and inner is not obj:
            g = _geometry(inner)
            if g is not None:
                return g
    return None


def _interval(value) -> list[float] | None:
    if value is None:
        return None
    start, end = getattr(value, "start", None), getattr(value, "end", None)
    if start is None or end is None:
        try:
            return [float(value), float(value)]
        except (TypeError, ValueError):
            return None
    return [float(start), float(end)]


def _agent_kind(obstacle_type) -> AgentType:
    name = str(getattr(obstacle_type, "value", obstacle_type)).lower().replace("_", "")
    if name in VEHICLE_KINDS:
        return AgentType.VEHICLE
    if name == "pedestrian":
        return AgentType.PEDESTRIAN
    if name == "bicycle":
        return AgentType.BICYCLE
    return AgentType.STATIC_OBJECT


def _size(shape) -> tuple[float, float]:
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width)
    if hasattr(shape, "radius"):
        return 2 * float(shape.radius), 2 * float(shape.radius)
    g = _geometry(shape)
    if g is not None and not g.is_empty:
        x0, y0, x1, y1 = g.bounds
        return max(x1 - x0, 0.1), max(y1 - y0, 0.1)
    return 1.0, 1.0


def _speed_limits(network) -> dict[int, float]:
    """Lanelet id -> MAX_SPEED sign value (m/s), where a sign applies."""
    out: dict[int, float] = {}
    for ll in network.lanelets:
        for sid in ll.traffic_signs:
            sign = network.find_traffic_sign_by_id(sid)
            for el in getattr(sign, "traffic_sign_elements", []) if sign is not None else []:
                name = getattr(el.traffic_sign_element_id, "name", "")
                if name == "MAX_SPEED" and el.additional_values:
                    try:
                        v = float(el.additional_values[0])
                    except (TypeError, ValueError):
                        continue
                    if v > 0:
                        out[ll.lanelet_id] = min(v, out.get(ll.lanelet_id, np.inf))
    return out


def _marking(marking, has_neighbor: bool) -> BoundaryType:
    name = str(getattr(marking, "name", marking)).upper()
    if "DASHED" in name:
        return BoundaryType.DASHED
    if "SOLID" in name:
        return BoundaryType.SOLID
    return BoundaryType.DASHED if has_neighbor else BoundaryType.ROAD_EDGE


MOTORWAY_TYPES = {"interstate", "highway", "mainCarriageWay", "accessRamp", "exitRamp", "shoulder"}
MOTORWAY_TAGS = {"interstate", "highway"}


def _road_classes(network, tags: set[str]) -> dict[int, str]:
    """Lanelet id -> road class (speed_limits.ROAD_CLASSES) from its lanelet types, else the scenario's tags."""
    by_tag = "motorway" if tags & MOTORWAY_TAGS else "rural" if "rural" in tags else "urban"
    out = {}
    for ll in network.lanelets:
        types = {str(getattr(t, "value", t)) for t in (getattr(ll, "lanelet_type", None) or set())}
        out[ll.lanelet_id] = ("motorway" if types & MOTORWAY_TYPES else "rural" if "country" in types
                              else "urban" if types & {"urban", "intersection"} else by_tag)
    return out


def _build_map(network, path: Path, tags: set[str] = frozenset(), region: str = "") -> tuple[MapData, dict]:
    limits = _speed_limits(network)
    lanes: dict[int, Lane] = {}
    known = {ll.lanelet_id for ll in network.lanelets}
    for ll in network.lanelets:
        left = np.asarray(ll.left_vertices, dtype=np.float64)
        right = np.asarray(ll.right_vertices, dtype=np.float64)
        if len(left) < 2 or len(right) < 2:
            warnings.warn(f"{path}: lanelet {ll.lanelet_id} has fewer than 2 vertices; dropped", stacklevel=2)
            continue
        if len(left) != len(right):  # resample the shorter bound by arc length so the mean is defined
            n = max(len(left), len(right))
            left, right = (_resample_line(left, n), _resample_line(right, n))
        left_n = (ll.adj_left if ll.adj_left is not None and ll.adj_left_same_direction and ll.adj_left in known
                  else None)
        right_n = (ll.adj_right if ll.adj_right is not None and ll.adj_right_same_direction and ll.adj_right in known
                   else None)
        lanes[ll.lanelet_id] = Lane(
            id=ll.lanelet_id, centerline=(left + right) / 2.0, left_boundary=left, right_boundary=right,
            speed_limit=float("nan"),
            predecessors=tuple(i for i in ll.predecessor if i in known),
            successors=tuple(i for i in ll.successor if i in known),
            left_neighbor=left_n, right_neighbor=right_n,
            left_boundary_type=_marking(ll.line_marking_left_vertices, left_n is not None),
            right_boundary_type=_marking(ll.line_marking_right_vertices, right_n is not None))
    if not lanes:
        raise ScenarioImportError(f"{path}: field 'lanelet_network' holds no lanelets")
    info = assign_speed_limits(lanes, limits, _road_classes(network, tags), "commonroad", region)
    text = warn_text(str(path), info)
    if text:
        warnings.warn(text, stacklevel=2)
    surface = shapely.union_all([ln.polygon for ln in lanes.values()]).buffer(0.05).buffer(-0.05)
    return (MapData(lanes=lanes, drivable_area=hole_free_parts(surface), default_speed_limit=info["map_default_m_s"]),
            info)


def _resample_line(points: np.ndarray, n: int) -> np.ndarray:
    s = polyline_arclength(points)
    si = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(si, s, points[:, 0]), np.interp(si, s, points[:, 1])])


def _obstacle_rows(obstacle, num_steps: int, where: str):
    """(states (S, 5) at the file's time steps, valid (S,)) of one obstacle."""
    states = np.zeros((num_steps, AGENT_STATE_DIM))
    valid = np.zeros(num_steps, bool)
    shift = float(getattr(obstacle.obstacle_shape, "origin_x_shift", 0.0) or 0.0)
    seq = [obstacle.initial_state]
    pred = getattr(obstacle, "prediction", None)
    traj = getattr(pred, "trajectory", None)
    if traj is not None:
        seq += list(traj.state_list)
    for st in seq:
        k = getattr(st, "time_step", None)
        pos = getattr(st, "position", None)
        if k is None or pos is None or not hasattr(pos, "__len__"):
            continue
        k = int(k)
        if not 0 <= k < num_steps:
            continue
        h = float(getattr(st, "orientation", 0.0) or 0.0)
        v = float(getattr(st, "velocity", 0.0) or 0.0)
        p = np.asarray(pos, dtype=np.float64)[:2]
        row = [p[0] + shift * np.cos(h), p[1] + shift * np.sin(h), wrap_angle(h), v * np.cos(h), v * np.sin(h)]
        if not np.all(np.isfinite(row)):
            raise ScenarioImportError(f"{where}: non-finite state at time step {k}")
        states[k], valid[k] = row, True
    return states, valid


def _route(map_data: MapData, start_pose: np.ndarray, goal_lanelets: set[int]) -> Route:
    ids = [i for i in map_data.lanes_containing(start_pose[:2]) if i in map_data.lanes]
    if ids:
        hd = [abs(wrap_angle(start_pose[2] - polyline_headings(map_data.lanes[i].centerline)[0])) for i in ids]
        first = ids[int(np.argmin(hd))]
    else:
        first = map_data.nearest_lane(start_pose)
    chain = [first]
    if goal_lanelets and first not in goal_lanelets:  # BFS over successors towards a goal lanelet
        prev = {first: None}
        queue = deque([first])
        hit = None
        while queue:
            cur = queue.popleft()
            if cur in goal_lanelets:
                hit = cur
                break
            for s in map_data.lanes[cur].successors:
                if s not in prev:
                    prev[s] = cur
                    queue.append(s)
        if hit is not None:
            chain = []
            while hit is not None:
                chain.append(hit)
                hit = prev[hit]
            chain.reverse()
    while map_data.lanes[chain[-1]].successors and len(chain) < 50:  # on to the end of the network
        nxt = [s for s in map_data.lanes[chain[-1]].successors if s not in chain]
        if not nxt:
            break
        chain.append(nxt[0])
    line = chain_centerline(map_data, chain)
    return Route(lane_ids=tuple(chain), centerline=line)


def _scenarios(cr_scenario, problems, path: Path) -> list[Scenario]:
    dt_src = float(cr_scenario.dt)
    if not dt_src > 0:
        raise ScenarioImportError(f"{path}: field 'dt' must be > 0, got {dt_src!r}")
    tags = {str(getattr(t, "value", t)) for t in (getattr(cr_scenario, "tags", None) or [])}
    region = str(getattr(getattr(cr_scenario, "scenario_id", None), "country_id", "") or "")
    map_data, limit_info = _build_map(cr_scenario.lanelet_network, path, tags, region)
    light_sources, light_info = traffic_lights(cr_scenario.lanelet_network, map_data, path)
    if light_sources:
        map_data = MapData(lanes=map_data.lanes, stop_lines=[ls.stop_line for ls in light_sources],
                           drivable_area=map_data.drivable_area, default_speed_limit=map_data.default_speed_limit)
    obstacles = list(cr_scenario.dynamic_obstacles) + list(cr_scenario.static_obstacles)
    last_step = 0
    for ob in cr_scenario.dynamic_obstacles:
        fin = getattr(getattr(ob, "prediction", None), "final_time_step", None)
        last_step = max(last_step, int(fin) if fin is not None else int(ob.initial_state.time_step))
    num_steps = last_step + 1
    rows, kept = [], []
    for ob in obstacles:
        where = f"{path}: obstacle {ob.obstacle_id}"
        try:
            s, v = _obstacle_rows(ob, num_steps, where)
        except ScenarioImportError as exc:
            warnings.warn(f"dropped track: {exc}", stacklevel=2)
            continue
        if ob in cr_scenario.static_obstacles:
            v[:] = v.any()
            s[:] = s[np.argmax(v)] if v.any() else s
        if v.any():
            rows.append((s, v))
            kept.append(ob)
    src_t = dt_src * np.arange(num_steps)
    states = np.stack([r[0] for r in rows], axis=1) if rows else np.zeros((num_steps, 0, AGENT_STATE_DIM))
    valid = np.stack([r[1] for r in rows], axis=1) if rows else np.zeros((num_steps, 0), bool)
    n_grid = int(np.floor(src_t[-1] / DT + 1e-6)) + 1 if num_steps > 1 else 1
    grid = DT * np.arange(n_grid)
    if num_steps > 1 and abs(dt_src - DT) > 1e-9:
        states, valid = resample(src_t, states, valid, grid, angle_columns=(2,))
    states = np.where(valid[..., None], states, 0.0)

    out = []
    history = int(round(HISTORY_S / DT))
    for pid, problem in problems.planning_problem_dict.items():
        init = problem.initial_state
        where = f"{path}: planning problem {pid}"
        try:
            pos = np.asarray(init.position, dtype=np.float64)[:2]
            heading = float(init.orientation)
            speed = float(getattr(init, "velocity", 0.0) or 0.0)
            accel = float(getattr(init, "acceleration", 0.0) or 0.0)
            k0 = int(init.time_step)
        except (AttributeError, TypeError, ValueError) as exc:
            raise ScenarioImportError(f"{where}: field 'initial_state' incomplete ({exc})") from None
        if not np.all(np.isfinite([*pos, heading, speed])):
            raise ScenarioImportError(f"{where}: field 'initial_state' is not finite")
        f0 = int(round(k0 * dt_src / DT))  # the initial state's frame on the 0.1 s grid
        pad = max(0, history - f0)
        start = f0 + pad
        t_total = pad + n_grid
        agent_states = np.concatenate([np.zeros((pad, *states.shape[1:])), states])
        agent_valid = np.concatenate([np.zeros((pad, valid.shape[1]), bool), valid])
        rear = center_to_rear_axle(np.array([*pos, heading]), PACIFICA.rear_axle_to_center)
        ego = np.zeros((t_total, EGO_STATE_DIM))
        back = DT * np.arange(-history, 1)  # constant speed backwards from the initial state
        ego[start - history: start + 1, 0] = rear[0] + speed * back * np.cos(heading)
        ego[start - history: start + 1, 1] = rear[1] + speed * back * np.sin(heading)
        ego[:, 2] = wrap_angle(heading)
        ego[:, EgoIndex.VELOCITY_X] = speed
        ego[start, EgoIndex.ACCELERATION_X] = accel
        ego[:start - history] = ego[start - history]
        ego[start + 1:] = ego[start]
        ego_valid = np.zeros(t_total, bool)
        ego_valid[start - history: start + 1] = True

        goal_info, goal_lanelets, goal_geom = _goal(problem, cr_scenario.lanelet_network, dt_src, k0)
        route = _route(map_data, rear, goal_lanelets)
        if goal_geom is not None:
            c = np.array([goal_geom.centroid.x, goal_geom.centroid.y])
            j = int(np.argmin(np.linalg.norm(route.centerline[:, :2] - c, axis=1)))
            route = Route(route.lane_ids, route.centerline, "reach the goal region",
                          np.array([*c, route.centerline[j, 2]]))
        s0, _ = route.project(rear[:2])
        room = route.arclength[-1] - s0 - PACIFICA.front_length
        frames_on_map = int(room / max(speed, 1.0) / DT)
        num_iterations = max(2, min(MAX_ITERATIONS, t_total - start, frames_on_map))
        if start + num_iterations > t_total:
            raise ScenarioImportError(f"{where}: the recording holds {t_total - start} frames after the initial state")
        meta = {
            "source": "commonroad", "file": path.name, "scenario_id": str(cr_scenario.scenario_id),
            "planning_problem_id": int(pid), "source_dt": dt_src, "resampled": abs(dt_src - DT) > 1e-9,
            "expert": False, "ego_history": "extrapolated backwards at constant speed" if pad else "none logged",
            "history_padded_frames": pad, "ego_reference": "initial state as box centre, shifted back 1.461 m",
            "goal": goal_info,
            "tags": sorted(str(getattr(t, "value", t)) for t in (getattr(cr_scenario, "tags", None) or [])),
            "agent_source_ids": [int(ob.obstacle_id) for ob in kept],
            "speed_limits": limit_info, "traffic_lights": light_info,
            "num_iterations_limited_by": ("map" if num_iterations == frames_on_map else
                                          "recording" if num_iterations == t_total - start else "max_iterations"),
        }
        agents = AgentTracks(ids=np.array([int(ob.obstacle_id) for ob in kept], np.int64),
                             types=np.array([_agent_kind(ob.obstacle_type) for ob in kept], np.int64),
                             sizes=np.array([_size(ob.obstacle_shape) for ob in kept]).reshape(-1, 2),
                             states=agent_states, valid=agent_valid)
        agents, meta["agent_source_ids"], meta["start_overlaps_dropped"] = drop_start_overlaps(
            agents, meta["agent_source_ids"], rear, PACIFICA, start, where)
        lights = light_timeline(light_sources, t_total, pad, dt_src)
        out.append(Scenario(token=f"{cr_scenario.scenario_id}-{pid}", scenario_type="unknown", map=map_data,
                            timestamps=DT * np.arange(t_total), ego_states=ego, agents=agents, traffic_lights=lights,
                            route=route, start_index=start, num_iterations=num_iterations, ego_valid=ego_valid,
                            metadata=meta))
    return out


def _goal(problem, network, dt_src: float, k0: int) -> tuple[dict, set[int], shapely.Geometry | None]:
    """JSON-able goal region, the goal's lanelets and its geometry (union over the goal states)."""
    geoms, times, speeds, orients = [], [], [], []
    for st in problem.goal.state_list:
        g = _geometry(getattr(st, "position", None))
        if g is not None and not g.is_empty:
            geoms.append(g)
        t = _interval(getattr(st, "time_step", None))
        if t is not None:
            times.append([(t[0] - k0) * dt_src, (t[1] - k0) * dt_src])
        for attr, acc in (("velocity", speeds), ("orientation", orients)):
            iv = _interval(getattr(st, attr, None))
            if iv is not None:
                acc.append(iv)
    lanelets: set[int] = set()
    for ids in (getattr(problem.goal, "lanelets_of_goal_position", None) or {}).values():
        lanelets.update(int(i) for i in ids)
    geom = shapely.union_all(geoms) if geoms else None
    if geom is not None and not lanelets:
        c = geom.centroid
        found = network.find_lanelet_by_position([np.array([c.x, c.y])])
        lanelets.update(int(i) for i in (found[0] if found else []))
    polygons = []
    for g in shapely.get_parts(geom) if geom is not None else []:
        if isinstance(g, shapely.Polygon):
            polygons.append([[round(float(x), 4), round(float(y), 4)] for x, y in np.asarray(g.exterior.coords)[:-1]])
    info = {"polygons": polygons,
            "centre": None if geom is None else [round(geom.centroid.x, 4), round(geom.centroid.y, 4)],
            "time_s": times[0] if times else None, "velocity": speeds[0] if speeds else None,
            "orientation": orients[0] if orients else None, "lanelets": sorted(lanelets),
            "time_s_reference": "seconds from the start frame (the planning problem's initial state)"}
    return info, lanelets, geom


def load_commonroad(path: str | Path) -> list[Scenario]:
    """Import a CommonRoad XML file: one Scenario per planning problem (see the module doc)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioImportError(f"{path}: no such file")
    reader = _reader()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # commonroad-io warns about deprecated attributes
            cr_scenario, problems = reader(str(path)).open()
    except ScenarioImportError:
        raise
    except Exception as exc:  # the reader raises many kinds (XML, asserts, KeyError) on malformed input
        raise ScenarioImportError(f"{path}: not a readable CommonRoad XML file ({type(exc).__name__}: {exc})") from None
    if problems is None or not getattr(problems, "planning_problem_dict", None):
        raise ScenarioImportError(f"{path}: field 'planningProblem': the file has none")
    return _scenarios(cr_scenario, problems, path)
