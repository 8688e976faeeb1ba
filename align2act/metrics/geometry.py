"""Vectorised geometry shared by the metrics: ego/agent boxes, convex overlap (SAT)."""

from __future__ import annotations

import numpy as np

from ..core.geometry import box_corners, ego_corners, rear_axle_to_center  # noqa: F401 (ego_corners: for the metrics)
from ..types import AgentIndex, EgoIndex
from ..vehicle import VehicleParameters


def ego_speeds(ego_states: np.ndarray) -> np.ndarray:
    """Speed `(S,)` at the rear axle: |(vx, vy)| as nuPlan's DynamicCarState.speed."""
    return np.hypot(ego_states[:, EgoIndex.VELOCITY_X], ego_states[:, EgoIndex.VELOCITY_Y])


def ego_centers(ego_states: np.ndarray, vehicle: VehicleParameters) -> np.ndarray:
    """Box-centre poses `(S, 3)` of rear-axle ego states `(S, 11)`."""
    return rear_axle_to_center(ego_states[:, :3], vehicle.rear_axle_to_center)


def agent_corners(poses: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Corners `(..., 4, 2)` of agent boxes with centre poses `(..., >=3)` and sizes `(..., 2)` [length, width]."""
    return box_corners(poses[..., :3], sizes[..., 0], sizes[..., 1])


def agent_speeds(agent_states: np.ndarray) -> np.ndarray:
    """Speed `(...)` of agent states `(..., 5)` (global velocity)."""
    return np.hypot(agent_states[..., AgentIndex.VELOCITY_X], agent_states[..., AgentIndex.VELOCITY_Y])


def _edge_normals(poly: np.ndarray) -> np.ndarray:
    edges = np.roll(poly, -1, axis=-2) - poly
    return np.stack([-edges[..., 1], edges[..., 0]], axis=-1)


def convex_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether convex polygons `a (..., K, 2)` and `b (..., M, 2)` intersect (touching counts, as shapely's
    `intersects`). Separating-axis test over the edge normals of both; broadcasts over the leading axes.
    A 2-vertex "polygon" is a segment."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    shape = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    a = np.broadcast_to(a, shape + a.shape[-2:])
    b = np.broadcast_to(b, shape + b.shape[-2:])
    axes = np.concatenate([_edge_normals(a), _edge_normals(b)], axis=-2)  # (..., K+M, 2)
    pa = np.einsum("...ad,...kd->...ak", axes, a)
    pb = np.einsum("...ad,...kd->...ak", axes, b)
    # Scale-aware tolerance so exactly touching boxes count as intersecting despite round-off.
    scale = np.maximum(np.abs(pa).max(axis=-1), np.abs(pb).max(axis=-1))
    tol = 1e-9 * np.maximum(scale, 1.0)
    separated = (pa.max(axis=-1) < pb.min(axis=-1) - tol) | (pb.max(axis=-1) < pa.min(axis=-1) - tol)
    return ~np.any(separated, axis=-1)


def rect_overlap(pose_a: np.ndarray, length_a, width_a, pose_b: np.ndarray, length_b, width_b) -> np.ndarray:
    """Whether oriented rectangles intersect (touching counts), broadcasting over leading axes.

    Centre poses `(..., 3)`, lengths and widths `(...)`. Separating-axis test on the two axes of each box,
    in closed form (no corners): along a unit axis u a box reaches l/2·|cos| + w/2·|sin| of its angle to u."""
    d = pose_b[..., :2] - pose_a[..., :2]
    ha, hb = pose_a[..., 2], pose_b[..., 2]
    la, wa, lb, wb = (np.asarray(v, dtype=np.float64) / 2.0 for v in (length_a, width_a, length_b, width_b))
    dh = hb - ha
    c, s = np.abs(np.cos(dh)), np.abs(np.sin(dh))
    tol = 1e-9
    overlap = np.ones(np.broadcast_shapes(d.shape[:-1], dh.shape, la.shape, lb.shape), dtype=bool)
    for heading, ra, rb in ((ha, la, lb * c + wb * s), (ha + np.pi / 2, wa, lb * s + wb * c),
                            (hb, la * c + wa * s, lb), (hb + np.pi / 2, la * s + wa * c, wb)):
        dist = np.abs(np.cos(heading) * d[..., 0] + np.sin(heading) * d[..., 1])
        overlap &= dist <= ra + rb + tol
    return overlap


def relative_angle(ref_poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, pi]) between each reference heading `(..., 3)` and the direction to `points (..., 2)`
    (nuPlan's get_agent_relative_angle)."""
    d = points[..., :2] - ref_poses[..., :2]
    norm = np.linalg.norm(d, axis=-1)
    along = np.cos(ref_poses[..., 2]) * d[..., 0] + np.sin(ref_poses[..., 2]) * d[..., 1]
    cos = along / np.where(norm > 0, norm, 1.0)
    return np.arccos(np.clip(np.where(norm > 0, cos, 1.0), -1.0, 1.0))
