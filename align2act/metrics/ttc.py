"""time_to_collision_within_bound: nuPlan's constant-velocity TTC, >= 0.95 s at every step.

At each step, nuPlan's rules:
- TTC is 0 at a step with an at-fault collision; inf (no constraint) when the ego is stopped
  (speed <= 5e-3 m/s) or no agent is relevant;
- agents considered: not yet collided with (a collided track is dropped from its collision step on), and
  ahead of the ego (centre within 30° of the ego heading, seen from the rear axle) — or, when the ego is
  between lanes or in an intersection, anything not behind (not beyond 150°);
- relevant: the ego box and the agent box, each stretched along its heading to cover the motion over the
  horizon, overlap;
- projection: ego centre along the ego heading at the ego speed, agent centre along its box heading at its
  speed (0 for static objects), at t = dt, 2·dt, ... < horizon; TTC = the first t where the boxes meet.
Within bound when every step's TTC is strictly above the least TTC.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..types import AgentType
from ..vehicle import PACIFICA, VehicleParameters
from .collisions import CollisionResult
from .geometry import agent_speeds, ego_centers, ego_speeds, rect_overlap, relative_angle

TIME_STEP_S = 0.1
HORIZON_S = 3.0
LEAST_MIN_TTC_S = 0.95
EGO_STOPPED_SPEED = 5e-3
AHEAD_ANGLE_DEG = 30.0
BEHIND_ANGLE_DEG = 150.0


@dataclass
class TTCResult:
    """score 1/0; ttc (S,) s (inf where unconstrained); min_ttc."""

    score: float
    min_ttc: float
    ttc: np.ndarray = field(repr=False)


def _stretch(poses: np.ndarray, length: np.ndarray, step_xy: np.ndarray, steps: float) -> tuple[np.ndarray, np.ndarray]:
    """Boxes stretched over their motion: the centre moved half way, the length grown by the distance travelled."""
    center = poses.copy()
    center[..., :2] = poses[..., :2] + 0.5 * steps * step_xy
    return center, length + np.hypot(step_xy[..., 0], step_xy[..., 1]) * steps


def time_to_collision(times: np.ndarray, ego_states: np.ndarray, agent_ids: np.ndarray, agent_types: np.ndarray,
                      agent_sizes: np.ndarray, agent_states: np.ndarray, agent_valid: np.ndarray,
                      ego_in_lane: np.ndarray, ego_in_intersection: np.ndarray,
                      collisions: CollisionResult | None = None, vehicle: VehicleParameters = PACIFICA,
                      time_step: float = TIME_STEP_S, horizon: float = HORIZON_S,
                      least_min_ttc: float = LEAST_MIN_TTC_S) -> TTCResult:
    """TTC over a history (arrays as in collisions.find_collisions; ego_in_intersection (S,) bool).

    `collisions` (from find_collisions on the same history) gives the at-fault steps and collided tracks.
    All steps, agents and projection times are handled at once: (S, N) masks, (S, T, N) projections."""
    s, n = agent_valid.shape
    ttc = np.full(s, np.inf)
    collided_from = np.full(n, s, dtype=np.int64)
    at_fault = np.zeros(s, dtype=bool)
    if collisions:
        column = {int(i): j for j, i in enumerate(agent_ids)}
        for e in collisions.events:
            j = column.get(e.agent_id)
            if j is not None:
                collided_from[j] = min(collided_from[j], e.iteration)
        at_fault[collisions.at_fault_iterations] = True
    if n and s:
        e_speed = ego_speeds(ego_states)
        e_pose = ego_centers(ego_states, vehicle)  # (S, 3)
        angle = relative_angle(ego_states[:, None, :3], agent_states[..., :2])  # (S, N)
        lateral_too = (~np.asarray(ego_in_lane, bool)) | np.asarray(ego_in_intersection, bool)
        keep = agent_valid & (collided_from[None, :] > np.arange(s)[:, None]) & (
            (angle < np.deg2rad(AHEAD_ANGLE_DEG))
            | (lateral_too[:, None] & ~(angle > np.deg2rad(BEHIND_ANGLE_DEG))))
        keep &= (e_speed > EGO_STOPPED_SPEED)[:, None]
        is_object = np.asarray(agent_types) == int(AgentType.STATIC_OBJECT)
        a_speed = np.where(is_object[None, :], 0.0, agent_speeds(agent_states))
        a_pose = np.where(agent_valid[..., None], agent_states[..., :3], 0.0)
        a_step = np.stack([np.cos(a_pose[..., 2]), np.sin(a_pose[..., 2])], axis=-1) * (a_speed * time_step)[..., None]
        e_step = np.stack([np.cos(e_pose[:, 2]), np.sin(e_pose[:, 2])], axis=-1) * (e_speed * time_step)[:, None]
        length, width = agent_sizes[:, 0], agent_sizes[:, 1]
        steps = horizon / time_step
        e_long, e_len = _stretch(e_pose, np.full(s, vehicle.length), e_step, steps)
        a_long, a_len = _stretch(a_pose, np.broadcast_to(length, (s, n)), a_step, steps)
        relevant = keep & rect_overlap(e_long[:, None], e_len[:, None], vehicle.width, a_long, a_len, width[None])
        offsets = np.arange(time_step, horizon, time_step)  # nuPlan's grid, e.g. 0.1 .. 2.9 for 3 s
        rows = np.nonzero(relevant.any(axis=1))[0]
        if len(rows) and len(offsets):
            m = np.arange(1, len(offsets) + 1, dtype=np.float64)[None, :, None]  # (1, T, 1)
            ep = np.repeat(e_pose[rows, None, None, :], len(offsets), axis=1)  # (R, T, 1, 3)
            ep[..., :2] = ep[..., :2] + m[..., None] * e_step[rows, None, None, :]
            ap = np.repeat(a_pose[rows, None], len(offsets), axis=1)  # (R, T, N, 3)
            ap[..., :2] = ap[..., :2] + m[..., None] * a_step[rows, None]
            meet = rect_overlap(ep, vehicle.length, vehicle.width, ap, length, width) & relevant[rows, None, :]
            hit = meet.any(axis=2)  # (R, T)
            found = hit.any(axis=1)
            ttc[rows[found]] = offsets[np.argmax(hit[found], axis=1)]
    ttc[at_fault] = 0.0
    return TTCResult(float(np.all(ttc > least_min_ttc)), float(np.min(ttc)) if s else float("inf"), ttc)


def time_to_collision_within_bound(history, scenario, context=None, collisions: CollisionResult | None = None,
                                   **params) -> TTCResult:
    """TTC metric of a SimulationHistory; computes the lane context and the collisions when absent."""
    from .collisions import find_collisions
    from .lanes import ego_lane_context

    context = context or ego_lane_context(scenario.map, history.ego_states, scenario.vehicle)
    if collisions is None:
        collisions = find_collisions(history.times, history.ego_states, history.agent_ids, history.agent_types,
                                     history.agent_sizes, history.agent_states, history.agent_valid,
                                     context.in_lane, scenario.vehicle)
    return time_to_collision(history.times, history.ego_states, history.agent_ids, history.agent_types,
                             history.agent_sizes, history.agent_states, history.agent_valid, context.in_lane,
                             context.in_intersection, collisions, scenario.vehicle, **params)
