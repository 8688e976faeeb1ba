"""align2act.core.frames / geometry / vehicle / types: the one wrap, the corner order, the ego footprint."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from align2act.core import types as core_types
from align2act.core.frames import wrap_angle
from align2act.core.geometry import box_corners, center_to_rear_axle, ego_corners, rear_axle_to_center
from align2act.core.vehicle import PACIFICA, VehicleParameters

angles = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(angles)
def test_wrap_is_in_half_open_range_and_a_multiple_of_two_pi_away(a):
    w = wrap_angle(a)
    assert isinstance(w, float)
    assert -math.pi < w <= math.pi
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9 * max(1.0, abs(a))


@settings(max_examples=100, deadline=None)
@given(st.lists(angles, min_size=1, max_size=20))
def test_scalar_fast_path_matches_array_path(values):
    arr = wrap_angle(np.array(values))
    assert arr.shape == (len(values),)
    np.testing.assert_array_equal(arr, [wrap_angle(v) for v in values])
    assert np.all(arr > -np.pi) and np.all(arr <= np.pi)


def test_wrap_edges_map_to_plus_pi():
    for a in (math.pi, -math.pi, 3 * math.pi, -3 * math.pi, np.nextafter(math.pi, 4.0), np.nextafter(-math.pi, -4.0)):
        w = wrap_angle(float(a))
        assert -math.pi < w <= math.pi, a
    assert wrap_angle(-math.pi) == math.pi
    np.testing.assert_array_equal(wrap_angle(np.array([-math.pi, math.pi])), [math.pi, math.pi])
    assert wrap_angle(np.float64(0.5)) == 0.5 and wrap_angle(np.array(7.0)) == pytest.approx(7.0 - 2 * math.pi)


def test_box_corner_order_is_fl_rl_rr_fr_counter_clockwise():
    # a 4 x 2 box at (10, 5) facing +y: its front is north, its left is west
    c = box_corners(np.array([10.0, 5.0, math.pi / 2]), 4.0, 2.0)
    np.testing.assert_allclose(c, [[9.0, 7.0], [9.0, 3.0], [11.0, 3.0], [11.0, 7.0]], atol=1e-12)
    x, y = c[:, 0], c[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(8.0)  # CCW: positive area


def test_box_corners_broadcast_sizes_and_batches():
    rng = np.random.default_rng(0)
    centers = rng.normal(size=(3, 5, 3))
    lengths, widths = rng.uniform(1, 5, (3, 5)), rng.uniform(1, 3, (3, 5))
    got = box_corners(centers, lengths, widths)
    assert got.shape == (3, 5, 4, 2)
    for i in range(3):
        for j in range(5):
            np.testing.assert_array_equal(got[i, j], box_corners(centers[i, j], lengths[i, j], widths[i, j]))
    # sides have the requested lengths
    np.testing.assert_allclose(np.linalg.norm(got[..., 0, :] - got[..., 1, :], axis=-1), lengths)
    np.testing.assert_allclose(np.linalg.norm(got[..., 1, :] - got[..., 2, :], axis=-1), widths)


def test_rear_axle_centre_round_trip_and_ego_footprint():
    poses = np.array([[0.0, 0.0, 0.0], [3.0, -2.0, 2.5]])
    centers = rear_axle_to_center(poses, PACIFICA.rear_axle_to_center)
    np.testing.assert_allclose(centers[0], [1.461, 0.0, 0.0])
    np.testing.assert_allclose(center_to_rear_axle(centers, PACIFICA.rear_axle_to_center), poses, atol=1e-12)
    fp = ego_corners(poses[0], PACIFICA)
    assert fp[:, 0].max() == pytest.approx(PACIFICA.front_length)         # front bumper 4.049 m ahead
    assert fp[:, 0].min() == pytest.approx(-PACIFICA.rear_axle_to_rear_bumper)
    assert fp[:, 1].max() == pytest.approx(PACIFICA.width / 2)
    inflated = ego_corners(poses[0], PACIFICA, inflate=0.5)
    assert inflated[:, 0].max() == pytest.approx(PACIFICA.front_length + 0.5)
    # full ego state rows (S, 11) work too: only the pose columns are read
    states = np.zeros((2, core_types.EGO_STATE_DIM))
    states[:, :3] = poses
    states[:, 3:] = 7.0
    np.testing.assert_array_equal(ego_corners(states, PACIFICA), ego_corners(poses, PACIFICA))


def test_vehicle_is_the_pacifica_once_and_rejects_nonsense():
    assert (PACIFICA.length, PACIFICA.width, PACIFICA.wheelbase) == (5.176, 2.297, 3.089)
    assert PACIFICA.rear_axle_to_center == 1.461 and PACIFICA.front_length == pytest.approx(4.049)
    with pytest.raises(ValueError, match="wheelbase"):
        VehicleParameters(wheelbase=0.0)
    with pytest.raises(ValueError, match="length"):
        VehicleParameters(length="5")
    with pytest.raises(ValueError, match="rear_axle_to_rear_bumper"):
        VehicleParameters(length=2.0, rear_axle_to_rear_bumper=2.5)


def test_one_definition_of_types_vehicle_and_wrap_across_packages():
    import align2act.frames
    import align2act.types
    import align2act.vehicle
    import mpc
    import mpc.config
    import shield
    import shield.geometry
    import shield.types

    assert shield.types.AgentType is align2act.types.AgentType is core_types.AgentType
    assert shield.types.LightState is align2act.types.LightState is core_types.LightState
    assert (mpc.VehicleParameters is mpc.config.VehicleParameters is align2act.vehicle.VehicleParameters
            is VehicleParameters)
    assert shield.geometry.wrap_angle is align2act.frames.wrap_angle is wrap_angle
    assert shield.geometry.box_corners is align2act.frames.box_corners is box_corners
    ego = shield.EgoSpec(np.zeros(3), 0.0)
    assert (ego.length, ego.width, ego.wheelbase, ego.rear_axle_to_center) == (
        PACIFICA.length, PACIFICA.width, PACIFICA.wheelbase, PACIFICA.rear_axle_to_center)


def test_box_corners_compiled_pass_equals_numpy():
    """Many boxes of one size take the compiled pass; they equal the numpy path (boxes given one by one)."""
    from align2act.core.geometry import _COMPILED_FROM, _corners

    rng = np.random.default_rng(2)
    c = np.concatenate([rng.normal(0, 50, (3, 40, 2)), rng.uniform(-4, 4, (3, 40, 1))], axis=-1)
    assert c.shape[0] * c.shape[1] >= _COMPILED_FROM
    many = box_corners(c, 4.8, 2.1)
    one_by_one = np.stack([[box_corners(c[i, j], 4.8, 2.1) for j in range(40)] for i in range(3)])
    np.testing.assert_allclose(many, one_by_one, atol=1e-12)
    py = np.empty((120, 4, 2))
    _corners.py_func(c.reshape(-1, 3), 2.4, 1.05, py)
    np.testing.assert_allclose(py.reshape(many.shape), many, atol=1e-12)


def test_box_corners_sized_compiled_pass_equals_numpy_to_the_bit():
    """Many boxes with a size each (the agents' predicted boxes, sizes broadcast over time) take the compiled
    pass; it equals the numpy path (boxes given one by one) to the bit."""
    from align2act.core.geometry import _COMPILED_FROM, _corners_sized

    rng = np.random.default_rng(3)
    c = np.concatenate([rng.normal(0, 50, (6, 30, 2)), rng.uniform(-4, 4, (6, 30, 1))], axis=-1)
    lengths, widths = rng.uniform(0.5, 12.0, (6, 1)), rng.uniform(0.5, 3.0, (6, 1))
    assert c.shape[0] * c.shape[1] >= _COMPILED_FROM
    many = box_corners(c, lengths, widths)
    one_by_one = np.stack([[box_corners(c[i, j], lengths[i, 0], widths[i, 0]) for j in range(30)] for i in range(6)])
    np.testing.assert_array_equal(many, one_by_one)
    py = np.empty((180, 4, 2))
    _corners_sized.py_func(c.reshape(-1, 3), np.repeat(0.5 * lengths[:, 0], 30), np.repeat(0.5 * widths[:, 0], 30), py)
    np.testing.assert_array_equal(py.reshape(many.shape), many)
    # sizes that broadcast to more boxes than the centres give take the numpy path
    assert box_corners(c[0, 0], rng.uniform(1, 2, (70,)), 2.0).shape == (70, 4, 2)


def test_ego_footprints_equal_centres_corners_and_headings_by_numpy():
    """ego_footprints (one compiled pass) equals rear_axle_to_center, box_corners and np.cos / np.sin of the
    headings to the bit, for a batch of candidates and for a single short one (box_corners' numpy path)."""
    from align2act.core.geometry import _footprints, ego_footprints

    rng = np.random.default_rng(2)
    for shape in ((7, 80), (1, 3)):
        poses = np.concatenate([rng.normal(0, 50, shape + (2,)), rng.uniform(-7, 7, shape + (1,))], axis=-1)
        centers, corners, cos, sin = ego_footprints(poses, 1.461, 5.176, 2.297)
        want = rear_axle_to_center(poses, 1.461)
        assert np.array_equal(centers, want)
        assert np.array_equal(corners, box_corners(want, 5.176, 2.297))
        assert np.array_equal(cos, np.cos(poses[..., 2])) and np.array_equal(sin, np.sin(poses[..., 2]))
        outs = [np.empty_like(a) for a in (centers, corners, cos, sin)]
        _footprints.py_func(np.ascontiguousarray(poses), 1.461, 0.5 * 5.176, 0.5 * 2.297, *outs)
        assert all(np.array_equal(a, b) for a, b in zip(outs, (centers, corners, cos, sin)))


def test_box_footprints_equal_box_corners_and_headings_by_numpy():
    """box_footprints (the agents' boxes at the scorer's times, one compiled pass) equals box_corners with a
    size per agent and np.cos / np.sin of the headings to the bit; its loop as Python equals it compiled."""
    from align2act.core.geometry import _box_footprints, box_footprints

    rng = np.random.default_rng(5)
    for n, t in ((9, 17), (1, 2), (0, 16)):
        c = np.concatenate([rng.normal(0, 60, (n, t, 2)), rng.uniform(-7, 7, (n, t, 1))], axis=-1)
        sizes = rng.uniform(0.5, 20.0, (n, 2))
        corners, cos, sin = box_footprints(c, sizes[:, 0], sizes[:, 1])
        assert np.array_equal(corners, box_corners(c, sizes[:, 0, None], sizes[:, 1, None]))
        assert np.array_equal(cos, np.cos(c[..., 2])) and np.array_equal(sin, np.sin(c[..., 2]))
        outs = [np.empty_like(a) for a in (corners, cos, sin)]
        _box_footprints.py_func(c, 0.5 * sizes[:, 0], 0.5 * sizes[:, 1], *outs)
        assert all(np.array_equal(a, b) for a, b in zip(outs, (corners, cos, sin)))
