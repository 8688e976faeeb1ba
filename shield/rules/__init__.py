"""The shield's rules: pure functions over arrays returning typed Violations."""

from .collision import ParallelTraffic, classify, collision_rule, pair_distances, parallel_traffic, side_of
from .drivable_area import drivable_area_rule, lane_boundary_rule, prepare_boundaries, prepare_drivable_area
from .kinematics import bounds_violations, kinematics_rule, reach_violation, structure_violations
from .speed_limit import limits_at, speed_limit_rule
from .traffic_light import first_crossings, red_crossings, state_at, states_at, traffic_light_rule

__all__ = ["ParallelTraffic", "classify", "collision_rule", "pair_distances", "parallel_traffic", "side_of",
           "drivable_area_rule", "lane_boundary_rule", "prepare_boundaries", "prepare_drivable_area",
           "bounds_violations", "kinematics_rule", "reach_violation", "structure_violations", "limits_at",
           "speed_limit_rule", "first_crossings", "red_crossings", "state_at", "states_at", "traffic_light_rule"]
