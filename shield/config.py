"""Shield configuration: dataclasses loaded from configs/shield/*.yaml; unknown keys are an error."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Union

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "configs" / "shield" / "default.yaml"


class ConfigError(ValueError):
    """A shield config key or value is wrong."""


@dataclass
class RuleSwitches:
    collision: bool = True
    traffic_light: bool = True
    speed_limit: bool = True
    drivable_area: bool = True
    lane_boundary: bool = True
    kinematics: bool = True


@dataclass
class CorrectionSwitches:
    retime: bool = True
    pull_back: bool = True
    replace: bool = True
    emergency: bool = True


@dataclass
class ProposalConfig:
    horizon: float = 8.0
    dt: float = 0.1
    rollout_dt: float = 0.2
    lateral_offsets: tuple = (-1.0, 0.0, 1.0)
    speed_fractions: tuple = (0.2, 0.4, 0.6, 0.8, 1.0)
    default_speed_limit: float = 13.4
    idm_accel_max: float = 1.5
    idm_min_gap: float = 2.0
    idm_headway: float = 1.5
    idm_delta: float = 4.0
    corridor_margin: float = 0.3
    lookahead_vehicle: float = 2.0
    lookahead_vru: float = 4.0
    vru_caution_lateral: float = 3.0
    vru_caution_decel: float = 1.0
    vru_caution_speed: float = 3.0
    idm_jerk: float = 1.5
    idm_jerk_ramp_in: float = 1.0
    offset_blend: float = 2.0
    offset_blend_min: float = 8.0
    error_blend: float = 0.2
    error_blend_min: float = 1.0
    error_blend_curvature: float = 0.0
    center_preference: float = 0.02
    curve_lat_accel: float = 2.5
    curve_yaw_fraction: float = 0.8
    curve_decel: float = 1.5
    weight_progress: float = 5.0
    weight_ttc: float = 5.0
    weight_speed_limit: float = 4.0
    weight_comfort: float = 2.0
    ttc_threshold: float = 0.95


@dataclass
class ShieldConfig:
    hazard_distance: float = 3.0
    critical_distance: float = 1.5
    drivable_tolerance: float = 0.3
    speed_tolerance: float = 0.0
    at_limit_band: float = 0.1
    accel_at_limit_tolerance: float = 0.1
    overspeed_slowdown_decel: float = 2.0
    overspeed_slowdown_delay: float = 1.0
    comfort_decel: float = 3.0
    stop_line_margin: float = 1.0
    parallel_advisory: bool = True            # side-by-side parallel traffic closer than critical: advisory
    parallel_heading_tolerance: float = 0.2   # rad
    parallel_min_lateral_gap: float = 0.5     # m
    parallel_min_speed: float = 0.0           # m/s (0: parked cars beside the path count too)
    accel_min: float = -4.0
    accel_max: float = 2.3
    jerk_max: float = 4.0
    max_curvature: float = 0.2216
    yaw_rate_max: float = 0.9
    speed_max: float = 40.0
    max_reverse_speed: float = 0.5
    min_step_for_curvature: float = 0.2
    reach_tolerance: float = 1.0
    reach_heading_tolerance: float = 0.2
    kinematic_bound_slack: float = 0.05
    pose_counts: tuple = (16, 80)
    max_horizon: float = 8.05
    emergency_decel: float = 4.0
    hard_emergency_decel: float = 7.0
    rules: RuleSwitches = field(default_factory=RuleSwitches)
    corrections: CorrectionSwitches = field(default_factory=CorrectionSwitches)
    retime_speed_factors: tuple = (1.0, 0.6, 0.3)
    proposals: ProposalConfig = field(default_factory=ProposalConfig)

    def __post_init__(self) -> None:
        if not 0 < self.critical_distance <= self.hazard_distance:
            raise ConfigError(f"need 0 < critical_distance <= hazard_distance, got "
                              f"{self.critical_distance} and {self.hazard_distance}")
        if not self.accel_min < 0 < self.accel_max:
            raise ConfigError(f"need accel_min < 0 < accel_max, got {self.accel_min}, {self.accel_max}")
        if not 0 <= self.parallel_heading_tolerance < 3.15:
            raise ConfigError(f"parallel_heading_tolerance must be in [0, pi] rad, got "
                              f"{self.parallel_heading_tolerance!r}")
        if not self.parallel_min_lateral_gap >= 0 or not self.parallel_min_speed >= 0:
            raise ConfigError(f"parallel_min_lateral_gap and parallel_min_speed must be >= 0, got "
                              f"{self.parallel_min_lateral_gap!r}, {self.parallel_min_speed!r}")
        for name in ("comfort_decel", "emergency_decel", "hard_emergency_decel", "jerk_max", "yaw_rate_max",
                     "max_curvature", "speed_max"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")


_NESTED = {"rules": RuleSwitches, "corrections": CorrectionSwitches, "proposals": ProposalConfig}


def _build(cls: type, data: Mapping[str, Any], where: str) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where or 'shield config'} must be a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown shield config key(s) {', '.join(where + k for k in unknown)}; "
                          f"allowed: {', '.join(sorted(fields))}")
    kwargs = {}
    for key, value in data.items():
        default = getattr(cls(), key) if cls is not ShieldConfig else getattr(ShieldConfig(), key)
        if key in _NESTED and cls is ShieldConfig:
            kwargs[key] = _build(_NESTED[key], value or {}, f"{key}.")
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}{key} must be true/false, got {value!r}")
            kwargs[key] = value
        elif isinstance(default, tuple):
            try:
                kwargs[key] = tuple(type(default[0])(v) for v in value)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}{key} must be a list of numbers, got {value!r}") from None
        else:
            try:
                kwargs[key] = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}{key} must be a number, got {value!r}") from None
    return cls(**kwargs)


def config_from_dict(data: Optional[Mapping[str, Any]]) -> ShieldConfig:
    """Build a ShieldConfig from a (possibly partial) mapping; missing keys take the defaults."""
    return _build(ShieldConfig, data or {}, "")


def load_config(path: Union[str, Path, None] = None, overrides: Optional[Mapping[str, Any]] = None
                ) -> ShieldConfig:
    """Load configs/shield/default.yaml (or `path`), then apply `overrides` (same nesting)."""
    import yaml  # only here: the rules themselves need numpy and shapely only

    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"shield config file not found: {p}") from None
    if overrides:
        data = dict(data)
        for k, v in overrides.items():
            if k in _NESTED and isinstance(v, Mapping):
                data[k] = {**(data.get(k) or {}), **v}
            else:
                data[k] = v
    return config_from_dict(data)
