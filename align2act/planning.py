"""The planner interface of our own simulator and the Plan contract."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from .core.frames import wrap_angle
from .map import MapData
from .scene import Route, Scene
from .validation import as_array, check_increasing
from .vehicle import PACIFICA, VehicleParameters

PLAN_DT = 0.1
PLAN_HORIZON_S = 8.0
PLAN_TIMES = PLAN_DT * np.arange(int(round(PLAN_HORIZON_S / PLAN_DT)) + 1)  # (81,) 0 .. 8 s: every planner's grid


# What a planner counts in its `stats` dict (int per key) when one of its own last-resort paths runs; the
# simulator records the counts of each run (SimulationHistory.planner_stats) and `evaluate` reports their totals.
# The *_exceptions are bugs caught by a stage's own guard (the step still gets a plan): expected to stay 0.
FALLBACK_COUNTERS = ("shield_exceptions", "mpc_exceptions", "mpc_fallbacks", "emergency_stops", "parse_failures",
                     "rule_fallbacks")


class PlanError(ValueError):
    """A plan that the simulator cannot execute (too short, non-finite, times out of order)."""


@dataclass
class Plan:
    """A planned ego trajectory in the global frame, rear axle.

    times: (T,) s relative to now, starting at 0 (the current state), step 0.1 s, >= 8 s;
    poses: (T, 3) [x, y, heading]; speeds: (T,) m/s, optional (derived from poses where absent);
    info: what the planner wants to report (chain text, shield level, solver status, ...).
    """

    times: np.ndarray
    poses: np.ndarray
    speeds: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def horizon_s(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0

    def validate(self, min_horizon_s: float = PLAN_HORIZON_S) -> Plan:
        """Raise PlanError naming what is wrong; return self when executable."""
        try:
            self.times = as_array("plan.times", self.times, (None,))
            self.poses = as_array("plan.poses", self.poses, (len(self.times), 3))
            if self.speeds is not None:
                self.speeds = as_array("plan.speeds", self.speeds, (len(self.times),))
            check_increasing("plan.times", self.times)
        except ValueError as exc:
            raise PlanError(str(exc)) from None
        if len(self.times) < 2:
            raise PlanError(f"plan.times: needs at least 2 poses, got {len(self.times)}")
        if abs(self.times[0]) > 1e-6:
            raise PlanError(f"plan.times: must start at 0 (the current state), starts at {self.times[0]!r}")
        if self.horizon_s < min_horizon_s - 1e-6:
            raise PlanError(f"plan.times: horizon {self.horizon_s:.2f} s is shorter than {min_horizon_s} s")
        return self

    def interpolate(self, t: np.ndarray) -> np.ndarray:
        """Poses `(len(t), 3)` at times `t`, linear in position, shortest-arc in heading; held at the ends."""
        t = np.asarray(t, dtype=np.float64)
        heading = np.unwrap(self.poses[:, 2])
        out = np.stack([np.interp(t, self.times, self.poses[:, 0]), np.interp(t, self.times, self.poses[:, 1]),
                        np.interp(t, self.times, heading)], axis=-1)
        out[:, 2] = wrap_angle(out[:, 2])
        return out


@dataclass
class PlannerInitialization:
    """What a planner learns once per scenario (nuPlan's PlannerInitialization)."""

    map: MapData
    route: Route
    scenario_token: str = ""
    scenario_type: str = ""
    vehicle: VehicleParameters = field(default_factory=lambda: PACIFICA)


class Planner(abc.ABC):
    """Our planner interface: `initialize` once, then `plan(scene)` at each of the N-1 steps."""

    name: str = "planner"

    def initialize(self, initialization: PlannerInitialization) -> None:  # noqa: B027 - optional hook
        """Receive the scenario-level information. Default: keep it."""
        self.initialization = initialization

    @abc.abstractmethod
    def plan(self, scene: Scene) -> Plan:
        """Return a Plan of >= 8 s at 0.1 s starting at the current state."""
