"""align2act.core.polyline: the projection family against a brute-force reference, arc length, interpolation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from align2act.core.polyline import (
    interpolate_polyline,
    polyline_arclength,
    polyline_headings,
    project_to_polyline,
    project_to_samples,
    project_to_segments,
)


def brute_force(q, line, ends, lateral):
    """Plain-Python nearest point: every segment, one at a time."""
    n = len(line) - 1
    cum = [0.0]
    for i in range(n):
        cum.append(cum[-1] + math.dist(line[i], line[i + 1]))
    best = None
    for i in range(n):
        (ax, ay), (bx, by) = line[i], line[i + 1]
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        t = ((q[0] - ax) * dx + (q[1] - ay) * dy) / L2
        lo = -math.inf if (ends == "lines" and i == 0) else 0.0
        hi = math.inf if (ends == "lines" and i == n - 1) else 1.0
        tc = min(max(t, lo), hi)
        d = math.hypot(q[0] - (ax + tc * dx), q[1] - (ay + tc * dy))
        if best is None or d < best[0] - 1e-12:
            best = (d, i, t, tc)
    d, i, t, tc = best
    if ends == "extend" and ((i == 0 and t < 0) or (i == n - 1 and t > 1)):
        tc = t
    (ax, ay), (bx, by) = line[i], line[i + 1]
    dx, dy = bx - ax, by - ay
    L = math.hypot(dx, dy)
    cross = dx * (q[1] - ay) - dy * (q[0] - ax)
    if lateral == "line":
        lat = cross / L
    else:
        lat = math.copysign(math.hypot(q[0] - (ax + tc * dx), q[1] - (ay + tc * dy)), cross) if cross else 0.0
    return cum[i] + tc * L, lat, i


def wiggly_line(rng, n):
    heading = np.cumsum(rng.normal(0, 0.15, n - 1))
    step = rng.uniform(0.3, 3.0, n - 1)
    pts = np.zeros((n, 2))
    pts[1:, 0] = np.cumsum(step * np.cos(heading))
    pts[1:, 1] = np.cumsum(step * np.sin(heading))
    return pts


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 40), st.integers(0, 2 ** 31 - 1), st.sampled_from(["extend", "clamp", "lines"]),
       st.sampled_from(["line", "foot"]))
def test_projection_matches_brute_force(n, seed, ends, lateral):
    rng = np.random.default_rng(seed)
    line = wiggly_line(rng, n)
    q = rng.uniform(line.min(0) - 15, line.max(0) + 15, (25, 2))
    s, lat, seg = project_to_polyline(q, line, ends=ends, lateral=lateral)
    for k in range(len(q)):
        s_ref, lat_ref, seg_ref = brute_force(q[k], line, ends, lateral)
        # equally near segments may pick either: then the distance must agree
        if seg[k] == seg_ref:
            assert s[k] == pytest.approx(s_ref, abs=1e-8) and lat[k] == pytest.approx(lat_ref, abs=1e-8)
        else:
            assert abs(lat[k]) == pytest.approx(abs(lat_ref), abs=1e-8) or lateral == "line"


def test_projection_ends_and_lateral_conventions():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    # behind the start, 1 m left: extend slides onto the extension, clamp stops at 0
    q = np.array([[-3.0, 1.0]])
    assert project_to_polyline(q, line)[0][0] == pytest.approx(-3.0)
    assert project_to_polyline(q, line, ends="clamp")[0][0] == 0.0
    assert project_to_polyline(q, line, ends="clamp", lateral="foot")[1][0] == pytest.approx(math.hypot(3, 1))
    assert project_to_polyline(q, line, ends="clamp", lateral="line")[1][0] == pytest.approx(1.0)
    # right of the corner's outside: left is positive, right negative
    s, lat, seg = project_to_polyline(np.array([[5.0, -2.0], [8.0, 4.0]]), line)
    np.testing.assert_allclose(s, [5.0, 14.0])
    np.testing.assert_allclose(lat, [-2.0, 2.0])
    np.testing.assert_array_equal(seg, [0, 1])
    # far behind the start but beside the second segment: "lines" prefers the extended first segment
    q2 = np.array([[-30.0, 0.5]])
    assert project_to_polyline(q2, line, ends="lines")[0][0] == pytest.approx(-30.0)
    with pytest.raises(ValueError, match="ends"):
        project_to_polyline(q, line, ends="wrap")


@settings(max_examples=30, deadline=None)
@given(st.floats(5.0, 60.0), st.floats(0.0, 1.5), st.integers(0, 2 ** 31 - 1))
@example(17.9921875, 1.4375, 96)  # a point 18 m off, at the arc's centre: the coarse pass settles 1.5 mm off
def test_coarse_to_fine_search_agrees_with_the_full_search(radius, sweep, seed):
    a = np.linspace(0.0, sweep, 200)
    line = np.stack([radius * np.sin(a), radius * (1 - np.cos(a))], axis=1)
    q = np.random.default_rng(seed).uniform(-10, 60, (300, 2))
    full = project_to_polyline(q, line)
    fast = project_to_polyline(q, line, budget=0)
    same = np.isclose(full[0], fast[0], atol=1e-6)
    assert same.mean() > 0.97
    # within 5 m of the path (where routes and agents are projected) the same distance; farther, near a centre
    # of curvature, the whole arc is nearly equidistant and the coarse pass may settle a hair off the nearest
    near = np.abs(full[1]) < 5.0
    np.testing.assert_allclose(np.abs(full[1][near]), np.abs(fast[1][near]), atol=1e-6)
    excess = np.abs(fast[1]) - np.abs(full[1])
    assert excess.min() > -1e-9 and (excess <= 1e-3 * np.abs(full[1]) + 1e-6).all()
    # under the budget the full search runs: bit-identical
    for x, y in zip(project_to_polyline(q[:5], line, budget=10 ** 6), project_to_polyline(q[:5], line)):
        np.testing.assert_array_equal(x, y)


def test_near_vertex_search_agrees_where_the_nearest_vertex_brackets_the_foot():
    rng = np.random.default_rng(3)
    line = wiggly_line(rng, 60)
    q = line[5:55] + rng.normal(0, 0.2, (50, 2))
    near = np.argmin(np.linalg.norm(q[:, None] - line[None], axis=-1), axis=1)
    s1, l1, _ = project_to_polyline(q, line, ends="lines", lateral="foot")
    s2, l2, _ = project_to_polyline(q, line, ends="lines", lateral="foot", near=near)
    np.testing.assert_allclose(s1, s2, atol=1e-9)
    np.testing.assert_allclose(l1, l2, atol=1e-9)


def test_project_to_segments_is_the_per_segment_foot():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    s, d = project_to_segments(np.array([[4.0, 3.0]]), line)
    np.testing.assert_allclose(s, [[4.0, 10.0 + 3.0]])
    np.testing.assert_allclose(d, [[3.0, 6.0]])
    s_c, _ = project_to_segments(np.array([[-2.0, 0.0]]), line, ends="clamp")
    s_l, _ = project_to_segments(np.array([[-2.0, 0.0]]), line, ends="lines")
    assert s_c[0, 0] == 0.0 and s_l[0, 0] == -2.0


def test_project_to_samples_exact_on_a_straight_path_and_batched():
    spacing = 0.5
    samples = np.column_stack([np.arange(0, 20, spacing), np.full(40, 2.0), np.zeros(40)])
    pts = np.array([[3.3, 3.0], [7.9, 0.5]])
    lon, lat = project_to_samples(pts, samples, spacing)
    np.testing.assert_allclose(lon, [3.3, 7.9])
    np.testing.assert_allclose(lat, [1.0, -1.5])
    lon1, lat1 = project_to_samples(pts[0], samples, spacing)  # one point (2,)
    assert np.ndim(lon1) == 0 and lon1 == pytest.approx(3.3)
    rows = np.stack([samples, samples + [0.0, 1.0, 0.0]])  # (B, K, 3), one path per row
    lon_b, lat_b = project_to_samples(np.stack([pts, pts]), rows, spacing)
    np.testing.assert_allclose(lon_b, [[3.3, 7.9], [3.3, 7.9]])
    np.testing.assert_allclose(lat_b, [[1.0, -1.5], [0.0, -2.5]])


def test_arclength_headings_interpolation():
    line = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]])
    cum = polyline_arclength(line)
    np.testing.assert_allclose(cum, [0.0, 5.0, 11.0])
    np.testing.assert_array_equal(polyline_arclength(np.column_stack([line, [9.0, 9.0, 9.0]])), cum)  # (P, 3)
    assert polyline_arclength(np.zeros((0, 2))).shape == (0,)
    np.testing.assert_allclose(polyline_headings(line), [math.atan2(4, 3), math.pi / 2, math.pi / 2])
    assert polyline_headings(np.zeros((1, 2))).tolist() == [0.0]
    pts, head = interpolate_polyline(line, cum, np.array([2.5, 8.0, 13.0, -1.0]))
    np.testing.assert_allclose(pts, [[1.5, 2.0], [3.0, 7.0], [3.0, 12.0], [-0.6, -0.8]])
    np.testing.assert_allclose(head, [math.atan2(4, 3), math.pi / 2, math.pi / 2, math.atan2(4, 3)])
    # projecting interpolated points gives their arc length back
    s = np.linspace(0.0, 11.0, 23)
    back = project_to_polyline(interpolate_polyline(line, cum, s)[0], line, cum)[0]
    np.testing.assert_allclose(back, s, atol=1e-9)


def _interpolate_numpy(line, cum, s):
    """interpolate_polyline as numpy expressions: the compiled loop must give these values exactly."""
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, line.shape[0] - 2)
    d = line[seg + 1] - line[seg]
    t = (s - cum[seg]) / np.maximum(cum[seg + 1] - cum[seg], 1e-12)
    return line[seg] + t[:, None] * d, np.arctan2(d[:, 1], d[:, 0])


@pytest.mark.parametrize("seed", range(5))
def test_interpolation_is_numpys_arithmetic_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    line = np.cumsum(rng.normal(size=(40, 2)), axis=0)
    line[7] = line[6]                                  # a repeated vertex: a zero-length segment
    cum = polyline_arclength(line)
    s = np.concatenate([rng.uniform(-5.0, cum[-1] + 5.0, 200), cum, [np.nan]])   # beyond the ends, on vertices
    pts, head = interpolate_polyline(line, cum, s)
    ref_pts, ref_head = _interpolate_numpy(line, cum, s)
    np.testing.assert_array_equal(pts, ref_pts)
    np.testing.assert_array_equal(head, ref_head)


def test_arclength_pass_equals_its_numpy_form_bit_for_bit():
    from align2act.core.polyline import _arclength_reference, polyline_arclength

    rng = np.random.default_rng(21)
    for p in (np.cumsum(rng.normal(0, 3, (500, 2)), axis=0), np.cumsum(rng.normal(0, 3, (40, 3)), axis=0),
              np.repeat(rng.normal(0, 1e4, (6, 2)), 2, axis=0), np.zeros((1, 2)), np.zeros((0, 2))):
        for view in (p, p[::-1], p[:, :2].copy(order="F")):
            np.testing.assert_array_equal(polyline_arclength(view), _arclength_reference(view))


def test_coarse_to_fine_windows_are_the_numpy_definition():
    """The coarse-to-fine search's decimated vertices and each point's window of fine segments, as the numpy
    expressions they replace: every m-th vertex and the last, and the 3m + 1 segments from the start of the
    coarse segment before the point's own, capped at the last segment."""
    from align2act.core.polyline import _coarse_knots, _fine_windows

    rng = np.random.default_rng(3)
    for n_seg in (25, 60, 99, 100, 257):
        knots, m = _coarse_knots(n_seg)
        assert m == max(2, int(np.sqrt(n_seg)))
        np.testing.assert_array_equal(knots, np.unique(np.concatenate([np.arange(0, n_seg + 1, m), [n_seg]])))
        assert not knots.flags.writeable    # shared between calls
        cseg = rng.integers(0, knots.size - 1, 40)
        want = np.minimum(np.maximum(knots[np.maximum(cseg - 1, 0)], 0)[:, None] + np.arange(3 * m + 1)[None, :],
                          n_seg - 1)
        for fn in (_fine_windows, _fine_windows.py_func):
            got = np.empty((cseg.size, 3 * m + 1), np.int64)
            fn(knots, cseg, n_seg - 1, got)
            np.testing.assert_array_equal(got, want)


def test_interp_scalar_is_np_interp():
    """interp_scalar (compiled loops' np.interp of one x) equals np.interp to the bit: inside, on knots,
    beyond both ends, at repeated values and for nan, compiled and as Python."""
    from align2act.core.polyline import interp_scalar

    rng = np.random.default_rng(4)
    for size in (1, 2, 7, 300):
        xp = np.cumsum(rng.uniform(0.1, 2.0, size)) - 3.0
        fp = rng.normal(0, 5, size)
        fp[size // 2:] = fp[size // 2]            # a flat stretch
        xs = np.concatenate([rng.uniform(xp[0] - 2, xp[-1] + 2, 200), xp, [np.nan, -np.inf, np.inf]])
        want = np.interp(xs, xp, fp)
        for fn in (interp_scalar, interp_scalar.py_func):
            got = np.array([fn(x, xp, fp) for x in xs])
            assert np.array_equal(got, want, equal_nan=True)
