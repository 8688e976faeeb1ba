"""Occluders: a long vehicle standing beside the ego's path (a parked van or bus) hides whoever may step out
in front of it, so its front end is passed slowly (ProposalConfig.occluder_caution).

An occluder, at the current step: a vehicle at least `occluder_min_length` long, standing still over the whole
prediction, beside the ego's corridor on the route centreline (a lateral gap of 0 .. `occluder_lateral` m: in
the corridor it is a lead or a blockage instead), its front end ahead of the ego's rear axle. The cap along
the route (s from the ego's projection): `occluder_speed` at the front bumper's arrival at the occluder's
front end, approached at `vru_caution_decel` (v^2 = v_o^2 + 2 a d), held until the rear axle is PAST_M
beyond that front end. `occlusion_rule` flags a trajectory faster than the cap."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..blockage import on_route, standing_still
from ..types import AgentType, Level, Violation

_VEHICLE = int(AgentType.VEHICLE)   # a plain int: an array compared with an IntEnum member takes numpy's slow path

RULE = "occlusion"
PAST_M = 3.0  # m the rear axle goes beyond the occluder's front end before the cap ends
TOLERANCE = 0.5  # m/s above the cap that the rule lets pass (a tracker's overshoot)


@dataclass(frozen=True)
class OccluderCaps:
    """agent_ids (O,) of the occluders; front_s (O,) their front ends along the route from the ego's rear axle;
    `cap(s)` the speed cap at route arc lengths s (inf where none)."""

    agent_ids: tuple[int, ...]
    front_s: np.ndarray
    speed: float
    decel: float
    front_offset: float

    def cap(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, float)
        room = self.front_s - s[..., None] - self.front_offset  # front bumper to each occluder's front end
        cap = np.sqrt(self.speed ** 2 + 2.0 * self.decel * np.maximum(room, 0.0))
        return np.where(s[..., None] < self.front_s + PAST_M, cap, np.inf).min(axis=-1)


def find_occluders(prep, cfg) -> OccluderCaps | None:
    """The occluders of this step (see the module docstring), or None. `prep`: a PreparedScene with a route."""
    pc = cfg.proposals
    if prep.route_xy is None or prep.agent_ids.size == 0 or prep.agent_boxes.shape[1] == 0:
        return None
    cand = standing_still(prep, pc.blocker_max_motion) & (prep.agent_types == _VEHICLE) & \
        (prep.agent_sizes[:, 0] >= pc.occluder_min_length)
    idx = np.nonzero(cand)[0]
    if idx.size == 0:
        return None
    r = on_route(prep, idx)
    edge = np.abs(r.lat) - r.ext_lat - (0.5 * prep.ego.width + pc.corridor_margin)
    front = r.s + r.ext_s
    hit = (edge >= 0.0) & (edge < pc.occluder_lateral) & (front > 0.0)
    if not hit.any():
        return None
    return OccluderCaps(tuple(int(i) for i in prep.agent_ids[idx[hit]]), front[hit], pc.occluder_speed,
                        pc.vru_caution_decel, prep.ego.front_offset)


def occlusion_rule(times: np.ndarray, speeds: np.ndarray, route_s: np.ndarray, caps: OccluderCaps,
                   tolerance: float = TOLERANCE) -> list:
    """times (T,), speeds (T,) m/s and route_s (T,) (arc length of each pose along the route from the ego's
    projection): CRITICAL at the first time the speed is over the occluders' cap by more than `tolerance`."""
    cap = caps.cap(route_s)
    over = np.nonzero(speeds > cap + tolerance)[0]
    if over.size == 0:
        return []
    k = int(over[0])
    return [Violation(RULE, Level.CRITICAL, float(times[k]), int(caps.agent_ids[0]), float(speeds[k]),
                      float(cap[k]), "over_occluder_cap m/s")]
