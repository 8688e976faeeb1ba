"""On-disk scenario format `.a2a.npz` (version 1): one numpy `.npz` archive, no pickles.

Members:
- `header`: UTF-8 JSON (uint8 array) — format name and version, token, scenario_type, dt, start_index,
  num_iterations, vehicle, route (lane ids, instruction), map scalars, lanes' scalar attributes, stop
  lines' and areas' ids/kinds/lane ids, metadata.
- dense arrays: `timestamps (T,)`, `ego_states (T, 11)`, `ego_valid (T,)`, `agent_ids (N,)`,
  `agent_types (N,)`, `agent_sizes (N, 2)`, `agent_states (T, N, 5)`, `agent_valid (T, N)`,
  `light_lane_ids (L,)`, `light_states (T, L)`, `route_centerline (P, 3)`, `route_goal (3,)` (optional).
- ragged polylines as `<name>_points (K, 2)` + `<name>_offsets (M + 1,)`: `lane_center`, `lane_left`,
  `lane_right`, `stop_line`, `area`, `drivable`.
Loading uses `allow_pickle=False`, checks the version, and validates through the dataclasses, so a
corrupt file gives an error naming the file and the field.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .map import Lane, MapArea, MapData, StopLine
from .scenario import AgentTracks, LightTimeline, Scenario
from .scene import Route
from .vehicle import VehicleParameters

FORMAT_NAME = "align2act-scenario"
FORMAT_VERSION = 1
SUFFIX = ".a2a.npz"


class ScenarioFormatError(ValueError):
    """A scenario file that cannot be read; the message names the file and the field."""


def _pack(polylines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    offsets = np.zeros(len(polylines) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(p) for p in polylines])
    points = np.concatenate(polylines).astype(np.float64) if polylines else np.zeros((0, 2))
    return points, offsets


def _unpack(points: np.ndarray, offsets: np.ndarray) -> list[np.ndarray]:
    return [points[offsets[i]: offsets[i + 1]] for i in range(len(offsets) - 1)]


def save_scenario(scenario: Scenario, path: str | Path) -> Path:
    """Write `scenario` to `path` (the `.a2a.npz` suffix is added when missing). Returns the path."""
    path = Path(path)
    if not str(path).endswith(SUFFIX):
        path = Path(str(path) + SUFFIX)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = scenario.map
    lanes = [m.lanes[i] for i in sorted(m.lanes)]
    header = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION,
        "token": scenario.token, "scenario_type": scenario.scenario_type, "dt": scenario.dt,
        "start_index": scenario.start_index, "num_iterations": scenario.num_iterations,
        "vehicle": asdict(scenario.vehicle),
        "route": {"lane_ids": list(scenario.route.lane_ids), "instruction": scenario.route.instruction},
        "map": {"default_speed_limit": m.default_speed_limit},
        "lanes": [{
            "id": ln.id, "speed_limit": None if np.isnan(ln.speed_limit) else ln.speed_limit,
            "predecessors": list(ln.predecessors), "successors": list(ln.successors),
            "left_neighbor": ln.left_neighbor, "right_neighbor": ln.right_neighbor,
            "left_boundary_type": int(ln.left_boundary_type), "right_boundary_type": int(ln.right_boundary_type),
            "is_intersection": ln.is_intersection, "turn": ln.turn} for ln in lanes],
        "stop_lines": [{"id": s.id, "lane_ids": list(s.lane_ids)} for s in m.stop_lines],
        "areas": [{"id": a.id, "kind": a.kind} for a in m.areas],
        "metadata": scenario.metadata,
    }
    arrays = {
        "header": np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8),
        "timestamps": scenario.timestamps, "ego_states": scenario.ego_states, "ego_valid": scenario.ego_valid,
        "agent_ids": scenario.agents.ids, "agent_types": scenario.agents.types, "agent_sizes": scenario.agents.sizes,
        "agent_states": scenario.agents.states, "agent_valid": scenario.agents.valid,
        "light_lane_ids": scenario.traffic_lights.lane_ids, "light_states": scenario.traffic_lights.states,
        "route_centerline": scenario.route.centerline,
    }
    if scenario.route.goal is not None:
        arrays["route_goal"] = scenario.route.goal
    for name, polys in (("lane_center", [ln.centerline for ln in lanes]),
                        ("lane_left", [ln.left_boundary for ln in lanes]),
                        ("lane_right", [ln.right_boundary for ln in lanes]),
                        ("stop_line", [s.line for s in m.stop_lines]),
                        ("area", [a.polygon for a in m.areas]), ("drivable", m.drivable_area)):
        arrays[f"{name}_points"], arrays[f"{name}_offsets"] = _pack(polys)
    _write_npz(path, arrays)
    return path


_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Like np.savez_compressed, but byte-reproducible: fixed member order and a fixed zip date
    (np.savez stamps the current time into every member)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def load_scenario(path: str | Path) -> Scenario:
    """Read a `.a2a.npz` scenario; raise ScenarioFormatError naming the file and field on bad input."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ScenarioFormatError(f"{path}: no such file") from None
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ScenarioFormatError(f"{path}: not a readable {SUFFIX} archive ({exc})") from None
    try:
        header = json.loads(bytes(data["header"]).decode("utf-8"))
    except KeyError:
        raise ScenarioFormatError(f"{path}: missing member 'header'") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioFormatError(f"{path}: field 'header' is not JSON ({exc})") from None
    if header.get("format") != FORMAT_NAME:
        raise ScenarioFormatError(
            f"{path}: field 'header.format' is {header.get('format')!r}, expected {FORMAT_NAME!r}")
    if header.get("version") != FORMAT_VERSION:
        raise ScenarioFormatError(f"{path}: field 'header.version' is {header.get('version')!r}; "
                                  f"this code reads version {FORMAT_VERSION}")
    try:
        return _build(header, data)
    except KeyError as exc:
        raise ScenarioFormatError(f"{path}: missing field {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ScenarioFormatError(f"{path}: {exc}") from None


def _build(header: dict, data: dict) -> Scenario:
    centers = _unpack(data["lane_center_points"], data["lane_center_offsets"])
    lefts = _unpack(data["lane_left_points"], data["lane_left_offsets"])
    rights = _unpack(data["lane_right_points"], data["lane_right_offsets"])
    if not (len(centers) == len(lefts) == len(rights) == len(header["lanes"])):
        raise ValueError("field 'lanes': header and polyline counts differ")
    lanes = []
    for meta, c, left, right in zip(header["lanes"], centers, lefts, rights):
        limit = meta["speed_limit"]
        lanes.append(Lane(id=meta["id"], centerline=c, left_boundary=left, right_boundary=right,
                          speed_limit=float("nan") if limit is None else limit,
                          predecessors=tuple(meta["predecessors"]), successors=tuple(meta["successors"]),
                          left_neighbor=meta["left_neighbor"], right_neighbor=meta["right_neighbor"],
                          left_boundary_type=meta["left_boundary_type"],
                          right_boundary_type=meta["right_boundary_type"],
                          is_intersection=meta["is_intersection"], turn=meta["turn"]))
    stop_polys = _unpack(data["stop_line_points"], data["stop_line_offsets"])
    stop_lines = [StopLine(id=m["id"], line=p, lane_ids=tuple(m["lane_ids"]))
                  for m, p in zip(header["stop_lines"], stop_polys)]
    area_polys = _unpack(data["area_points"], data["area_offsets"])
    areas = [MapArea(id=m["id"], kind=m["kind"], polygon=p) for m, p in zip(header["areas"], area_polys)]
    drivable = _unpack(data["drivable_points"], data["drivable_offsets"])
    map_data = MapData(lanes={ln.id: ln for ln in lanes}, stop_lines=stop_lines, areas=areas, drivable_area=drivable,
                       default_speed_limit=header["map"]["default_speed_limit"])
    route = Route(lane_ids=tuple(header["route"]["lane_ids"]), centerline=data["route_centerline"],
                  instruction=header["route"]["instruction"], goal=data.get("route_goal"))
    agents = AgentTracks(data["agent_ids"], data["agent_types"], data["agent_sizes"], data["agent_states"],
                         data["agent_valid"])
    lights = LightTimeline(data["light_lane_ids"], data["light_states"])
    return Scenario(token=header["token"], scenario_type=header["scenario_type"], map=map_data,
                    timestamps=data["timestamps"], ego_states=data["ego_states"], agents=agents, traffic_lights=lights,
                    route=route, start_index=header["start_index"], num_iterations=header["num_iterations"],
                    dt=header["dt"], vehicle=VehicleParameters(**header["vehicle"]), ego_valid=data["ego_valid"],
                    metadata=header.get("metadata", {}))
