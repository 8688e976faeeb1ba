"""A lane blocked by something that will not move, and the parallel lanes the ego could pass it in.

The rule (documented in `ProposalConfig.pass_blocked`): an agent blocks the ego's lane when, at the current
step, it
- stands still over the whole prediction (predicted displacement below `blocker_max_motion`),
- overlaps the ego's corridor on the route centreline (the ego's half width plus `corridor_margin`),
- lies ahead: its far edge not yet behind the ego's rear bumper plus `blocker_clearance` (the ego keeps
  passing until it is clear of it), the nearest blocker's near edge within `blocker_lookahead` m of the rear
  axle, and the others at most CHAIN_M beyond that (a warning triangle, then the car behind it: one blockage),
- and gives a reason to believe it will stay: a static object (a cone, a warning triangle), or a vehicle
  skewed against the lane (more than `blocker_skew` rad) or standing off the lane's centre (more than
  `blocker_offcentre` m) — a stalled or double-parked car. A car queued in its lane, aligned and centred,
  is not a blockage: it waits for a light or for traffic, and so does the ego.
Pedestrians and cyclists are never blockers (they move on; the ego waits for them). What stands still along
the blocked stretch (from STRETCH_M before the first blocker to STRETCH_M beyond the last), in the lane or
beside it — the rest of a row of cones, a car parked beside the stalled one — is passed with it
(`Blockage.passable_ids`: the shield passes those at any heading, with a lateral gap that holds)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from align2act.core.jit import jit

from .geometry import interpolate_polyline, project_to_polyline, wrap_angle

CHAIN_M = 40.0  # m beyond the lookahead that blockers still belong to the blockage the nearest one starts
STRETCH_M = 5.0  # m before and after the blockers over which what stands still is passed with them


@dataclass(frozen=True)
class Blockage:
    """The blockers (agent ids) and, along the route centreline from the ego's rear axle, the near edge of the
    first and the far edge of the last (m)."""

    agent_ids: tuple[int, ...]
    s_near: float
    s_far: float
    passable_ids: tuple[int, ...] = ()  # the blockers and what stands beside them along the stretch
    lat_left: float = 0.0  # m from the route centreline (+ left) to the blockers' leftmost edge...
    lat_right: float = 0.0  # ... and to their rightmost


def standing_still(prep, max_motion: float) -> np.ndarray:
    """(N,) bool: agents valid now whose predicted box centre never moves `max_motion` m from where it is
    (once per step and threshold: the blockage and the occluders both ask)."""
    def make() -> np.ndarray:
        boxes, valid = prep.agent_boxes, prep.agent_valid
        out = np.zeros(boxes.shape[0], np.bool_)
        if boxes.shape[0] and boxes.shape[1]:
            _standing_still(np.ascontiguousarray(boxes, dtype=np.float64),
                            np.ascontiguousarray(valid, dtype=np.bool_), float(max_motion), out)
        out.flags.writeable = False
        return out

    return prep.memo(("standing_still", float(max_motion)), make)


@jit
def _standing_still(boxes, valid, max_motion, out):
    """standing_still per agent: valid now, and the largest displacement over its valid samples (nan kept, as
    numpy's max) under max_motion (a compiled loop; `_standing_still_reference` is its numpy form)."""
    for n in range(boxes.shape[0]):
        moved = 0.0
        for h in range(boxes.shape[1]):
            d = np.hypot(boxes[n, h, 0] - boxes[n, 0, 0], boxes[n, h, 1] - boxes[n, 0, 1]) if valid[n, h] else 0.0
            if d != d or d > moved:
                moved = d if moved == moved else moved
        out[n] = valid[n, 0] and moved < max_motion


def _standing_still_reference(boxes: np.ndarray, valid: np.ndarray, max_motion: float) -> np.ndarray:
    moved = np.where(valid, np.hypot(boxes[..., 0] - boxes[:, :1, 0], boxes[..., 1] - boxes[:, :1, 1]), 0.0)
    return valid[:, 0] & (moved.max(axis=1) < max_motion)


@dataclass(frozen=True)
class OnRoute:
    """Agents now in the route centreline's frame: s (n,) arc length from the ego's projection, lat (n,) signed
    offset (+ left), dh (n,) heading against the route, ext_s / ext_lat (n,) half extents along / across it."""

    s: np.ndarray
    lat: np.ndarray
    dh: np.ndarray
    ext_s: np.ndarray
    ext_lat: np.ndarray


def on_route(prep, idx: np.ndarray) -> OnRoute:
    """The agents `idx` at t = 0 on the route of `prep` (a PreparedScene with a route)."""
    now = prep.agent_boxes[idx, 0]
    s, lat, _ = project_to_polyline(now[:, :2], prep.route_xy, prep.route_s)
    dh = wrap_angle(now[:, 2] - interpolate_polyline(prep.route_xy, prep.route_s, s)[1])
    hl, hw = 0.5 * prep.agent_sizes[idx, 0], 0.5 * prep.agent_sizes[idx, 1]
    c, sn = np.abs(np.cos(dh)), np.abs(np.sin(dh))
    return OnRoute(s - prep.ego_route_s, lat, dh, hl * c + hw * sn, hl * sn + hw * c)


def find_blockage(prep, cfg) -> Blockage | None:
    """The blockage of the ego's lane at this step (see the module docstring), or None. `prep`: a
    PreparedScene with a route; `cfg`: a ShieldConfig."""
    pc = cfg.proposals
    if prep.route_xy is None or prep.agent_ids.size == 0:
        return None
    if prep.agent_boxes.shape[1] == 0:
        return None
    # the scene's type masks (a comparison of an array with an IntEnum member takes numpy's slow path)
    still = standing_still(prep, pc.blocker_max_motion) & ~prep.agent_vru
    idx = np.nonzero(still)[0]
    if idx.size == 0:
        return None
    r = on_route(prep, idx)
    s, lat, dh, ext_s, ext_lat = r.s, r.lat, r.dh, r.ext_s, r.ext_lat
    half_w = 0.5 * prep.ego.width + pc.corridor_margin
    in_corridor = np.abs(lat) - ext_lat < half_w
    rear = prep.ego.rear_axle_to_center - 0.5 * prep.ego.length  # rear bumper, from the rear axle (< 0)
    ahead = (s - ext_s < pc.blocker_lookahead + CHAIN_M) & (s + ext_s > rear - pc.blocker_clearance)
    # folded onto [0, pi/2]: a car standing reversed in its lane is as aligned as one facing forward
    skew = np.minimum(np.abs(dh), np.pi - np.abs(dh))
    stays = prep.agent_static[idx] | (skew > pc.blocker_skew) | (np.abs(lat) > pc.blocker_offcentre)
    hit = in_corridor & ahead & stays
    if not hit.any():
        return None
    near, far = s[hit] - ext_s[hit], s[hit] + ext_s[hit]
    if near.min() >= pc.blocker_lookahead:
        return None
    lo, hi = near.min() - STRETCH_M, far.max() + STRETCH_M
    along = (s + ext_s > lo) & (s - ext_s < hi)
    return Blockage(tuple(int(i) for i in prep.agent_ids[idx[hit]]), float(near.min()), float(far.max()),
                    tuple(int(i) for i in prep.agent_ids[idx[hit | along]]),
                    float((lat[hit] + ext_lat[hit]).max()), float((lat[hit] - ext_lat[hit]).min()))


def straddle_offsets(blockage: Blockage, lane_edges: tuple[float, float], half_width: float, margin: float,
                     gap: float, min_gap: float, lat0: float = 0.0) -> list[float]:
    """Offsets from the route centreline (+ left) at which the ego passes `blockage` inside its own lane: its
    footprint `gap` m beside the blockers' edge, its centre at least `margin` m inside the lane's edge
    (`lane_edges`: left > 0 > right). A side is left out where the gap that remains is under `min_gap`. An ego
    already further out than that (`lat0`, its offset now; a tracker overshoots) stays there, up to half the
    margin from the edge: turning back towards the blocker while beside it swings the front corner in."""
    left_edge, right_edge = lane_edges
    out = []
    want = blockage.lat_left + gap + half_width  # pass on the left
    off = min(want, left_edge - margin)
    if off > 0 and off - half_width - blockage.lat_left >= min_gap:
        out.append(float(max(off, min(lat0, left_edge - 0.5 * margin))))
    want = blockage.lat_right - gap - half_width  # ... on the right
    off = max(want, right_edge + margin)
    if off < 0 and blockage.lat_right - (off + half_width) >= min_gap:
        out.append(float(min(off, max(lat0, right_edge + 0.5 * margin))))
    return out
