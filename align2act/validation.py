"""Checks that turn bad input into a clear ValueError naming the field and the offending value."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def as_array(name: str, value, shape: Sequence[int | None], dtype=np.float64, finite: bool = True) -> np.ndarray:
    """Convert `value` to an array of `dtype` and check its shape (None = any size) and finiteness.

    `name` is the field path used in the error, e.g. ``"agents.sizes"``.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot be read as a {np.dtype(dtype).name} array ({exc})") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if finite and arr.dtype.kind == "f" and arr.size and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name}: non-finite value {arr[tuple(bad)].item()!r} at index {tuple(int(i) for i in bad)}")
    return arr


def check_positive(name: str, arr: np.ndarray) -> None:
    """Every entry strictly positive."""
    if arr.size and not np.all(arr > 0):
        bad = np.argwhere(~(arr > 0))[0]
        raise ValueError(f"{name}: must be > 0, got {arr[tuple(bad)].item()!r} at index {tuple(int(i) for i in bad)}")


def check_increasing(name: str, arr: np.ndarray) -> None:
    """Strictly increasing along the first axis (time stamps in order)."""
    if arr.size > 1 and not np.all(np.diff(arr) > 0):
        i = int(np.argmax(~(np.diff(arr) > 0)))
        raise ValueError(f"{name}: must be strictly increasing, but [{i}]={arr[i].item()!r} "
                         f"then [{i + 1}]={arr[i + 1].item()!r}")


def finite_mask_error(name: str, arr: np.ndarray, mask: np.ndarray) -> None:
    """Non-finite values where `mask` says the entry is valid."""
    rows = ~np.all(np.isfinite(arr), axis=-1) & mask
    if np.any(rows):
        bad = tuple(int(i) for i in np.argwhere(rows)[0])
        raise ValueError(f"{name}: non-finite value at valid index {bad}: {arr[bad].tolist()!r}")


def light_arrays(lane_ids, states, per_frame: bool) -> tuple[np.ndarray, np.ndarray]:
    """Validated traffic-light arrays: lane_ids (L,) and states (L,), or (T, L) when `per_frame`."""
    from .types import LightState

    lane_ids = as_array("traffic_lights.lane_ids", lane_ids, (None,), dtype=np.int64)
    shape = (None, len(lane_ids)) if per_frame else (len(lane_ids),)
    states = as_array("traffic_lights.states", states, shape, dtype=np.int64)
    bad = ~np.isin(states, [s.value for s in LightState])
    if np.any(bad):
        raise ValueError(f"traffic_lights.states: unknown light state {int(states[bad][0])}")
    return lane_ids, states


# Vehicle fields that may be zero (a rear axle at the rear bumper); every other physical field is a size or
# a limit and must be strictly positive. Fields are read by name so the check follows the dataclass, wherever
# it lives.
def check_vehicle(vehicle, name: str = "vehicle") -> None:
    """Every physical field of a vehicle-parameters dataclass in range (`core.vehicle.check_vehicle_values`),
    errors named after `name` (e.g. `scenario.vehicle.width`)."""
    import dataclasses

    from .core.vehicle import check_vehicle_values

    if not dataclasses.is_dataclass(vehicle):
        raise ValueError(f"{name}: expected vehicle parameters, got {type(vehicle).__name__}")
    check_vehicle_values({f.name: getattr(vehicle, f.name) for f in dataclasses.fields(vehicle)}, name)


def as_count(name: str, value) -> int:
    """An integer field (frame index, iteration count): a Python or numpy integer, or a float holding an
    integer; strings, booleans and fractions are refused rather than silently truncated."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be an integer (got {value!r})")  # noqa: TRY004 - the CLI reports ValueErrors as bad input
    if isinstance(value, (float, np.floating)) and not (np.isfinite(value) and float(value).is_integer()):
        raise ValueError(f"{name}: must be an integer (got {value!r})")
    return int(value)


def as_positive_number(name: str, value) -> float:
    """A finite number > 0 (time steps, speeds)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be a number (got {value!r})")  # noqa: TRY004 - the CLI reports ValueErrors as bad input
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name}: must be a finite number > 0 (got {value!r})")
    return float(value)
