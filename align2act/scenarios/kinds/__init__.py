"""One builder per scenario type: `BUILDERS[type](draft)` fills a generator.Draft."""

from __future__ import annotations

from . import junction, longtail, road

BUILDERS = {
    "starting_left_turn": junction.starting_left_turn,
    "starting_right_turn": junction.starting_right_turn,
    "starting_straight_traffic_light_intersection_traversal":
        junction.starting_straight_traffic_light_intersection_traversal,
    "stopping_with_lead": road.stopping_with_lead,
    "high_lateral_acceleration": road.high_lateral_acceleration,
    "high_magnitude_speed": road.high_magnitude_speed,
    "low_magnitude_speed": road.low_magnitude_speed,
    "traversing_pickup_dropoff": road.traversing_pickup_dropoff,
    "waiting_for_pedestrian_to_cross": road.waiting_for_pedestrian_to_cross,
    "behind_long_vehicle": road.behind_long_vehicle,
    "stationary_in_traffic": junction.stationary_in_traffic,
    "near_multiple_vehicles": road.near_multiple_vehicles,
    "changing_lane": road.changing_lane,
    "following_lane_with_lead": road.following_lane_with_lead,
}
BUILDERS.update({name: getattr(longtail, name) for name in longtail.LONGTAIL_TYPES})
