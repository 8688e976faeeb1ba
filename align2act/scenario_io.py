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

from .atomic import atomic_output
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
    with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


# What a loader will read. Names outside `_MEMBERS` are refused before anything is decompressed; every
# member's declared shape is checked against the shapes the header and the other members fix, and against
# these caps, before its bytes are read. The caps are far above any real log (a nuPlan log is ~12 000 frames
# of a few hundred agents) and keep a small hostile file from asking for gigabytes.
MAX_FRAMES = 200_000
MAX_AGENTS = 20_000
MAX_POINTS = 20_000_000
MAX_HEADER_BYTES = 64 << 20
MAX_TOTAL_BYTES = 4 << 30
_POLYLINES = ("lane_center", "lane_left", "lane_right", "stop_line", "area", "drivable")
_MEMBERS = {"header", "timestamps", "ego_states", "ego_valid", "agent_ids", "agent_types", "agent_sizes",
            "agent_states", "agent_valid", "light_lane_ids", "light_states", "route_centerline", "route_goal",
            *(f"{n}_points" for n in _POLYLINES), *(f"{n}_offsets" for n in _POLYLINES)}
_OPTIONAL = {"route_goal"}
# dtype kind each member may have: b bool, i/u integers, f floats (no objects, strings or structured types)
_KINDS = {"header": "u", "ego_valid": "b", "agent_valid": "b", "agent_ids": "iu", "agent_types": "iu",
          "light_lane_ids": "iu", "light_states": "iu", **{f"{n}_offsets": "iu" for n in _POLYLINES}}


def load_scenario(path: str | Path) -> Scenario:
    """Read a `.a2a.npz` scenario; raise ScenarioFormatError naming the file and field on bad input."""
    path = Path(path)
    try:
        zf = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise ScenarioFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ScenarioFormatError(f"{path}: is a folder, not a {SUFFIX} file") from None
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ScenarioFormatError(f"{path}: not a readable {SUFFIX} archive ({exc})") from None
    with zf:
        try:
            header, data = _read_members(path, zf)
        except (zipfile.BadZipFile, OSError, EOFError, NotImplementedError, RuntimeError, zlib_error) as exc:
            raise ScenarioFormatError(f"{path}: not a readable {SUFFIX} archive ({exc})") from None
    try:
        return _build(header, data)
    except KeyError as exc:
        raise ScenarioFormatError(f"{path}: missing field {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ScenarioFormatError(f"{path}: {exc}") from None


def _member_names(path: Path, zf: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by array name; unknown, duplicate or nested names are refused (nothing is
    decompressed yet: the names come from the zip's central directory)."""
    members: dict[str, zipfile.ZipInfo] = {}
    for info in zf.infolist():
        name = info.filename[:-4] if info.filename.endswith(".npy") else None
        if name not in _MEMBERS:
            raise ScenarioFormatError(f"{path}: unknown archive member {info.filename!r}; a {SUFFIX} file holds only "
                                      "the members its format lists")
        if name in members:
            raise ScenarioFormatError(f"{path}: archive member {info.filename!r} appears twice")
        members[name] = info
    missing = sorted(_MEMBERS - _OPTIONAL - set(members))
    if "header" in missing:
        raise ScenarioFormatError(f"{path}: missing member 'header'")
    if missing:
        raise ScenarioFormatError(f"{path}: missing field {missing[0]!r} (no archive member {missing[0]}.npy)")
    return members


def _read_members(path: Path, zf: zipfile.ZipFile) -> tuple[dict, dict[str, np.ndarray]]:
    members = _member_names(path, zf)
    budget = [MAX_TOTAL_BYTES]
    raw = _read_array(path, zf, members["header"], "header", lambda shape: shape == (shape[0],) if shape else False,
                      "(N,)", budget, MAX_HEADER_BYTES)
    try:
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ScenarioFormatError(f"{path}: field 'header' is not JSON ({exc})") from None
    if not isinstance(header, dict):
        raise ScenarioFormatError(f"{path}: field 'header': expected a JSON object, got {type(header).__name__} "
                                  f"(got {_short(header)})")
    if header.get("format") != FORMAT_NAME:
        raise ScenarioFormatError(f"{path}: field 'header.format' is {_short(header.get('format'))}, "
                                  f"expected {FORMAT_NAME!r}")
    if header.get("version") != FORMAT_VERSION:
        raise ScenarioFormatError(f"{path}: field 'header.version' is {_short(header.get('version'))}; "
                                  f"this code reads version {FORMAT_VERSION}")
    counts = {}
    for key in ("lanes", "stop_lines", "areas"):
        value = header.get(key)
        if not isinstance(value, list):
            raise ScenarioFormatError(f"{path}: field 'header.{key}': expected a list (got {_short(value)})")
        counts[key] = len(value)
    # Dimensions fixed by the header or by an earlier member; each member's shape must match them.
    dims: dict[str, int] = {}
    caps = {"T": MAX_FRAMES, "N": MAX_AGENTS, "L": MAX_AGENTS}
    fixed = {"M_lane": counts["lanes"] + 1, "M_stop": counts["stop_lines"] + 1, "M_area": counts["areas"] + 1}
    spec = {"timestamps": ("T",), "ego_states": ("T", 11), "ego_valid": ("T",), "agent_ids": ("N",),
            "agent_types": ("N",), "agent_sizes": ("N", 2), "agent_states": ("T", "N", 5), "agent_valid": ("T", "N"),
            "light_lane_ids": ("L",), "light_states": ("T", "L"), "route_centerline": ("P", 3), "route_goal": (3,),
            "lane_center_offsets": ("M_lane",), "lane_left_offsets": ("M_lane",), "lane_right_offsets": ("M_lane",),
            "stop_line_offsets": ("M_stop",), "area_offsets": ("M_area",), "drivable_offsets": ("M_drivable",),
            **{f"{n}_points": (f"K_{n}", 2) for n in _POLYLINES}}
    order = (["timestamps", "agent_ids", "light_lane_ids"]
             + sorted(set(spec) - {"timestamps", "agent_ids", "light_lane_ids"}))
    data: dict[str, np.ndarray] = {}
    for name in order:
        if name not in members:
            continue
        want = spec[name]

        def fits(shape, want=want):
            if len(shape) != len(want):
                return False
            for d, w in zip(shape, want):
                if isinstance(w, int):
                    if d != w:
                        return False
                elif w in fixed:
                    if d != fixed[w]:
                        return False
                elif w in dims:
                    if d != dims[w]:
                        return False
                elif d > caps.get(w, MAX_POINTS):
                    return False
            return True

        desc = "(" + ", ".join(str(fixed.get(w, dims.get(w, w))) for w in want) + ")"
        arr = _read_array(path, zf, members[name], name, fits, desc, budget)
        for d, w in zip(arr.shape, want):
            if isinstance(w, str) and w not in fixed:
                dims.setdefault(w, d)
        data[name] = arr
    for n in _POLYLINES:
        _check_offsets(path, n, data[f"{n}_offsets"], len(data[f"{n}_points"]))
    for name, cols in _POSITIONS.items():
        if name in data:
            _check_coordinates(path, name, data[name][..., cols])
    return header, data


# Positions beyond 100 000 km are no place on Earth (UTM and map frames stay below 1e7 m); far enough out
# float64 cannot tell points a metre apart and axis limits overflow, so geometry and pictures would be
# silent garbage or a crash.
MAX_COORDINATE = 1e8
_POSITIONS = {"ego_states": slice(0, 2), "agent_states": slice(0, 2), "route_centerline": slice(0, 2),
              "route_goal": slice(0, 2), **{f"{n}_points": slice(0, 2) for n in _POLYLINES}}


def _check_coordinates(path: Path, name: str, xy: np.ndarray) -> None:
    with np.errstate(invalid="ignore"):
        bad = np.abs(xy) > MAX_COORDINATE  # NaN compares False: invalid frames are checked elsewhere
    if np.any(bad):
        i = tuple(int(k) for k in np.argwhere(bad)[0])
        raise ScenarioFormatError(f"{path}: member {name!r}: coordinate beyond {MAX_COORDINATE:.0e} m at index {i} "
                                  f"(got {xy[i].item()!r})")


try:
    from zlib import error as zlib_error
except ImportError:  # pragma: no cover - zlib is part of every CPython build
    zlib_error = OSError


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _read_array(path: Path, zf: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, fits, want: str,
                budget: list[int], max_bytes: int | None = None) -> np.ndarray:
    """One `.npy` member: its header is read and checked (dtype, shape against `fits`, byte budget) before
    the data is decompressed, and exactly the declared number of bytes is read, straight into the array."""
    with zf.open(info) as f:
        try:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise ValueError(f"unsupported .npy version {version}")
        except (ValueError, SyntaxError, TypeError, EOFError) as exc:
            raise ScenarioFormatError(f"{path}: member {name!r}: not a .npy array ({exc})") from None
        kinds = _KINDS.get(name, "f")
        if dtype.kind not in kinds or dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
            expected = "/".join({"b": "bool", "i": "int", "u": "uint", "f": "float"}[k] for k in kinds)
            raise ScenarioFormatError(f"{path}: member {name!r}: unexpected dtype {dtype.str!r} "
                                      f"(expected {expected})")
        if not fits(tuple(shape)):
            raise ScenarioFormatError(f"{path}: member {name!r}: declared shape {tuple(shape)} does not fit the "
                                      f"header (expected {want})")
        nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if (max_bytes is not None and nbytes > max_bytes) or nbytes > budget[0]:
            raise ScenarioFormatError(f"{path}: member {name!r}: declared shape {tuple(shape)} needs {nbytes} bytes, "
                                      "more than a scenario file may hold")
        if f.tell() + nbytes != info.file_size:
            raise ScenarioFormatError(f"{path}: member {name!r}: declares {nbytes} bytes of data but the archive "
                                      f"holds {info.file_size - f.tell()}")
        budget[0] -= nbytes
        arr = np.empty(shape[::-1] if fortran else shape, dtype=dtype)
        view = memoryview(arr.reshape(-1).view(np.uint8)) if arr.size else memoryview(b"")
        got = 0
        while got < nbytes:
            n = f.readinto(view[got:])
            if not n:
                raise ScenarioFormatError(f"{path}: member {name!r}: truncated ({got} of {nbytes} bytes)")
            got += n
    if fortran:
        arr = arr.T
    return arr.astype(dtype.newbyteorder("="), copy=False)


def _check_offsets(path: Path, name: str, offsets: np.ndarray, num_points: int) -> None:
    """Offsets into a ragged polyline array: start at 0, never decrease, end at the number of points."""
    field = f"{name}_offsets"
    if (len(offsets) == 0 or offsets[0] != 0 or np.any(np.diff(offsets.astype(np.int64)) < 0)
            or offsets[-1] != num_points):
        raise ScenarioFormatError(f"{path}: member {field!r}: must run from 0 up to {num_points} without decreasing "
                                  f"(got {_short(offsets.tolist())})")


def _field(obj, key: str, where: str, kind, optional: bool = False):
    """`obj[key]`, type-checked; errors name the header path, e.g. `header.lanes[3].id`."""
    if not isinstance(obj, dict):
        raise ValueError(f"field '{where}': expected a JSON object (got {_short(obj)})")  # noqa: TRY004 - the CLI reports ValueErrors as bad input
    if key not in obj:
        if optional:
            return None
        raise ValueError(f"field '{where}.{key}': missing")
    value = obj[key]
    if value is None and optional:
        return None
    ok = {"int": isinstance(value, int) and not isinstance(value, bool),
          "number": isinstance(value, (int, float)) and not isinstance(value, bool),
          "str": isinstance(value, str), "bool": isinstance(value, bool),
          "ints": isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value),
          "dict": isinstance(value, dict)}[kind]
    if not ok:
        want = {"int": "an integer", "number": "a number", "str": "a string", "bool": "true or false",
                "ints": "a list of integers", "dict": "a JSON object"}[kind]
        raise ValueError(f"field '{where}.{key}': expected {want} (got {_short(value)})")
    return value


def _vehicle(header: dict) -> VehicleParameters:
    from dataclasses import fields

    from .core.vehicle import check_vehicle_values

    raw = _field(header, "vehicle", "header", "dict")
    known = {f.name for f in fields(VehicleParameters)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ValueError(f"field 'header.vehicle.{unknown[0]}': unknown vehicle parameter (known: {sorted(known)})")
    values = {k: _field(raw, k, "header.vehicle", "number") for k in raw}
    check_vehicle_values(values, "header.vehicle")  # before construction: its own check names no file field
    vehicle = VehicleParameters(**values)
    return vehicle


def _build(header: dict, data: dict) -> Scenario:
    centers = _unpack(data["lane_center_points"], data["lane_center_offsets"])
    lefts = _unpack(data["lane_left_points"], data["lane_left_offsets"])
    rights = _unpack(data["lane_right_points"], data["lane_right_offsets"])
    vehicle = _vehicle(header)
    lanes = []
    for i, (meta, c, left, right) in enumerate(zip(header["lanes"], centers, lefts, rights)):
        w = f"header.lanes[{i}]"
        limit = _field(meta, "speed_limit", w, "number", optional=True)
        lanes.append(Lane(id=_field(meta, "id", w, "int"), centerline=c, left_boundary=left, right_boundary=right,
                          speed_limit=float("nan") if limit is None else limit,
                          predecessors=tuple(_field(meta, "predecessors", w, "ints")),
                          successors=tuple(_field(meta, "successors", w, "ints")),
                          left_neighbor=_field(meta, "left_neighbor", w, "int", optional=True),
                          right_neighbor=_field(meta, "right_neighbor", w, "int", optional=True),
                          left_boundary_type=_field(meta, "left_boundary_type", w, "int"),
                          right_boundary_type=_field(meta, "right_boundary_type", w, "int"),
                          is_intersection=_field(meta, "is_intersection", w, "bool"),
                          turn=_field(meta, "turn", w, "str")))
    ids = [ln.id for ln in lanes]
    if len(set(ids)) != len(ids):
        raise ValueError("field 'header.lanes': duplicate lane id")
    stop_polys = _unpack(data["stop_line_points"], data["stop_line_offsets"])
    stop_lines = [StopLine(id=_field(m, "id", f"header.stop_lines[{i}]", "int"), line=p,
                           lane_ids=tuple(_field(m, "lane_ids", f"header.stop_lines[{i}]", "ints")))
                  for i, (m, p) in enumerate(zip(header["stop_lines"], stop_polys))]
    area_polys = _unpack(data["area_points"], data["area_offsets"])
    areas = [MapArea(id=_field(m, "id", f"header.areas[{i}]", "int"),
                     kind=_field(m, "kind", f"header.areas[{i}]", "str"),
                     polygon=p) for i, (m, p) in enumerate(zip(header["areas"], area_polys))]
    drivable = _unpack(data["drivable_points"], data["drivable_offsets"])
    map_meta = _field(header, "map", "header", "dict")
    map_data = MapData(lanes={ln.id: ln for ln in lanes}, stop_lines=stop_lines, areas=areas, drivable_area=drivable,
                       default_speed_limit=_field(map_meta, "default_speed_limit", "header.map", "number"))
    route_meta = _field(header, "route", "header", "dict")
    route = Route(lane_ids=tuple(_field(route_meta, "lane_ids", "header.route", "ints")),
                  centerline=data["route_centerline"],
                  instruction=_field(route_meta, "instruction", "header.route", "str"), goal=data.get("route_goal"))
    agents = AgentTracks(data["agent_ids"], data["agent_types"], data["agent_sizes"], data["agent_states"],
                         data["agent_valid"])
    lights = LightTimeline(data["light_lane_ids"], data["light_states"])
    metadata = _field(header, "metadata", "header", "dict", optional=True)
    return Scenario(token=_field(header, "token", "header", "str"),
                    scenario_type=_field(header, "scenario_type", "header", "str"), map=map_data,
                    timestamps=data["timestamps"], ego_states=data["ego_states"], agents=agents, traffic_lights=lights,
                    route=route, start_index=_field(header, "start_index", "header", "int"),
                    num_iterations=_field(header, "num_iterations", "header", "int"),
                    dt=_field(header, "dt", "header", "number"), vehicle=vehicle, ego_valid=data["ego_valid"],
                    metadata={} if metadata is None else metadata)
