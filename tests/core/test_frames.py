import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from align2act import frames

coord = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)


def test_convention_x_forward_y_left_ccw():
    # Ego at (10, 5) facing +y (north): a point 3 m further north is 3 m ahead (x), one to the west is left (y > 0).
    origin = np.array([10.0, 5.0, np.pi / 2])
    ahead = frames.points_to_frame(np.array([10.0, 8.0]), origin)
    left = frames.points_to_frame(np.array([7.0, 5.0]), origin)
    np.testing.assert_allclose(ahead, [3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(left, [0.0, 3.0], atol=1e-12)
    # A global heading of pi (west) is a left turn of +pi/2 in this frame (counter-clockwise positive).
    pose = frames.poses_to_frame(np.array([0.0, 0.0, np.pi]), origin)
    assert np.isclose(pose[2], np.pi / 2)


def test_wrap_angle_range():
    a = frames.wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 0.0, -3 * np.pi / 2]))
    np.testing.assert_allclose(a, [np.pi, np.pi, np.pi, 0.0, np.pi / 2])
    assert np.all(a > -np.pi) and np.all(a <= np.pi)


@given(coord, coord, angle, coord, coord, angle)
def test_pose_round_trip(ox, oy, oh, px, py, ph):
    origin = np.array([ox, oy, oh])
    pose = np.array([px, py, ph])
    back = frames.poses_from_frame(frames.poses_to_frame(pose, origin), origin)
    np.testing.assert_allclose(back[:2], pose[:2], atol=1e-6)
    assert abs(frames.wrap_angle(back[2] - ph)) < 1e-9


def test_vectors_rotate_without_translation():
    origin = np.array([100.0, -50.0, np.pi / 2])
    v = frames.vectors_to_frame(np.array([0.0, 2.0]), origin)
    np.testing.assert_allclose(v, [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(frames.vectors_from_frame(v, origin), [0.0, 2.0], atol=1e-12)


def test_rear_axle_to_center_and_corners():
    pose = np.array([0.0, 0.0, 0.0])
    center = frames.rear_axle_to_center(pose, 1.461)
    np.testing.assert_allclose(center, [1.461, 0.0, 0.0])
    corners = frames.box_corners(center, 5.176, 2.297)
    # Front bumper 1.461 + 2.588 = 4.049 m ahead of the rear axle, rear bumper 1.127 m behind it.
    assert np.isclose(corners[:, 0].max(), 4.049) and np.isclose(corners[:, 0].min(), -1.127)
    assert np.isclose(corners[:, 1].max(), 2.297 / 2)
    np.testing.assert_allclose(frames.center_to_rear_axle(center, 1.461), pose, atol=1e-12)


def test_unwrap_equals_numpys_unwrap():
    """frames.unwrap (one compiled pass) equals np.unwrap to the bit: jumps past pi either way, exactly pi,
    slow drifts, one sample, none."""
    from align2act.core.frames import _unwrap, unwrap, wrap_angle

    rng = np.random.default_rng(1)
    cases = [np.cumsum(rng.normal(0, 1.5, 200)), wrap_angle(np.cumsum(rng.normal(0, 0.3, 300))),
             np.array([0.0, np.pi, 0.0, -np.pi, 2 * np.pi, -3.0, 3.0]), np.array([1.0]), np.zeros(0)]
    for a in cases:
        assert np.array_equal(unwrap(a), np.unwrap(a))
        if a.size:
            py = np.empty_like(a)
            _unwrap.py_func(a, py)
            assert np.array_equal(py, np.unwrap(a))


def test_pose_transforms_are_the_point_transforms_and_wrap_angle_bit_for_bit():
    # the compiled pose transforms against their numpy forms, exactly (the closed loop is compared bit for bit)
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.normal(0, 300, 500), rng.normal(0, 300, 500), rng.uniform(-12, 12, 500)])
    poses[:4, 2] = [np.pi, -np.pi, 3 * np.pi, 0.0]
    for origin in (np.array([12.5, -7.25, 2.9]), np.array([0.0, 0.0, np.pi]), np.array([-3.0, 4.0, -0.1])):
        local = frames.poses_to_frame(poses, origin)
        np.testing.assert_array_equal(local[:, :2], frames.points_to_frame(poses[:, :2], origin))
        np.testing.assert_array_equal(local[:, 2], frames.wrap_angle(poses[:, 2] - origin[2]))
        back = frames.poses_from_frame(local.reshape(50, 10, 3), origin)
        np.testing.assert_array_equal(back.reshape(-1, 3)[:, :2], frames.points_from_frame(local[:, :2], origin))
        np.testing.assert_array_equal(back.reshape(-1, 3)[:, 2], frames.wrap_angle(local[:, 2] + origin[2]))
    assert frames.poses_to_frame(np.array([1.0, 2.0, 0.5]), np.zeros(3)).shape == (3,)


def test_wrap_angle_compiled_pass_equals_numpys_form_bit_for_bit():
    # the array path is one compiled pass; numpy's np.mod form is its reference (edges: mod rounding up to 2 pi,
    # exactly +-pi, multiples of 2 pi, large values, nan), in any shape and memory layout
    from align2act.core.frames import _wrap_reference, wrap_angle

    rng = np.random.default_rng(7)
    a = np.concatenate([rng.uniform(-50, 50, 2000), rng.normal(0, 1e6, 200),
                        [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 2 * np.pi, 0.0, -0.0, np.nextafter(-np.pi, 0),
                         np.nextafter(np.pi, 4), -1e-300, np.nan]])
    np.testing.assert_array_equal(wrap_angle(a), _wrap_reference(a))
    grid = a[:2200].reshape(44, 50)
    for view in (grid, grid.T, grid[::3, 1::2]):
        out = wrap_angle(view)
        assert out.shape == view.shape
        np.testing.assert_array_equal(out, _wrap_reference(view))
    assert wrap_angle(np.zeros(0)).shape == (0,)
    assert isinstance(wrap_angle(np.float64(7.0)), float) and wrap_angle(np.float64(7.0)) == _wrap_reference(7.0)
