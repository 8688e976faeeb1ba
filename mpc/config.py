"""Configuration dataclasses for the MPC smoother (DESIGN §6).

`MPCConfig` holds every bound, weight and solver cap. `from_yaml` / `from_dict` use the project's one config
loader (`align2act.core.config`): types and ranges checked, unknown keys rejected, a file holds only what
differs from these defaults.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from align2act.core.config import ConfigError, from_mapping, load, setting, validate
from align2act.core.vehicle import VehicleParameters  # the one vehicle (nuPlan Pacifica); the state is at the rear axle

BACKENDS = ("osqp", "ipopt", "fatrop")


@dataclass
class MPCConfig:
    """All MPC settings. Hard bounds just inside nuPlan's comfort limits; soft ones are penalised slacks."""

    __config_dir__ = "mpc"  # named configs: align2act/configs/mpc/<name>.yaml

    backend: str = setting("osqp", choices=BACKENDS)
    dt: float = setting(0.1, gt=0)
    horizon_s: float = setting(8.0, gt=0)
    vehicle: VehicleParameters = field(default_factory=VehicleParameters)
    # hard bounds
    a_min: float = setting(-4.0, lt=0)
    a_max: float = setting(2.3, gt=0)
    jerk_max: float = setting(4.0, gt=0)
    delta_max: float = setting(0.6, gt=0)
    delta_rate_max: float = setting(0.5, gt=0)
    v_min: float = 0.0
    # soft bounds
    lat_accel_max: float = setting(4.5, gt=0)
    yaw_rate_max: float = setting(0.9, gt=0)
    yaw_accel_max: float = setting(1.8, gt=0)
    # reference conditioning (re-timing the path so curvature/stops are reachable)
    retime: bool = True
    retime_lat_accel: float = setting(3.5, gt=0)
    retime_yaw_rate: float = setting(0.8, gt=0)
    retime_accel: float = setting(2.0, gt=0)
    retime_decel: float = setting(3.0, gt=0)
    stop_margin_m: float = setting(0.05, ge=0)
    # cost weights
    w_lon: float = setting(1.0, ge=0)
    w_lat: float = setting(4.0, ge=0)
    w_heading: float = setting(10.0, ge=0)
    w_speed: float = setting(0.5, ge=0)
    w_accel: float = setting(0.05, ge=0)
    w_steer: float = setting(0.1, ge=0)
    w_jerk: float = setting(0.5, ge=0)
    w_steer_rate: float = setting(5.0, ge=0)
    w_terminal: float = setting(2.0, ge=0)
    w_slack_l1: float = setting(10.0, ge=0)
    w_slack_l2: float = setting(10.0, ge=0)
    w_stop_l1: float = setting(100.0, ge=0)
    # solver caps
    max_iter: int = setting(4000, ge=1)
    # A safety bound only: OSQP's time limit cuts a solve by the wall clock, so a solve that hits it makes the
    # plan depend on the machine's load; max_iter is the cap that decides.
    time_limit_s: float = setting(1.0, gt=0)
    eps_abs: float = setting(1.0e-3, gt=0)
    eps_rel: float = setting(1.0e-3, gt=0)
    polish: bool = False
    osqp_rho: float = setting(0.1, gt=0)
    # rho is adapted every this many iterations; 0 lets OSQP choose by timing, which makes plans load-dependent
    osqp_rho_interval: int = setting(25, ge=0)
    osqp_check_every: int = setting(5, ge=1)  # termination check interval (iterations)
    # Ruiz passes, recomputed at every matrix update (3: faster medians, longer N = 80 tails)
    osqp_scaling: int = setting(5, ge=0)
    sqp_max_passes: int = setting(2, ge=1)
    sqp_gap_m: float = setting(0.3, gt=0)
    warm_start: bool = True
    call_period_s: float = setting(0.1, gt=0)
    nlp_max_iter: int = setting(200, ge=1)
    nlp_tol: float = setting(1.0e-6, gt=0)
    jit: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.vehicle, Mapping):
            self.vehicle = from_mapping(VehicleParameters, self.vehicle, prefix="vehicle")
        validate(self)
        n = self.horizon_s / self.dt
        if not math.isfinite(n) or abs(n - round(n)) > 1e-6 or round(n) < 2:
            raise ConfigError(f"horizon_s / dt must be an integer >= 2 (dt={self.dt!r})", key="horizon_s",
                              value=self.horizon_s)

    @property
    def n_steps(self) -> int:
        """Number of plan intervals N (plan has N + 1 knots)."""
        return int(round(self.horizon_s / self.dt))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MPCConfig:
        """Build from a (partial) mapping over the defaults; unknown keys (also inside `vehicle`) raise a
        ConfigError naming the key."""
        return from_mapping(cls, d)

    @classmethod
    def from_yaml(cls, path: str | Path) -> MPCConfig:
        """A YAML file (or a name under align2act/configs/mpc/) over the defaults."""
        return load(cls, path)
