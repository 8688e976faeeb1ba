"""Ego vehicle parameters: nuPlan's Chrysler Pacifica (DESIGN §3), the one definition every stage uses."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

_VEHICLE_NONNEGATIVE = {"rear_axle_to_rear_bumper"}
_VEHICLE_SIGNED = {"rear_axle_to_center"}  # may sit behind the box centre only on an odd vehicle; finite


def check_vehicle_values(fields: dict, name: str = "VehicleParameters") -> None:
    """Every physical field of a vehicle-parameters dataclass is a finite real number in range.

    Sizes, wheelbase and limits must be > 0, the rear overhang >= 0, and the axles must lie inside the body
    (overhang < length, wheelbase <= rear axle to front bumper). A negative width or a zero wheelbase would
    otherwise give a planner a car that passes through others or a division by zero."""
    values = {}
    for key, v in fields.items():
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ValueError(f"{name}.{key}: must be a number (got {v!r})")  # noqa: TRY004 - the CLI reports ValueErrors as bad input
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"{name}.{key}: must be finite (got {v!r})")
        if key in _VEHICLE_NONNEGATIVE:
            if v < 0:
                raise ValueError(f"{name}.{key}: must be >= 0 (got {v!r})")
        elif key not in _VEHICLE_SIGNED and v <= 0:
            raise ValueError(f"{name}.{key}: must be > 0 (got {v!r})")
        values[key] = v
    length = values.get("length")
    if length is None:
        return
    rear = values.get("rear_axle_to_rear_bumper")
    if rear is not None and rear >= length:
        raise ValueError(f"{name}.rear_axle_to_rear_bumper: must be shorter than the length {length!r} (got {rear!r})")
    if "rear_axle_to_center" in values and abs(values["rear_axle_to_center"]) >= length / 2:
        raise ValueError(f"{name}.rear_axle_to_center: the rear axle must lie inside the body of length {length!r} "
                         f"(got {values['rear_axle_to_center']!r})")
    if rear is None and "rear_axle_to_center" in values:
        rear = length / 2 - values["rear_axle_to_center"]
    wheelbase = values.get("wheelbase")
    if wheelbase is not None and rear is not None and wheelbase > length - rear + 1e-9:
        raise ValueError(f"{name}.wheelbase: the front axle must lie inside the body: wheelbase {wheelbase!r} > "
                         f"rear axle to front bumper {length - rear!r}")


@dataclass(frozen=True)
class VehicleParameters:
    """Footprint and wheelbase (m). The state lives at the rear axle; the box centre is derived."""

    length: float = 5.176
    width: float = 2.297
    wheelbase: float = 3.089
    rear_axle_to_rear_bumper: float = 1.127
    height: float = 1.777

    def __post_init__(self) -> None:
        check_vehicle_values({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})

    @property
    def rear_axle_to_center(self) -> float:
        """Distance from the rear axle forward to the box centre (1.461 m for the Pacifica)."""
        return self.length / 2.0 - self.rear_axle_to_rear_bumper

    @property
    def front_length(self) -> float:
        """Rear axle to front bumper."""
        return self.length - self.rear_axle_to_rear_bumper


PACIFICA = VehicleParameters()
