"""Our metrics against nuPlan's own expected values (`../shared/fixtures/nuplan-metrics/`, atol 1e-2).

Known differences, each asserted below so a change is noticed:
- ego_is_comfortable.json expects False: in nuPlan's test the six sub-metrics are never computed, so their
  `within_bound_status` keeps its initial False. Every bound holds on that scene, and we report True.
- Collisions: whether a lateral collision is at fault depends on nuPlan's map (is the ego between lanes?).
  Without the map we pass the flag: between lanes for active_lateral_collision (the ego is changing lanes
  there), in its lane elsewhere; types, counts per class and energies do not depend on the map.
- TTC: the map only decides whether lateral agents count; every fixture gives the same value either way.
"""

from __future__ import annotations

import numpy as np
import pytest

from align2act.metrics.collisions import find_collisions
from align2act.metrics.comfort import (
    COMFORT_BOUNDS,
    comfort_from_states,
    comfort_signals,
    ego_mean_speed,
    signal_statistics,
)
from align2act.metrics.ttc import time_to_collision
from tests.metrics.nuplan_fixture import FIXTURES, load

pytestmark = pytest.mark.skipif(not FIXTURES.is_dir(), reason=f"nuPlan fixtures not found at {FIXTURES}")
ATOL = 1e-2

# fixture -> (our signal, the bounds nuPlan's test used for its BOOLEAN statistic or None)
SIGNALS = {
    "ego_acceleration": ("acceleration", None),
    "ego_lon_acceleration": ("lon_acceleration", (0.0, 10.0)),
    "ego_lat_acceleration": ("lat_acceleration", (-10.0, 10.0)),
    "ego_jerk": ("jerk", (-7.0, 7.0)),
    "ego_lon_jerk": ("lon_jerk", (-8.0, 8.0)),
    "ego_yaw_rate": ("yaw_rate", (-5.0, 5.0)),
    "ego_yaw_acceleration": ("yaw_acceleration", (-3.0, 3.0)),
}


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_comfort_signal_statistics_and_series_match(name):
    scene = load(f"{name}/{name}.json")
    signal, bounds = SIGNALS[name]
    values = comfort_signals(scene.ego_states, scene.times)[signal]
    stats = signal_statistics(values)
    ours = {"MAX": stats["max"], "MIN": stats["min"], "MEAN": stats["mean"], "P90": stats["p90"]}
    if bounds is not None:
        ours["BOOLEAN"] = bool(np.all((values > bounds[0]) & (values < bounds[1])))
    assert len(scene.expected["statistics"]) == len(ours)
    for kind, expected in scene.expected["statistics"]:
        assert np.isclose(ours[kind], expected, atol=ATOL), (kind, ours[kind], expected)
    series = scene.expected["time_series"]
    np.testing.assert_allclose(scene.times * 1e6, series["time_stamps"])
    np.testing.assert_array_equal(np.round(values, 2) + 0.0, np.array(series["values"]) + 0.0)


def test_ego_is_comfortable_fixture_documented_difference():
    scene = load("ego_is_comfortable/ego_is_comfortable.json")
    assert scene.expected["statistics"] == [["BOOLEAN", False]]  # an artifact of nuPlan's test (module doc)
    result = comfort_from_states(scene.ego_states, scene.times)
    assert result.score == 1.0 and set(result.within) == set(COMFORT_BOUNDS) and all(result.within.values())
    # Independent evidence that every bound holds: the largest |value| of each signal is far inside.
    lon = result.statistics["lon_acceleration"]
    assert max(abs(lon["max"]), abs(lon["min"])) < 1.0
    assert abs(result.statistics["jerk"]["max"]) < 1.0 and abs(result.statistics["yaw_rate"]["max"]) < 1e-6


def test_ego_mean_speed_matches():
    scene = load("ego_mean_speed/ego_mean_speed.json")
    assert np.isclose(ego_mean_speed(scene.ego_states), scene.statistic("VALUE"), atol=ATOL)


COLLISIONS = {  # fixture -> (ego between lanes?, expected collision types in order)
    "no_collision": (False, []),
    "active_front_collision": (False, ["active_front_collision"]),
    "active_lateral_collision": (True, ["active_lateral_collision"]),
    "active_rear_collision": (False, ["active_rear_collision"]),
    "stopped_ego_collision": (False, ["stopped_ego_collision"]),
    "stopped_track_collision": (False, ["stopped_track_collision"]),
    "multiple_collisions": (False, ["active_lateral_collision", "active_front_collision", "active_front_collision"]),
}


def _collisions(scene, between_lanes: bool):
    return find_collisions(scene.times, scene.ego_states, scene.agent_ids, scene.agent_types, scene.agent_sizes,
                           scene.agent_states, scene.agent_valid, np.full(len(scene.times), not between_lanes))


@pytest.mark.parametrize("name", sorted(COLLISIONS))
def test_collision_statistics_match(name):
    scene = load(f"no_ego_at_fault_collision/{name}.json")
    between_lanes, types = COLLISIONS[name]
    result = _collisions(scene, between_lanes)
    assert [e.collision_type for e in result.events] == types
    # nuPlan: BOOLEAN no at-fault, COUNT total, COUNT VRUs / vehicles / objects, then energy MAX/MIN/MEAN.
    assert (result.num_at_fault == 0) == scene.statistic("BOOLEAN")
    assert result.num_at_fault == scene.statistic("COUNT", 0)
    assert [result.at_fault_counts[c] for c in ("vrus", "vehicles", "objects")] == [
        scene.statistic("COUNT", i) for i in (1, 2, 3)]
    energies = [e.ego_delta_v for e in result.events if e.at_fault]
    if energies:
        assert np.isclose(max(energies), scene.statistic("MAX"), atol=ATOL)
        assert np.isclose(min(energies), scene.statistic("MIN"), atol=ATOL)
        assert np.isclose(np.mean(energies), scene.statistic("MEAN"), atol=ATOL)
    assert result.score == (1.0 if result.num_at_fault == 0 else 0.0)


def test_lateral_collision_fault_depends_only_on_the_lane_flag():
    scene = load("no_ego_at_fault_collision/active_lateral_collision.json")
    assert _collisions(scene, between_lanes=False).num_at_fault == 0  # in its lane: the other car's fault
    assert _collisions(scene, between_lanes=True).num_at_fault == 1


@pytest.mark.parametrize("name", ["ego_stopped", "in_collision", "no_collisions", "no_relevant_tracks",
                                  "time_to_collision_above_threshold"])
@pytest.mark.parametrize("between_lanes", [False, True])
def test_time_to_collision_matches(name, between_lanes):
    scene = load(f"time_to_collision_within_bound/{name}.json")
    p = scene.raw["metric_parameters"]
    in_lane = np.full(len(scene.times), not between_lanes)
    collisions = _collisions(scene, between_lanes)
    result = time_to_collision(scene.times, scene.ego_states, scene.agent_ids, scene.agent_types, scene.agent_sizes,
                               scene.agent_states, scene.agent_valid, in_lane, np.zeros(len(in_lane), bool),
                               collisions, time_step=p["time_step_size"], horizon=p["time_horizon"],
                               least_min_ttc=p["least_min_ttc"])
    expected_min = scene.statistic("MIN")
    if np.isinf(expected_min):
        assert np.isinf(result.min_ttc)
    else:
        assert np.isclose(result.min_ttc, expected_min, atol=ATOL)
    assert bool(result.score) == scene.statistic("BOOLEAN")
    np.testing.assert_allclose(result.ttc, scene.expected["time_series"]["values"], atol=ATOL)
