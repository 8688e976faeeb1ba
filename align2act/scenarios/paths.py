"""A path parameterised by arc length: interpolation, projection, curvature (global frame)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..core.polyline import polyline_arclength, project_to_polyline
from ..frames import wrap_angle


class ArcPath:
    """A polyline path `(P, 3)` [x, y, heading] with arc length `s (P,)` and curvature `kappa (P,)`."""

    def __init__(self, poses: np.ndarray, resample: float | None = 0.5) -> None:
        poses = np.asarray(poses, dtype=np.float64)
        seg = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-6])
        poses = poses[keep]
        s = polyline_arclength(poses[:, :2])
        if resample:
            n = max(2, int(np.ceil(s[-1] / resample)) + 1)
            grid = np.linspace(0.0, s[-1], n)
            h = np.unwrap(poses[:, 2])
            poses = np.column_stack([np.interp(grid, s, poses[:, 0]), np.interp(grid, s, poses[:, 1]),
                                     np.interp(grid, s, h)])
            s = grid
        self.xy = poses[:, :2].copy()
        self.heading = np.unwrap(poses[:, 2])
        self.s = s
        ds = np.maximum(np.diff(s), 1e-9)
        k = np.diff(self.heading) / ds
        self.kappa = np.concatenate([k[:1], 0.5 * (k[1:] + k[:-1]), k[-1:]]) if len(k) > 1 else np.zeros(len(s))
        self._tree: cKDTree | None = None

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def poses(self, s: np.ndarray) -> np.ndarray:
        """Poses `(..., 3)` at arc lengths `s` (clamped to the path; linear extrapolation beyond the ends)."""
        s = np.asarray(s, dtype=np.float64)
        x = np.interp(s, self.s, self.xy[:, 0])
        y = np.interp(s, self.s, self.xy[:, 1])
        h = np.interp(s, self.s, self.heading)
        # extend straight beyond the ends so that callers never see a frozen pose
        for end, mask in ((0, s < 0), (-1, s > self.s[-1])):
            if np.any(mask):
                d = s[mask] - self.s[end]
                x[mask] = self.xy[end, 0] + d * np.cos(self.heading[end])
                y[mask] = self.xy[end, 1] + d * np.sin(self.heading[end])
        return np.stack([x, y, wrap_angle(h)], axis=-1)

    def curvature(self, s: np.ndarray) -> np.ndarray:
        return np.interp(s, self.s, self.kappa)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (left +) of points `(M, 2)` on the path."""
        if self._tree is None:
            self._tree = cKDTree(self.xy)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        _, idx = self._tree.query(pts)
        # the two segments beside the nearest vertex; extrapolation at the path ends only
        s, lat, _ = project_to_polyline(pts, self.xy, self.s, ends="lines", lateral="foot", near=idx)
        return s, lat
