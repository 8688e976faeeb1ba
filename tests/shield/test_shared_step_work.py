"""Work shared within a planning step gives the same results as doing it separately: the batched rule plans
of several configs, the grouped scorer, the shield on the caller's PreparedScene, and its lazy score."""

import dataclasses

import numpy as np
import pytest

from shield import (
    AgentPredictions,
    AgentType,
    CandidateTrajectory,
    EgoSpec,
    Shield,
    ShieldConfig,
    plan_with_rules,
    plan_with_rules_multi,
    score_proposals,
)
from shield.check import PreparedScene
from shield.proposals import _blend_only
from tests.builders import H, red_light, road_map, straight


def _blended(cfg: ShieldConfig, k: float) -> ShieldConfig:
    return dataclasses.replace(cfg, proposals=dataclasses.replace(cfg.proposals, error_blend_curvature=k))


def _scene(kind: str):
    """Ego off the centreline and turned a little (so the blend matters), with a lead car, a crossing
    pedestrian, a red light or nothing."""
    ego = EgoSpec(np.array([0.0, 0.6, 0.05]), 9.0, 0.4)
    agents, lights = None, None
    if kind == "lead":
        boxes = np.zeros((1, H.size, 3))
        boxes[0, :, 0] = 30.0 + 4.0 * H
        agents = AgentPredictions(np.array([3]), np.array([AgentType.VEHICLE]), np.array([[4.6, 1.9]]), boxes, H)
    elif kind == "crossing":
        boxes = np.zeros((2, H.size, 3))
        boxes[0, :, 0], boxes[0, :, 1], boxes[0, :, 2] = 25.0, -6.0 + 1.4 * H, np.pi / 2
        boxes[1, :, 0], boxes[1, :, 1] = 45.0 + 8.0 * H, 3.5   # the next lane: never an obstacle here
        agents = AgentPredictions(np.array([4, 5]), np.array([AgentType.PEDESTRIAN, AgentType.VEHICLE]),
                                  np.array([[0.6, 0.6], [4.6, 1.9]]), boxes, H)
    elif kind == "red":
        lights = red_light(35.0)
    return ego, agents, lights, road_map()


@pytest.mark.parametrize("kind", ["free", "lead", "crossing", "red"])
def test_multi_config_plans_equal_separate_plans(kind):
    ego, agents, lights, map_ = _scene(kind)
    base = ShieldConfig()
    cfgs = [_blended(base, 0.15), base]
    prep = PreparedScene(ego, agents, lights, map_)
    multi = plan_with_rules_multi(prep, cfgs)
    for cfg, got in zip(cfgs, multi):
        alone = plan_with_rules(ego, map_, agents, lights, cfg, prep=PreparedScene(ego, agents, lights, map_))
        assert np.array_equal(got.poses, alone.poses) and np.array_equal(got.speeds, alone.speeds)
        assert got.score == alone.score and got.lateral_offset == alone.lateral_offset
        for f in dataclasses.fields(alone.scores):
            assert np.array_equal(getattr(got.scores, f.name), getattr(alone.scores, f.name)), f.name
    # the blend changes the candidates: the shared rollout did not make the two sets one
    assert not np.array_equal(multi[0].candidates.poses, multi[1].candidates.poses)


def test_configs_that_differ_elsewhere_are_rolled_out_apart():
    base = ShieldConfig()
    other = dataclasses.replace(_blended(base, 0.15), accel_max=base.accel_max - 0.5)
    assert _blend_only(base, _blended(base, 0.15)) and _blend_only(base, base)
    assert not _blend_only(base, other)
    ego, agents, lights, map_ = _scene("lead")
    prep = PreparedScene(ego, agents, lights, map_)
    for cfg, got in zip([other, base], plan_with_rules_multi(prep, [other, base])):
        alone = plan_with_rules(ego, map_, agents, lights, cfg)
        assert np.array_equal(got.poses, alone.poses) and got.score == alone.score


@pytest.mark.parametrize("kind", ["lead", "red"])
def test_shield_on_the_callers_prepared_scene_and_its_lazy_score(kind):
    ego, agents, lights, map_ = _scene(kind)
    t, p = straight(12.0)
    p[:, 1] = 0.6
    sh = Shield(ShieldConfig())
    own = sh.check_and_correct(ego, CandidateTrajectory(t, p), agents, lights, map_)
    prep = PreparedScene(ego, agents, lights, map_)
    shared = sh.check_and_correct(ego, CandidateTrajectory(t, p), agents, lights, map_, prep=prep)
    assert own.level == shared.level and own.level.name != "NONE"
    assert np.array_equal(own.poses, shared.poses) and own.chain_step == shared.chain_step
    expected = float(score_proposals(prep, shared.times, shared.poses[None], sh.cfg).total[0])
    assert shared.score == expected and own.score == expected and not shared.errors


def test_near_distances_equal_distance_to_the_whole_area():
    import shapely

    from shield.rules.drivable_area import _buffered, near_distances, outside_distances

    # a large area with a hole (its ring counts) and a second part far away
    road = shapely.union_all([shapely.box(0, -5, 400, 5), shapely.box(195, -200, 205, 200)])
    area = shapely.MultiPolygon([shapely.Polygon(road.exterior, [[(50, -1), (60, -1), (60, 1), (50, 1)]]),
                                 shapely.box(1000, 0, 1010, 10)])
    shapely.prepare(area)
    rng = np.random.default_rng(3)
    pts = np.concatenate([[200.0, 5.0] + rng.normal(0, 0.4, (300, 2)), [55.0, 1.0] + rng.normal(0, 0.4, (300, 2))])
    out = ~shapely.contains_xy(area, pts[:, 0], pts[:, 1])
    band = out & shapely.contains_xy(_buffered(area, 0.3), pts[:, 0], pts[:, 1])
    assert band.sum() > 50
    exact = shapely.distance(area, shapely.points(pts[band]))
    assert np.array_equal(near_distances(area, pts[band], 0.35), exact)
    # the compiled minimum over the same segments (GEOS's point-to-segment formula) equals GEOS's distance to
    # the kept segments, outside the area and inside it (the distance to the ring there), and its reference
    # loop equals it over all segments
    from shield.rules.drivable_area import _segment_distances, _segments

    near = np.abs(shapely.distance(shapely.boundary(area), shapely.points(pts))) < 0.35
    assert near.sum() > 100 and (near & ~out).sum() > 20
    np.testing.assert_allclose(near_distances(area, pts[near], 0.35, compiled=True),
                               near_distances(area, pts[near], 0.35), rtol=0, atol=1e-12)
    segs = _segments(area)[0]
    ref, fast = np.empty(40), np.empty(40)
    _segment_distances.py_func(pts[:40], segs, ref)
    _segment_distances(pts[:40], segs, fast)
    np.testing.assert_allclose(ref, shapely.distance(shapely.boundary(area), shapely.points(pts[:40])), rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(ref, fast)
    d = outside_distances(area, pts, 0.3)
    assert np.array_equal(d[band], exact) and (d[~out] == 0).all() and np.isinf(d[out & ~band]).all()


def test_cell_grid_answers_as_the_exact_query():
    """outside_distances with its cell grid (warm and cold) equals the query of every point, on curved areas
    (arcs of a ring road, a hole, a far part) and points scattered across inside, band and far outside."""
    import shapely

    from shield.rules.drivable_area import outside_distances, outside_distances_exact

    ring = shapely.Point(0, 0).buffer(60.0, quad_segs=32).difference(shapely.Point(0, 0).buffer(52.0, quad_segs=32))
    spur = shapely.LineString([(55, 0), (140, 30), (160, 90)]).buffer(3.5)
    area = shapely.MultiPolygon(list(shapely.get_parts(shapely.union_all([ring, spur]))) +
                                [shapely.box(300, 300, 310, 320)])
    shapely.prepare(area)
    rng = np.random.default_rng(7)
    edge = shapely.get_coordinates(shapely.get_exterior_ring(shapely.get_parts(area)))
    for tol in (0.3, 0.0):
        for _ in range(3):  # the second and third call find their cells classified
            pts = np.concatenate([edge[rng.integers(0, len(edge), 4000)] + rng.normal(0, 0.6, (4000, 2)),
                                  rng.uniform(-80, 320, (2000, 2))])
            fast, exact = outside_distances(area, pts, tol), outside_distances_exact(area, pts, tol)
            assert np.array_equal(fast, exact)
            assert (fast == 0).sum() > 1000 and np.isinf(fast).sum() > 1000
            assert tol == 0 or ((fast > 0) & (fast < 1)).sum() > 200   # the band, answered exactly


def test_any_beyond_answers_as_the_exact_query():
    """any_beyond (cell classes, NEAR cells decided by their centre's signed distance, the rest queried) equals
    the exact query's any-corner-beyond per row, on the ring road of the test above; rows whose points lie
    along the boundary (most NEAR) and the grid's decisions both occur."""
    import shapely

    from shield.rules.drivable_area import _cell_grid, any_beyond, outside_distances_exact

    ring = shapely.Point(0, 0).buffer(60.0, quad_segs=32).difference(shapely.Point(0, 0).buffer(52.0, quad_segs=32))
    spur = shapely.LineString([(55, 0), (140, 30), (160, 90)]).buffer(3.5)
    area = shapely.union_all([ring, spur])
    shapely.prepare(area)
    rng = np.random.default_rng(11)
    edge = shapely.get_coordinates(shapely.get_exterior_ring(shapely.get_parts(area)))
    for tol in (0.3, 0.0):
        decided = 0
        for _ in range(3):
            # 400 rows of 16 points: a short walk along / across the boundary
            start = edge[rng.integers(0, len(edge), 400)] + rng.normal(0, 0.5, (400, 2))
            pts = start[:, None, :] + np.cumsum(rng.normal(0, 0.08, (400, 16, 2)), axis=1)
            fast = any_beyond(area, pts, tol)
            exact = (outside_distances_exact(area, pts.reshape(-1, 2), tol) > tol).reshape(400, -1).any(axis=1)
            assert np.array_equal(fast, exact)
            assert 50 < fast.sum() < 350
            dec = _cell_grid(area, tol).beyond(pts.reshape(-1, 2))
            decided += int(((dec != 2) & (_cell_grid(area, tol).classify(pts.reshape(-1, 2)) == 3)).sum())
        assert decided > 1000    # NEAR cells' points answered without a query


def test_cell_grid_blocks_classify_every_cell_by_its_centre():
    """Cells are classified a block at a time around the queried points; every classified cell (queried or
    not) has the class its own centre's tests give, and all three classes occur."""
    import shapely

    from shield.rules.drivable_area import _CellGrid

    ring = shapely.Point(0, 0).buffer(60.0, quad_segs=32).difference(shapely.Point(0, 0).buffer(52.0, quad_segs=32))
    spur = shapely.LineString([(55, 0), (140, 30), (160, 90)]).buffer(3.5)
    area = shapely.union_all([ring, spur, shapely.box(-70, -70, 70, -62)])
    shapely.prepare(area)
    grid = _CellGrid(area, 0.3)
    rng = np.random.default_rng(5)
    grid.classify(np.concatenate([rng.uniform(-80, 170, (3000, 2)), [[grid.x0 + 1e-3, grid.y0 + 1e-3]]]))
    cls = grid.cls.reshape(-1)
    cells = np.flatnonzero(cls != _CellGrid.UNKNOWN)
    cx = grid.x0 + (cells % grid.nx + 0.5) * grid.h
    cy = grid.y0 + (cells // grid.nx + 0.5) * grid.h
    want = np.full(cells.size, _CellGrid.NEAR, np.int8)
    want[shapely.contains_xy(grid.eroded, cx, cy)] = _CellGrid.INSIDE
    want[~shapely.contains_xy(grid.grown, cx, cy)] = _CellGrid.FAR
    np.testing.assert_array_equal(cls[cells], want)
    for kind in (_CellGrid.INSIDE, _CellGrid.FAR, _CellGrid.NEAR):
        assert (want == kind).sum() > 1000
