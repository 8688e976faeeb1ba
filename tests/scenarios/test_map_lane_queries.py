"""MapData.lanes_containing: the surfaces' boxes scanned compiled, the hits in the STRtree's order."""

from __future__ import annotations

import numpy as np
import shapely

from align2act.map import _boxes_containing
from align2act.scenarios.registry import get_scenario, list_scenarios


def _tree_query(map_data, q):
    """The definition: the tree's candidates for the point, in its order, kept where the surface holds it."""
    tree, ids = map_data._lane_tree
    hits = tree.query(shapely.Point(q[0], q[1]))
    hits = hits[shapely.intersects_xy(map_data._lane_polygons[hits], q[0], q[1])]
    return [ids[i] for i in hits]


def test_lanes_containing_equals_the_tree_query_in_its_order():
    """On intersection maps (where lane surfaces overlap: several hits whose order the tree decides), points
    around the expert's drive give the same lanes in the same order as the tree's query."""
    rng = np.random.default_rng(0)
    multi = 0
    for sid in list_scenarios("builtin-test14")[::20]:
        sc = get_scenario(sid)
        for p in sc.ego_states[::10, :2]:
            for q in p + rng.normal(0, 4.0, (4, 2)):
                want = _tree_query(sc.map, q)
                multi += len(want) > 1
                assert sc.map.lanes_containing(q) == want
        assert sc.map.lanes_containing(np.array([np.nan, 0.0])) == []
        far = np.asarray(shapely.total_bounds(sc.map._lane_polygons))[2:] + 100.0
        assert sc.map.lanes_containing(far) == []
    assert multi > 10   # the order was exercised


def test_boxes_containing_kernel_touching_counts():
    """The box scan counts a point on a box's edge or corner as inside (the tree's envelope test), compiled
    and as Python."""
    boxes = np.array([[0.0, 0.0, 1.0, 1.0], [1.0, 1.0, 2.0, 3.0], [5.0, 5.0, 6.0, 6.0]])
    for fn in (_boxes_containing, _boxes_containing.py_func):
        out = np.empty(3, np.int64)
        assert list(out[:fn(boxes, 1.0, 1.0, out)]) == [0, 1]
        assert list(out[:fn(boxes, 1.5, 3.0, out)]) == [1]
        assert fn(boxes, 3.0, 3.0, out) == 0
