"""Shield configuration: dataclasses whose defaults are the shield's settings (DESIGN §4, §5).

Loaded with the project's one config loader (`align2act.core.config`): types and ranges checked, unknown
keys rejected, a YAML file or mapping holds only what differs from these defaults.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from align2act.core.config import ConfigError, from_mapping, load, overlay, setting, validate

__all__ = ["ConfigError", "CorrectionSwitches", "ProposalConfig", "RuleSwitches", "ShieldConfig",
           "config_from_dict", "load_config"]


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
    """The rule proposals (PDM-Closed's idea): IDM rollouts along lateral offsets of the route, scored."""

    horizon: float = setting(8.0, gt=0)
    dt: float = setting(0.1, gt=0)  # s between output poses
    rollout_dt: float = setting(0.2, gt=0)  # s, IDM integration step (sampled to dt with constant accel)
    lateral_offsets: tuple[float, ...] = setting((-1.0, 0.0, 1.0), min_len=1)  # m from the route centerline
    speed_fractions: tuple[float, ...] = setting((0.2, 0.4, 0.6, 0.8, 1.0), min_len=1, ge=0)  # of the limit
    default_speed_limit: float = setting(13.4, gt=0)  # m/s when the route has no limit
    idm_accel_max: float = setting(1.5, gt=0)
    # m, standstill gap kept to an agent stopped for (IDM s0), in the rule proposals and re-timed corrections
    idm_min_gap: float = setting(2.0, ge=0)
    idm_headway: float = setting(1.5, ge=0)
    idm_delta: float = setting(4.0, gt=0)
    corridor_margin: float = setting(0.3, ge=0)  # m added to the ego half-width when looking for lead agents
    lookahead_vehicle: float = setting(2.0, ge=0)  # s: a vehicle entering the corridor this soon is in it now
    lookahead_vru: float = setting(4.0, ge=0)  # s: the same for pedestrians and bicycles (they cross slowly)
    vru_caution_lateral: float = setting(3.0, ge=0)  # m beyond the corridor: a standing VRU this close...
    vru_caution_decel: float = setting(1.0, gt=0)  # m/s2 ...caps the approach speed to what stops at this...
    vru_caution_speed: float = setting(3.0, ge=0)  # m/s ...but never below this (creep past if it stays put)
    idm_jerk: float = setting(1.5, gt=0)  # m/s3, rollout jerk limit (lifted only for urgent braking)
    # s over which that limit grows from 0: plans first continue the current acceleration
    idm_jerk_ramp_in: float = setting(1.0, ge=0)
    offset_blend: float = setting(2.0, ge=0)  # s per sqrt(m) of shift over which a new offset is reached...
    offset_blend_min: float = setting(8.0, ge=0)  # ...and at least this many m
    error_blend: float = setting(0.2, ge=0)  # s over which the ego's error from its offset is taken out...
    error_blend_min: float = setting(1.0, ge=0)  # ...at least this many m (the tracker closes the rest)
    # 1/m, > 0: ...and long enough that the blend curves less than this. Off for the rules planner (it feeds
    # nuPlan's lagging LQR, which left the road in a right turn with 0.1-0.22); the pipeline sets it when its
    # MPC is on (an MPC brakes to follow a fast blend)
    error_blend_curvature: float = setting(0.0, ge=0)
    center_preference: float = setting(0.02, ge=0)  # score per m of offset: an offset must win by more
    curve_lat_accel: float = setting(2.5, gt=0)  # m/s2: target speeds in curves keep v^2 kappa below this...
    curve_yaw_fraction: float = setting(0.8, gt=0)  # ...and the yaw rate below this fraction of yaw_rate_max
    curve_decel: float = setting(1.5, gt=0)  # m/s2 ...slowing down for the curve ahead at most this hard
    weight_progress: float = setting(5.0, ge=0)
    weight_ttc: float = setting(5.0, ge=0)
    weight_speed_limit: float = setting(4.0, ge=0)
    weight_comfort: float = setting(2.0, ge=0)
    ttc_threshold: float = setting(0.95, gt=0)  # s, nuPlan's TTC bound
    # Passing a blocked lane (the rule: shield/blockage.py): a lane blocked by something that will not move
    # adds candidates in the parallel same-direction lanes (Map.lane_change_offsets), announced as a lane
    # change. Off here, so the `rules` planner stays the centre-line baseline; the pipeline turns it on.
    pass_blocked: bool = False
    blocker_max_motion: float = setting(0.5, ge=0)  # m it moves over the prediction at most: it stands
    blocker_lookahead: float = setting(60.0, ge=0)  # m from the ego's rear axle to its near edge at most
    blocker_clearance: float = setting(2.0, ge=0)  # m behind the ego's rear bumper: passed, back to the lane
    blocker_skew: float = setting(0.35, ge=0)  # rad against the lane: stalled, not queued...
    blocker_offcentre: float = setting(0.7, ge=0)  # ...or m off the lane's centre: double parked
    blocker_gap: float = setting(10.0, ge=0)  # m, front bumper to a blocker when waiting to pass: room to swing out
    pass_blend_min: float = setting(16.0, ge=0)  # m over which a lane change (to pass, or back) is made at least
    # Where no parallel lane of the same direction is there (one lane each way: a double-parked truck), the ego
    # passes inside its own lane, over the centre line with part of the car: its centre stays straddle_margin m
    # inside its lane (Map.lane_edges), so it never drives in the oncoming lane, and its footprint pass_gap m
    # from the blocker (at least parallel_min_lateral_gap, which the collision rule asks of a blocker passed)
    straddle_margin: float = setting(0.3, ge=0)
    pass_gap: float = setting(0.6, ge=0)
    # Occluders: a long vehicle standing beside the ego's path (a parked van or bus) hides whoever may step out
    # in front of it; the ego passes its front end at no more than occluder_speed, slowing at
    # vru_caution_decel. Off here (the `rules` baseline); the pipeline turns it on.
    occluder_caution: bool = False
    occluder_speed: float = setting(4.0, ge=0)  # m/s past the occluder's front end...
    occluder_min_length: float = setting(5.5, gt=0)  # m: longer than any car: a van, a truck, a bus
    occluder_lateral: float = setting(2.5, ge=0)  # m at most between it and the ego's corridor

    def __post_init__(self) -> None:
        validate(self)


@dataclass
class ShieldConfig:
    __config_dir__ = "shield"  # named configs: align2act/configs/shield/<name>.yaml

    hazard_distance: float = setting(3.0, gt=0)  # m, footprint to footprint: closer is a hazard
    critical_distance: float = setting(1.5, gt=0)  # m, closer is critical; an overlap is a collision
    drivable_tolerance: float = setting(0.3, ge=0)  # m a corner may lie outside the drivable area (nuPlan)
    speed_tolerance: float = setting(0.0, ge=0)  # m/s allowed above the limit
    at_limit_band: float = setting(0.1, ge=0)  # m/s below the limit that still counts as "at the limit"
    accel_at_limit_tolerance: float = setting(0.1, ge=0)  # m/s2 of acceleration tolerated at the limit
    overspeed_slowdown_decel: float = setting(2.0, gt=0)  # m/s2: over the limit, slow down this fast...
    overspeed_slowdown_delay: float = setting(1.0, ge=0)  # s ...after this reaction time
    comfort_decel: float = setting(3.0, gt=0)  # m/s2, yellow light: stop if doable within this; re-timed stops
    stop_line_margin: float = setting(1.0, ge=0)  # m before a stop line (the tracker overshoots a little)
    # Side-by-side parallel traffic: a critical finding (no overlap) on the ego's left/right with a vehicle
    # whose heading stays within the tolerance and whose lateral gap never falls below the floor (within
    # hazard_distance) is advisory: reported, not corrected. Pedestrians, cyclists, static objects,
    # front/rear findings and closing gaps stay blocking.
    parallel_advisory: bool = True
    parallel_heading_tolerance: float = setting(0.2, ge=0, lt=3.15)  # rad, |agent heading - ego heading|
    parallel_min_lateral_gap: float = setting(0.5, ge=0)  # m, lateral gap floor in the ego's frame
    # m/s: a slower vehicle stays blocking unless the ego stands too. 0: a parked car beside the path with a
    # stable gap above the floor is advisory too (0.5 stopped the ego for good beside a car parked in a
    # pickup bay, 1.2 m off its path)
    parallel_min_speed: float = setting(0.0, ge=0)
    # kinematic bounds, matching the MPC (DESIGN §6)
    accel_min: float = setting(-4.0, lt=0)
    accel_max: float = setting(2.3, gt=0)
    jerk_max: float = setting(4.0, gt=0)
    max_curvature: float = setting(0.2216, gt=0)  # 1/m, tan(0.6 rad steering) / wheelbase 3.089
    yaw_rate_max: float = setting(0.9, gt=0)  # rad/s
    speed_max: float = setting(40.0, gt=0)  # m/s, sanity bound
    max_reverse_speed: float = setting(0.5, ge=0)  # m/s backward motion tolerated (noise at standstill)
    min_step_for_curvature: float = setting(0.2, gt=0)  # m, curvature is not measured over shorter steps
    reach_tolerance: float = setting(1.0, ge=0)  # m, first pose vs what the current state can reach
    reach_heading_tolerance: float = setting(0.2, ge=0)  # rad
    # fraction above a bound tolerated (finite-difference noise of 0.5 s poses)
    kinematic_bound_slack: float = setting(0.05, ge=0)
    pose_counts: tuple[int, ...] = setting((16, 80), min_len=1, ge=2)  # accepted proposal lengths
    max_horizon: float = setting(8.05, gt=0)  # s, last proposal time allowed
    emergency_decel: float = setting(4.0, gt=0)  # m/s2, comfortable emergency stop (= MPC bound)
    hard_emergency_decel: float = setting(7.0, gt=0)  # m/s2, only when a collision is otherwise certain
    rules: RuleSwitches = field(default_factory=RuleSwitches)
    corrections: CorrectionSwitches = field(default_factory=CorrectionSwitches)
    # x the proposal's own speed; the IDM also stops for lines and agents
    retime_speed_factors: tuple[float, ...] = setting((1.0, 0.6, 0.3), min_len=1, gt=0)
    proposals: ProposalConfig = field(default_factory=ProposalConfig)

    def __post_init__(self) -> None:
        validate(self)
        if not self.critical_distance <= self.hazard_distance:
            raise ConfigError(f"must be at most hazard_distance ({self.hazard_distance!r})",
                              key="critical_distance", value=self.critical_distance)


def config_from_dict(data: Mapping[str, Any] | None) -> ShieldConfig:
    """A ShieldConfig from a (possibly partial) mapping; missing keys take the defaults."""
    return from_mapping(ShieldConfig, data or {})


def load_config(path: str | Path | Mapping[str, Any] | ShieldConfig | None = None,
                overrides: Mapping[str, Any] | None = None) -> ShieldConfig:
    """The defaults; or a YAML file (a path or a name under align2act/configs/shield/) or a mapping over
    them; or a ShieldConfig as it is. Then `overrides` (same nesting) over that."""
    config = load(ShieldConfig, path)
    return overlay(config, overrides) if overrides else config
