"""Configuration dataclasses for the MPC smoother (DESIGN §6).

`MPCConfig` holds every bound, weight and solver cap; `from_yaml` / `from_dict` reject unknown keys so a
typo in a YAML file fails loudly instead of silently using a default.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from align2act.core.vehicle import VehicleParameters  # the one vehicle (nuPlan Pacifica); the state is at the rear axle

BACKENDS = ("osqp", "ipopt", "fatrop")


@dataclass
class MPCConfig:
    """All MPC settings. Hard bounds just inside nuPlan's comfort limits; soft ones are penalised slacks."""

    backend: str = "osqp"
    dt: float = 0.1
    horizon_s: float = 8.0
    vehicle: VehicleParameters = field(default_factory=VehicleParameters)
    # hard bounds
    a_min: float = -4.0
    a_max: float = 2.3
    jerk_max: float = 4.0
    delta_max: float = 0.6
    delta_rate_max: float = 0.5
    v_min: float = 0.0
    # soft bounds
    lat_accel_max: float = 4.5
    yaw_rate_max: float = 0.9
    yaw_accel_max: float = 1.8
    # reference conditioning (re-timing the path so curvature/stops are reachable)
    retime: bool = True
    retime_lat_accel: float = 3.5
    retime_yaw_rate: float = 0.8
    retime_accel: float = 2.0
    retime_decel: float = 3.0
    stop_margin_m: float = 0.05
    # cost weights
    w_lon: float = 1.0
    w_lat: float = 4.0
    w_heading: float = 10.0
    w_speed: float = 0.5
    w_accel: float = 0.05
    w_steer: float = 0.1
    w_jerk: float = 0.5
    w_steer_rate: float = 5.0
    w_terminal: float = 2.0
    w_slack_l1: float = 10.0
    w_slack_l2: float = 10.0
    w_stop_l1: float = 100.0
    # solver caps
    max_iter: int = 4000
    time_limit_s: float = 0.05
    eps_abs: float = 1.0e-3
    eps_rel: float = 1.0e-3
    polish: bool = False
    osqp_rho: float = 0.1
    osqp_rho_interval: int = 0  # 0: OSQP adapts rho when the iteration time reaches a fraction of a factorisation
    osqp_check_every: int = 5  # termination check interval (iterations)
    osqp_scaling: int = 5  # Ruiz passes, recomputed at every matrix update (3: faster medians, longer N = 80 tails)
    sqp_max_passes: int = 2
    sqp_gap_m: float = 0.3
    warm_start: bool = True
    call_period_s: float = 0.1
    nlp_max_iter: int = 200
    nlp_tol: float = 1.0e-6
    jit: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.vehicle, Mapping):
            self.vehicle = _build(VehicleParameters, self.vehicle, "vehicle")
        if self.backend not in BACKENDS:
            raise ValueError(f"MPCConfig.backend must be one of {BACKENDS}, got {self.backend!r}")
        if not (self.dt > 0 and self.horizon_s > 0):
            raise ValueError(
                f"MPCConfig.dt and horizon_s must be > 0, got dt={self.dt!r}, horizon_s={self.horizon_s!r}")
        n = self.horizon_s / self.dt
        if abs(n - round(n)) > 1e-6 or round(n) < 2:
            raise ValueError(f"MPCConfig.horizon_s / dt must be an integer >= 2, got {self.horizon_s}/{self.dt}")
        if not (self.a_min < 0 < self.a_max):
            raise ValueError(f"MPCConfig needs a_min < 0 < a_max, got a_min={self.a_min}, a_max={self.a_max}")
        for name in ("jerk_max", "delta_max", "delta_rate_max", "lat_accel_max", "yaw_rate_max", "yaw_accel_max",
                     "retime_lat_accel", "retime_yaw_rate", "retime_accel", "retime_decel", "sqp_gap_m",
                     "time_limit_s", "eps_abs", "eps_rel", "osqp_rho"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MPCConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_iter < 1 or self.sqp_max_passes < 1 or self.nlp_max_iter < 1 or self.osqp_check_every < 1:
            raise ValueError("MPCConfig.max_iter, sqp_max_passes, nlp_max_iter and osqp_check_every must be >= 1")
        if self.osqp_rho_interval < 0 or self.osqp_scaling < 0:
            raise ValueError(f"MPCConfig.osqp_rho_interval and osqp_scaling must be >= 0, got "
                             f"{self.osqp_rho_interval!r}, {self.osqp_scaling!r}")

    @property
    def n_steps(self) -> int:
        """Number of plan intervals N (plan has N + 1 knots)."""
        return int(round(self.horizon_s / self.dt))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "MPCConfig":
        """Build from a mapping; unknown keys (also inside `vehicle`) raise ValueError naming the key."""
        return _build(cls, d, "MPCConfig")

    @classmethod
    def from_yaml(cls, path: str | Path) -> "MPCConfig":
        import yaml  # only needed for files; kept out of the import path of the package

        p = Path(path)
        if not p.is_file():
            raise ValueError(f"MPCConfig.from_yaml: no such file {str(p)!r}")
        data = yaml.safe_load(p.read_text()) or {}
        if not isinstance(data, Mapping):
            raise ValueError(f"MPCConfig.from_yaml: {str(p)!r} must hold a mapping, got {type(data).__name__}")
        return cls.from_dict(data)


def _build(cls, d: Mapping[str, Any], where: str):
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: expected a mapping, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(names))})")
    kwargs = dict(d)
    if cls is MPCConfig and "vehicle" in kwargs and isinstance(kwargs["vehicle"], Mapping):
        kwargs["vehicle"] = _build(VehicleParameters, kwargs["vehicle"], "MPCConfig.vehicle")
    return cls(**kwargs)
