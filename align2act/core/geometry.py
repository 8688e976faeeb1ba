"""Oriented boxes: corners, the rear-axle <-> box-centre shift, the ego footprint.

Poses are `(..., 3)` [x, y, heading] in any one planar frame (see `frames`); the ego's pose is at its rear
axle, its box centre `rear_axle_to_center` m ahead along the heading.
"""

from __future__ import annotations

import numpy as np

from .jit import jit


def box_corners(centers: np.ndarray, length: np.ndarray | float, width: np.ndarray | float) -> np.ndarray:
    """Corners `(..., 4, 2)` of oriented boxes with centre poses `(..., 3)`; length, width broadcastable to `(...)`.

    Order: front-left, rear-left, rear-right, front-right (counter-clockwise), as nuPlan's OrientedBox.
    """
    c = np.asarray(centers, dtype=np.float64)
    hl = 0.5 * np.asarray(length, dtype=np.float64)
    hw = 0.5 * np.asarray(width, dtype=np.float64)
    if c.size >= 3 * _COMPILED_FROM:
        flat = np.ascontiguousarray(c.reshape(-1, 3))
        if not hl.ndim and not hw.ndim:
            # one size for all (the ego's K candidates x T poses): one compiled pass
            out = np.empty((flat.shape[0], 4, 2))
            _corners(flat, float(hl), float(hw), out)
            return out.reshape(c.shape[:-1] + (4, 2))
        if np.broadcast_shapes(c.shape[:-1], hl.shape, hw.shape) == c.shape[:-1]:
            # a size per box (the agents' N x T predicted boxes)
            out = np.empty((flat.shape[0], 4, 2))
            _corners_sized(flat, np.ascontiguousarray(np.broadcast_to(hl, c.shape[:-1])).reshape(-1),
                           np.ascontiguousarray(np.broadcast_to(hw, c.shape[:-1])).reshape(-1), out)
            return out.reshape(c.shape[:-1] + (4, 2))
    cos, sin = np.cos(c[..., 2]), np.sin(c[..., 2])
    fx, fy = hl * cos, hl * sin       # half-length along heading
    lx, ly = -hw * sin, hw * cos      # half-width to the left
    x, y = c[..., 0], c[..., 1]
    shape = c.shape[:-1]
    if hl.ndim or hw.ndim:
        shape = np.broadcast_shapes(shape, hl.shape, hw.shape)
    # written into one array (not stacked): this runs for every shield proposal
    out = np.empty(shape + (4, 2))
    out[..., 0, 0], out[..., 0, 1] = x + fx + lx, y + fy + ly
    out[..., 1, 0], out[..., 1, 1] = x - fx + lx, y - fy + ly
    out[..., 2, 0], out[..., 2, 1] = x - fx - lx, y - fy - ly
    out[..., 3, 0], out[..., 3, 1] = x + fx - lx, y + fy - ly
    return out


_COMPILED_FROM = 64  # boxes; below, numpy's few calls cost less than entering the compiled loop


@jit
def box_corners_into(x, y, cos, sin, hl, hw, out):
    """The corners of one box (centre x, y; heading's cosine and sine; half length and width) into out (4, 2),
    box_corners' order and arithmetic (compiled code's one box corner formula)."""
    fx, fy, lx, ly = hl * cos, hl * sin, -hw * sin, hw * cos
    out[0, 0], out[0, 1] = x + fx + lx, y + fy + ly
    out[1, 0], out[1, 1] = x - fx + lx, y - fy + ly
    out[2, 0], out[2, 1] = x - fx - lx, y - fy - ly
    out[3, 0], out[3, 1] = x + fx - lx, y + fy - ly


@jit
def _corners(c, hl, hw, out):
    """box_corners of boxes c (M, 3) of one size, into out (M, 4, 2) (a compiled loop; also its reference)."""
    for i in range(c.shape[0]):
        box_corners_into(c[i, 0], c[i, 1], np.cos(c[i, 2]), np.sin(c[i, 2]), hl, hw, out[i])


@jit
def _corners_sized(c, hl, hw, out):
    """box_corners of boxes c (M, 3) with half sizes hl, hw (M,), into out (M, 4, 2) (_corners' arithmetic)."""
    for i in range(c.shape[0]):
        box_corners_into(c[i, 0], c[i, 1], np.cos(c[i, 2]), np.sin(c[i, 2]), hl[i], hw[i], out[i])


def ego_footprints(poses: np.ndarray, offset: float, length: float, width: float):
    """For rear-axle poses `(K, T, 3)` of one vehicle: box centres `(K, T, 3)` (`rear_axle_to_center`), corners
    `(K, T, 4, 2)` (`box_corners`) and the headings' cosine and sine `(K, T)`, in one compiled pass (the
    scorer's per-call geometry: each numpy step of it costs more than its arithmetic)."""
    p = np.ascontiguousarray(poses, dtype=np.float64)
    k, t = p.shape[:2]
    centers, corners = np.empty((k, t, 3)), np.empty((k, t, 4, 2))
    cos, sin = np.empty((k, t)), np.empty((k, t))
    _footprints(p, float(offset), 0.5 * float(length), 0.5 * float(width), centers, corners, cos, sin)
    return centers, corners, cos, sin


@jit
def _footprints(p, offset, hl, hw, centers, corners, cos_out, sin_out):
    """ego_footprints into its outputs, with rear_axle_to_center's and _corners' arithmetic (a compiled loop;
    those two are its reference)."""
    for k in range(p.shape[0]):
        for t in range(p.shape[1]):
            h = p[k, t, 2]
            cos, sin = np.cos(h), np.sin(h)
            x, y = p[k, t, 0] + offset * cos, p[k, t, 1] + offset * sin
            centers[k, t, 0], centers[k, t, 1], centers[k, t, 2] = x, y, h
            cos_out[k, t], sin_out[k, t] = cos, sin
            box_corners_into(x, y, cos, sin, hl, hw, corners[k, t])


def box_footprints(centers: np.ndarray, lengths: np.ndarray, widths: np.ndarray):
    """For box centre poses `(N, T, 3)` of N agents with sizes `(N,)`: corners `(N, T, 4, 2)` (`box_corners`) and
    the headings' cosine and sine `(N, T)`, in one compiled pass (the scorer's agent boxes at each call's
    times: the cosine and sine are the corners' own, not computed a second time)."""
    c = np.ascontiguousarray(centers, dtype=np.float64)
    n, t = c.shape[:2]
    corners, cos, sin = np.empty((n, t, 4, 2)), np.empty((n, t)), np.empty((n, t))
    hl = 0.5 * np.ascontiguousarray(lengths, dtype=np.float64).reshape(-1)
    hw = 0.5 * np.ascontiguousarray(widths, dtype=np.float64).reshape(-1)
    _box_footprints(c, hl, hw, corners, cos, sin)
    return corners, cos, sin


@jit
def _box_footprints(c, hl, hw, corners, cos_out, sin_out):
    """box_footprints into its outputs, with _corners_sized's arithmetic (a compiled loop; box_corners and
    np.cos / np.sin are its reference)."""
    for n in range(c.shape[0]):
        for t in range(c.shape[1]):
            cos, sin = np.cos(c[n, t, 2]), np.sin(c[n, t, 2])
            cos_out[n, t], sin_out[n, t] = cos, sin
            box_corners_into(c[n, t, 0], c[n, t, 1], cos, sin, hl[n], hw[n], corners[n, t])


@jit
def bounding_box(xy):
    """(x min, y min, x max, y max) of points (P >= 1, 2), as numpy's min / max give them (a nan in a column
    makes its bounds nan), for compiled callers."""
    lo0, lo1, hi0, hi1 = xy[0, 0], xy[0, 1], xy[0, 0], xy[0, 1]
    for i in range(xy.shape[0]):
        x, y = xy[i, 0], xy[i, 1]
        lo0 = x if x != x or x < lo0 else lo0
        hi0 = x if x != x or x > hi0 else hi0
        lo1 = y if y != y or y < lo1 else lo1
        hi1 = y if y != y or y > hi1 else hi1
    return lo0, lo1, hi0, hi1


def rear_axle_to_center(poses: np.ndarray, offset: float) -> np.ndarray:
    """Move rear-axle poses `(..., 3)` forward along heading by `offset` m to the box centre."""
    poses = np.asarray(poses, dtype=np.float64)
    out = poses.copy()
    out[..., 0] += offset * np.cos(poses[..., 2])
    out[..., 1] += offset * np.sin(poses[..., 2])
    return out


def center_to_rear_axle(poses: np.ndarray, offset: float) -> np.ndarray:
    """Inverse of `rear_axle_to_center`."""
    return rear_axle_to_center(poses, -offset)


def ego_corners(poses: np.ndarray, vehicle, inflate: float = 0.0) -> np.ndarray:
    """Footprint corners `(..., 4, 2)` (order as `box_corners`) of rear-axle poses `(..., >=3)`.

    vehicle: anything with `length`, `width` and `rear_axle_to_center` (a `VehicleParameters`, the shield's
    `EgoSpec`); inflate: m added on every side.
    """
    centers = rear_axle_to_center(np.asarray(poses, dtype=np.float64)[..., :3], vehicle.rear_axle_to_center)
    return box_corners(centers, vehicle.length + 2 * inflate, vehicle.width + 2 * inflate)
