"""The project's coordinate convention and box geometry; defined once in `align2act.core`, re-exported here."""

from __future__ import annotations

from .core.frames import (  # noqa: F401
                          points_from_frame,
                          points_to_frame,
                          poses_from_frame,
                          poses_to_frame,
                          rotation,
                          vectors_from_frame,
                          vectors_to_frame,
                          wrap_angle,
)
from .core.geometry import box_corners, center_to_rear_axle, ego_corners, rear_axle_to_center  # noqa: F401
