"""Agents the ego starts inside of: found at import, dropped, and recorded.

CommonRoad planning problems (and, rarely, a mis-annotated log) can put the ego's initial box inside an
obstacle's. Every planner would then get an at-fault collision at iteration 0, whatever it does. Such an
agent is dropped, its whole track: shifting it would invent positions the log never had, and a box
that starts inside the ego tells nothing about how traffic would have moved around it. Each drop is
warned about and listed in `metadata['start_overlaps_dropped']` (source id, type, overlap area).
"""

from __future__ import annotations

import warnings

import numpy as np
import shapely

from ..frames import box_corners, rear_axle_to_center
from ..scenario import AgentTracks
from ..types import AgentType
from ..vehicle import VehicleParameters

MIN_OVERLAP_M2 = 1e-3  # boxes that only touch are not inside each other


def start_overlaps(ego_pose: np.ndarray, vehicle: VehicleParameters, agents: AgentTracks,
                   frame: int) -> list[tuple[int, float]]:
    """(agent index, overlap area m²) of the agents valid at `frame` whose box overlaps the ego's box
    (rear-axle pose `ego_pose (3,)`)."""
    idx = np.nonzero(agents.valid[frame])[0] if agents.valid.shape[1] else np.zeros(0, int)
    if not len(idx):
        return []
    ego = shapely.Polygon(box_corners(rear_axle_to_center(np.asarray(ego_pose, float)[:3], vehicle.rear_axle_to_center),
                                      vehicle.length, vehicle.width))
    corners = box_corners(agents.states[frame, idx, :3], agents.sizes[idx, 0], agents.sizes[idx, 1])
    boxes = shapely.polygons(corners)
    areas = shapely.area(shapely.intersection(boxes, ego))
    return [(int(i), float(a)) for i, a in zip(idx, areas) if a > MIN_OVERLAP_M2]


def drop_start_overlaps(agents: AgentTracks, source_ids: list, ego_pose: np.ndarray, vehicle: VehicleParameters,
                        frame: int, where: str) -> tuple[AgentTracks, list, list[dict]]:
    """Agents without those overlapping the ego at `frame`, their source ids likewise, and the record of
    what was dropped (see the module doc); one warning per dropped agent."""
    hits = start_overlaps(ego_pose, vehicle, agents, frame)
    if not hits:
        return agents, source_ids, []
    record = []
    for i, area in hits:
        kind = AgentType(int(agents.types[i])).name.lower()
        record.append({"agent": source_ids[i], "type": kind, "overlap_m2": round(area, 3)})
        warnings.warn(f"{where}: the ego starts inside {kind} {source_ids[i]} (overlap {area:.2f} m² at the "
                      "start frame); that agent is dropped", stacklevel=2)
    keep = np.setdiff1d(np.arange(len(agents.ids)), [i for i, _ in hits])
    kept = AgentTracks(ids=agents.ids[keep], types=agents.types[keep], sizes=agents.sizes[keep],
                       states=agents.states[:, keep], valid=agents.valid[:, keep])
    return kept, [source_ids[i] for i in keep], record
