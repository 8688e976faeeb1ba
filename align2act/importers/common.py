"""Pieces shared by the real-log importers: errors, resampling to 0.1 s, expert states, lane geometry,
route building and polygon clean-up. Pure functions over numpy arrays."""

from __future__ import annotations

import numpy as np
import shapely
from scipy.signal import savgol_filter

from ..frames import wrap_angle
from ..map import Lane, MapData, polyline_arclength, polyline_headings
from ..scenario import DT
from ..scene import Route
from ..types import EGO_STATE_DIM, EgoIndex
from ..vehicle import PACIFICA

DEFAULT_LANE_HALF_WIDTH = 1.75  # m: a 3.5 m lane where the source gives no width or boundary alongside
MIN_HALF_WIDTH, MAX_HALF_WIDTH = 0.8, 3.0  # m: plausible half widths; outside = not "alongside"
SMOOTH_WINDOW_S = 1.1  # s: Savitzky-Golay window for the expert's derivatives (real logs jitter)


class ScenarioImportError(ValueError):
    """A source file that cannot be imported; the message names the file and the field."""


def nominal_grid(ts: np.ndarray, where: str) -> tuple[np.ndarray, bool]:
    """The 0.1 s grid `(T,)` (relative to ts[0]) a log `ts (S,)` maps onto, and whether it must be
    interpolated (True when the source step is not 0.1 s within 2 %: jitter of a 10 Hz log is not
    resampled, its frames are taken as the nominal 0.1 s frames)."""
    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim != 1 or len(ts) < 2 or not np.all(np.isfinite(ts)) or not np.all(np.diff(ts) > 0):
        raise ScenarioImportError(f"{where}: time stamps must be finite and strictly increasing")
    step = float(np.median(np.diff(ts)))
    if abs(step - DT) <= 0.02 * DT:
        return DT * np.arange(len(ts)), False
    n = int(np.floor((ts[-1] - ts[0]) / DT + 1e-6)) + 1
    return DT * np.arange(n), True


def resample(ts_src: np.ndarray, values: np.ndarray, valid: np.ndarray, t_new: np.ndarray,
             angle_columns: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of `values (S, N, D)` at source times `ts_src (S,)` (relative) onto
    `t_new (T,)`; a new frame is valid when both bracketing source frames are (or it hits a valid one).
    Angle columns are interpolated along the shortest arc. Returns `(T, N, D)`, `(T, N)`."""
    ts_src = np.asarray(ts_src, dtype=np.float64)
    s = len(ts_src)
    idx = np.clip(np.searchsorted(ts_src, t_new, side="right") - 1, 0, s - 2)
    t0, t1 = ts_src[idx], ts_src[idx + 1]
    w = np.clip((t_new - t0) / (t1 - t0), 0.0, 1.0)
    a, b = values[idx], values[idx + 1]
    out = a + w[:, None, None] * (b - a)
    for c in angle_columns:
        out[..., c] = wrap_angle(a[..., c] + w[:, None] * wrap_angle(b[..., c] - a[..., c]))
    va, vb = valid[idx], valid[idx + 1]
    exact_a, exact_b = (w <= 1e-9)[:, None], (w >= 1 - 1e-9)[:, None]
    ok = (va & vb) | (va & exact_a) | (vb & exact_b)
    return out, ok


def _savgol(x: np.ndarray, deriv: int, dt: float) -> np.ndarray:
    n = len(x)
    window = min(int(round(SMOOTH_WINDOW_S / dt)) | 1, n if n % 2 else n - 1)
    if window < 3:
        return np.gradient(x, dt) if deriv == 1 else (np.gradient(np.gradient(x, dt), dt) if deriv == 2 else x)
    order = min(2 if deriv == 2 else 3, window - 1)  # quadratic for accelerations: calm at the log ends
    return savgol_filter(x, window, order, deriv=deriv, delta=dt, mode="interp")


def ego_states_from_rear_axle(poses: np.ndarray, dt: float = DT, wheelbase: float = PACIFICA.wheelbase) -> np.ndarray:
    """Expert states `(T, 11)` (EgoIndex) from logged rear-axle poses `(T, 3)`.

    Real logs jitter (the nuScenes ego pose jumps by ~0.3 m now and then), so poses are smoothed with
    a Savitzky-Golay filter (window ~1.1 s, cubic; it keeps turns and stops, moving the path by a few
    cm) and velocities, accelerations, yaw rate/acceleration are its derivatives: states and poses
    agree. Body frame at the rear axle; steering = atan(wheelbase * yaw_rate / speed)."""
    poses = np.asarray(poses, dtype=np.float64)
    out = np.zeros((len(poses), EGO_STATE_DIM))
    out[:, :3] = poses
    out[:, 2] = wrap_angle(poses[:, 2])
    if len(poses) < 2:
        return out
    heading = _savgol(np.unwrap(poses[:, 2]), 0, dt)
    out[:, 0], out[:, 1] = _savgol(poses[:, 0], 0, dt), _savgol(poses[:, 1], 0, dt)
    out[:, 2] = wrap_angle(heading)
    vxg, vyg = _savgol(poses[:, 0], 1, dt), _savgol(poses[:, 1], 1, dt)
    axg, ayg = _savgol(poses[:, 0], 2, dt), _savgol(poses[:, 1], 2, dt)
    c, s = np.cos(heading), np.sin(heading)
    out[:, EgoIndex.VELOCITY_X] = c * vxg + s * vyg
    out[:, EgoIndex.VELOCITY_Y] = -s * vxg + c * vyg
    out[:, EgoIndex.ACCELERATION_X] = c * axg + s * ayg
    out[:, EgoIndex.ACCELERATION_Y] = -s * axg + c * ayg
    yaw_rate = _savgol(np.unwrap(poses[:, 2]), 1, dt)
    out[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    out[:, EgoIndex.ANGULAR_ACCELERATION] = _savgol(np.unwrap(poses[:, 2]), 2, dt)
    speed = np.abs(out[:, EgoIndex.VELOCITY_X])
    steer = np.where(speed > 0.5, np.arctan(wheelbase * yaw_rate / np.maximum(speed, 0.5)), 0.0)
    out[:, EgoIndex.STEERING_ANGLE] = steer
    out[:, EgoIndex.STEERING_RATE] = np.gradient(steer, dt)
    return out


def turn_of(centerline: np.ndarray, u_turn: bool = True) -> str:
    """A lane's turn from its heading change end to end: straight / left / right (> 0.5 rad), u_turn
    (> 2.6 rad; with u_turn=False those count as left / right)."""
    h = np.unwrap(polyline_headings(centerline))
    d = h[-1] - h[0]
    if u_turn and abs(d) > 2.6:
        return "u_turn"
    return "left" if d > 0.5 else "right" if d < -0.5 else "straight"


def offset_polyline(points: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Points `(P, 2)` moved left (positive) by `offsets (P,)` along the polyline's normal."""
    h = polyline_headings(points)
    if len(points) > 2:  # average the adjacent segment headings at inner vertices
        d = np.diff(points, axis=0)
        seg = np.arctan2(d[:, 1], d[:, 0])
        h[1:-1] = np.arctan2(np.sin(seg[:-1]) + np.sin(seg[1:]), np.cos(seg[:-1]) + np.cos(seg[1:]))
    normal = np.column_stack([-np.sin(h), np.cos(h)])
    return points + offsets[:, None] * normal


def dedupe_polyline(points: np.ndarray, min_step: float = 1e-3) -> np.ndarray:
    """Drop consecutive points closer than `min_step` (zero-length segments break headings)."""
    if len(points) < 2:
        return points
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > min_step])
    return points[keep]


def ray_half_widths(centerline: np.ndarray, target: shapely.Geometry, side: float,
                    max_dist: float = MAX_HALF_WIDTH) -> np.ndarray:
    """Distance `(P,)` from each centerline point along its normal (side +1 left, -1 right) to the
    first crossing of `target` (a line or polygon boundary); nan where no crossing within max_dist."""
    h = polyline_headings(centerline)
    normal = side * np.column_stack([-np.sin(h), np.cos(h)])
    ends = centerline + max_dist * normal
    rays = shapely.linestrings(np.stack([centerline, ends], axis=1))
    hits = shapely.intersection(rays, target)
    d = shapely.distance(shapely.points(centerline), hits)
    d = np.where(shapely.is_empty(hits), np.nan, d)
    return np.where((d >= MIN_HALF_WIDTH) & (d <= max_dist), d, np.nan)


def fill_half_widths(w: np.ndarray, fallback: np.ndarray | float = DEFAULT_LANE_HALF_WIDTH) -> np.ndarray:
    """Replace nan half widths by interpolation along the lane, else the fallback."""
    w = np.asarray(w, dtype=np.float64).copy()
    ok = np.isfinite(w)
    if ok.sum() >= 1 and not ok.all():
        i = np.arange(len(w))
        if ok.sum() >= max(2, 0.3 * len(w)):  # enough evidence along the lane: interpolate the gaps
            w[~ok] = np.interp(i[~ok], i[ok], w[ok])
        else:
            w[~ok] = np.broadcast_to(fallback, w.shape)[~ok]
    elif not ok.any():
        w = np.broadcast_to(np.asarray(fallback, dtype=np.float64), w.shape).copy()
    return np.clip(w, MIN_HALF_WIDTH, MAX_HALF_WIDTH)


def hole_free_parts(geom: shapely.Geometry) -> list[np.ndarray]:
    """Exterior rings `(P, 2)` of polygons that together cover `geom` exactly: polygons with holes
    are cut through each hole so the list-of-rings form of MapData.drivable_area loses no hole."""
    out: list[np.ndarray] = []
    stack = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, shapely.Polygon) and not g.is_empty]
    guard = 0
    while stack and guard < 10000:
        guard += 1
        poly = stack.pop()
        if poly.area < 1e-3:
            continue
        if not poly.interiors:
            out.append(np.asarray(poly.exterior.coords)[:-1])
            continue
        hx = poly.interiors[0].centroid.x
        minx, miny, maxx, maxy = poly.bounds
        for half in (shapely.box(minx - 1, miny - 1, hx, maxy + 1), shapely.box(hx, miny - 1, maxx + 1, maxy + 1)):
            part = poly.intersection(half)
            stack.extend(g for g in getattr(part, "geoms", [part]) if isinstance(g, shapely.Polygon) and not g.is_empty)
    return out


def propagate_speed_limits(lanes: dict[int, Lane], rounds: int = 3) -> None:
    """Lanes without a limit (connectors often have none) take the largest limit among their
    predecessors/successors, a few rounds deep; the rest keep nan (map default)."""
    for _ in range(rounds):
        changed = False
        for lane in lanes.values():
            if np.isnan(lane.speed_limit):
                near = [lanes[i].speed_limit for i in (*lane.predecessors, *lane.successors) if i in lanes]
                near = [v for v in near if not np.isnan(v)]
                if near:
                    lane.speed_limit = float(max(near))
                    changed = True
        if not changed:
            break


# ---- route from the expert path ------------------------------------------------------------------

def _lane_candidates(map_data: MapData, pose: np.ndarray, max_dist: float = 2.5, max_heading: float = 1.0):
    """(lane id, cost) pairs for a pose: lanes within `max_dist` of the point, headings aligned."""
    out = []
    for lane_id in map_data.lanes_containing(pose[:2]) or []:
        out.append(lane_id)
    tree, ids = map_data._lane_tree
    for i in tree.query(shapely.Point(pose[0], pose[1]).buffer(max_dist)):
        if ids[i] not in out:
            out.append(ids[i])
    res = []
    for lane_id in out:
        c = map_data.lanes[lane_id].centerline
        seg = np.diff(c, axis=0)
        L2 = np.maximum(np.sum(seg**2, axis=1), 1e-12)
        u = np.clip(np.sum((pose[None, :2] - c[:-1]) * seg, axis=1) / L2, 0, 1)
        foot = c[:-1] + u[:, None] * seg
        d = np.linalg.norm(pose[None, :2] - foot, axis=1)
        j = int(np.argmin(d))
        dh = abs(wrap_angle(pose[2] - np.arctan2(seg[j, 1], seg[j, 0])))
        if d[j] <= max_dist and dh <= max_heading:
            res.append((lane_id, float(d[j] + 2.0 * dh)))
    return res


def match_lane_chain(map_data: MapData, poses: np.ndarray) -> tuple[list[int], float]:
    """Lanes the path `poses (T, 3)` drives through, in order (Viterbi over per-frame candidates:
    staying costs 0, a successor 0.5, a neighbour (lane change) 2, anything else 20) and the fraction
    of frames that had a candidate."""
    frames = [(t, _lane_candidates(map_data, p)) for t, p in enumerate(poses)]
    frames = [(t, c) for t, c in frames if c]
    matched = len(frames) / max(len(poses), 1)
    if not frames:
        return [], 0.0
    lanes = map_data.lanes

    def trans(a: int, b: int) -> float:
        if a == b:
            return 0.0
        la = lanes[a]
        if b in la.successors:
            return 0.5
        if b in (la.left_neighbor, la.right_neighbor) or a in (lanes[b].left_neighbor, lanes[b].right_neighbor):
            return 2.0
        if any(b in lanes[s].successors for s in la.successors if s in lanes):
            return 1.5  # skipped a short connector between frames
        return 20.0

    cost = {lid: c for lid, c in frames[0][1]}
    back: list[dict[int, int]] = []
    for _, cands in frames[1:]:
        new, ptr = {}, {}
        for lid, c in cands:
            prev = min(cost, key=lambda p: cost[p] + trans(p, lid))
            new[lid] = cost[prev] + trans(prev, lid) + c
            ptr[lid] = prev
        cost, _ = new, back.append(ptr)
    last = min(cost, key=cost.get)
    path = [last]
    for ptr in reversed(back):
        path.append(ptr[path[-1]])
    path.reverse()
    chain = [path[0]]
    for lid in path[1:]:
        if lid != chain[-1]:
            chain.append(lid)
    return chain, matched


def extend_chain(map_data: MapData, chain: list[int], extra_m: float = 60.0) -> list[int]:
    """Append successors (the best aligned) past the chain's end for `extra_m` metres, so the route
    continues beyond the log."""
    chain = list(chain)
    run = 0.0
    while chain and run < extra_m:
        lane = map_data.lanes[chain[-1]]
        succ = [s for s in lane.successors if s in map_data.lanes and s not in chain]
        if not succ:
            break
        end_h = polyline_headings(lane.centerline)[-1]

        def misalign(s, end_h=end_h):
            h = polyline_headings(map_data.lanes[s].centerline)[0]
            return abs(wrap_angle(h - end_h))
        nxt = min(succ, key=misalign)
        chain.append(nxt)
        run += map_data.lanes[nxt].length
    return chain


def chain_centerline(map_data: MapData, chain: list[int]) -> np.ndarray:
    """Concatenated centerlines `(P, 2)` of a lane chain (duplicate joints dropped)."""
    pts = [map_data.lanes[chain[0]].centerline]
    for lid in chain[1:]:
        c = map_data.lanes[lid].centerline
        if np.linalg.norm(c[0] - pts[-1][-1]) < 0.5:
            c = c[1:]
        pts.append(c)
    return dedupe_polyline(np.concatenate(pts), 0.05)


def lateral_errors(line: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance `(T,)` of points `(T, 2)` to a polyline `(P, 2)`."""
    ls = shapely.LineString(line)
    return shapely.distance(shapely.points(points), ls)


def build_route(map_data: MapData, expert_poses: np.ndarray, extra_m: float = 60.0,
                max_lateral: float = 1.5, min_good: float = 0.9) -> tuple[Route, dict]:
    """The route of a logged expert `expert_poses (T, 3)` (rear axle, valid frames only).

    Lanes: the matched chain, extended by successors. Centerline: the chain's concatenated
    centerlines when the chain is connected by successors only and >= 90 % of the expert's frames lie
    within 1.5 m of it; otherwise (lane changes, poor matching, missing lane graph) the expert path
    itself, resampled at ~1 m and continued along the last lane for `extra_m`. Returns the route and a
    JSON-able summary for the scenario's metadata."""
    chain, matched = match_lane_chain(map_data, expert_poses)
    info: dict = {"matched_fraction": round(matched, 3)}
    ext = extend_chain(map_data, chain, extra_m) if chain else []
    source = "expert_path"
    if chain:
        connected = all(b in map_data.lanes[a].successors for a, b in zip(chain, chain[1:]))
        line = chain_centerline(map_data, ext)
        good = float(np.mean(lateral_errors(line, expert_poses[:, :2]) <= max_lateral))
        info["lane_fit_fraction"] = round(good, 3)
        if connected and good >= min_good and len(line) >= 2:
            source = "lanes"
    if source == "expert_path":
        path = _expert_path_line(expert_poses)
        if ext:
            tail = chain_centerline(map_data, ext[len(chain) - 1:])
            s_tail = polyline_arclength(tail)
            # continue from the tail point nearest the path's end, if it is ahead and close
            j = int(np.argmin(np.linalg.norm(tail - path[-1], axis=1)))
            if np.linalg.norm(tail[j] - path[-1]) < 3.0 and s_tail[-1] - s_tail[j] > 1.0:
                path = np.concatenate([path, tail[j + 1:]])
        else:
            h = expert_poses[-1, 2]  # no lane: go straight on for extra_m
            path = np.concatenate([path, path[-1] + np.outer(np.arange(1, int(extra_m) + 1), [np.cos(h), np.sin(h)])])
        line = dedupe_polyline(path, 0.05)
    info["route_source"] = source
    turn = wrap_angle(expert_poses[-1, 2] - expert_poses[0, 2])
    instruction = ("turn left" if turn > 0.7 else "turn right" if turn < -0.7 else "follow the route")
    route = Route(lane_ids=tuple(ext), centerline=line, instruction=instruction, goal=expert_poses[-1].copy())
    return route, info


def _expert_path_line(poses: np.ndarray, step: float = 1.0) -> np.ndarray:
    """The expert's path `(P, 2)` resampled every ~`step` m (stationary frames collapse)."""
    pts = dedupe_polyline(poses[:, :2], 0.05)
    if len(pts) < 2:  # a standing expert: a short stub along its heading
        h = poses[0, 2]
        return np.array([poses[0, :2], poses[0, :2] + [np.cos(h), np.sin(h)]])
    s = polyline_arclength(pts)
    n = max(2, int(np.ceil(s[-1] / step)) + 1)
    si = np.linspace(0, s[-1], n)
    return np.column_stack([np.interp(si, s, pts[:, 0]), np.interp(si, s, pts[:, 1])])


def remove_position_jumps(xy: np.ndarray, dt: float = DT, threshold: float = 1.0) -> tuple[np.ndarray, int]:
    """Positions `(T, 2)` with step-length outliers removed, and how many steps were corrected.

    Logged ego poses sometimes jump (nuScenes' CAN-bus pose: +0.27 m in one 0.1 s step, then on as
    before; scene-0103 steps 0.3 m backwards at 8 m/s near its end). A step whose speed differs from
    the running median (9 steps) by more than `threshold` m/s, or that points against the direction of
    travel around it while moving, is replaced by the median length along that direction; later
    positions shift with it."""
    from scipy.ndimage import median_filter, uniform_filter1d

    xy = np.asarray(xy, dtype=np.float64)
    if len(xy) < 5:
        return xy.copy(), 0
    d = np.diff(xy, axis=0)
    length = np.linalg.norm(d, axis=1)
    med = median_filter(length, size=9, mode="nearest")
    travel = uniform_filter1d(d, size=9, axis=0, mode="nearest")  # mean step around: where the car is going
    travel_len = np.linalg.norm(travel, axis=1)
    moving = travel_len > threshold * dt
    backwards = moving & (np.sum(d * travel, axis=1) < 0)
    bad = ((np.abs(length - med) > threshold * dt) & (length > 1e-6)) | backwards
    along = np.where(moving[:, None], travel / np.maximum(travel_len, 1e-12)[:, None],
                     d / np.maximum(length, 1e-12)[:, None])
    d[bad] = along[bad] * med[bad][:, None]
    return np.concatenate([xy[:1], xy[0] + np.cumsum(d, axis=0)]), int(bad.sum())
