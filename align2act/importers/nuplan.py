"""nuPlan scenarios (any nuplan-devkit `AbstractScenario`) -> Scenario.

nuplan-devkit is optional: this module imports without it, and `nuplan` is only imported inside the
functions that need it (`Point2D`, `SemanticMapLayer`, the scenario builder). Only the devkit's public
scenario / map API is used, duck-typed, so any AbstractScenario works (a NuPlanScenario from the
database, the devkit's MockAbstractScenario, a cached one).

Facts of the devkit this importer relies on (read from its source):
- `EgoState.rear_axle` is the rear-axle pose; `dynamic_car_state.rear_axle_velocity_2d` /
  `rear_axle_acceleration_2d` are body-frame vectors at the rear axle; `angular_velocity` /
  `angular_acceleration` the yaw rate / yaw acceleration. The database fills `tire_steering_angle`
  (and its rate) with 0.0; where a whole log has zero steering while the ego turns, the steering is
  estimated as atan(wheelbase * yaw_rate / speed) (metadata `steering`).
- Tracked objects: `track_token`, `tracked_object_type`, `center` (box centre pose), `box.length/width`,
  `velocity` (global frame; static objects have none -> 0).
- The scenario's iterations are `database_interval` apart (0.05 s raw, 0.1 s with the usual 0.5
  subsample ratio); `get_ego_past_trajectory` / `get_past_tracked_objects` /
  `get_past_traffic_light_status_history` (and the future ones) sample at the same interval with
  `num_samples` given, oldest first, and exclude the anchor iteration. The database returns what the
  log holds; the devkit's mock raises instead, so a shorter horizon is tried.
- Traffic lights: `TrafficLightStatusData(status, lane_connector_id)`; the controlled lane is the lane
  connector; its stop lines are `lane_connector.stop_lines` (thin polygons).
- Lanes and lane connectors: `baseline_path` (centerline), `left_boundary`/`right_boundary`,
  `speed_limit_mps` (None where unknown), `incoming_edges`/`outgoing_edges`, lanes' `adjacent_edges`
  (connectors have none), `get_roadblock_id()`; the route is a list of roadblock / roadblock-connector ids.

Choices (documented defaults):
- Frames: `past_s` (2 s) of log before iteration 0, every iteration, then `future_s` (8 s) after the
  last iteration where the log has it (the open-loop metrics' horizon); resampled to 0.1 s when the
  interval is not 0.1 s (a 20 Hz scenario keeps every other frame after linear interpolation);
  start_index = the frame of iteration 0, or frame 20 when the log holds less past (the first
  iterations are then history). num_iterations = the scenario's iterations from start_index.
- Expert: the logged EgoState values as they are (no smoothing: nuPlan's poses are clean).
- Map: every lane, lane connector, roadblock, roadblock connector, crosswalk, intersection, walkway,
  carpark and stop line within `map_radius` of the expert path (queried every map_radius / 2 m along
  it). Lane half widths: ray-cast from the baseline to the lane's own boundary lines (0.8-3.0 m),
  else to its polygon, else 1.75 m; boundaries are the baseline offset by them (point-aligned).
  Boundary types: DASHED towards an adjacent lane, SOLID where there is none (the devkit's API has no
  marking types), VIRTUAL on lane connectors. Lane connectors inside an intersection polygon are
  `is_intersection`. Speed limits: `speed_limit_mps`; None -> inherited from the lane graph
  (`propagate_speed_limits`), else nan (MapData default 13.41 m/s = 30 mph, as the ScenarioNet importer).
- Drivable area: the union of roadblocks, roadblock connectors, carparks and lane surfaces, and of the
  DRIVABLE_AREA layer's polygons where the map API serves that layer as objects (our map adapter does;
  nuPlan's own maps do not: there the roadblocks are the drivable area).
- Lights: one LightTimeline column per lane connector that has a status in some frame (UNKNOWN in
  frames without one); one StopLine per nuPlan stop-line polygon of those connectors (its long axis;
  lane_ids = the connectors it stops), or across the connector's start where it has none. Stop lines
  of stop signs / crosswalks / yields without a light are counted in the metadata, not mapped.
- Route: the lanes of `get_route_roadblock_ids()` that the expert drives through (lane matching over
  those lanes only), extended along them, centerline as `common.build_route` builds it; the whole map
  when the route's lanes are not near the expert's path.
- Bad input: a missing/failing API call or a non-finite ego value -> ScenarioImportError naming the
  scenario token and the field; a track with a non-finite value is dropped with a warning.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import shapely

from ..frames import wrap_angle
from ..map import (
    Lane,
    MapArea,
    MapData,
    StopLine,
    polyline_arclength,
)
from ..scenario import DT, HISTORY_S, AgentTracks, LightTimeline, Scenario
from ..types import (
    AGENT_STATE_DIM,
    EGO_STATE_DIM,
    AgentType,
    BoundaryType,
    EgoIndex,
    LightState,
)
from ..vehicle import PACIFICA
from .common import (
    DEFAULT_LANE_HALF_WIDTH,
    ScenarioImportError,
    build_route,
    dedupe_polyline,
    fill_half_widths,
    hole_free_parts,
    nominal_grid,
    offset_polyline,
    propagate_speed_limits,
    ray_half_widths,
    resample,
    turn_of,
)

INSTALL_HINT = ("nuplan-devkit is not on PyPI: install it from https://github.com/motional/nuplan-devkit, "
                "then `pip install -e .[nuplan]`")
CONNECTOR_PREFIX = "c:"  # keys a lane connector whose fid collides with a lane's
FUTURE_S = 8.0  # s of log after the last iteration (the open-loop metrics' longest horizon)
AGENT_TYPES = {"VEHICLE": AgentType.VEHICLE, "PEDESTRIAN": AgentType.PEDESTRIAN, "BICYCLE": AgentType.BICYCLE,
               "TRAFFIC_CONE": AgentType.STATIC_OBJECT, "BARRIER": AgentType.STATIC_OBJECT,
               "CZONE_SIGN": AgentType.STATIC_OBJECT, "GENERIC_OBJECT": AgentType.STATIC_OBJECT}
LIGHT_STATES = {"GREEN": LightState.GREEN, "YELLOW": LightState.YELLOW, "RED": LightState.RED,
                "UNKNOWN": LightState.UNKNOWN}
AREA_LAYERS = (("CROSSWALK", "crosswalk"), ("INTERSECTION", "intersection"), ("WALKWAYS", "walkway"),
               ("CARPARK_AREA", "carpark"))
MAP_LAYERS = ("LANE", "LANE_CONNECTOR", "ROADBLOCK", "ROADBLOCK_CONNECTOR", "STOP_LINE",
              *(name for name, _ in AREA_LAYERS))


# ---- pure helpers (no nuplan needed) --------------------------------------------------------------

def _name(value: Any) -> str:
    """Enum member name (TrackedObjectType, TrafficLightStatusType, ...) or the string itself, upper case."""
    return str(getattr(value, "name", value)).upper()


def agent_type(tracked_object_type: Any) -> AgentType | None:
    """nuPlan TrackedObjectType (or its name) -> AgentType; None for the ego; unknown kinds are static."""
    name = _name(tracked_object_type)
    if name == "EGO":
        return None
    return AGENT_TYPES.get(name, AgentType.STATIC_OBJECT)


def light_state(status: Any) -> LightState:
    """nuPlan TrafficLightStatusType (or its name / int value) -> LightState (unknown -> UNKNOWN)."""
    if isinstance(status, (int, np.integer)) and not hasattr(status, "name"):
        return LightState(int(status)) if 0 <= int(status) <= 3 else LightState.UNKNOWN
    return LIGHT_STATES.get(_name(status), LightState.UNKNOWN)


def ego_state_row(ego: Any) -> np.ndarray:
    """One nuPlan EgoState -> an EgoIndex row `(11,)` at the rear axle (body-frame velocity/accel)."""
    pose, dyn = ego.rear_axle, ego.dynamic_car_state
    vel, acc = dyn.rear_axle_velocity_2d, dyn.rear_axle_acceleration_2d
    row = np.zeros(EGO_STATE_DIM)
    row[EgoIndex.X], row[EgoIndex.Y], row[EgoIndex.HEADING] = pose.x, pose.y, wrap_angle(float(pose.heading))
    row[EgoIndex.VELOCITY_X], row[EgoIndex.VELOCITY_Y] = vel.x, vel.y
    row[EgoIndex.ACCELERATION_X], row[EgoIndex.ACCELERATION_Y] = acc.x, acc.y
    row[EgoIndex.STEERING_ANGLE] = float(getattr(ego, "tire_steering_angle", 0.0) or 0.0)
    row[EgoIndex.STEERING_RATE] = float(getattr(dyn, "tire_steering_rate", 0.0) or 0.0)
    row[EgoIndex.ANGULAR_VELOCITY] = float(dyn.angular_velocity or 0.0)
    row[EgoIndex.ANGULAR_ACCELERATION] = float(dyn.angular_acceleration or 0.0)
    return row


def fill_steering(states: np.ndarray, dt: float = DT, wheelbase: float = PACIFICA.wheelbase) -> tuple[np.ndarray, str]:
    """Expert rows `(T, 11)` with steering filled where the log has none (nuPlan's database stores 0.0):
    all-zero steering while the ego turns -> atan(wheelbase * yaw_rate / speed) (0 below 0.5 m/s);
    a steering angle without a rate -> its time derivative. Returns the rows and how steering was got."""
    out = states.copy()
    steer, rate = out[:, EgoIndex.STEERING_ANGLE], out[:, EgoIndex.STEERING_RATE]
    yaw_rate, speed = out[:, EgoIndex.ANGULAR_VELOCITY], out[:, EgoIndex.VELOCITY_X]
    source = "logged"
    if not np.any(np.abs(steer) > 1e-9) and np.any(np.abs(yaw_rate) > 1e-3):
        fast = np.abs(speed) > 0.5
        out[:, EgoIndex.STEERING_ANGLE] = np.where(
            fast, np.arctan(wheelbase * yaw_rate / np.where(fast, speed, 1.0)), 0.0)
        source = "estimated_from_yaw_rate"
    if len(out) > 1 and not np.any(np.abs(rate) > 1e-9) and np.any(np.abs(out[:, EgoIndex.STEERING_ANGLE]) > 1e-9):
        out[:, EgoIndex.STEERING_RATE] = np.gradient(out[:, EgoIndex.STEERING_ANGLE], dt)
    return out, source


def agent_record(obj: Any) -> tuple[str, AgentType | None, np.ndarray, np.ndarray]:
    """One nuPlan tracked object -> (track token, type, state `(5,)` [box centre x, y, heading, global
    vx, vy], size `(2,)` [length, width])."""
    c, box = obj.center, obj.box
    vel = getattr(obj, "velocity", None)  # StaticObject has no velocity
    vx, vy = (float(vel.x), float(vel.y)) if vel is not None else (0.0, 0.0)
    state = np.array([c.x, c.y, wrap_angle(float(c.heading)), vx, vy], dtype=np.float64)
    size = np.array([box.length, box.width], dtype=np.float64)
    return str(obj.track_token), agent_type(obj.tracked_object_type), state, size


def agent_tracks(frames: list[list[Any]], where: str) -> tuple[list[str], list[AgentType], np.ndarray,
                                                               np.ndarray, np.ndarray, list[str]]:
    """Tracked objects per source frame -> (track tokens (N), types, sizes (N, 2) median, states
    (S, N, 5), valid (S, N), dropped tokens). A track with a non-finite value or size is dropped with a
    warning; the ego (if listed) is skipped."""
    order: list[str] = []
    rows: dict[str, dict[int, np.ndarray]] = {}
    sizes: dict[str, list[np.ndarray]] = {}
    kinds: dict[str, AgentType] = {}
    bad: dict[str, str] = {}
    for s, objs in enumerate(frames):
        for obj in objs or ():
            try:
                token, kind, state, size = agent_record(obj)
            except (AttributeError, TypeError, ValueError) as exc:
                token = str(getattr(obj, "track_token", "?"))
                bad.setdefault(token, f"unreadable ({type(exc).__name__}: {exc})")
                continue
            if kind is None:
                continue
            if token not in rows:
                order.append(token)
                rows[token], sizes[token] = {}, []
                kinds[token] = kind
            if not np.all(np.isfinite(state)):
                field = ["center.x", "center.y", "center.heading", "velocity.x", "velocity.y"][
                    int(np.argmax(~np.isfinite(state)))]
                bad.setdefault(token, f"non-finite '{field}' at frame {s}")
            elif not (np.all(np.isfinite(size)) and np.all(size > 0)):
                bad.setdefault(token, f"bad 'box' size {size.tolist()} at frame {s}")
            rows[token][s] = state
            sizes[token].append(size)
    dropped = [t for t in order if t in bad]
    for t in dropped:
        warnings.warn(f"dropped track: {where}: track {t}: {bad[t]}", stacklevel=2)
    keep = [t for t in order if t not in bad]
    n_src = len(frames)
    states = np.zeros((n_src, len(keep), AGENT_STATE_DIM))
    valid = np.zeros((n_src, len(keep)), bool)
    for j, t in enumerate(keep):
        for s, st in rows[t].items():
            states[s, j], valid[s, j] = st, True
    size_arr = np.array([np.median(np.array(sizes[t]), axis=0) for t in keep]).reshape(-1, 2)
    return keep, [kinds[t] for t in keep], size_arr, states, valid, dropped


def light_matrix(frames: list[list[Any] | None],
                 lane_of: Callable[[str], int | None]) -> tuple[np.ndarray, np.ndarray, int]:
    """Light statuses per source frame -> (lane ids (L,), states (S, L) LightState, statuses skipped).
    `lane_of(lane_connector_id)` maps a connector id to our lane id (None: not in the map). A connector
    without a status in a frame is UNKNOWN there."""
    per_lane: dict[int, dict[int, LightState]] = {}
    skipped = 0
    for s, statuses in enumerate(frames):
        for st in statuses or ():
            lane = lane_of(str(st.lane_connector_id))
            if lane is None:
                skipped += 1
                continue
            per_lane.setdefault(lane, {})[s] = light_state(st.status)
    ids = np.array(sorted(per_lane), dtype=np.int64)
    states = np.full((len(frames), len(ids)), int(LightState.UNKNOWN), dtype=np.int64)
    for j, lane in enumerate(ids):
        for s, v in per_lane[int(lane)].items():
            states[s, j] = int(v)
    return ids, states, skipped


def source_to_grid(ts: np.ndarray, where: str) -> tuple[np.ndarray, bool, np.ndarray]:
    """Source time stamps `(S,)` (s, any origin) -> (0.1 s grid `(T,)`, whether interpolated, the
    source frame nearest each grid frame `(T,)`)."""
    ts = np.asarray(ts, dtype=np.float64)
    ts = ts - ts[0] if len(ts) else ts
    t_grid, interpolate = nominal_grid(ts, where)
    if not interpolate:
        return t_grid, False, np.arange(len(ts))
    j = np.clip(np.searchsorted(ts, t_grid), 1, len(ts) - 1)
    nearest = np.where(np.abs(ts[j - 1] - t_grid) <= np.abs(ts[j] - t_grid), j - 1, j)
    return t_grid, True, nearest


def grid_index(ts: np.ndarray, i: int, interpolated: bool) -> int:
    """The grid frame of source frame `i` (the last grid frame not after it when interpolated)."""
    return int(np.floor((ts[i] - ts[0]) / DT + 1e-6)) if interpolated else int(i)


def stop_line_segment(polygon: shapely.Geometry) -> np.ndarray | None:
    """A stop-line polygon (a thin strip) -> its long axis `(2, 2)` through the centre; None if degenerate."""
    rect = polygon.minimum_rotated_rectangle
    if not isinstance(rect, shapely.Polygon) or rect.is_empty:
        return None
    p = np.asarray(rect.exterior.coords)[:4]
    e0, e1 = p[1] - p[0], p[2] - p[1]
    long_edge, _short_edge = (e0, e1) if np.linalg.norm(e0) >= np.linalg.norm(e1) else (e1, e0)
    if np.linalg.norm(long_edge) < 0.5:
        return None
    mid = p.mean(axis=0)
    return np.array([mid - 0.5 * long_edge, mid + 0.5 * long_edge])


def query_points(xy: np.ndarray, spacing: float) -> np.ndarray:
    """Points `(Q, 2)` along a path `(T, 2)` every `spacing` m of arc length, first and last included."""
    s = polyline_arclength(xy)
    if s[-1] < 1e-6:
        return xy[:1].copy()
    marks = np.append(np.arange(0.0, s[-1], max(spacing, 1.0)), s[-1])
    return np.column_stack([np.interp(marks, s, xy[:, 0]), np.interp(marks, s, xy[:, 1])])


def _coords(geom: Any) -> np.ndarray:
    return np.asarray(geom.coords, dtype=np.float64)[:, :2]


def _polygons(geom: Any) -> list[shapely.Polygon]:
    if geom is None or geom.is_empty:
        return []
    return [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, shapely.Polygon) and not g.is_empty]


def _try(fn: Callable[[], Any], default: Any = None) -> Any:
    """Optional map attributes: the devkit raises NotImplementedError (connector.turn_type,
    parallel_edges) or lookup errors for rows a map lacks; those read as absent."""
    try:
        return fn()
    except Exception:  # noqa: BLE001 - any failure of an optional attribute means "not given"
        return default


# ---- nuplan access --------------------------------------------------------------------------------

def _nuplan_types():
    try:
        from nuplan.common.actor_state.state_representation import Point2D
        from nuplan.common.maps.maps_datatypes import SemanticMapLayer
    except ImportError as exc:
        raise ScenarioImportError(f"nuplan-devkit is not installed ({exc}); {INSTALL_HINT}") from None
    return Point2D, SemanticMapLayer


class _Reader:
    """Calls into one scenario (or one map, `label` naming it), turning failures into ScenarioImportError
    naming token and field."""

    def __init__(self, scenario: Any, label: str | None = None):
        self.scenario = scenario
        self.token = str(_try(lambda: scenario.token, "?"))
        self.label = label or f"nuplan scenario {self.token}"

    def where(self, field: str) -> str:
        return f"{self.label}: field '{field}'"

    def call(self, field: str, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except ScenarioImportError:
            raise
        except Exception as exc:  # noqa: BLE001 - any devkit/DB failure becomes a named import error
            raise ScenarioImportError(f"{self.where(field)}: {type(exc).__name__}: {exc}") from None

    def sampled(self, field: str, method: str, iteration: int, horizon: float, interval: float) -> list:
        """`scenario.<method>(iteration, horizon, num_samples)` as a list; where the scenario refuses the
        horizon (the devkit's mock asserts, the database just returns less) a shorter one is tried."""
        fn = getattr(self.scenario, method, None)
        if fn is None:
            return []
        n = round(horizon / interval)
        while n >= 1:
            try:
                return list(fn(iteration, n * interval, num_samples=n))
            except (AssertionError, ValueError, IndexError):
                n -= 1
            except Exception as exc:  # noqa: BLE001
                raise ScenarioImportError(f"{self.where(method)}: {type(exc).__name__}: {exc}") from None
        return []


def _ego_row(reader: _Reader, ego: Any, field: str) -> tuple[np.ndarray, int]:
    row = reader.call(field, lambda: ego_state_row(ego))
    if not np.all(np.isfinite(row)):
        col = EgoIndex(int(np.argmax(~np.isfinite(row)))).name.lower()
        raise ScenarioImportError(f"{reader.where(field)}: non-finite {col}")
    return row, int(reader.call(f"{field}.time_point", lambda: ego.time_point.time_us))


def _objects(detections: Any) -> list:
    objs = getattr(detections, "tracked_objects", detections)
    return list(objs) if objs is not None else []


def _statuses(item: Any) -> list:
    return list(getattr(item, "traffic_lights", item) or [])


# ---- map -------------------------------------------------------------------------------------------

def _lane_int_ids(keys: list[str]) -> tuple[dict[str, int], bool]:
    """nuPlan lane / connector fids -> our int ids (the number itself when all are distinct integers)."""
    try:
        ids = {k: int(k) for k in keys}
        if len(set(ids.values())) == len(ids):
            return ids, False
    except (TypeError, ValueError):
        pass
    return {k: i + 1 for i, k in enumerate(sorted(keys))}, True


def _edge_key(fid: str, to_connector: bool, keys: Any) -> str:
    """The key of a referenced lane / connector fid among `keys` (see CONNECTOR_PREFIX)."""
    if to_connector and f"{CONNECTOR_PREFIX}{fid}" in keys:
        return f"{CONNECTOR_PREFIX}{fid}"
    return fid


def _half_widths(center: np.ndarray, line: Any, polygon: Any, side: float) -> np.ndarray:
    w = np.full(len(center), np.nan)
    if line is not None and len(line) >= 2:
        w = ray_half_widths(center, shapely.LineString(line), side)
    if polygon is not None and not np.all(np.isfinite(w)):
        ring = polygon.exterior if isinstance(polygon, shapely.Polygon) else polygon.boundary
        w = np.where(np.isfinite(w), w, ray_half_widths(center, ring, side))
    return fill_half_widths(w, DEFAULT_LANE_HALF_WIDTH)


def _build_lanes(objs: dict[str, tuple[Any, bool]], intersections: list[shapely.Polygon], where: str):
    """nuPlan lanes/connectors (id -> (object, is_connector)) -> our Lanes, the id map and per-lane facts."""
    ids, remapped = _lane_int_ids(list(objs))
    raw: dict[str, np.ndarray] = {}
    for key, (obj, _) in objs.items():
        line = _try(lambda o=obj: _coords(o.baseline_path.linestring))
        if line is None or len(line) < 2 or not np.all(np.isfinite(line)):
            warnings.warn(f"{where}: lane {key} has no usable 'baseline_path'; dropped", stacklevel=2)
            continue
        line = dedupe_polyline(line, 0.01)
        if len(line) >= 2:
            raw[key] = line
    inter = shapely.union_all(intersections) if intersections else None
    lanes: dict[int, Lane] = {}
    roadblock_of: dict[int, str] = {}
    has_lights: set[int] = set()
    for key, center in raw.items():
        obj, is_connector = objs[key]
        polygon = _try(lambda o=obj: o.polygon)
        left = _try(lambda o=obj: _coords(o.left_boundary.linestring))
        right = _try(lambda o=obj: _coords(o.right_boundary.linestring))
        wl, wr = _half_widths(center, left, polygon, 1.0), _half_widths(center, right, polygon, -1.0)

        def linked(attr: str, o=obj, key=key, conn=is_connector) -> tuple[int, ...]:
            edges = _try(lambda: list(getattr(o, attr)), []) or []
            keys = [_edge_key(str(e.id), not conn, raw) for e in edges]  # lanes link to connectors and back
            return tuple(ids[k] for k in keys if k in raw and k != key)

        adjacent = ((None, None) if is_connector
                    else (_try(lambda o=obj: tuple(o.adjacent_edges), (None, None)) or (None, None)))
        neighbours = [ids[str(a.id)] if a is not None and str(a.id) in raw and str(a.id) != key else None
                      for a in adjacent]
        limit = _try(lambda o=obj: o.speed_limit_mps)
        limit = float(limit) if limit is not None and np.isfinite(float(limit)) and float(limit) > 0 else float("nan")
        if is_connector:
            types = (BoundaryType.VIRTUAL, BoundaryType.VIRTUAL)
            in_inter = bool(inter.intersects(shapely.LineString(center))) if inter is not None else True
        else:
            types = tuple(BoundaryType.DASHED if n is not None else BoundaryType.SOLID for n in neighbours)
            in_inter = False
        lid = ids[key]
        lanes[lid] = Lane(id=lid, centerline=center, left_boundary=offset_polyline(center, wl),
                          right_boundary=offset_polyline(center, -wr), speed_limit=limit,
                          predecessors=linked("incoming_edges"), successors=linked("outgoing_edges"),
                          left_neighbor=neighbours[0], right_neighbor=neighbours[1], left_boundary_type=types[0],
                          right_boundary_type=types[1], is_intersection=in_inter, turn=turn_of(center))
        rb = _try(lambda o=obj: o.get_roadblock_id())
        if rb is not None:
            roadblock_of[lid] = str(rb)
        if is_connector and _try(lambda o=obj: bool(o.has_traffic_lights()), False):
            has_lights.add(lid)
    return lanes, {k: ids[k] for k in raw}, roadblock_of, has_lights, remapped


def _stop_lines(lanes: dict[int, Lane], objs: dict[str, tuple[Any, bool]], id_of: dict[str, int],
                controlled: set[int]) -> tuple[list[StopLine], set[str]]:
    """One StopLine per nuPlan stop-line polygon of the light-controlled connectors (lane_ids = those
    connectors); a connector without one gets a line across its start. Returns them and the nuPlan
    stop-line ids used."""
    groups: dict[str, tuple[np.ndarray, list[int]]] = {}
    fallback: list[int] = []
    key_of = {v: k for k, v in id_of.items()}
    for lid in sorted(controlled):
        obj = objs[key_of[lid]][0]
        found = False
        for sl in _try(lambda o=obj: list(o.stop_lines), []) or []:
            seg = _try(lambda s=sl: stop_line_segment(s.polygon))
            if seg is None:
                continue
            groups.setdefault(str(sl.id), (seg, []))[1].append(lid)
            found = True
        if not found:
            fallback.append(lid)
    out: list[StopLine] = []
    try:
        numeric = {k: int(k) for k in groups}
        if len(set(numeric.values())) != len(numeric):
            raise ValueError
    except ValueError:
        numeric = {k: i + 1 for i, k in enumerate(sorted(groups))}
    for k, (seg, lane_ids) in groups.items():
        out.append(StopLine(id=numeric[k], line=seg, lane_ids=tuple(lane_ids)))
    next_id = max([*numeric.values(), 0]) + 1
    for lid in fallback:
        ln = lanes[lid]
        out.append(StopLine(id=next_id, line=np.array([ln.left_boundary[0], ln.right_boundary[0]]), lane_ids=(lid,)))
        next_id += 1
    return out, set(groups)


def _query_map(reader: _Reader, map_api: Any, xy: np.ndarray, radius: float) -> dict[str, dict[str, Any]]:
    """Map objects (layer name -> id -> object) within `radius` of the path `xy (T, 2)`."""
    point2d, layer_enum = _nuplan_types()
    names = list(MAP_LAYERS)
    # DRIVABLE_AREA (what nuPlan's drivable_area_compliance reads) where the map serves it as objects: our
    # map adapter does (shoulders beyond the lanes), nuPlan's own maps do not (there the roadblocks cover it)
    available = _try(lambda: map_api.get_available_map_objects(), None)
    if available is not None and layer_enum["DRIVABLE_AREA"] in list(available):
        names.append("DRIVABLE_AREA")
    layers = [layer_enum[name] for name in names]
    found: dict[str, dict[str, Any]] = {name: {} for name in (*MAP_LAYERS, "DRIVABLE_AREA")}
    for p in query_points(xy, 0.5 * radius):
        res = reader.call("map_api.get_proximal_map_objects",
                          lambda p=p: map_api.get_proximal_map_objects(point2d(float(p[0]), float(p[1])), radius,
                                                                       layers))
        for layer, objs in (res or {}).items():
            name = _name(layer)
            if name in found:
                for o in objs:
                    found[name].setdefault(str(o.id), o)
    return found


def _build_map(reader: _Reader, scenario: Any, xy: np.ndarray, radius: float):
    map_api = reader.call("map_api", lambda: scenario.map_api)
    return _map_near(reader, map_api, xy, radius)


@dataclasses.dataclass
class NuplanMap:
    """A nuPlan map's content near a path, converted (`map_from_nuplan`): our MapData (no stop lines yet:
    they depend on which connectors are light-controlled, see `with_stop_lines`), nuPlan's objects by key,
    the lane / connector fid -> our lane id map, each lane's roadblock id, the connectors the map says have
    lights, every object found per layer, and a JSON-able summary."""

    map: MapData
    objects: dict[str, tuple[Any, bool]]
    id_of: dict[str, int]
    roadblock_of: dict[int, str]
    has_lights: set[int]
    found: dict[str, dict[str, Any]]
    info: dict

    def lane_id(self, lane_connector_id: Any) -> int | None:
        """Our lane id of a nuPlan lane connector id (a traffic light's), None where not in this map."""
        return self.id_of.get(_edge_key(str(lane_connector_id), True, self.id_of))

    def with_stop_lines(self, controlled: set[int]) -> tuple[MapData, set[str]]:
        """The MapData with the stop lines of the `controlled` connectors (and the nuPlan stop-line ids used)."""
        stop_lines, used = _stop_lines(self.map.lanes, self.objects, self.id_of, controlled)
        return MapData(lanes=self.map.lanes, stop_lines=stop_lines, areas=self.map.areas,
                       drivable_area=self.map.drivable_area), used


def map_from_nuplan(map_api: Any, xy: np.ndarray, radius: float, label: str = "nuplan map") -> NuplanMap:
    """Convert the nuPlan map content within `radius` m of the path `xy (T, 2)` (see the module doc for the
    choices); the importer and the nuPlan planner adapter (`align2act.nuplan`) both convert maps here."""
    return NuplanMap(*_map_near(_Reader(None, label), map_api, np.asarray(xy, dtype=np.float64).reshape(-1, 2),
                                radius))


def _map_near(reader: _Reader, map_api: Any, xy: np.ndarray, radius: float):
    found = _query_map(reader, map_api, xy, radius)
    # a connector whose fid equals a lane's is keyed "c:<fid>" (lanes and connectors are separate tables)
    objs = {**{k: (o, False) for k, o in found["LANE"].items()},
            **{(f"{CONNECTOR_PREFIX}{k}" if k in found["LANE"] else k): (o, True)
               for k, o in found["LANE_CONNECTOR"].items()}}
    polys = {name: [p for o in found[name].values() for p in _polygons(_try(lambda o=o: o.polygon))]
             for name, _ in AREA_LAYERS}
    lanes, id_of, roadblock_of, has_lights, remapped = _build_lanes(objs, polys["INTERSECTION"],
                                                                    reader.where("map_api"))
    if not lanes:
        raise ScenarioImportError(f"{reader.where('map_api')}: no lanes or lane connectors within {radius:g} m "
                                  f"of the ego's path")
    propagate_speed_limits(lanes)
    areas: list[MapArea] = []
    next_area = 1
    for name, kind in AREA_LAYERS:
        for poly in polys[name]:
            ring = np.asarray(poly.exterior.coords)[:-1, :2]
            if len(ring) >= 3:
                areas.append(MapArea(id=next_area, kind=kind, polygon=ring))
                next_area += 1
    surfaces = [p for name in ("ROADBLOCK", "ROADBLOCK_CONNECTOR") for o in found[name].values()
                for p in _polygons(_try(lambda o=o: o.polygon))]
    surfaces += polys["CARPARK_AREA"] + [ln.polygon for ln in lanes.values()]
    surfaces += [p for o in found["DRIVABLE_AREA"].values() for p in _polygons(_try(lambda o=o: o.polygon))]
    drivable = hole_free_parts(shapely.union_all(surfaces).buffer(0))
    info = {"map_name": str(_try(lambda: map_api.map_name, "unknown")),
            "num_lanes": sum(not c for _, c in objs.values()),
            "num_lane_connectors": sum(c for _, c in objs.values()), "num_roadblocks": len(found["ROADBLOCK"]),
            "num_roadblock_connectors": len(found["ROADBLOCK_CONNECTOR"]), "lane_ids_remapped": remapped}
    if remapped:
        info["lane_source_ids"] = {str(v): k for k, v in id_of.items()}
    return MapData(lanes=lanes, areas=areas, drivable_area=drivable), objs, id_of, roadblock_of, has_lights, found, info


def _route(map_data: MapData, roadblock_of: dict[int, str], route_ids: list[str], poses: np.ndarray):
    """Route over the lanes of the route's roadblocks (see module doc); falls back to the whole map."""
    wanted = set(route_ids)
    keep = {i for i, rb in roadblock_of.items() if rb in wanted}
    info: dict = {"route_roadblocks": len(wanted), "route_lanes_in_map": len(keep)}
    if keep:
        sub = {i: dataclasses.replace(
            map_data.lanes[i], predecessors=tuple(p for p in map_data.lanes[i].predecessors if p in keep),
            successors=tuple(s for s in map_data.lanes[i].successors if s in keep),
            left_neighbor=map_data.lanes[i].left_neighbor if map_data.lanes[i].left_neighbor in keep else None,
            right_neighbor=map_data.lanes[i].right_neighbor if map_data.lanes[i].right_neighbor in keep else None)
            for i in keep}
        route, rinfo = build_route(MapData(lanes=sub), poses)
        if rinfo.get("matched_fraction", 0.0) >= 0.5:
            return route, {**info, **rinfo, "route_lanes_from": "route_roadblocks"}
    route, rinfo = build_route(map_data, poses)
    return route, {**info, **rinfo, "route_lanes_from": "whole_map"}


# ---- the converter ---------------------------------------------------------------------------------

def scenario_from_nuplan(scenario: Any, *, map_radius: float = 120.0, past_s: float = HISTORY_S,
                         future_s: float = FUTURE_S) -> Scenario:
    """Convert a nuplan-devkit AbstractScenario into our Scenario (see the module doc for the choices).

    Frames at 0.1 s: `past_s` of log before iteration 0, the scenario's iterations, then up to
    `future_s` of log after them. Expert `ego_states (T, 11)` at the rear axle; agents by track token;
    the map within `map_radius` m of the expert's path; lights per frame; the route from the scenario's
    route roadblocks."""
    reader = _Reader(scenario)
    n_iter = int(reader.call("get_number_of_iterations", scenario.get_number_of_iterations))
    if n_iter < 1:
        raise ScenarioImportError(f"{reader.where('get_number_of_iterations')}: {n_iter} iterations")
    interval = float(reader.call("database_interval", lambda: scenario.database_interval))
    if not np.isfinite(interval) or interval <= 0:
        raise ScenarioImportError(f"{reader.where('database_interval')}: {interval!r} is not a positive time step")

    past_ego = reader.sampled("get_ego_past_trajectory", "get_ego_past_trajectory", 0, past_s,
                              interval) if past_s > 0 else []
    past_obj = reader.sampled("get_past_tracked_objects", "get_past_tracked_objects", 0, past_s,
                              interval) if past_ego else []
    past_tl = reader.sampled("get_past_traffic_light_status_history", "get_past_traffic_light_status_history", 0,
                             past_s, interval) if past_ego else []
    last = n_iter - 1
    fut_ego = reader.sampled("get_ego_future_trajectory", "get_ego_future_trajectory", last, future_s,
                             interval) if future_s > 0 else []
    fut_obj = reader.sampled("get_future_tracked_objects", "get_future_tracked_objects", last, future_s,
                             interval) if fut_ego else []
    fut_tl = reader.sampled("get_future_traffic_light_status_history", "get_future_traffic_light_status_history",
                            last, future_s, interval) if fut_ego else []

    def aligned(items: list, n: int, at_end: bool) -> list:
        """Pair history/future queries with the ego frames (the same sampling; align at the anchor)."""
        items = items[-n:] if at_end else items[:n]
        pad = [None] * (n - len(items))
        return pad + items if at_end else items + pad

    egos = list(past_ego)
    objects = aligned([_objects(d) for d in past_obj], len(past_ego), True)
    lights = aligned([_statuses(x) for x in past_tl], len(past_ego), True)
    for i in range(n_iter):
        egos.append(reader.call(f"get_ego_state_at_iteration({i})", lambda i=i: scenario.get_ego_state_at_iteration(i)))
        objects.append(_objects(reader.call(f"get_tracked_objects_at_iteration({i})",
                                            lambda i=i: scenario.get_tracked_objects_at_iteration(i))))
        lights.append(_statuses(_try(lambda i=i: list(scenario.get_traffic_light_status_at_iteration(i)), [])))
    egos += fut_ego
    objects += aligned([_objects(d) for d in fut_obj], len(fut_ego), False)
    lights += aligned([_statuses(x) for x in fut_tl], len(fut_ego), False)
    i0, i_last = len(past_ego), len(past_ego) + n_iter - 1

    rows, stamps = [], []
    for s, ego in enumerate(egos):
        row, t_us = _ego_row(reader, ego, f"ego state at source frame {s}")
        rows.append(row)
        stamps.append(t_us)
    ego_src = np.array(rows)
    ts = (np.array(stamps, dtype=np.float64) - stamps[0]) * 1e-6
    t_grid, interpolated, nearest = source_to_grid(ts, reader.where("ego time stamps"))

    tokens, kinds, sizes, a_states, a_valid, dropped = agent_tracks(objects, f"nuplan scenario {reader.token}")
    if interpolated:
        a_states, a_valid = resample(ts, a_states, a_valid, t_grid, angle_columns=(2,))
        e, _ = resample(ts, ego_src[:, None], np.ones((len(ts), 1), bool), t_grid, angle_columns=(2,))
        expert = e[:, 0]
    else:
        expert = ego_src
    a_states = np.where(a_valid[..., None], a_states, 0.0)
    grid_dt = DT
    expert, steering = fill_steering(expert, grid_dt, float(_try(lambda: scenario.ego_vehicle_parameters.wheel_base,
                                                                PACIFICA.wheelbase)))
    t = len(t_grid)
    g0, g_last = grid_index(ts, i0, interpolated), min(grid_index(ts, i_last, interpolated), t - 1)
    history = round(HISTORY_S / DT)
    start = max(g0, history)
    num_iterations = g_last - start + 1
    if num_iterations < 2:
        raise ScenarioImportError(f"{reader.where('get_ego_past_trajectory')}: {g0 * DT:.1f} s of past and "
                                  f"{(g_last - g0) * DT:.1f} s of scenario leave fewer than 2 frames to simulate "
                                  f"after {HISTORY_S:g} s of history")

    map_data, objs, id_of, roadblock_of, has_lights, found, map_info = _build_map(reader, scenario, expert[:, :2],
                                                                                  map_radius)
    lane_ids, light_src, lights_skipped = light_matrix(lights, lambda k: id_of.get(_edge_key(k, True, id_of)))
    controlled = {int(i) for i in lane_ids} | {i for i in has_lights}
    stop_lines, used_stop_ids = _stop_lines(map_data.lanes, objs, id_of, controlled)
    map_data = MapData(lanes=map_data.lanes, stop_lines=stop_lines, areas=map_data.areas,
                       drivable_area=map_data.drivable_area)
    timeline = LightTimeline(lane_ids, light_src[nearest] if len(lane_ids) else np.zeros((t, 0), np.int64))
    route_ids = [str(r) for r in (reader.call("get_route_roadblock_ids", scenario.get_route_roadblock_ids) or [])]
    route, route_info = _route(map_data, roadblock_of, route_ids, expert[:, :3])

    agents = AgentTracks(ids=np.arange(1, len(tokens) + 1, dtype=np.int64), types=np.array(kinds, np.int64),
                         sizes=sizes, states=a_states, valid=a_valid)
    unmapped_stops = [str(_name(_try(lambda o=o: o.stop_line_type, "UNKNOWN"))) for k, o in found["STOP_LINE"].items()
                      if k not in used_stop_ids]
    goal = _try(lambda: scenario.get_mission_goal())
    metadata = {
        "source": "nuplan", "scenario_token": reader.token, "log_name": str(_try(lambda: scenario.log_name, "")),
        "scenario_name": str(_try(lambda: scenario.scenario_name, "")), "source_dt": interval,
        "resampled": bool(interpolated), "ego_reference": "rear_axle (logged)", "expert": True,
        "steering": steering, "past_frames": int(g0), "iteration_frames": int(g_last - g0 + 1),
        "future_frames_after_end": int(t - 1 - g_last), "history_taken_from_iterations": int(start - g0),
        "dropped_tracks": dropped, "lights_skipped": lights_skipped, "agent_source_ids": tokens,
        "stop_lines_unmapped": {k: unmapped_stops.count(k) for k in sorted(set(unmapped_stops))},
        "mission_goal": None if goal is None else [float(goal.x), float(goal.y), float(goal.heading)],
        **map_info, **route_info,
    }
    return Scenario(token=f"nuplan-{reader.token}", scenario_type=str(_try(lambda: scenario.scenario_type, "unknown")),
                    map=map_data, timestamps=t_grid, ego_states=expert, agents=agents, traffic_lights=timeline,
                    route=route, start_index=start, num_iterations=num_iterations, metadata=metadata)


# ---- scenarios from the nuPlan database -------------------------------------------------------------

def nuplan_scenarios(data_root: str, map_root: str, db_files: str | list[str] | None = None,
                     map_version: str = "nuplan-maps-v1.0", scenario_types: list[str] | None = None,
                     limit: int | None = None, *, sensor_root: str | None = None, scenario_duration: float = 15.0,
                     extraction_offset: float = -3.0, subsample_ratio: float = 0.5, map_radius: float = 120.0,
                     past_s: float = HISTORY_S, future_s: float = FUTURE_S, skip_invalid: bool = True,
                     **filter_kwargs: Any) -> Iterator[Scenario]:
    """Scenarios from nuPlan log databases, converted lazily one at a time (sequential worker).

    Every scenario type is extracted as nuPlan's challenge does: `scenario_duration` s from
    `extraction_offset` s around the tagged moment, at 0.05 / `subsample_ratio` s (0.1 s). `filter_kwargs`
    override ScenarioFilter fields (e.g. `log_names`, `num_scenarios_per_type`, `scenario_tokens`).
    A scenario that fails to convert is skipped with a warning (`skip_invalid=False`: raised). The
    devkit import, the filter and the database scan happen on the call (errors surface there), the
    conversions one by one as the iterator is consumed."""
    try:
        from nuplan.planning.scenario_builder.nuplan_db.nuplan_scenario_builder import (
            NuPlanScenarioBuilder,
        )
        from nuplan.planning.scenario_builder.nuplan_db.nuplan_scenario_utils import (
            ScenarioExtractionInfo,
            ScenarioMapping,
        )
        from nuplan.planning.scenario_builder.scenario_filter import ScenarioFilter
        from nuplan.planning.utils.multithreading.worker_sequential import Sequential
    except ImportError as exc:
        raise ScenarioImportError(f"nuplan-devkit is not installed ({exc}); {INSTALL_HINT}") from None

    class _AllTypes(ScenarioMapping):
        """The same extraction for every scenario type (ScenarioMapping only knows listed names)."""

        def get_extraction_info(self, scenario_type: str):
            return ScenarioExtractionInfo(scenario_name=scenario_type, scenario_duration=scenario_duration,
                                          extraction_offset=extraction_offset, subsample_ratio=subsample_ratio)

    fields = {"scenario_types": scenario_types, "scenario_tokens": None, "log_names": None, "map_names": None,
              "num_scenarios_per_type": None, "limit_total_scenarios": limit, "timestamp_threshold_s": None,
              "ego_displacement_minimum_m": None, "expand_scenarios": False, "remove_invalid_goals": True,
              "shuffle": False}
    unknown = set(filter_kwargs) - {f.name for f in dataclasses.fields(ScenarioFilter)}
    if unknown:
        raise ScenarioImportError(f"filter_kwargs: unknown ScenarioFilter field(s) {sorted(unknown)}")
    fields.update(filter_kwargs)
    try:
        builder = NuPlanScenarioBuilder(data_root=str(data_root), map_root=str(map_root),
                                        sensor_root=str(sensor_root or data_root), db_files=db_files,
                                        map_version=map_version, verbose=False,
                                        scenario_mapping=_AllTypes({}, subsample_ratio))
        scenarios = builder.get_scenarios(ScenarioFilter(**fields), Sequential())
    except Exception as exc:  # noqa: BLE001 - missing files, bad filters: one named error
        raise ScenarioImportError(f"nuplan database {data_root} (db_files={db_files}): "
                                  f"{type(exc).__name__}: {exc}") from None

    def convert() -> Iterator[Scenario]:
        for sc in scenarios:
            try:
                yield scenario_from_nuplan(sc, map_radius=map_radius, past_s=past_s, future_s=future_s)
            except ScenarioImportError as exc:
                if not skip_invalid:
                    raise
                warnings.warn(f"skipped: {exc}", stacklevel=2)
    return convert()
