"""ScenarioNet scenario descriptions (Waymo, nuScenes, ... converted by ScenarioNet) -> Scenario.

Facts of the format this importer relies on (checked on the shared Waymo and nuScenes files):
- a pickled dict with `tracks`, `map_features`, `dynamic_map_states`, `metadata` (`sdc_id`, `ts`);
  read with `safe_pickle` only. Some converter versions store lists/dicts inside map features as their
  `str()`; those are parsed with `ast.literal_eval` (literals only, nothing is executed).
- track `position` is the **box centre** (Waymo boxes; nuScenes annotations), heading and global
  velocity per step, `valid` per step. Exception: the nuScenes ego comes from `ego_pose`, whose origin
  is the **rear axle** (ScenarioNet copies its translation), so it is not shifted.
- lanes: `polyline` = centerline; Waymo gives `entry_lanes`/`exit_lanes`, neighbours and boundary
  feature references with index ranges, plus a per-point `width` (P, 2); nuScenes gives a lane
  `polygon` for lanes (not connectors), `speed_limit_kmh`, and no lane graph (it is inferred from
  end-to-start contact). nuScenes `boundary_*` lines are the drivable-area outline.
- traffic lights: `dynamic_map_states[*]` with `lane` (the controlled lane, which starts at the stop
  line), `stop_point` and a per-step `object_state`.

Choices (documented defaults):
- Lane half widths: ray-cast along the normal to the boundary features the lane references (Waymo) or
  to its own polygon (nuScenes), accepted within 0.8-3.0 m; else the source's `width` column; else
  1.75 m (a 3.5 m lane). Drivable area: the union of lane surfaces closed by 0.3 m (fills slivers
  between adjacent lanes), plus nuScenes drivable-area faces that hold a lane.
- Speed limits: `speed_limit_mph`/`speed_limit_kmh` when > 0 and not a placeholder (nuScenes' 100 km/h on
  every lane); lanes without one inherit from their neighbours in the lane graph; otherwise the default of
  the road class (LANE_FREEWAY: motorway, else urban; see speed_limits). `metadata['speed_limits']` counts
  which lanes got which.
- Malformed elements: a track, lane, map area or light with a malformed field is dropped with a warning
  naming file, element and field, and listed in `metadata` (`dropped_tracks`, `dropped_map_features`,
  `dropped_lights`); a malformed ego, time stamps or top-level structure fails the file.
- Light states: *STOP* -> RED, *CAUTION* -> YELLOW, *GO* -> GREEN, UNKNOWN/FLASHING/missing -> UNKNOWN.
  One stop line per controlled lane, across it at the stop point.
- Time: a 10 Hz log (step within 2 % of 0.1 s) keeps its frames on the nominal 0.1 s grid; any other
  rate is linearly interpolated to 0.1 s.
- Frames: start_index = 20 (2 s of past) or the first frame with that much expert past;
  num_iterations = min(150, what the log holds after it). A 9.1 s Waymo scene simulates 7.1 s and has
  no log beyond its end: the open-loop metrics only see the horizons the log covers.
- An agent whose box overlaps the ego's at the start frame is dropped (see overlap).
- Stop signs are not mapped (no stop-sign rule downstream); they are counted in the metadata.
"""

from __future__ import annotations

import ast
import pickle
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import shapely

from ..frames import center_to_rear_axle, wrap_angle
from ..map import Lane, MapArea, MapData, StopLine, polyline_headings
from ..scenario import DT, HISTORY_S, AgentTracks, LightTimeline, Scenario
from ..types import AGENT_STATE_DIM, AgentType, BoundaryType, LightState
from ..vehicle import PACIFICA
from .common import (
    DEFAULT_LANE_HALF_WIDTH,
    MAX_HALF_WIDTH,
    MIN_HALF_WIDTH,
    ScenarioImportError,
    build_route,
    dedupe_polyline,
    ego_states_from_rear_axle,
    fill_half_widths,
    hole_free_parts,
    nominal_grid,
    offset_polyline,
    ray_half_widths,
    remove_position_jumps,
    resample,
    turn_of,
)
from .overlap import drop_start_overlaps
from .safe_pickle import UnsafePickleError, safe_load
from .speed_limits import assign_speed_limits, warn_text

MAX_ITERATIONS = 150  # 15 s, nuPlan's scenario length
LANE_TYPES = {"LANE_SURFACE_STREET", "LANE_FREEWAY", "LANE_SURFACE_UNSTRUCTURE", "LANE_UNKNOWN", "LANE_UNDEFINED"}
AGENT_TYPES = {"VEHICLE": AgentType.VEHICLE, "PEDESTRIAN": AgentType.PEDESTRIAN, "CYCLIST": AgentType.BICYCLE,
               "TRAFFIC_BARRIER": AgentType.STATIC_OBJECT, "TRAFFIC_CONE": AgentType.STATIC_OBJECT,
               "TRAFFIC_OBJECT": AgentType.STATIC_OBJECT, "OTHER": AgentType.STATIC_OBJECT,
               "UNSET": AgentType.STATIC_OBJECT}
DEFAULT_SIZES = {AgentType.VEHICLE: (4.5, 2.0), AgentType.PEDESTRIAN: (0.7, 0.7), AgentType.BICYCLE: (1.8, 0.7),
                 AgentType.STATIC_OBJECT: (1.0, 1.0)}
REAR_AXLE_EGO_DATASETS = {"nuscenes"}  # ego position logged at the rear axle (ego_pose), not the box centre


def light_state(value) -> LightState:
    """ScenarioNet / Waymo light state name -> LightState."""
    if value is None:
        return LightState.UNKNOWN
    s = str(value).upper()
    if "FLASHING" in s or "UNKNOWN" in s:
        return LightState.UNKNOWN
    if "STOP" in s or "RED" in s:
        return LightState.RED
    if "CAUTION" in s or "YELLOW" in s:
        return LightState.YELLOW
    if "GO" in s or "GREEN" in s:
        return LightState.GREEN
    return LightState.UNKNOWN


def _literal(value, where: str):
    """A field that some converter versions store as its str(): parse it as a Python literal."""
    if isinstance(value, str):
        try:
            return ast.literal_eval(value)
        except (ValueError, SyntaxError):
            raise ScenarioImportError(f"{where}: cannot parse {value[:60]!r}") from None
    return value


def _as_list(value, where: str, field: str) -> list:
    """A list-valued field (lane references, neighbours): None -> [], a str() -> parsed; anything that is
    not a sequence is a ScenarioImportError naming the field."""
    value = _literal(value, f"{where}: field '{field}'")
    if value is None:
        return []
    if isinstance(value, np.ndarray):
        return list(value.reshape(-1))
    if isinstance(value, (list, tuple)):
        return list(value)
    raise ScenarioImportError(f"{where}: field '{field}' is {type(value).__name__} {str(value)[:40]!r}, "
                              "expected a list")


def _points(value, where: str, field: str, min_points: int = 2) -> np.ndarray:
    """A finite `(P, 2)` point array from a `(P, 2|3)` field; ScenarioImportError otherwise."""
    try:
        pts = np.asarray(_literal(value, f"{where}: field '{field}'"), dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioImportError(f"{where}: field '{field}' is not a numeric array ({str(value)[:40]!r})") from None
    if pts.ndim != 2 or pts.shape[1] < 2 or len(pts) < min_points or not np.all(np.isfinite(pts[:, :2])):
        raise ScenarioImportError(f"{where}: field '{field}' has shape {pts.shape}, expected finite "
                                  f"(P >= {min_points}, 2|3)")
    return pts[:, :2]


# What a malformed element raises before our own checks catch it; such an element is dropped, not the file.
_BAD_ELEMENT = (ScenarioImportError, ValueError, TypeError, KeyError, IndexError, AttributeError)


def _float(value, default=float("nan")) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return default
    return v if np.isfinite(v) else default


def _read(path: Path) -> dict:
    try:
        data = safe_load(path)
    except FileNotFoundError:
        raise ScenarioImportError(f"{path}: no such file") from None
    except UnsafePickleError:
        raise
    except (EOFError, pickle.UnpicklingError, ValueError, TypeError, AttributeError, IndexError, MemoryError) as exc:
        raise ScenarioImportError(
            f"{path}: truncated or not a ScenarioNet pickle ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise ScenarioImportError(f"{path}: top level is {type(data).__name__}, expected a ScenarioNet dict")
    for key in ("tracks", "map_features", "metadata"):
        if key not in data:
            raise ScenarioImportError(f"{path}: missing field '{key}'")
        if not isinstance(data[key], dict):
            raise ScenarioImportError(f"{path}: field '{key}' is {type(data[key]).__name__}, expected a dict")
    if "sdc_id" not in data["metadata"]:
        raise ScenarioImportError(f"{path}: missing field 'metadata.sdc_id'")
    return data


def _timestamps(data: dict, path: Path, n: int) -> np.ndarray:
    md = data["metadata"]
    if "ts" in md:
        try:
            ts = np.asarray(md["ts"], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ScenarioImportError(f"{path}: field 'metadata.ts' is not a numeric array "
                                      f"({str(md['ts'])[:40]!r})") from None
        if len(ts) != n:
            raise ScenarioImportError(f"{path}: field 'metadata.ts' has {len(ts)} stamps, tracks have {n} steps")
        if not len(ts):
            raise ScenarioImportError(f"{path}: field 'metadata.ts' is empty")
        return ts - ts[0]
    rate = _float(md.get("sample_rate"), DT)
    return rate * np.arange(n)


def _numeric(value, where: str, field: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioImportError(f"{where}: field '{field}' is not numeric ({str(value)[:40]!r})") from None


def _track_arrays(tid: str, track: dict, n: int, where: str):
    """(states (S, 5), valid (S,), size (2,), type) of one track; ScenarioImportError on bad fields."""
    if not isinstance(track, dict) or "state" not in track:
        raise ScenarioImportError(f"{where}: missing field 'state'")
    st = track["state"]
    if not isinstance(st, dict):
        raise ScenarioImportError(f"{where}: field 'state' is {type(st).__name__}, expected a dict")
    for key in ("position", "heading", "valid"):
        if key not in st:
            raise ScenarioImportError(f"{where}: missing field 'state.{key}'")
    pos = _numeric(st["position"], where, "state.position")
    if pos.ndim != 2 or pos.shape[0] != n or pos.shape[1] < 2:
        raise ScenarioImportError(f"{where}: field 'state.position' has shape {pos.shape}, expected ({n}, 2|3)")
    heading = _numeric(st["heading"], where, "state.heading").reshape(-1)
    valid = _numeric(st["valid"], where, "state.valid").reshape(-1).astype(bool)
    if len(heading) != n or len(valid) != n:
        raise ScenarioImportError(f"{where}: fields 'state.heading'/'state.valid' must have {n} steps")
    if "velocity" in st:
        vel = _numeric(st["velocity"], where, "state.velocity")
        if vel.shape != (n, 2):
            raise ScenarioImportError(f"{where}: field 'state.velocity' has shape {vel.shape}, expected ({n}, 2)")
    else:
        vel = np.zeros((n, 2))
    states = np.column_stack([pos[:, :2], wrap_angle(heading), vel])
    bad = valid & ~np.all(np.isfinite(states), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        field = ["position", "position", "heading", "velocity", "velocity"][int(np.argmax(~np.isfinite(states[i])))]
        raise ScenarioImportError(f"{where}: non-finite 'state.{field}' at valid step {i}")
    kind = AGENT_TYPES.get(str(track.get("type", "UNSET")).upper(), AgentType.STATIC_OBJECT)
    size = []
    for key, default in zip(("length", "width"), DEFAULT_SIZES[kind]):
        v = _numeric(st.get(key, np.full(n, default)), where, f"state.{key}").reshape(-1)
        v = v[valid[: len(v)]] if len(v) == n else v
        v = v[np.isfinite(v) & (v > 0)]
        size.append(float(np.median(v)) if len(v) else default)
    return np.where(valid[:, None], states, 0.0), valid, np.array(size), kind


# ---- map ------------------------------------------------------------------------------------------

def _int_ids(keys: list[str]) -> dict[str, int]:
    """Source ids -> our int ids: the number itself when every id is an integer, else 1, 2, ..."""
    try:
        ids = {k: int(k) for k in keys}
        if len(set(ids.values())) == len(ids):
            return ids
    except (TypeError, ValueError):
        pass
    return {k: i + 1 for i, k in enumerate(sorted(keys))}


def _boundary_type(feature_type: str) -> BoundaryType:
    t = feature_type.upper()
    if "EDGE" in t:
        return BoundaryType.ROAD_EDGE
    if "BROKEN" in t:
        return BoundaryType.DASHED
    if "LINE" in t:
        return BoundaryType.SOLID
    return BoundaryType.DASHED


def _lane_side(lane_pts: np.ndarray, refs, features: dict, side: float, where: str, field: str):
    """Half widths (P,) from referenced boundary features (nan where none) and the side's type."""
    w = np.full(len(lane_pts), np.nan)
    types: list[tuple[int, BoundaryType]] = []
    for ref in _as_list(refs, where, field):
        if not isinstance(ref, dict):
            continue
        fid = str(ref.get("boundary_feature_id", ""))
        feat = features.get(fid)
        poly = None if feat is None else feat.get("polyline")
        if poly is None:
            continue
        poly = _points(poly, f"{path_of(where)}: boundary {fid}", "polyline")
        i0 = int(_float(ref.get("lane_start_index"), 0))
        i1 = int(_float(ref.get("lane_end_index"), len(lane_pts) - 1))
        i0, i1 = max(0, i0), min(len(lane_pts) - 1, i1)
        if i1 < i0:
            continue
        hit = ray_half_widths(lane_pts[i0:i1 + 1], shapely.LineString(poly), side)
        w[i0:i1 + 1] = np.fmin(w[i0:i1 + 1], hit)  # fmin ignores nan: the nearest referenced line wins
        btype = str(ref.get("boundary_type", "UNKNOWN"))
        named = btype if "UNKNOWN" not in btype.upper() else str(feat.get("type", ""))
        types.append((i1 - i0 + 1, _boundary_type(named)))
    kind = max(types, key=lambda t: t[0])[1] if types else None
    return w, kind


def path_of(where: str) -> str:
    """The file part of a `"<file>: lane 7"` location."""
    return where.split(": ")[0]


def _infer_graph(raw: dict[int, np.ndarray], tol: float = 1.0, max_turn: float = 0.8) -> dict[int, tuple[list, list]]:
    """Successors/predecessors from end-to-start contact (nuScenes has no lane graph in the file)."""
    ids = list(raw)
    starts = np.array([raw[i][0] for i in ids])
    ends = np.array([raw[i][-1] for i in ids])
    h_start = np.array([polyline_headings(raw[i])[0] for i in ids])
    h_end = np.array([polyline_headings(raw[i][-2:])[0] for i in ids])
    d = np.linalg.norm(ends[:, None] - starts[None], axis=2)
    dh = np.abs(wrap_angle(h_end[:, None] - h_start[None]))
    hit = (d < tol) & (dh < max_turn)
    np.fill_diagonal(hit, False)
    graph = {i: ([], []) for i in ids}
    for a, b in zip(*np.nonzero(hit)):
        graph[ids[a]][1].append(ids[b])
        graph[ids[b]][0].append(ids[a])
    return graph


def _lane(lid: int, pts: np.ndarray, f: dict, features: dict, ids: dict[str, int], raw: dict, inferred,
          has_graph: bool, where: str) -> Lane:
    """One lane from its feature dict (see the module doc); ScenarioImportError on a malformed field."""
    wl, tl = _lane_side(pts, f.get("left_boundaries"), features, 1.0, where, "left_boundaries")
    wr, tr = _lane_side(pts, f.get("right_boundaries"), features, -1.0, where, "right_boundaries")
    polygon = f.get("polygon")
    if polygon is not None and np.asarray(polygon).ndim == 2 and len(polygon) >= 3:
        ring = shapely.LinearRing(_points(polygon, where, "polygon", 3))
        wl = np.where(np.isfinite(wl), wl, ray_half_widths(pts, ring, 1.0))
        wr = np.where(np.isfinite(wr), wr, ray_half_widths(pts, ring, -1.0))
    fallback_l = fallback_r = DEFAULT_LANE_HALF_WIDTH
    width = f.get("width")
    if width is not None and np.asarray(width).ndim == 2 and np.asarray(width).shape[1] == 2 \
            and len(width) == len(f["polyline"]):
        wcol = _numeric(width, where, "width")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(np.asarray(f["polyline"], dtype=np.float64)[:, :2],
                                                               axis=0), axis=1) > 0.01])
        wcol = wcol[keep][: len(pts)]
        ok = (wcol >= MIN_HALF_WIDTH) & (wcol <= MAX_HALF_WIDTH)
        fallback_l = np.where(ok[:, 0], wcol[:, 0], DEFAULT_LANE_HALF_WIDTH)
        fallback_r = np.where(ok[:, 1], wcol[:, 1], DEFAULT_LANE_HALF_WIDTH)
    wl, wr = fill_half_widths(wl, fallback_l), fill_half_widths(wr, fallback_r)
    if inferred is not None:
        preds, succs = inferred[lid]
    else:
        preds = [ids.get(str(i)) for i in _as_list(f.get("entry_lanes"), where, "entry_lanes")]
        succs = [ids.get(str(i)) for i in _as_list(f.get("exit_lanes"), where, "exit_lanes")]
    preds = [i for i in preds if i in raw and i != lid]
    succs = [i for i in succs if i in raw and i != lid]
    neighbours = []
    for side in ("left_neighbor", "right_neighbor"):
        cand = None
        for ref in _as_list(f.get(side), where, side):
            nid = ids.get(str(ref.get("feature_id"))) if isinstance(ref, dict) else None
            if nid in raw and nid != lid:
                cand = nid
                break
        neighbours.append(cand)
    no_marks = tl is None and tr is None
    unmarked = BoundaryType.VIRTUAL if no_marks and has_graph else BoundaryType.DASHED
    return Lane(
        id=lid, centerline=pts, left_boundary=offset_polyline(pts, wl), right_boundary=offset_polyline(pts, -wr),
        speed_limit=float("nan"), predecessors=tuple(preds), successors=tuple(succs),
        left_neighbor=neighbours[0], right_neighbor=neighbours[1],
        left_boundary_type=tl if tl is not None else unmarked, right_boundary_type=tr if tr is not None else unmarked,
        is_intersection=bool(has_graph and no_marks and preds and succs), turn=turn_of(pts, u_turn=False))


def _without_dropped(lanes: dict[int, Lane]) -> dict[int, Lane]:
    """Lanes with references to dropped lanes removed (the map refuses unknown ids)."""
    known = set(lanes)
    return {lid: replace(ln, predecessors=tuple(i for i in ln.predecessors if i in known),
                         successors=tuple(i for i in ln.successors if i in known),
                         left_neighbor=ln.left_neighbor if ln.left_neighbor in known else None,
                         right_neighbor=ln.right_neighbor if ln.right_neighbor in known else None)
            for lid, ln in lanes.items()}


def _speed_limits(lanes: dict[int, Lane], features: dict, key_of: dict[int, str], dataset: str, region: str,
                  path: Path) -> dict:
    """Lane limits from `speed_limit_mph` / `speed_limit_kmh`, else inherited, else per road class
    (speed_limits module); LANE_FREEWAY lanes are motorway, the rest urban."""
    file_limits, road_class = {}, {}
    for lid in lanes:
        f = features[key_of[lid]]
        limit = _float(f.get("speed_limit_mph")) * 0.44704
        if not limit > 0:
            limit = _float(f.get("speed_limit_kmh")) / 3.6
        if limit > 0:
            file_limits[lid] = limit
        road_class[lid] = "motorway" if "FREEWAY" in str(f.get("type", "")).upper() else "urban"
    info = assign_speed_limits(lanes, file_limits, road_class, dataset, region)
    text = warn_text(str(path), info)
    if text:
        warnings.warn(text, stacklevel=2)
    return info


def _build_map(data: dict, path: Path, dataset: str) -> tuple[MapData, dict[str, int], dict]:
    features = {str(k): v for k, v in data["map_features"].items() if isinstance(v, dict)}
    lane_keys = [k for k, v in features.items() if str(v.get("type", "")).upper() in LANE_TYPES]
    ids = _int_ids(lane_keys)
    raw: dict[int, np.ndarray] = {}
    dropped: list[str] = []
    degenerate = 0

    def drop(key: str, exc: Exception) -> None:
        reason = (exc if isinstance(exc, ScenarioImportError)
                  else f"{path}: map feature {key}: {type(exc).__name__}: {exc}")
        warnings.warn(f"dropped map feature: {reason}", stacklevel=2)
        dropped.append(key)

    for k in lane_keys:
        if features[k].get("polyline") is None:
            drop(k, ScenarioImportError(f"{path}: lane {k}: missing field 'polyline'"))
            continue
        try:
            pts = dedupe_polyline(_points(features[k]["polyline"], f"{path}: lane {k}", "polyline", 1), 0.01)
        except ScenarioImportError as exc:
            drop(k, exc)
            continue
        if len(pts) >= 2:
            raw[ids[k]] = pts
        else:
            degenerate += 1  # a one-point lane (Waymo has a few): no direction, nothing to drive
    if not raw:
        raise ScenarioImportError(f"{path}: field 'map_features' holds no usable lanes")
    key_of = {v: k for k, v in ids.items()}
    has_graph = any("exit_lanes" in features[key_of[i]] for i in raw)
    inferred = None if has_graph else _infer_graph(raw)
    edge_lines = []
    for k, v in features.items():
        if "polyline" in v and ("EDGE" in str(v.get("type", "")).upper()
                                or (dataset == "nuscenes" and k.startswith("boundary_"))):
            try:
                edge_lines.append(_points(v["polyline"], f"{path}: road edge {k}", "polyline", 1))
            except ScenarioImportError as exc:
                drop(k, exc)

    lanes: dict[int, Lane] = {}
    for lid, pts in raw.items():
        where = f"{path}: lane {key_of[lid]}"
        try:
            lanes[lid] = _lane(lid, pts, features[key_of[lid]], features, ids, raw, inferred, has_graph, where)
        except _BAD_ELEMENT as exc:
            drop(key_of[lid], exc)
    if not lanes:
        raise ScenarioImportError(f"{path}: field 'map_features' holds no lanes")
    if len(lanes) < len(raw):
        lanes = _without_dropped(lanes)
    limit_info = _speed_limits(lanes, features, key_of, dataset, str(data["metadata"].get("map", "")), path)

    areas: list[MapArea] = []
    area_kinds = {"CROSSWALK": "crosswalk", "SPEED_BUMP": "speed_bump", "DRIVEWAY": "driveway",
                  "BOUNDARY_SIDEWALK": "walkway"}
    next_id = max(lanes) + 1
    for _k, v in features.items():
        kind = area_kinds.get(str(v.get("type", "")).upper())
        if kind is None or "polygon" not in v:
            continue
        try:
            areas.append(MapArea(id=next_id, kind=kind,
                                 polygon=_points(v["polygon"], f"{path}: {kind} {k}", "polygon", 3)))
        except _BAD_ELEMENT as exc:
            drop(k, exc)
            continue
        next_id += 1

    surface = shapely.union_all([ln.polygon for ln in lanes.values()]).buffer(0.3).buffer(-0.3)
    if dataset == "nuscenes" and edge_lines:  # drivable-area outline: keep its faces that hold a lane
        faces = shapely.get_parts(shapely.polygonize([shapely.LineString(e) for e in edge_lines if len(e) >= 2]))
        lane_pts = shapely.points(np.concatenate([ln.centerline for ln in lanes.values()]))
        holds = [f for f in faces if np.any(shapely.contains(f, lane_pts))]
        if holds:
            surface = shapely.union_all([surface, *holds])
    drivable = hole_free_parts(surface)
    num_stop_signs = sum(1 for v in features.values() if str(v.get("type", "")).upper() == "STOP_SIGN")
    info = {"num_lanes": len(lanes), "lane_graph": "file" if has_graph else "inferred_from_contact",
            "num_stop_signs_unmapped": num_stop_signs, "num_road_edges": len(edge_lines),
            "dropped_map_features": dropped,
            "one_point_lanes_skipped": degenerate, "speed_limits": limit_info}
    return (MapData(lanes=lanes, areas=areas, drivable_area=drivable,
                    default_speed_limit=limit_info["map_default_m_s"]),
            ids, info)


def _light(light, where: str, lane: int, map_data: MapData, n_src: int, src_index: np.ndarray):
    """(states on the 0.1 s grid (T,), its stop line) of one light; ScenarioImportError on a bad field."""
    if not isinstance(light, dict):
        raise ScenarioImportError(f"{where}: is {type(light).__name__}, expected a dict")
    state = light.get("state")
    seq = state.get("object_state") if isinstance(state, dict) else None
    if seq is None:
        raise ScenarioImportError(f"{where}: missing field 'state.object_state'")
    if isinstance(seq, (str, bytes)) or not hasattr(seq, "__len__"):
        raise ScenarioImportError(f"{where}: field 'state.object_state' is {type(seq).__name__}, expected a list")
    seq = list(seq)
    if len(seq) != n_src:
        raise ScenarioImportError(f"{where}: field 'state.object_state' has {len(seq)} steps, tracks have {n_src}")
    src = np.array([light_state(s) for s in seq], dtype=np.int64)
    ln = map_data.lanes[lane]
    stop = light.get("stop_point")
    sp = ln.centerline[0]
    if stop is not None:
        p = _numeric(stop, where, "stop_point").reshape(-1)
        if len(p) < 2:
            raise ScenarioImportError(f"{where}: field 'stop_point' has {len(p)} values, expected 2 or 3")
        if np.all(np.isfinite(p[:2])):
            sp = p[:2]
    j = int(np.argmin(np.linalg.norm(ln.centerline - sp, axis=1)))
    h = polyline_headings(ln.centerline)[j]
    normal = np.array([-np.sin(h), np.cos(h)])
    half_l = float(np.linalg.norm(ln.left_boundary[j] - ln.centerline[j]))
    half_r = float(np.linalg.norm(ln.right_boundary[j] - ln.centerline[j]))
    return src[src_index], StopLine(id=lane, line=np.array([sp + half_l * normal, sp - half_r * normal]),
                                    lane_ids=(lane,))


def _lights(data: dict, path: Path, map_data: MapData, lane_ids: dict[str, int], n_src: int,
            src_index: np.ndarray) -> tuple[LightTimeline, list[StopLine], int, list[str]]:
    """Light timelines, stop lines, how many lights are on unmapped lanes (or duplicates), and the keys of
    malformed lights, dropped with a warning."""
    states_by_lane: dict[int, np.ndarray] = {}
    stop_lines: list[StopLine] = []
    skipped, dropped = 0, []
    lights = data.get("dynamic_map_states")
    if lights is not None and not isinstance(lights, dict):
        warnings.warn(f"dropped lights: {path}: field 'dynamic_map_states' is {type(lights).__name__}, "
                      "expected a dict; no traffic lights imported", stacklevel=2)
        lights, dropped = {}, ["dynamic_map_states"]
    for key, light in (lights or {}).items():
        where = f"{path}: dynamic_map_states[{key}]"
        lane = lane_ids.get(str(light.get("lane"))) if isinstance(light, dict) else None
        if isinstance(light, dict) and (lane is None or lane not in map_data.lanes or lane in states_by_lane):
            skipped += 1  # a light on a lane we do not map (bike lanes) or a duplicate
            continue
        try:
            states_by_lane[lane], stop_line = _light(light, where, lane, map_data, n_src, src_index)
        except _BAD_ELEMENT as exc:
            reason = exc if isinstance(exc, ScenarioImportError) else f"{where}: {type(exc).__name__}: {exc}"
            warnings.warn(f"dropped light: {reason}", stacklevel=2)
            dropped.append(str(key))
            states_by_lane.pop(lane, None)
            continue
        stop_lines.append(stop_line)
    ids = np.array(sorted(states_by_lane), dtype=np.int64)
    states = (np.stack([states_by_lane[i] for i in ids], axis=1) if len(ids)
              else np.zeros((len(src_index), 0), np.int64))
    return LightTimeline(ids, states), stop_lines, skipped, dropped


def load_scenarionet(path: str | Path) -> Scenario:
    """Import one ScenarioNet scenario pickle as a Scenario (logged ego = expert). See the module doc."""
    path = Path(path)
    data = _read(path)
    md = data["metadata"]
    dataset = str(md.get("dataset", "unknown")).lower()
    sdc = str(md["sdc_id"])
    tracks = {str(k): v for k, v in data["tracks"].items()}
    if sdc not in tracks:
        raise ScenarioImportError(f"{path}: field 'metadata.sdc_id' names track {sdc!r}, which is not in 'tracks'")
    try:
        n_src = len(np.asarray(tracks[sdc]["state"]["position"]))
    except (KeyError, TypeError, IndexError, ValueError):
        raise ScenarioImportError(f"{path}: track {sdc} (the ego): missing field 'state.position'") from None
    ts = _timestamps(data, path, n_src)
    t_grid, interpolate = nominal_grid(ts, f"{path}: field 'metadata.ts'")
    src_index = (np.clip(np.searchsorted(ts, t_grid - 1e-6), 0, n_src - 1) if interpolate else np.arange(n_src))

    ego_states, ego_valid, _, _ = _track_arrays(sdc, tracks[sdc], n_src, f"{path}: track {sdc} (the ego)")
    agent_rows, dropped = [], []
    for tid, tr in tracks.items():
        if tid == sdc:
            continue
        try:
            rows = _track_arrays(tid, tr, n_src, f"{path}: track {tid}")
        except _BAD_ELEMENT as exc:
            reason = (exc if isinstance(exc, ScenarioImportError)
                      else f"{path}: track {tid}: {type(exc).__name__}: {exc}")
            warnings.warn(f"dropped track: {reason}", stacklevel=2)
            dropped.append(tid)
            continue
        if rows[1].any():
            agent_rows.append((tid, *rows))
    n_agents = len(agent_rows)
    states = np.zeros((n_src, n_agents, AGENT_STATE_DIM))
    valid = np.zeros((n_src, n_agents), bool)
    for j, (_, s, v, _, _) in enumerate(agent_rows):
        states[:, j], valid[:, j] = s, v
    if interpolate:
        states, valid = resample(ts, states, valid, t_grid, angle_columns=(2,))
        e, ev = resample(ts, ego_states[:, None], ego_valid[:, None], t_grid, angle_columns=(2,))
        ego_states, ego_valid = e[:, 0], ev[:, 0]
    t = len(t_grid)
    states = np.where(valid[..., None], states, 0.0)

    # the expert: its valid span, gaps inside it interpolated, converted to rear-axle states
    idx = np.nonzero(ego_valid)[0]
    if len(idx) < 2:
        raise ScenarioImportError(f"{path}: track {sdc} (the ego): fewer than 2 valid steps")
    first, last = int(idx[0]), int(idx[-1])
    span = np.arange(first, last + 1)
    pose = np.column_stack([np.interp(span, idx, ego_states[idx, 0]), np.interp(span, idx, ego_states[idx, 1]),
                            wrap_angle(np.interp(span, idx, np.unwrap(ego_states[idx, 2])))])
    rear_axle_logged = dataset in REAR_AXLE_EGO_DATASETS
    if not rear_axle_logged:
        pose = center_to_rear_axle(pose, PACIFICA.rear_axle_to_center)
    pose[:, :2], jumps = remove_position_jumps(pose[:, :2], DT)
    expert = np.zeros((t, 11))
    expert[span] = ego_states_from_rear_axle(pose, DT)
    expert[:first], expert[last + 1:] = expert[first], expert[last]
    expert_valid = np.zeros(t, bool)
    expert_valid[span] = True

    history = int(round(HISTORY_S / DT))
    start = first + history
    if start >= last:
        raise ScenarioImportError(f"{path}: track {sdc} (the ego): {last - first + 1} valid steps leave nothing "
                                  f"to simulate after {history} steps of history")
    num_iterations = min(MAX_ITERATIONS, last + 1 - start)

    map_data, lane_ids, map_info = _build_map(data, path, dataset)
    lights, stop_lines, lights_skipped, lights_dropped = _lights(data, path, map_data, lane_ids, n_src, src_index)
    map_data = MapData(lanes=map_data.lanes, stop_lines=stop_lines, areas=map_data.areas,
                       drivable_area=map_data.drivable_area)
    route, route_info = build_route(map_data, expert[span, :3])

    agent_keys = [r[0] for r in agent_rows]
    agent_ids = _int_ids(agent_keys) if agent_keys else {}
    agents = AgentTracks(ids=np.array([agent_ids[k] for k in agent_keys], np.int64),
                         types=np.array([r[4] for r in agent_rows], np.int64),
                         sizes=np.array([r[3] for r in agent_rows]).reshape(-1, 2),
                         states=states, valid=valid)
    agents, agent_keys, overlaps = drop_start_overlaps(agents, agent_keys, expert[start, :3], PACIFICA, start,
                                                       str(path))
    scenario_id = str(md.get("scenario_id", md.get("id", data.get("id", path.stem))))
    metadata = {
        "source": "scenarionet", "dataset": dataset, "file": path.name, "scenario_id": scenario_id,
        "source_dt": round(float(np.median(np.diff(ts))), 5), "resampled": bool(interpolate),
        "ego_reference": "rear_axle (logged)" if rear_axle_logged else "box centre shifted back 1.461 m",
        "expert": True, "future_frames_after_end": int(last - (start + num_iterations - 1)),
        "ego_position_jumps_removed": jumps, "dropped_tracks": dropped, "lights_skipped": lights_skipped,
        "dropped_lights": lights_dropped,
        "agent_source_ids": agent_keys, "start_overlaps_dropped": overlaps, **map_info, **route_info,
    }
    return Scenario(token=f"{dataset}-{scenario_id}", scenario_type=str(md.get("scenario_type") or "unknown"),
                    map=map_data, timestamps=t_grid, ego_states=expert, agents=agents, traffic_lights=lights,
                    route=route, start_index=start, num_iterations=num_iterations, ego_valid=expert_valid,
                    metadata=metadata)
