"""Road-network builder: multi-lane roads, 3-/4-way intersections, stop lines, crosswalks, bays.

Everything is built from *paths* `(P, 3)` [x, y, heading] in the global frame, sampled densely along
their arc length. Lanes are offsets of a road's reference path (the line between the two directions);
right-hand traffic. Turns are built from a smooth curvature bump (zero curvature and zero curvature
slope at both ends), so a vehicle following a connector has a continuous yaw rate — the expert ego and
reactive agents can drive them within nuPlan's comfort bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..frames import wrap_angle
from ..map import Lane, MapArea, MapData, StopLine
from ..types import BoundaryType

LANE_WIDTH = 3.6
JUNCTION_MARGIN = 7.5  # m from the outer lane edge to the junction box edge (sets the right-turn radius)


# ----------------------------------------------------------------------------------------------- paths
def path_from_curvature(start: np.ndarray, curvature: np.ndarray, ds: float) -> np.ndarray:
    """Integrate a curvature profile `(P,)` sampled every `ds` m from a start pose `(3,)` -> path `(P, 3)`."""
    k = np.asarray(curvature, dtype=np.float64)
    heading = start[2] + np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * ds)])
    mid = 0.5 * (heading[1:] + heading[:-1])
    x = start[0] + np.concatenate([[0.0], np.cumsum(np.cos(mid) * ds)])
    y = start[1] + np.concatenate([[0.0], np.cumsum(np.sin(mid) * ds)])
    return np.column_stack([x, y, wrap_angle(heading)])


def straight_path(start: np.ndarray, length: float, ds: float = 1.0) -> np.ndarray:
    n = max(2, int(np.ceil(length / ds)) + 1)
    return path_from_curvature(np.asarray(start, float), np.zeros(n), length / (n - 1))


def bump_curvature(length: float, angle: float, ds: float, ramp: float = 0.3) -> np.ndarray:
    """Curvature `(P,)` of a smooth turn by `angle` over `length`: cosine ramps over `ramp` x length at
    each end (zero curvature and curvature slope there) around a constant middle. A flat top keeps the
    peak curvature near 1.4x the mean (a pure cosine bump has 2x): junction turns are wider, so a tracked
    ego (nuPlan's LQR) neither cuts the kerb nor swings out of the lane accelerating from the turn."""
    n = max(3, int(np.ceil(length / ds)) + 1)
    s = np.linspace(0.0, length, n)
    u = np.clip(np.minimum(s, length - s) / (ramp * length), 0.0, 1.0)
    w = 0.5 * (1.0 - np.cos(np.pi * u))
    return angle / (length * (1.0 - ramp)) * w  # the mean of w over [0, L] is 1 - ramp


def curve_profile(lengths: list[tuple[float, float]], ds: float = 0.5, ramp: float = 30.0) -> np.ndarray:
    """Curvature samples for consecutive sections [(length, curvature), ...] joined by cosine ramps."""
    total = sum(seg for seg, _ in lengths)
    s = np.arange(0.0, total + 1e-9, ds)
    k = np.zeros_like(s)
    start, prev = 0.0, 0.0
    for seg, kap in lengths:
        # ramp from prev to kap centred on the section start (half before, half after)
        lo = start - ramp / 2
        w = np.clip((s - lo) / ramp, 0.0, 1.0)
        blend = prev + (kap - prev) * 0.5 * (1 - np.cos(np.pi * w))
        k = np.where(s >= lo, blend, k)
        start += seg
        prev = kap
    return k


def join_paths(paths: list[np.ndarray]) -> np.ndarray:
    """Concatenate paths, dropping duplicated junction points."""
    out = [paths[0]]
    for p in paths[1:]:
        if np.linalg.norm(p[0, :2] - out[-1][-1, :2]) < 1e-6:
            p = p[1:]
        if len(p):
            out.append(p)
    return np.concatenate(out)


def offset_path(path: np.ndarray, offset: float) -> np.ndarray:
    """Shift a path laterally by `offset` m (left positive)."""
    n = np.column_stack([-np.sin(path[:, 2]), np.cos(path[:, 2])])
    return np.column_stack([path[:, :2] + offset * n, path[:, 2]])


def reverse_path(path: np.ndarray) -> np.ndarray:
    return np.column_stack([path[::-1, :2], wrap_angle(path[::-1, 2] + np.pi)])


def turn_path(p0: np.ndarray, p1: np.ndarray, ds: float = 0.5) -> tuple[np.ndarray, str]:
    """A smooth connector from pose p0 to pose p1 (straight, or a 90-degree-ish turn with straights)."""
    angle = float(wrap_angle(p1[2] - p0[2]))
    c, s = np.cos(p0[2]), np.sin(p0[2])
    d = p1[:2] - p0[:2]
    dx, dy = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    if abs(angle) < 1e-3:
        if abs(dy) < 1e-6:
            return straight_path(p0, dx, ds), "straight"
        # lateral shift: an S made of two opposite bumps (not used by the intersections here)
        raise ValueError(f"turn_path: parallel poses with lateral offset {dy:.2f} m are not supported")
    # unit-length bump turn -> displacement per metre of curve
    unit = path_from_curvature(np.zeros(3), bump_curvature(1.0, angle, 1.0 / 400), 1.0 / 400)
    ux, uy = unit[-1, 0], unit[-1, 1]
    # post-straight direction after the turn, in p0's frame
    px, py = np.cos(angle), np.sin(angle)
    # solve  a*(1,0) + L*(ux,uy) + b*(px,py) = (dx,dy)  with min(a, b) = 0  -> try both
    best = None
    for zero in ("a", "b"):
        if zero == "a":  # L*(ux,uy) + b*(px,py) = d
            m = np.array([[ux, px], [uy, py]])
        else:  # a*(1,0) + L*(ux,uy) = d
            m = np.array([[1.0, ux], [0.0, uy]])
        try:
            sol = np.linalg.solve(m, [dx, dy])
        except np.linalg.LinAlgError:
            continue
        if zero == "a":
            a, length, b = 0.0, sol[0], sol[1]
        else:
            a, length, b = sol[0], sol[1], 0.0
        if length > 1.0 and a >= -1e-9 and b >= -1e-9:
            best = (max(a, 0.0), length, max(b, 0.0))
            break
    if best is None:
        raise ValueError(f"turn_path: cannot connect {p0} to {p1}")
    a, length, b = best
    parts = []
    pose = np.asarray(p0, float)
    if a > 1e-6:
        parts.append(straight_path(pose, a, ds))
        pose = parts[-1][-1]
    bump = bump_curvature(length, angle, ds)
    parts.append(path_from_curvature(pose, bump, length / (len(bump) - 1)))
    pose = parts[-1][-1]
    if b > 1e-6:
        parts.append(straight_path(pose, b, ds))
    path = join_paths(parts)
    path[-1, :2] = p1[:2]  # remove sub-millimetre integration drift
    return path, ("left" if angle > 0 else "right")


# --------------------------------------------------------------------------------------------- builder
@dataclass
class Road:
    """Lanes of a road: `forward` along the reference path, `backward` against it; index 0 is next to the
    centre line (the inner lane), the last index is the outer (kerb-side) lane."""

    reference: np.ndarray
    forward: list[int]
    backward: list[int]
    lane_width: float


@dataclass
class Arm:
    name: str
    angle: float  # outward direction of the arm from the intersection centre
    incoming: list[int]  # lanes driving towards the centre, inner first
    outgoing: list[int]  # lanes driving away, inner first
    stop_line: int | None = None
    crosswalk: int | None = None


@dataclass
class Intersection:
    centre: np.ndarray
    half_size: float  # connectors span [-half_size, half_size] around the centre
    arms: dict[str, Arm]
    connectors: dict[tuple[int, int], int] = field(default_factory=dict)  # (incoming, outgoing) -> lane id
    turns: dict[int, str] = field(default_factory=dict)  # connector id -> straight/left/right


class MapBuilder:
    """Accumulates lanes, stop lines, areas and drivable polygons, then builds a MapData."""

    def __init__(self, default_speed_limit: float = 13.41) -> None:
        self._lanes: dict[int, dict] = {}
        self.stop_lines: list[StopLine] = []
        self.areas: list[MapArea] = []
        self.drivable: list[np.ndarray] = []
        self.default_speed_limit = default_speed_limit
        self._next = 1

    def _id(self) -> int:
        i = self._next
        self._next += 1
        return i

    # lanes --------------------------------------------------------------------------------------
    def add_lane(self, path: np.ndarray, width: float, speed_limit: float,
                 left_type: BoundaryType = BoundaryType.DASHED, right_type: BoundaryType = BoundaryType.DASHED,
                 is_intersection: bool = False, turn: str = "straight") -> int:
        lane_id = self._id()
        self._lanes[lane_id] = dict(
            id=lane_id, path=np.asarray(path, float), width=width, speed_limit=speed_limit,
            predecessors=[], successors=[], left_neighbor=None, right_neighbor=None,
            left_boundary_type=left_type, right_boundary_type=right_type,
            is_intersection=is_intersection, turn=turn)
        return lane_id

    def connect(self, a: int, b: int) -> None:
        self._lanes[a]["successors"].append(b)
        self._lanes[b]["predecessors"].append(a)

    def set_neighbors(self, left: int, right: int) -> None:
        self._lanes[left]["right_neighbor"] = right
        self._lanes[right]["left_neighbor"] = left

    def lane_path(self, lane_id: int) -> np.ndarray:
        return self._lanes[lane_id]["path"]

    def lane_width(self, lane_id: int) -> float:
        return self._lanes[lane_id]["width"]

    # roads --------------------------------------------------------------------------------------
    def add_road(self, reference: np.ndarray, forward: int, backward: int = 0, lane_width: float = LANE_WIDTH,
                 speed_limit: float = 13.41, shoulder: float = 0.0, drivable: bool = True) -> Road:
        """Lanes offset from `reference`: `forward` to its right (same direction), `backward` to its left
        (opposite direction). `shoulder` widens the drivable area beyond the kerb-side forward lane."""
        fwd, bwd = [], []
        centre_type = BoundaryType.SOLID if backward else BoundaryType.ROAD_EDGE
        for i in range(forward):
            left = centre_type if i == 0 else BoundaryType.DASHED
            right = BoundaryType.ROAD_EDGE if i == forward - 1 else BoundaryType.DASHED
            fwd.append(self.add_lane(offset_path(reference, -(i + 0.5) * lane_width), lane_width, speed_limit, left,
                                     right))
        rev = reverse_path(reference)
        for j in range(backward):
            left = BoundaryType.SOLID if j == 0 else BoundaryType.DASHED
            right = BoundaryType.ROAD_EDGE if j == backward - 1 else BoundaryType.DASHED
            bwd.append(self.add_lane(offset_path(rev, -(j + 0.5) * lane_width), lane_width, speed_limit, left, right))
        for lanes in (fwd, bwd):
            for a, b in zip(lanes[:-1], lanes[1:]):
                self.set_neighbors(a, b)
        if drivable:
            left_edge = offset_path(reference, backward * lane_width)[:, :2]
            right_edge = offset_path(reference, -(forward * lane_width + shoulder))[:, :2]
            self.drivable.append(np.concatenate([left_edge, right_edge[::-1]]))
        return Road(reference, fwd, bwd, lane_width)

    def add_stop_line(self, lane_ids: list[int]) -> int:
        """A stop line across the ends of the given (adjacent, parallel) lanes."""
        pts = []
        for lane_id in lane_ids:
            end = self._lanes[lane_id]["path"][-1]
            w = self._lanes[lane_id]["width"]
            n = np.array([-np.sin(end[2]), np.cos(end[2])])
            pts += [end[:2] + n * w / 2, end[:2] - n * w / 2]
        pts = np.array(pts)
        # the two extreme points along the lanes' normal
        end = self._lanes[lane_ids[0]]["path"][-1]
        n = np.array([-np.sin(end[2]), np.cos(end[2])])
        proj = pts @ n
        line = np.array([pts[int(np.argmax(proj))], pts[int(np.argmin(proj))]])
        sid = self._id()
        self.stop_lines.append(StopLine(sid, line, tuple(lane_ids)))
        return sid

    def add_area(self, kind: str, polygon: np.ndarray, drivable: bool = False) -> int:
        aid = self._id()
        self.areas.append(MapArea(aid, kind, np.asarray(polygon, float)))
        if drivable:
            self.drivable.append(np.asarray(polygon, float))
        return aid

    def add_crosswalk(self, centre: np.ndarray, heading: float, length: float, width: float = 4.0) -> int:
        """A crosswalk rectangle centred at `centre`, its long side (the walking direction) along `heading`."""
        return self.add_area("crosswalk", rectangle(centre, heading, length, width))

    # intersections ------------------------------------------------------------------------------
    def add_intersection(self, centre: np.ndarray = (0.0, 0.0), arms: tuple[str, ...] = ("S", "E", "N", "W"),
                         lanes_in: int = 1, lanes_out: int = 1, lane_width: float = LANE_WIDTH,
                         arm_length: float = 120.0, speed_limit: float = 13.41, crosswalks: bool = True,
                         signalised: bool = True, crosswalk_width: float = 4.0,
                         arm_lengths: dict[str, float] | None = None) -> Intersection:
        """A 4-way (or 3-way: leave an arm out) intersection of straight roads.

        Each arm has `lanes_in` lanes towards the centre and `lanes_out` away; the inner incoming lane turns
        left (and goes straight), the outer one turns right (and goes straight). Stop lines sit at the ends of
        the incoming lanes; crosswalks span each arm between the stop line and the junction box."""
        centre = np.asarray(centre, float)
        angles = {"E": 0.0, "N": np.pi / 2, "W": np.pi, "S": -np.pi / 2}
        box = max(lanes_in, lanes_out) * lane_width + JUNCTION_MARGIN  # the turning box half size
        half = box + (crosswalk_width + 1.5 if crosswalks else 1.0)  # where the arms' lanes end
        out_arms: dict[str, Arm] = {}
        for name in arms:
            phi = angles[name]
            u = np.array([np.cos(phi), np.sin(phi)])
            length = (arm_lengths or {}).get(name, arm_length)
            ref = straight_path(np.array([*(centre + half * u), phi]), length, 1.0)  # outward
            road = self.add_road(ref, lanes_out, lanes_in, lane_width, speed_limit)
            arm = Arm(name, phi, incoming=road.backward, outgoing=road.forward)
            if signalised or crosswalks:
                arm.stop_line = self.add_stop_line(arm.incoming)
            if crosswalks:
                width = (lanes_in + lanes_out) * lane_width + 1.0
                c = centre + (box + crosswalk_width / 2 + 0.5) * u
                arm.crosswalk = self.add_crosswalk(c, phi + np.pi / 2, width, crosswalk_width)
            out_arms[name] = arm
        inter = Intersection(centre, half, out_arms)
        for a in out_arms.values():
            for b in out_arms.values():
                if a is b:
                    continue
                turn_angle = float(wrap_angle(b.angle - (a.angle + np.pi)))
                kind = "straight" if abs(turn_angle) < 0.1 else ("left" if turn_angle > 0 else "right")
                if kind == "straight":
                    pairs = list(zip(a.incoming, b.outgoing))
                elif kind == "left":
                    pairs = [(a.incoming[0], b.outgoing[0])]
                else:
                    pairs = [(a.incoming[-1], b.outgoing[-1])]
                for lin, lout in pairs:
                    p0 = self._lanes[lin]["path"][-1]
                    p1 = self._lanes[lout]["path"][0]
                    path, turn = turn_path(p0, p1)
                    cid = self.add_lane(path, lane_width, speed_limit, BoundaryType.VIRTUAL, BoundaryType.VIRTUAL,
                                        is_intersection=True, turn=turn)
                    self.connect(lin, cid)
                    self.connect(cid, lout)
                    inter.connectors[(lin, lout)] = cid
                    inter.turns[cid] = turn
        # the junction box is drivable (a square covering every connector)
        self.drivable.append(rectangle(centre, 0.0, 2 * half + 0.2, 2 * half + 0.2))
        self.add_area("intersection", rectangle(centre, 0.0, 2 * half, 2 * half))
        return inter

    # build --------------------------------------------------------------------------------------
    def build(self) -> MapData:
        lanes = {}
        for rec in self._lanes.values():
            path, w = rec["path"], rec["width"]
            lanes[rec["id"]] = Lane(
                id=rec["id"], centerline=path[:, :2], left_boundary=offset_path(path, w / 2)[:, :2],
                right_boundary=offset_path(path, -w / 2)[:, :2], speed_limit=rec["speed_limit"],
                predecessors=tuple(rec["predecessors"]), successors=tuple(rec["successors"]),
                left_neighbor=rec["left_neighbor"], right_neighbor=rec["right_neighbor"],
                left_boundary_type=rec["left_boundary_type"], right_boundary_type=rec["right_boundary_type"],
                is_intersection=rec["is_intersection"], turn=rec["turn"])
        return MapData(lanes=lanes, stop_lines=list(self.stop_lines), areas=list(self.areas),
                       drivable_area=[np.asarray(p, float) for p in self.drivable],
                       default_speed_limit=self.default_speed_limit)


def rectangle(centre: np.ndarray, heading: float, length: float, width: float) -> np.ndarray:
    """Corners `(4, 2)` of a rectangle (counter-clockwise)."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = length / 2, width / 2
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    return np.asarray(centre, float)[:2] + local @ np.array([[c, s], [-s, c]])
