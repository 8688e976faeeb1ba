"""MapData's lane queries against their plain per-lane definitions, on the built-in maps."""

import numpy as np
import pytest

from align2act.map import polyline_headings
from align2act.scenarios.registry import get_scenario, list_scenarios


def _nearest_lane_scan(map_data, pose, heading_weight=2.0):
    """The definition: for each lane in order, its nearest centerline vertex (first of equals) and that
    vertex's heading; the lane of the smallest cost, the first of equals; -1 if none is finite."""
    best, best_cost = -1, np.inf
    for lane_id, lane in map_data.lanes.items():
        d = np.linalg.norm(lane.centerline - pose[:2], axis=1)
        i = int(np.argmin(d))
        heading = polyline_headings(lane.centerline)[i]
        diff = abs(np.arctan2(np.sin(pose[2] - heading), np.cos(pose[2] - heading)))
        cost = d[i] + heading_weight * diff
        if cost < best_cost:
            best, best_cost = lane_id, cost
    return best


@pytest.mark.parametrize("sid", list_scenarios("builtin-test14")[::20] + list_scenarios("builtin-longtail")[::25])
def test_nearest_lane_equals_the_per_lane_scan(sid):
    sc = get_scenario(sid)
    rng = np.random.default_rng(0)
    xy = sc.ego_states[:, :2]
    lo, hi = xy.min(0) - 30.0, xy.max(0) + 30.0
    poses = np.column_stack([rng.uniform(lo, hi, (200, 2)), rng.uniform(-4.0, 4.0, 200)])
    poses = np.concatenate([poses, sc.ego_states[::7, :3]])
    for pose in poses:
        assert sc.map.nearest_lane(pose) == _nearest_lane_scan(sc.map, pose)
    # exactly on a vertex shared by two lanes (a lane's end is its successor's start): ties go to the first
    lane = next(iter(sc.map.lanes.values()))
    p = np.array([*lane.centerline[-1], 0.3])
    assert sc.map.nearest_lane(p) == _nearest_lane_scan(sc.map, p)
    nan_pose = np.array([np.nan, 0.0, 0.0])
    assert sc.map.nearest_lane(nan_pose) == -1 == _nearest_lane_scan(sc.map, nan_pose)


@pytest.mark.parametrize("sid", list_scenarios("builtin-test14")[::20] + list_scenarios("builtin-longtail")[::25])
def test_lanes_containing_equals_the_tree_predicate_query(sid):
    import shapely

    sc = get_scenario(sid)
    rng = np.random.default_rng(1)
    xy = sc.ego_states[:, :2]
    pts = np.concatenate([rng.uniform(xy.min(0) - 10.0, xy.max(0) + 10.0, (300, 2)), xy[::5],
                          next(iter(sc.map.lanes.values())).left_boundary[:3]])   # on a boundary: touching counts
    tree, ids = sc.map._lane_tree
    for p in pts:
        want = [ids[i] for i in tree.query(shapely.Point(p[0], p[1]), predicate="intersects")]
        assert sc.map.lanes_containing(p) == want
