"""Ego vehicle parameters: nuPlan's Chrysler Pacifica (DESIGN §3)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleParameters:
    length: float = 5.176
    width: float = 2.297
    wheelbase: float = 3.089
    rear_axle_to_rear_bumper: float = 1.127
    height: float = 1.777

    @property
    def rear_axle_to_center(self) -> float:
        """Distance from the rear axle forward to the box centre (1.461 m for the Pacifica)."""
        return self.length / 2.0 - self.rear_axle_to_rear_bumper

    @property
    def front_length(self) -> float:
        """Rear axle to front bumper."""
        return self.length - self.rear_axle_to_rear_bumper


PACIFICA = VehicleParameters()
