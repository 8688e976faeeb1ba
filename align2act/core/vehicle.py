"""Ego vehicle parameters: nuPlan's Chrysler Pacifica (DESIGN §3), the one definition every stage uses."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleParameters:
    """Footprint and wheelbase (m). The state lives at the rear axle; the box centre is derived."""

    length: float = 5.176
    width: float = 2.297
    wheelbase: float = 3.089
    rear_axle_to_rear_bumper: float = 1.127
    height: float = 1.777

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"VehicleParameters.{f.name} must be a positive number, got {v!r}")
        if not self.rear_axle_to_rear_bumper < self.length:
            raise ValueError(f"VehicleParameters.rear_axle_to_rear_bumper ({self.rear_axle_to_rear_bumper}) must be "
                             f"shorter than length ({self.length})")

    @property
    def rear_axle_to_center(self) -> float:
        """Distance from the rear axle forward to the box centre (1.461 m for the Pacifica)."""
        return self.length / 2.0 - self.rear_axle_to_rear_bumper

    @property
    def front_length(self) -> float:
        """Rear axle to front bumper."""
        return self.length - self.rear_axle_to_rear_bumper


PACIFICA = VehicleParameters()
