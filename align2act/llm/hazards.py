"""Which agents come near a given ego path: the shield's footprint-to-footprint distance against the agents'
predicted boxes in the Scene (`shield.geometry.box_distance`), so "the chain says hazard" and "the shield sees
hazard" are the same test. Used by the labels (on the expert's future), the prompt's stated facts (on the nominal
drive along the route) and the chain's verification (on both). `footprint_distances` is the one place that
geometry is called; switch it if the shield grows a dedicated collision function.
"""

from __future__ import annotations

import numpy as np

from shield.geometry import box_distance

from ..frames import poses_to_frame, rear_axle_to_center
from ..scene import Scene
from ..vehicle import VehicleParameters
from .chain import MAX_HAZARDS, POSE_TIMES, Hazard

HAZARD_M = 3.0  # an agent within this of the ego's footprint is a hazard (the paper's 3 m) ...
CRITICAL_M = 1.5  # ... and critical within this


def footprint_distances(ego_poses: np.ndarray, vehicle: VehicleParameters, agent_centres: np.ndarray,
                        agent_sizes: np.ndarray) -> np.ndarray:
    """Footprint-to-footprint distance `(N, T)` (0 = overlap) between the ego at rear-axle poses `(T, 3)`
    and agents with box centres `(N, T, 3)` and sizes `(N, 2)` [length, width], all in one frame."""
    n, t = agent_centres.shape[:2]
    ego_c = rear_axle_to_center(ego_poses, vehicle.rear_axle_to_center)
    ca = np.broadcast_to(ego_c[None], (n, t, 3)).reshape(-1, 3)
    cb = agent_centres.reshape(-1, 3)
    lb = np.broadcast_to(agent_sizes[:, None, 0], (n, t)).reshape(-1)
    wb = np.broadcast_to(agent_sizes[:, None, 1], (n, t)).reshape(-1)
    return box_distance(ca, vehicle.length, vehicle.width, cb, lb, wb).reshape(n, t)


def _side(ego_pose: np.ndarray, point: np.ndarray) -> str:
    local = poses_to_frame(np.array([point[0], point[1], 0.0]), ego_pose)
    ang = np.arctan2(local[1], local[0])
    if abs(ang) <= np.pi / 4:
        return "front"
    if abs(ang) >= 3 * np.pi / 4:
        return "rear"
    return "left" if ang > 0 else "right"


def hazards_for(scene: Scene, prompt_agent_ids: np.ndarray, ego_poses_ego: np.ndarray, hazard_m: float = HAZARD_M,
                critical_m: float = CRITICAL_M) -> tuple[Hazard, ...]:
    """Agents (by prompt index) within `hazard_m` of the ego footprint along `ego_poses_ego (16, 3)`, nearest
    first, at most MAX_HAZARDS."""
    ag = scene.agents
    if len(prompt_agent_ids) == 0 or ag.predictions is None:
        return ()
    pos = {int(i): k for k, i in enumerate(ag.ids)}
    rows = np.array([pos[int(i)] for i in prompt_agent_ids])
    pt = ag.prediction_times
    cols = np.array([int(np.argmin(np.abs(pt - t))) for t in POSE_TIMES])
    preds = ag.predictions[rows][:, cols]  # (K, 16, 3) global
    valid = ag.prediction_valid[rows][:, cols]
    local = poses_to_frame(preds, scene.ego_pose)
    d = footprint_distances(ego_poses_ego, scene.vehicle, np.where(valid[..., None], local, 1e6), ag.sizes[rows])
    d = np.where(valid, d, np.inf)
    out = []
    for k in range(len(rows)):
        j = int(np.argmin(d[k]))
        dist = float(d[k, j])
        if dist >= hazard_m:
            continue
        level = "collision" if dist <= 0.0 else ("critical" if dist < critical_m else "hazard")
        out.append((dist, Hazard(k, _side(ego_poses_ego[j], local[k, j]), dist, float(POSE_TIMES[j]), level)))
    out.sort(key=lambda x: (x[0], x[1].index))
    return tuple(h for _, h in out[:MAX_HAZARDS])
