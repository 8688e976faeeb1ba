"""Input/output contracts of the smoother."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class InitialState:
    """Current ego state at the rear axle, in the reference's frame."""

    x: float
    y: float
    heading: float
    speed: float
    acceleration: float = 0.0
    steering: float = 0.0

    def as_array(self) -> np.ndarray:
        """(6,) [x, y, psi, v, a, delta]."""
        return np.array([self.x, self.y, self.heading, self.speed, self.acceleration, self.steering], float)


@dataclass
class Reference:
    """Reference trajectory to smooth.

    times: (K,) seconds after now, > 0 and increasing; poses: (K, 3) [x, y, heading];
    speeds: optional (K,); stop_s: optional hard limit on arc length travelled along the reference path.
    Values are not validated here: the smoother sanitises them (NaN rows dropped) so `.solve` never raises.
    """

    times: np.ndarray
    poses: np.ndarray
    speeds: np.ndarray | None = None
    stop_s: float | None = None


@dataclass
class MPCResult:
    """A plan: times (N+1,) from 0 at dt; states (N+1, 6) [x, y, psi, v, a, delta]; inputs (N, 2) [jerk, delta_rate]."""

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    status: str
    success: bool
    fallback: bool
    iterations: int
    solve_time_s: float
    sqp_passes: int
    violations: dict[str, float] = field(default_factory=dict)
    message: str = ""
    # set when the smoother caught an exception of its own (a rejected reference, numerical trouble, a bug):
    # `fallback` says whether the plan is usable, this says the last-resort path ran; callers count it
    exception: str = ""

    @property
    def poses(self) -> np.ndarray:
        """(N+1, 3) [x, y, heading]."""
        return self.states[:, :3]
