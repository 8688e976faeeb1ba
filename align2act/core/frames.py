"""The one coordinate convention of the project, written once.

Ego frame: origin at the ego's **rear axle**, x forward, y left, heading counter-clockwise from +x,
radians wrapped to (-pi, pi]. Global (map) frame: any right-handed planar frame, same units.
A pose is `[x, y, heading]`; arrays of poses are `(..., 3)`. Boxes and the rear-axle shift: `geometry`.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap radians to (-pi, pi]; a float (or numpy float scalar) in gives a float out, by a scalar fast path
    with the same rounding as the array path."""
    if isinstance(angle, float):
        w = math.pi - (math.pi - float(angle)) % _TWO_PI
        return math.pi if w == -math.pi else w
    a = np.asarray(angle, dtype=np.float64)
    if a.ndim == 0:
        w = math.pi - (math.pi - float(a)) % _TWO_PI
        return math.pi if w == -math.pi else w
    out = np.empty(a.shape)
    _wrap_into(a.reshape(-1), out.reshape(-1))   # one compiled pass (numpy's form: 4 calls, ~8 us on 16 values)
    return out


def _wrap_reference(angle: np.ndarray) -> np.ndarray:
    """wrap_angle's array path in numpy (the compiled pass's reference in the tests)."""
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle, dtype=np.float64), _TWO_PI)
    # mod can round up to exactly 2 pi, which would give -pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def unwrap(angles: np.ndarray) -> np.ndarray:
    """np.unwrap of a 1-D array of radians (period 2 pi), with numpy's arithmetic in one compiled pass (the
    rule proposals unwrap their base path's headings at every step)."""
    a = np.ascontiguousarray(angles, dtype=np.float64)
    out = np.empty_like(a)
    if a.size:
        _unwrap(a, out)
    return out


@jit
def _unwrap(a, out):
    """unwrap into out (a compiled loop; np.unwrap is its reference in the tests): each step's jump taken to
    [-pi, pi) (pi for a positive jump that lands on -pi), corrected only where it exceeds pi, the corrections
    summed in order."""
    pi = np.pi
    out[0] = a[0]
    acc = 0.0
    for i in range(1, a.size):
        dd = a[i] - a[i - 1]
        ddmod = np.mod(dd - -pi, 2.0 * pi) + -pi
        if ddmod == -pi and dd > 0:
            ddmod = pi
        corr = 0.0 if abs(dd) < pi else ddmod - dd
        acc += corr
        out[i] = a[i] + acc


def rotation(heading: float) -> np.ndarray:
    """2x2 rotation matrix taking frame-local vectors to the parent frame."""
    c, s = np.cos(heading), np.sin(heading)
    return np.array([[c, -s], [s, c]])


def points_to_frame(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Express global points `(..., 2)` in the frame whose global pose is `origin (3,)`."""
    points = np.asarray(points, dtype=np.float64)
    c, s = np.cos(origin[2]), np.sin(origin[2])
    dx = points[..., 0] - origin[0]
    dy = points[..., 1] - origin[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def points_from_frame(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Inverse of `points_to_frame`: frame-local points `(..., 2)` to global."""
    points = np.asarray(points, dtype=np.float64)
    c, s = np.cos(origin[2]), np.sin(origin[2])
    x, y = points[..., 0], points[..., 1]
    return np.stack([origin[0] + c * x - s * y, origin[1] + s * x + c * y], axis=-1)


def poses_to_frame(poses: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Global poses `(..., 3)` expressed in the frame at global pose `origin (3,)`."""
    return _poses_frame(poses, origin, False)


def poses_from_frame(poses: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Frame-local poses `(..., 3)` to global, for a frame at global pose `origin (3,)`."""
    return _poses_frame(poses, origin, True)


def _poses_frame(poses, origin, inverse: bool) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    out = np.empty(poses.shape, dtype=np.float64)
    if poses.shape[-1] != 3:
        raise ValueError(f"poses: expected shape (..., 3), got {poses.shape}")
    # the angle's cosine and sine by numpy (as the point transforms take them); the rest in one compiled pass
    _transform_poses(np.ascontiguousarray(poses.reshape(-1, 3)), float(o[0]), float(o[1]), float(o[2]),
                     float(np.cos(o[2])), float(np.sin(o[2])), inverse, out.reshape(-1, 3))
    return out


@jit
def _transform_poses(p, ox, oy, oh, c, s, inverse, out):
    """poses p (M, 3) into out: to the frame at (ox, oy, oh) with c, s its cosine and sine, or (`inverse`)
    from it, with the arithmetic of points_to_frame / points_from_frame and wrap_angle (a compiled loop;
    the numpy forms are its reference in the tests)."""
    for i in range(p.shape[0]):
        x, y = p[i, 0], p[i, 1]
        if inverse:
            out[i, 0], out[i, 1] = ox + c * x - s * y, oy + s * x + c * y
            h = p[i, 2] + oh
        else:
            dx, dy = x - ox, y - oy
            out[i, 0], out[i, 1] = c * dx + s * dy, -s * dx + c * dy
            h = p[i, 2] - oh
        out[i, 2] = wrap_scalar(h)


@jit
def _wrap_into(a, out):
    for i in range(a.size):
        out[i] = wrap_scalar(a[i])


@jit
def wrap_scalar(angle):
    """wrap_angle of one float in compiled code (the same arithmetic: mod can round to exactly 2 pi)."""
    w = np.pi - np.mod(np.pi - angle, _TWO_PI)
    return np.pi if w == -np.pi else w


def vectors_to_frame(vectors: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Rotate global free vectors `(..., 2)` (velocities) into the frame at `origin`; no translation."""
    vectors = np.asarray(vectors, dtype=np.float64)
    c, s = np.cos(origin[2]), np.sin(origin[2])
    return np.stack([c * vectors[..., 0] + s * vectors[..., 1],
                     -s * vectors[..., 0] + c * vectors[..., 1]], axis=-1)


def vectors_from_frame(vectors: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Rotate frame-local free vectors `(..., 2)` to global."""
    vectors = np.asarray(vectors, dtype=np.float64)
    c, s = np.cos(origin[2]), np.sin(origin[2])
    return np.stack([c * vectors[..., 0] - s * vectors[..., 1],
                     s * vectors[..., 0] + c * vectors[..., 1]], axis=-1)
