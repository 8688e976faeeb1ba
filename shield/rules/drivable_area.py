"""Drivable-area rule (corners outside by more than the tolerance) and lane-boundary crossings."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from align2act.core.cache import IdentityCache
from align2act.core.geometry import bounding_box
from align2act.core.jit import jit

from ..geometry import path_crossings, segment_crossings
from ..types import Level, Maneuver, Violation

RULE = "drivable_area"
LANE_RULE = "lane_boundary"


def prepare_drivable_area(area) -> shapely.Geometry | None:
    """shapely (Multi)Polygon, or a list of (P, 2) exterior rings (unioned) -> a prepared shapely geometry."""
    if area is None:
        return None
    if isinstance(area, shapely.Geometry):
        geom = area
    else:
        polys = [shapely.Polygon(np.asarray(r, float)) for r in area if np.asarray(r).shape[0] >= 3]
        geom = shapely.union_all(shapely.make_valid(np.array(polys, dtype=object))) if polys else None
        if geom is None:
            return None
    shapely.prepare(geom)
    return geom


_BUFFERED = IdentityCache(32)


def _buffered(area, tolerance: float):
    """The area grown by `tolerance` + 1 cm (prepared), cached per geometry object: points outside it are
    certainly farther than `tolerance` outside, so the exact distance is needed only in the thin band."""
    def grow():
        grown = shapely.buffer(area, tolerance + 0.01, quad_segs=4)
        shapely.prepare(grown)
        return grown
    return _BUFFERED.get((area,), grow, (round(float(tolerance), 6),))


_SEGMENTS = IdentityCache(32)


def _segments(area):
    """The area's ring segments (M, 2, 2) and their bounding boxes (M, 2) lo, hi, cached per geometry."""
    return _SEGMENTS.get((area,), lambda: _ring_segments(area))


def _ring_segments(area):
    parts = []
    for ring in shapely.get_rings(shapely.get_parts(area)):
        c = shapely.get_coordinates(ring)
        parts.append(np.stack([c[:-1], c[1:]], axis=1))
    segs = np.concatenate(parts) if parts else np.zeros((0, 2, 2))
    return segs, segs.min(axis=1), segs.max(axis=1)


def near_distances(area, pts: np.ndarray, reach: float, compiled: bool = False) -> np.ndarray:
    """(P,) distance to `area` of points (P, 2) outside it and within `reach` of it: GEOS's distance to only
    the ring segments near the points (a point's nearest segment is among those within `reach` of the
    points' bounding box), the same point-to-segment values as the distance to the whole area at a
    fraction of its cost on a large map. `compiled`: the same minimum over the same segments by GEOS's
    point-to-segment formula in a compiled loop, without building geometries (equal to within rounding;
    for the cell table's centimetres, which carry a margin for it)."""
    segs, lo, hi = _segments(area)
    qlo, qhi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
    keep = (hi[:, 0] >= qlo[0]) & (lo[:, 0] <= qhi[0]) & (hi[:, 1] >= qlo[1]) & (lo[:, 1] <= qhi[1])
    if not keep.any():
        return shapely.distance(area, shapely.points(pts))
    if compiled:
        out = np.empty(pts.shape[0])
        _segment_distances(np.ascontiguousarray(pts, dtype=float), np.ascontiguousarray(segs[keep]), out)
        return out
    return shapely.distance(shapely.multilinestrings(shapely.linestrings(segs[keep])), shapely.points(pts))


@jit
def _segment_distances(pts, segs, out):
    """Each point's (P, 2) distance to the nearest of the segments (M, 2, 2), into out (P,), by GEOS's
    point-to-segment formula (a compiled loop; GEOS's distance to their multilinestring is its reference)."""
    for i in range(pts.shape[0]):
        px, py = pts[i, 0], pts[i, 1]
        best = np.inf
        for m in range(segs.shape[0]):
            ax, ay, bx, by = segs[m, 0, 0], segs[m, 0, 1], segs[m, 1, 0], segs[m, 1, 1]
            dx, dy = bx - ax, by - ay
            len2 = dx * dx + dy * dy
            if len2 == 0.0:
                d = np.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
            else:
                r = ((px - ax) * dx + (py - ay) * dy) / len2
                if r <= 0.0:
                    d = np.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
                elif r >= 1.0:
                    d = np.sqrt((px - bx) * (px - bx) + (py - by) * (py - by))
                else:
                    d = abs(((ay - py) * dx - (ax - px) * dy) / len2) * np.sqrt(len2)
            if d < best:
                best = d
        out[i] = best


class _CellGrid:
    """Square cells over the area's bounding box, each classified on first use as certainly inside the area,
    certainly more than `tolerance` (+ 1 cm) outside it, or near its boundary. A cell is inside when its
    centre lies in the area eroded by the cell's half diagonal, far when its centre lies outside the area
    grown by tolerance + half diagonal (both with margins for the buffers' chords), so every point of an
    inside cell is inside and every point of a far cell is outside `_buffered(area, tolerance)`: the answers
    of `outside_distances` for those points are known without a query. Most footprint corners of a step fall
    in cells seen before; only the boundary cells' points are tested exactly."""

    UNKNOWN, INSIDE, FAR, NEAR = 0, 1, 2, 3
    MAX_CELLS = 4_000_000
    BLOCK = 16            # cells per side classified together

    def __init__(self, area, tolerance: float, cell: float = 0.25):
        x0, y0, x1, y1 = shapely.bounds(area)
        pad = tolerance + 2.0
        self.h = cell
        while ((x1 - x0 + 2 * pad) / self.h) * ((y1 - y0 + 2 * pad) / self.h) > self.MAX_CELLS:
            self.h *= 2.0
        self.x0, self.y0 = x0 - pad, y0 - pad
        self.nx = int(np.ceil((x1 - x0 + 2 * pad) / self.h))
        self.ny = int(np.ceil((y1 - y0 + 2 * pad) / self.h))
        self.cls = np.zeros((self.ny, self.nx), np.int8)
        self.tolerance = float(tolerance)
        self.area = area
        # NEAR cells' signed distance to the area at their centre (cm, < 0 inside; filled on a point's first
        # query in the cell): a point at distance e from the centre has its signed distance within e of it
        # (1-Lipschitz), which decides "more than tolerance outside" for most points of a NEAR cell
        self.sd_cm = np.full((self.ny, self.nx), _SD_UNKNOWN, np.int16)
        r = self.h * np.sqrt(0.5)
        # margins: a buffer's arcs are chords inside the true offset curve (16 per quarter: < 5 mm here)
        self.eroded = shapely.buffer(area, -(r + 0.02), quad_segs=16)
        self.grown = shapely.buffer(area, tolerance + r + 0.06, quad_segs=16)
        shapely.prepare(self.eroded)
        shapely.prepare(self.grown)

    def classify(self, pts: np.ndarray) -> np.ndarray:
        """(P,) int8 class of each point's cell (NEAR for points outside the grid)."""
        return self._classes(np.ascontiguousarray(pts, dtype=float))[0]

    def _classes(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """classify, and each point's flat cell index (-1 off the grid)."""
        cls = self.cls.reshape(-1)
        out = np.empty(pts.shape[0], np.int8)
        flat = np.empty(pts.shape[0], np.int64)
        if _lookup(pts, self.x0, self.y0, self.h, self.nx, self.ny, cls, out, flat):
            # classify whole blocks of B x B cells at once: the next steps' corners fall in their neighbours
            new = out == self.UNKNOWN
            b = self.BLOCK
            blocks = np.unique((flat[new] // self.nx // b) * self.nx + (flat[new] % self.nx) // b * b)
            by, bx = np.divmod(blocks, self.nx)      # each block's first cell row (by b) and column
            # a block whose square lies inside the eroded area has every cell centre inside it (an interior
            # point of the square is one of the area's), one clear of the grown area none in it: its cells'
            # classes at once, the same as each centre's query gives. The other blocks cell by cell.
            xlo, ylo = self.x0 + bx * self.h, self.y0 + by * b * self.h
            sq = shapely.box(xlo, ylo, xlo + b * self.h, ylo + b * self.h)
            whole = np.where(shapely.contains(self.eroded, sq), self.INSIDE,
                             np.where(shapely.intersects(self.grown, sq), self.UNKNOWN, self.FAR)).astype(np.int8)
            iy = (by[:, None] * b + np.arange(b)[None, :])[:, :, None]
            ix = (bx[:, None] + np.arange(b)[None, :])[:, None, :]
            ok = (iy < self.ny) & (ix < self.nx)
            cells = np.broadcast_to(iy * self.nx + ix, ok.shape)[ok]      # distinct: the blocks are
            c = np.broadcast_to(whole[:, None, None], ok.shape)[ok].copy()
            rest = c == self.UNKNOWN
            if rest.any():
                cr = cells[rest]
                cx = self.x0 + (cr % self.nx + 0.5) * self.h
                cy = self.y0 + (cr // self.nx + 0.5) * self.h
                cc = np.full(cr.size, self.NEAR, np.int8)
                cc[shapely.contains_xy(self.eroded, cx, cy)] = self.INSIDE
                cc[~shapely.contains_xy(self.grown, cx, cy)] = self.FAR
                c[rest] = cc
            cls[cells] = c
            out[new] = cls[flat[new]]
        return out, flat

    def beyond(self, pts: np.ndarray) -> np.ndarray:
        """(P,) int8 per point: 1 certainly more than `tolerance` outside the area, 0 certainly not, 2 unknown
        (a query decides: on the grid's edge, or within about 1 cm + its distance from its NEAR cell's centre
        of the tolerance contour)."""
        pts = np.ascontiguousarray(pts, dtype=float)
        cls, flat = self._classes(pts)
        out = np.empty(pts.shape[0], np.int8)
        sd = self.sd_cm.reshape(-1)
        missing = np.empty(pts.shape[0], np.int64)
        n = _decide(pts, cls, flat, self.x0, self.y0, self.h, self.nx, sd, self.tolerance, out, missing)
        if n:   # NEAR cells queried for the first time: their centres' signed distances, then decide again
            cells = np.unique(missing[:n])
            cx = self.x0 + (cells % self.nx + 0.5) * self.h
            cy = self.y0 + (cells // self.nx + 0.5) * self.h
            sd[cells] = _signed_cm(self.area, cx, cy, self.tolerance + self.h + 0.1)
            _decide(pts, cls, flat, self.x0, self.y0, self.h, self.nx, sd, self.tolerance, out, missing)
        return out


# the signed distance's error in the cell table: 0.5 cm of rounding, with room for GEOS's arithmetic
_SD_SLACK_M = 0.01
_SD_UNKNOWN = -32768   # int16 sentinel: not computed yet (stored values are within +-32000 cm)


def _signed_cm(area, x: np.ndarray, y: np.ndarray, reach: float) -> np.ndarray:
    """Signed distance (cm, int16, < 0 inside) of points to `area`, points within `reach` of its boundary."""
    pts = np.column_stack([x, y])
    d = near_distances(area, pts, reach, compiled=True)   # to the nearest ring segment: inside or out
    d = np.where(shapely.contains_xy(area, x, y), -d, d)
    return np.clip(np.rint(100.0 * d), -32000, 32000).astype(np.int16)


@jit
def _decide(pts, cls, flat, x0, y0, h, nx, sd_cm, tol, out, missing):
    """_CellGrid.beyond for classified points; returns how many NEAR points' cells have no signed distance yet
    (their cell indices in missing[:n], those points left undecided) (a compiled loop; the exact query is its
    reference)."""
    n = 0
    for i in range(pts.shape[0]):
        c = cls[i]
        if c == 1:
            out[i] = 0
        elif c == 2:
            out[i] = 1
        else:
            out[i] = 2
            cell = flat[i]
            if cell >= 0:
                fx, fy = cell % nx, cell // nx
                if sd_cm[cell] == _SD_UNKNOWN:
                    missing[n] = cell
                    n += 1
                    continue
                e = np.hypot(pts[i, 0] - (x0 + (fx + 0.5) * h), pts[i, 1] - (y0 + (fy + 0.5) * h)) + _SD_SLACK_M
                sd = 0.01 * sd_cm[cell]
                if sd - e > tol:
                    out[i] = 1
                elif sd + e < tol:
                    out[i] = 0
    return n


@jit
def _lookup(pts, x0, y0, h, nx, ny, cls, out, flat):
    """Each point's cell class into out (P,) and its flat cell index into flat (NEAR and -1 off the grid);
    returns whether any cell is still unclassified (a compiled loop; this function is also its reference)."""
    unknown = False
    for i in range(pts.shape[0]):
        fx, fy = np.floor((pts[i, 0] - x0) / h), np.floor((pts[i, 1] - y0) / h)
        if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
            c = int(fy) * nx + int(fx)
            flat[i] = c
            out[i] = cls[c]
            unknown |= cls[c] == 0
        else:
            flat[i] = -1
            out[i] = 3
    return unknown


_GRIDS = IdentityCache(32)


def _cell_grid(area, tolerance: float) -> _CellGrid:
    return _GRIDS.get((area,), lambda: _CellGrid(area, tolerance), (round(float(tolerance), 6),))


def outside_distances(area, pts: np.ndarray, tolerance: float) -> np.ndarray:
    """(P,) distance outside `area` of points (P, 2): 0 inside; exact where it is near `tolerance`; points far
    outside get a value > tolerance (their exact distance is not needed). Points in cells known to be inside
    or far outside (`_CellGrid`) are answered without a geometric query; the others as
    `outside_distances_exact`, with the same values."""
    pts = np.asarray(pts, float)
    out = np.zeros(pts.shape[0])
    if pts.shape[0] == 0:
        return out
    cls = _cell_grid(area, tolerance).classify(pts)
    out[cls == _CellGrid.FAR] = np.inf
    rest = np.nonzero((cls != _CellGrid.INSIDE) & (cls != _CellGrid.FAR))[0]
    if rest.size:
        out[rest] = outside_distances_exact(area, pts[rest], tolerance)
    return out


def any_beyond(area, pts: np.ndarray, tolerance: float) -> np.ndarray:
    """pts (K, P, 2) -> (K,) bool: any of a row's points more than `tolerance` outside `area`, equal to
    `(outside_distances_exact(area, pts, tolerance) > tolerance).any(axis=1)`. The cell grid decides most
    points (`_CellGrid.beyond`); the rest are queried only in rows that no point has decided yet."""
    pts = np.asarray(pts, float)
    k = pts.shape[0]
    flat = pts.reshape(-1, 2)
    if flat.shape[0] == 0:
        return np.zeros(k, bool)
    dec = _cell_grid(area, tolerance).beyond(flat).reshape(k, -1)
    out = np.empty(k, np.bool_)
    if _rows_beyond(dec, out):   # some row has undecided points and none decided beyond
        ask = (dec == 2) & ~out[:, None]
        idx = np.nonzero(ask.reshape(-1))[0]
        hit = np.zeros(flat.shape[0], bool)
        hit[idx] = outside_distances_exact(area, flat[idx], tolerance) > tolerance
        out |= hit.reshape(k, -1).any(axis=1)
    return out


def outside_distances_exact(area, pts: np.ndarray, tolerance: float) -> np.ndarray:
    """outside_distances with a geometric query for every point (the reference)."""
    out = np.zeros(pts.shape[0])
    inside = shapely.contains_xy(area, pts[:, 0], pts[:, 1])
    if inside.all():
        return out
    o = np.nonzero(~inside)[0]
    in_band = shapely.contains_xy(_buffered(area, tolerance), pts[o, 0], pts[o, 1])
    out[o[~in_band]] = np.inf
    b = o[in_band]
    if b.size:
        # in the band: within tolerance + 1 cm (the buffer's chords lie inside the true offset curve)
        out[b] = near_distances(area, pts[b], tolerance + 0.05)
    return out


def drivable_area_rule(times: np.ndarray, corners: np.ndarray, area, tolerance: float = 0.3) -> list:
    """times: (T,); corners: (T, 4, 2) ego footprint corners; area: prepared shapely geometry.
    A corner farther than `tolerance` outside -> CRITICAL at the worst time (value = distance outside)."""
    if area is None or times.size == 0:
        return []
    pts = corners.reshape(-1, 2)
    if not any_beyond(area, pts[None], tolerance)[0]:      # the usual answer, mostly from the cell grid
        return []
    d = outside_distances(area, pts, tolerance)
    far = np.isinf(d)
    if far.any():                       # report the true worst distance (rare: only when violated)
        d[far] = shapely.distance(area, shapely.points(pts[far]))
    w = int(np.argmax(d))
    i = w // 4
    return [Violation(RULE, Level.CRITICAL, float(times[i]), -1, float(d[w]), float(tolerance),
                      f"corner_outside corner={w % 4}")]


_PREPARED_BOUNDARIES = IdentityCache(16)


def prepare_boundaries(boundaries: Sequence) -> tuple:
    """List of LaneBoundary -> (segments (Q, 2, 2), crossable (Q,) bool, boundary index (Q,)).
    Cached per list object (the pipeline passes the same list while the ego stays in the same map crop),
    and its length; do not mutate a list once passed."""
    if boundaries is None or isinstance(boundaries, tuple):
        return _prepare_boundaries(boundaries)
    return _PREPARED_BOUNDARIES.get((boundaries,), lambda: _prepare_boundaries(boundaries), (len(boundaries),))


def _prepare_boundaries(boundaries: Sequence) -> tuple:
    segs, flags, bid = [], [], []
    for j, b in enumerate(boundaries or []):
        p = np.asarray(b.points, float)
        if p.ndim != 2 or p.shape[0] < 2 or not np.isfinite(p).all():
            continue
        segs.append(np.stack([p[:-1], p[1:]], axis=1))
        flags.append(np.full(p.shape[0] - 1, bool(b.crossable)))
        bid.append(np.full(p.shape[0] - 1, j))
    if not segs:
        return np.zeros((0, 2, 2)), np.zeros(0, bool), np.zeros(0, int)
    return np.concatenate(segs), np.concatenate(flags), np.concatenate(bid)


@jit
def _rows_beyond(dec, out):
    """out (K,) = (dec == 1).any(axis=1) for dec (K, P) int8; returns ((dec == 2) & ~out[:, None]).any()."""
    ask = False
    for k in range(dec.shape[0]):
        beyond, unknown = False, False
        for p in range(dec.shape[1]):
            if dec[k, p] == 1:
                beyond = True
                break
            unknown |= dec[k, p] == 2
        out[k] = beyond
        ask |= unknown and not beyond
    return ask


@jit
def _segments_near(c, segments, pad, out):
    """out (Q,): a segment's bounding box overlaps the points' box (c (T, 2)) grown by `pad` — the numpy form
    `_segments_near_reference` in one compiled pass (min / max with numpy's nan propagation)."""
    lo0, lo1, hi0, hi1 = bounding_box(c)
    lo0, lo1, hi0, hi1 = lo0 - pad, lo1 - pad, hi0 + pad, hi1 + pad
    for q in range(segments.shape[0]):
        x0, y0, x1, y1 = segments[q, 0, 0], segments[q, 0, 1], segments[q, 1, 0], segments[q, 1, 1]
        xmax = x0 if x0 >= x1 or x0 != x0 else x1   # np.maximum / np.minimum, nan kept
        xmin = x0 if x0 <= x1 or x0 != x0 else x1
        ymax = y0 if y0 >= y1 or y0 != y0 else y1
        ymin = y0 if y0 <= y1 or y0 != y0 else y1
        out[q] = xmax >= lo0 and xmin <= hi0 and ymax >= lo1 and ymin <= hi1


def _segments_near_reference(c: np.ndarray, segments: np.ndarray, pad: float) -> np.ndarray:
    lo, hi = c.min(0) - pad, c.max(0) + pad
    x0, y0, x1, y1 = segments[:, 0, 0], segments[:, 0, 1], segments[:, 1, 0], segments[:, 1, 1]
    return (np.maximum(x0, x1) >= lo[0]) & (np.minimum(x0, x1) <= hi[0]) & \
        (np.maximum(y0, y1) >= lo[1]) & (np.minimum(y0, y1) <= hi[1])


_ALLOWED = {Maneuver.CHANGE_LANE_LEFT: (True, False), Maneuver.CHANGE_LANE_RIGHT: (False, True),
            Maneuver.TURN_LEFT: (True, True), Maneuver.TURN_RIGHT: (True, True)}


def lane_boundary_rule(times: np.ndarray, centers: np.ndarray, segments: np.ndarray, crossable: np.ndarray,
                       boundary_index: np.ndarray, maneuver: Maneuver = Maneuver.FOLLOW_LANE,
                       route_xy: np.ndarray | None = None) -> list:
    """times: (T,); centers: (T+1, 3) footprint centres, index 0 = now; segments (Q, 2, 2) from
    prepare_boundaries. The footprint centre crossing a road edge -> CRITICAL 'road_edge'; crossing a lane
    divider in a direction the maneuver did not announce -> HAZARD 'unannounced_crossing_left/right', unless
    the route's own centreline `route_xy` (P, 2) crosses that divider segment too: the route goes there (a merge,
    a junction's painted lines), and following the route is announced by the route."""
    if segments.shape[0] == 0 or times.size == 0:
        return []
    c = centers[:, :2]
    near = np.empty(segments.shape[0], np.bool_)
    _segments_near(np.ascontiguousarray(c, dtype=float), np.ascontiguousarray(segments, dtype=float), 1.0, near)
    keep = np.nonzero(near)[0]
    if keep.size == 0:
        return []
    sg = segments[keep]
    hit = path_crossings(np.ascontiguousarray(c), sg)                                       # (T, Q')
    if not hit.any():
        return []
    left_ok, right_ok = _ALLOWED.get(Maneuver.parse(maneuver), (False, False))
    out, seen = [], set()
    for k, q in zip(*np.nonzero(hit)):
        j = keep[q]
        b = sg[q, 1] - sg[q, 0]
        h = np.array([np.cos(centers[k + 1, 2]), np.sin(centers[k + 1, 2])])
        if b @ h < 0:
            b = -b
        d = c[k + 1] - c[k]
        left = (b[0] * d[1] - b[1] * d[0]) > 0
        key = (int(boundary_index[j]), left)
        if key in seen:
            continue
        seen.add(key)
        side = "left" if left else "right"
        if not crossable[j]:
            out.append(Violation(LANE_RULE, Level.CRITICAL, float(times[k]), -1, float(boundary_index[j]), -1.0,
                                 f"road_edge_{side}"))
        elif not (left_ok if left else right_ok) and not _route_crosses(route_xy, sg[q]):
            out.append(Violation(LANE_RULE, Level.HAZARD, float(times[k]), -1, float(boundary_index[j]), -1.0,
                                 f"unannounced_crossing_{side}"))
    return out


def _route_crosses(route_xy: np.ndarray | None, segment: np.ndarray) -> bool:
    """Whether the polyline route_xy (P, 2) crosses segment (2, 2) (checked only for the rare hit)."""
    if route_xy is None or len(route_xy) < 2:
        return False
    hit, _ = segment_crossings(route_xy[:-1], route_xy[1:], segment[None, 0], segment[None, 1])
    return bool(hit.any())
