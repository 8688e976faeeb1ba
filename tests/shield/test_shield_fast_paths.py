"""The vectorised / cached fast paths agree with the plain definitions; the rear-end advisory, crossing
agents seen early, curve speeds and the red line behind the bumper."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shield import AgentPredictions, AgentType, EgoSpec, plan_with_rules
from shield.check import PreparedScene, check_trajectory, is_advisory
from shield.geometry import project_to_polyline
from shield.motion import derive_motion, derive_motion_batch, interp_predictions
from shield.proposals import curve_speed_cap
from shield.rules import limits_at, red_crossings, speed_limit_rule, traffic_light_rule
from shield.rules.traffic_light import states_at
from shield.types import LightState
from tests.builders import H, red_light, road_map, straight


@settings(max_examples=40, deadline=None)
@given(st.floats(5.0, 60.0), st.floats(0.0, 1.5), st.integers(0, 2 ** 31 - 1))
def test_fast_projection_matches_exact(radius, sweep, seed):
    a = np.linspace(0.0, sweep, 200)
    line = np.stack([radius * np.sin(a), radius * (1 - np.cos(a))], axis=1)
    q = np.random.default_rng(seed).uniform(-10, 60, (300, 2))
    s1, l1, _ = project_to_polyline(q, line)
    s2, l2, _ = project_to_polyline(q, line, budget=0)
    # on a path that does not fold back, the windowed search finds the same nearest point; where two
    # segments are equally near, (s, lateral) may differ but the distance to the path may not
    same = np.isclose(s1, s2, atol=1e-6)
    assert same.mean() > 0.97
    assert np.allclose(np.abs(l1[~same]), np.abs(l2[~same]), atol=1e-6)


def _motion_with_numpy(pose0, v0, a0, times, poses, min_step=0.2):
    """derive_motion's definitions written with numpy, for one trajectory (the reference)."""
    from shield.geometry import wrap_angle

    t = np.concatenate([[0.0], times])
    p = np.concatenate([np.asarray(pose0, float)[None], poses])
    dt = np.diff(t)
    dxy = np.diff(p[:, :2], axis=0)
    dist = np.hypot(dxy[:, 0], dxy[:, 1])
    dpsi = wrap_angle(np.diff(p[:, 2]))
    hmid = p[:-1, 2] + 0.5 * dpsi
    ds = np.where(dxy[:, 0] * np.cos(hmid) + dxy[:, 1] * np.sin(hmid) < 0, -dist, dist)
    speed = np.interp(times, np.concatenate([[0.0], t[:-1] + 0.5 * dt]), np.concatenate([[v0], ds / dt]))
    accel = np.diff(np.concatenate([[v0], speed])) / dt
    jerk = np.concatenate([[np.nan], np.diff(accel) / dt[1:]])
    with np.errstate(divide="ignore", invalid="ignore"):
        curvature = np.where(dist >= min_step, dpsi / np.maximum(dist, 1e-12), np.nan)
    return dict(s=np.cumsum(dist), speed=speed, accel=accel, jerk=jerk, yaw_rate=dpsi / dt, curvature=curvature)


def test_motion_matches_its_numpy_definition():
    """Batch and single derivation equal the definition written with numpy (speeds at segment mid-times
    interpolated to the pose times, differences of those, curvature where the step is long enough), on even
    and uneven times, forward, reversing and standing."""
    rng = np.random.default_rng(1)
    for t in (0.1 * np.arange(1, 81), np.cumsum(rng.uniform(0.05, 0.4, 80))):
        p = np.stack([np.cumsum(rng.uniform(-0.3, 1.5, (4, 80)), axis=1), rng.normal(0, 0.1, (4, 80)),
                      rng.normal(0, 0.05, (4, 80))], axis=-1)
        p[3, 40:] = p[3, 40]
        mb = derive_motion_batch(np.zeros(3), 8.0, 0.3, t, p)
        for k in range(4):
            want = _motion_with_numpy(np.zeros(3), 8.0, 0.3, t, p[k])
            m = derive_motion(np.zeros(3), 8.0, 0.3, t, p[k])
            for name, value in want.items():
                np.testing.assert_allclose(getattr(mb, name)[k], value, equal_nan=True, atol=1e-9)
                np.testing.assert_allclose(getattr(m, name), value, equal_nan=True, atol=1e-9)


def test_motion_kernel_compiled_equals_its_python_loop():
    """The compiled motion pass and its plain loop agree on uneven times, reversing and turning paths, and on
    a path that stands still (curvature undefined)."""
    from shield.motion import _motion_batch

    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.05, 0.3, 40))
    p = np.stack([np.cumsum(rng.uniform(-0.5, 1.5, (6, 40)), axis=1), rng.normal(0, 0.3, (6, 40)),
                  rng.uniform(-3.2, 3.2, (6, 40))], axis=-1)
    p[5] = p[5, :1]
    a, b = np.empty((6, 6, 40)), np.empty((6, 6, 40))
    _motion_batch(np.array([0.1, -0.2, 3.1]), 4.0, -0.5, t, p, 0.2, a)
    _motion_batch.py_func(np.array([0.1, -0.2, 3.1]), 4.0, -0.5, t, p, 0.2, b)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, equal_nan=True)


def test_interp_fast_path_matches_interpolation():
    boxes = np.random.default_rng(2).normal(size=(5, 81, 3))
    pt = 0.1 * np.arange(81)
    valid = np.ones((5, 81), bool)
    on_grid = 0.5 * np.arange(1, 17)
    fast, v1 = interp_predictions(boxes, valid, pt, on_grid)
    slow, v2 = interp_predictions(boxes, valid, pt, on_grid + 1e-4)      # off the grid: interpolated
    np.testing.assert_allclose(fast[..., :2], slow[..., :2], atol=0.02)
    assert v1.all() and v2.all() and fast.shape == (5, 16, 3)


def test_limits_at_cropped_matches_brute_force():
    cl = np.stack([np.linspace(0, 300, 301), 5 * np.sin(np.linspace(0, 3, 301))], axis=1)
    lim = np.where(cl[:, 0] < 150, 10.0, 15.0)
    pts = np.random.default_rng(3).uniform([0, -30], [300, 30], (500, 2))
    brute = lim[np.argmin(((pts[:, None] - cl[None]) ** 2).sum(-1), axis=1)]
    np.testing.assert_array_equal(limits_at(pts, cl, lim), brute)
    assert (limits_at(pts, cl, np.full(301, 9.0)) == 9.0).all()


def test_red_crossings_matches_rule_and_states_at():
    tl = red_light(60.0, np.where(H < 4.0, LightState.GREEN, LightState.RED))
    st_ = states_at(tl.states, tl.times, np.array([0.0, 3.95, 4.0, 9.0]))
    assert st_.tolist() == [[0, 0, 2, 2]]
    poses = []
    for v in (5.0, 10.0, 15.0):                 # reaches the line after / at / before it turns red
        t, p = straight(v)
        poses.append(p)
    poses = np.stack(poses)
    got = red_crossings(np.zeros(3), t, poses, 4.049, 1.15, tl.stop_lines, tl.states, tl.times, tl.on_route)
    want = [bool(traffic_light_rule(np.zeros(3), t, poses[k], np.full(16, 1.0), 1.0, 4.049, 1.15, tl.stop_lines,
                                    tl.states, tl.times, tl.on_route)) for k in range(3)]
    assert got.tolist() == want and want == [False, True, False]


def _red_crossings_by_segments(pose0, times, poses, front, half_w, lines, states, light_times):
    """The red-light test written with segment_crossings over (line, trajectory, step, bumper point)."""
    from shield.geometry import segment_crossings

    k = poses.shape[0]
    p = np.concatenate([np.broadcast_to(pose0, (k, 1, 3)), poses], axis=1)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    fx, fy = p[..., 0] + front * c, p[..., 1] + front * s
    fp = np.stack([np.stack([fx + side * -half_w * s, fy + side * half_w * c], -1) for side in (0, 1, -1)], axis=2)
    hit, u = segment_crossings(fp[None, :, :-1], fp[None, :, 1:], lines[:, None, None, None, 0],
                               lines[:, None, None, None, 1])
    u = np.where(hit, u, np.inf).min(axis=3)                                     # (L, K, T)
    t_all = np.concatenate([[0.0], times])
    out = np.zeros(k, bool)
    for ln, kk in zip(*np.nonzero(np.isfinite(u).any(axis=2))):
        t = int(np.argmax(np.isfinite(u[ln, kk])))
        tc = t_all[t] + u[ln, kk, t] * (t_all[t + 1] - t_all[t])
        out[kk] |= states_at(states[ln:ln + 1], light_times, np.array([tc]))[0, 0] == LightState.RED
    return out


def test_red_crossings_kernel_matches_segment_crossings():
    """Random trajectories (turning, some reversing) across lines whose lights change within the horizon:
    the compiled test, its Python loop and the same test written with segment_crossings agree."""
    from shield.rules.traffic_light import _red_crossings

    rng = np.random.default_rng(11)
    times = 0.2 * np.arange(1, 41)
    light_times = 0.5 * np.arange(17)
    reds = 0
    for trial in range(20):
        k = 12
        heading = np.cumsum(rng.normal(0, 0.05, (k, 40)), axis=1)
        step = rng.uniform(-0.5, 3.0, (k, 40))
        poses = np.stack([np.cumsum(step * np.cos(heading), 1), np.cumsum(step * np.sin(heading), 1), heading], -1)
        lines = np.stack([np.stack([rng.uniform(5, 60, 4), rng.uniform(-8, 0, 4)], -1),
                          np.stack([rng.uniform(5, 60, 4), rng.uniform(0, 8, 4)], -1)], axis=1)
        states = rng.choice([LightState.GREEN, LightState.RED, LightState.YELLOW], (4, 17)).astype(int)
        want = _red_crossings_by_segments(np.zeros(3), times, poses, 4.049, 1.15, lines, states, light_times)
        got = red_crossings(np.zeros(3), times, poses, 4.049, 1.15, lines, states, light_times, np.ones(4, bool))
        py = np.zeros(k, bool)
        _red_crossings.py_func(np.zeros(3), times, poses, 4.049, 1.15, lines, states, light_times, py)
        assert got.tolist() == want.tolist() == py.tolist(), trial
        reds += int(want.sum())
    assert 20 < reds < 200   # both answers occur
    assert not red_crossings(np.zeros(3), times, poses, 4.049, 1.15, lines, states, light_times,
                             np.zeros(4, bool)).any()


def test_speed_limit_tolerates_what_cannot_be_shed_yet():
    t = 0.5 * np.arange(1, 17)
    v = np.maximum(12.0 - 1.5 * np.maximum(t - 0.5, 0), 9.0)      # slowing from 12 to the 9 m/s limit
    lim = np.full(16, 9.0)
    assert [x.detail for x in speed_limit_rule(t, v, np.gradient(v, t), lim)] == ["overspeed"]
    assert speed_limit_rule(t, v, np.gradient(v, t), lim, v0=12.0) == []
    stays = np.full(16, 12.0)                                        # not slowing down at all: flagged
    assert [x.detail for x in speed_limit_rule(t, stays, np.zeros(16), lim, v0=12.0)] == ["overspeed"]


def _agent_track(xy, heading, typ=AgentType.VEHICLE, size=(4.5, 2.0)):
    boxes = np.zeros((1, H.size, 3))
    boxes[0, :, :2] = xy
    boxes[0, :, 2] = heading
    return AgentPredictions(np.array([5]), np.array([typ]), np.array([size], float), boxes, H)


def test_rear_end_collision_is_advisory(ego, cfg):
    # a faster car from behind runs into a proposal that brakes for a red light: reported, not corrected for
    x = -12.0 + 16.0 * H
    ag = _agent_track(np.stack([x, 0 * H], 1), 0.0)
    t, p = straight(10.0)
    prep = PreparedScene(ego, ag, None, road_map())
    slow = p.copy()
    slow[:, 0] = np.minimum(p[:, 0], 25.0)
    r = check_trajectory(prep, t, slow, 0, cfg)
    rear = [v for v in r.violations if v.rule == "collision"]
    assert rear and all(v.detail == "rear" and is_advisory(v) for v in rear)
    assert not any(v.rule == "collision" for v in r.blocking)


def test_crossing_pedestrian_is_seen_before_it_enters_the_lane(cfg):
    # walking towards the lane at 1 m/s, 4 m to the right of the centre at x = 30: enters in ~2 s
    ego = EgoSpec(np.zeros(3), 8.0)
    ped = _agent_track(np.stack([np.full(H.size, 30.0), -4.0 + 1.0 * H], 1), np.pi / 2, AgentType.PEDESTRIAN,
                       (0.6, 0.6))
    plan = plan_with_rules(ego, road_map(), ped, None, cfg)
    front = plan.poses[:, 0] + ego.front_offset
    ped_y = -4.0 + 1.0 * plan.times
    on_lane = np.abs(ped_y) < 1.75 + 0.3
    assert on_lane.any() and front[on_lane].max() < 30.0 - 0.3    # never at its path while it is on the lane
    assert plan.speeds[10] < 8.0 - 0.5                      # already braking within the first second


def test_curve_speed_cap():
    s = np.arange(0.0, 200.0, 1.0)
    kappa = np.where((s > 100) & (s < 130), 0.1, 0.0)      # a 10 m radius curve from s = 100
    heading = np.cumsum(kappa)
    cap = curve_speed_cap(s, heading, 2.5, 0.72, 1.5)
    assert cap[115] == pytest.approx(np.sqrt(2.5 / 0.1), rel=0.05)
    assert cap[0] > 15.0 and np.all(np.diff(cap[:100]) <= 1e-9)      # slowing down towards it
    assert np.isinf(curve_speed_cap(s, np.zeros_like(s), 2.5, 0.72, 1.5)).all()


def test_red_line_just_behind_the_bumper_holds_the_ego(cfg):
    # the tracker stopped the front bumper 0.4 m past a red stop line: the planner must not drive on
    front = EgoSpec(np.zeros(3), 0.0).front_offset
    ego = EgoSpec(np.zeros(3), 0.0)
    plan = plan_with_rules(ego, road_map(), None, red_light(front - 0.4), cfg)
    assert np.abs(plan.poses[:, 0]).max() < 0.3
    far = plan_with_rules(ego, road_map(), None, red_light(front - 3.0), cfg)   # well inside: go on
    assert far.poses[-1, 0] > 5.0


def test_error_blend_curvature_bounds_the_correction_path():
    # 0.3 m right of a straight centreline at 2 m/s: by default the error is taken out within ~1 m (a sharp
    # hook the rules planner's LQR needs); with error_blend_curvature the blend's curvature stays under it
    import dataclasses

    from shield import ShieldConfig
    from shield.check import PreparedScene
    from shield.proposals import generate_rule_proposals
    ego = EgoSpec(np.array([0.0, -0.3, 0.0]), 2.0, 0.0)

    def max_curvature(cfg):
        cand = generate_rule_proposals(PreparedScene(ego, None, None, road_map()), cfg)
        k = int(np.argmin(np.abs(cand.lateral_offsets)))               # the centreline candidate
        p = np.concatenate([ego.pose[None], cand.poses[k]])
        ds = np.hypot(*np.diff(p[:, :2], axis=0).T)
        dh = np.diff(np.unwrap(p[:, 2]))
        ok = ds > 0.05
        return float(np.max(np.abs(dh[ok] / ds[ok]))), cand.poses[k, -1, 1]

    base = ShieldConfig()
    fast, end_fast = max_curvature(base)
    slow, end_slow = max_curvature(dataclasses.replace(
        base, proposals=dataclasses.replace(base.proposals, error_blend_curvature=0.1)))
    assert fast > 0.3 and slow < 0.1 * 1.15          # 15 %: finite differences of the sampled poses
    assert abs(end_fast) < 0.01 and abs(end_slow) < 0.01   # both reach the centreline


def test_lateral_profile_kernel_is_the_hermite_blend():
    """The compiled blend equals the Hermite formula written with numpy, for a shared row of arc lengths and
    per-row ones, and its Python loop equals it compiled."""
    from shield.proposals import _hermite_rows, _lateral_profile

    rng = np.random.default_rng(5)
    sb, d = rng.uniform(5, 40, 7), rng.normal(0, 1.5, 7)
    for s in (np.arange(0.0, 100.0)[None], rng.uniform(-5, 60, (7, 80))):
        u = np.clip(s / sb[:, None], 0.0, 1.0)
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        want = d[:, None] + (0.3 - d[:, None]) * h00 + 0.1 * sb[:, None] * h10
        dwant = (0.3 - d[:, None]) * (6 * u ** 2 - 6 * u) / sb[:, None] + 0.1 * (3 * u ** 2 - 4 * u + 1)
        lat, dlat = _lateral_profile(s, sb[:, None], 0.3, 0.1, d[:, None])
        np.testing.assert_allclose(lat, want, atol=1e-12)
        np.testing.assert_allclose(dlat, dwant, atol=1e-12)
        py, dpy = np.empty_like(lat), np.empty_like(lat)
        _hermite_rows.py_func(np.ascontiguousarray(s), sb, 0.3, 0.1, d, py, dpy)
        np.testing.assert_allclose(py, lat, atol=1e-12)
        np.testing.assert_allclose(dpy, dlat, atol=1e-12)


def _blend_lengths_with_numpy(offs, lat0, v0, pc, slope0):
    shift = np.abs(offs - lat0)
    k, b = pc.error_blend_curvature, 4.0 * abs(slope0)
    s_feasible = (b + np.sqrt(b * b + 24.0 * k * shift)) / (2.0 * k) if k > 0 else 0.0
    s_err = np.maximum(max(pc.error_blend_min, v0 * pc.error_blend), s_feasible)
    manoeuvre = (offs != 0.0) & (shift > 0.5)
    if pc.pass_blocked:
        manoeuvre |= shift > 2.0
    s_man = np.maximum(pc.offset_blend_min, v0 * pc.offset_blend * np.sqrt(shift))
    if pc.pass_blocked:
        s_man = np.where(shift > 2.0, np.maximum(s_man, pc.pass_blend_min), s_man)
    return np.where(manoeuvre, np.maximum(s_man, s_err), s_err)


@pytest.mark.parametrize("pass_blocked", [False, True])
@pytest.mark.parametrize("curvature", [0.0, 0.05])
def test_blend_lengths_kernel_is_the_numpy_definition(pass_blocked, curvature):
    """The compiled blend lengths equal their numpy definition bit for bit (the error taken out, a real
    change of offset, the way back from a passing lane), and the Python loop equals it compiled."""
    import dataclasses

    from shield.config import ShieldConfig
    from shield.proposals import _blend_into, _blend_lengths

    pc = dataclasses.replace(ShieldConfig().proposals, pass_blocked=pass_blocked, error_blend_curvature=curvature)
    offs = np.array([-3.5, -1.0, -0.3, 0.0, 0.4, 1.0, 2.6, 3.5])
    for lat0, v0, slope0 in ((0.0, 0.0, 0.0), (0.35, 8.0, -0.2), (-1.2, 14.0, 0.5), (3.4, 2.0, 0.05)):
        want = _blend_lengths_with_numpy(offs, lat0, v0, pc, slope0)
        got = _blend_lengths(offs, lat0, v0, pc, slope0)
        np.testing.assert_array_equal(got, want)
        py = np.empty(offs.size)
        _blend_into.py_func(offs, lat0, v0, slope0, pc.error_blend_curvature, pc.error_blend_min, pc.error_blend,
                            pc.pass_blocked, pc.offset_blend_min, pc.offset_blend, pc.pass_blend_min, py)
        np.testing.assert_array_equal(py, want)
    assert len(set(_blend_lengths(offs, 0.2, 10.0, pc, 0.1).tolist())) > 2   # the cases differ


def _curve_cap_with_numpy(s, heading, lat_accel, yaw_rate, decel, smooth_m):
    kappa = np.abs(np.gradient(heading, s))
    w = max(1, int(round(smooth_m / max(float(np.median(np.diff(s))), 1e-3))))
    if w > 1:
        kappa = np.convolve(kappa, np.ones(w) / w, mode="same")
    with np.errstate(divide="ignore"):
        vc = np.minimum(np.sqrt(lat_accel / kappa), yaw_rate / kappa)
    wv = np.where(np.isfinite(vc), vc * vc + 2.0 * decel * s, np.inf)
    return np.sqrt(np.maximum(np.minimum.accumulate(wv[::-1])[::-1] - 2.0 * decel * s, 0.0))


def test_curve_speed_cap_kernel_matches_numpy():
    """The compiled cap equals the same definition in numpy (gradient, "same" convolution, backward
    envelope) on even and uneven grids, odd and even smoothing windows, curves and straights."""
    from shield.proposals import _curve_cap, curve_speed_cap

    rng = np.random.default_rng(8)
    for trial in range(120):
        n = int(rng.integers(3, 150))
        s = np.arange(n) * 1.0 if trial % 2 else np.cumsum(rng.uniform(0.3, 2.0, n))
        h = np.cumsum(rng.normal(0, 0.05, n)) * (trial % 3 > 0)
        smooth = (5.0, 1.0, 4.0, 2.5)[trial % 4]
        got = curve_speed_cap(s, h, 3.0, 0.5, 2.0, smooth)
        want = _curve_cap_with_numpy(s, h, 3.0, 0.5, 2.0, smooth)
        assert np.array_equal(np.isinf(got), np.isinf(want))
        np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-12)
    py = np.empty(n)
    _curve_cap.py_func(s, h, 3.0, 0.5, 2.0, 3, py)
    np.testing.assert_allclose(py, curve_speed_cap(s, h, 3.0, 0.5, 2.0, 3 * float(np.median(np.diff(s)))))


def test_interp_predictions_kernel_matches_numpy():
    """Off the grid the compiled interpolation equals the numpy definition: neighbours' linear blend,
    headings the short way round (across +-pi), extrapolation one step beyond the ends, validity of both."""
    from shield.geometry import wrap_angle
    from shield.motion import _interp_boxes

    rng = np.random.default_rng(9)
    pt = 0.1 * np.arange(1, 41)
    boxes = rng.normal(0, 5, (6, 40, 3))
    boxes[..., 2] = rng.uniform(-np.pi, np.pi, (6, 40))
    valid = rng.random((6, 40)) > 0.1
    times = np.concatenate([[0.0, 1e-6, 0.05], rng.uniform(0, 4.3, 30), [4.09, 4.2]])
    got, ok = interp_predictions(boxes, valid, pt, times)
    i1 = np.clip(np.searchsorted(pt, times, side="left"), 1, 39)
    i0 = i1 - 1
    w = np.clip((times - pt[i0]) / (pt[i1] - pt[i0]), -1.0, 2.0)
    b0, b1 = boxes[:, i0], boxes[:, i1]
    want = b0 + w[None, :, None] * (b1 - b0)
    want[..., 2] = b0[..., 2] + w * wrap_angle(b1[..., 2] - b0[..., 2])
    in_range = (times >= pt[0] - 0.1 - 1e-9) & (times <= pt[-1] + 0.1 + 1e-9)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.array_equal(ok, valid[:, i0] & valid[:, i1] & in_range) and not in_range.all()
    py, pok = np.empty_like(got), np.empty_like(ok)
    _interp_boxes.py_func(boxes, valid, pt, times, 0.1, py, pok)
    np.testing.assert_allclose(py, got, atol=1e-12)
    assert np.array_equal(pok, ok)


def test_first_crossings_kernel_matches_segment_crossings():
    """Time and arc length of each line's first crossing by the bumper's three points: the compiled pass equals
    the same written with segment_crossings and the path's arc length (lines never crossed: nan)."""
    from shield.geometry import polyline_arclength, segment_crossings
    from shield.rules import first_crossings

    rng = np.random.default_rng(12)
    times = 0.1 * np.arange(1, 81)
    crossed = 0
    for _ in range(15):
        heading = np.cumsum(rng.normal(0, 0.02, 80))
        step = rng.uniform(0.0, 1.5, 80)
        poses = np.stack([np.cumsum(step * np.cos(heading)), np.cumsum(step * np.sin(heading)), heading], -1)
        lines = np.stack([np.stack([rng.uniform(5, 80, 5), rng.uniform(-8, 0, 5)], -1),
                          np.stack([rng.uniform(5, 80, 5), rng.uniform(0, 8, 5)], -1)], axis=1)
        tc, sc = first_crossings(np.zeros(3), times, poses, 4.049, 1.15, lines)
        p = np.concatenate([np.zeros((1, 3)), poses])
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        fx, fy = p[:, 0] + 4.049 * c, p[:, 1] + 4.049 * s
        fp = np.stack([np.stack([fx + side * -1.15 * s, fy + side * 1.15 * c], -1) for side in (0, 1, -1)], 1)
        hit, u = segment_crossings(fp[None, :-1], fp[None, 1:], lines[:, None, None, 0], lines[:, None, None, 1])
        u = np.where(hit, u, np.inf).min(axis=2)                                   # (M, T)
        cum, t_all = polyline_arclength(p[:, :2]), np.concatenate([[0.0], times])
        for j in range(5):
            if not np.isfinite(u[j]).any():
                assert np.isnan(tc[j]) and np.isnan(sc[j])
                continue
            k = int(np.argmax(np.isfinite(u[j])))
            crossed += 1
            want = [t_all[k] + u[j, k] * 0.1, cum[k] + u[j, k] * (cum[k + 1] - cum[k])]
            np.testing.assert_allclose([tc[j], sc[j]], want, atol=1e-9)
    assert 10 < crossed < 75


def test_corridor_obstacles_kernel_matches_numpy():
    """The obstacles' corridor occupancy (now or within the look-ahead, per group offset) equals the numpy
    definition: lateral gap against each group's offset interpolated at the agent's arc length, a forward
    window of w steps (w per agent type), inf / -inf where the agent is no obstacle."""
    from shield.longitudinal import _corridor_obstacles

    rng = np.random.default_rng(13)
    n, f, g = 7, 41, 3
    cum_s = np.arange(0.0, 120.0)
    group_lat = np.stack([np.clip(cum_s / 30.0, 0, 1) * o for o in (-3.5, 0.0, 1.0)])
    s_f = np.cumsum(rng.uniform(-0.5, 2.0, (n, f)), axis=1) + rng.uniform(0, 60, (n, 1))
    lat_f = rng.normal(0, 3.0, (n, f))
    exl_f = rng.uniform(0.3, 1.2, (n, f))
    s_lo = s_f - rng.uniform(1, 3, (n, f))
    valid = rng.random((n, f)) > 0.1
    vru = np.array([True, False, True, False, False, True, False])
    lo, c, used = np.empty((g, f, n)), np.empty((g, f, n)), np.empty(n, bool)
    valid[3] = False                                 # an agent never seen: never an obstacle
    _corridor_obstacles(s_f, lat_f, exl_f, s_lo, valid, vru, cum_s, group_lat, 1.35, 15, 5, lo, c, used)
    lat_e = np.stack([np.interp(s_f, cum_s, gl) for gl in group_lat])                  # (G, n, F)
    inside = ((np.abs(lat_f[None] - lat_e) - exl_f[None]) < 1.35) & valid[None]

    def within(mask, w):   # any of mask[..., t : t + w + 1]
        return np.stack([mask[..., t:t + w + 1].any(axis=-1) for t in range(f)], axis=-1)

    soon = np.where(vru[None, :, None], within(inside, 15), within(inside, 5)) & valid[None]
    assert 0.1 < soon.mean() < 0.9
    np.testing.assert_array_equal(lo, np.where(soon, s_lo[None], np.inf).transpose(0, 2, 1))
    np.testing.assert_array_equal(c, np.where(soon, s_f[None], -np.inf).transpose(0, 2, 1))
    np.testing.assert_array_equal(used, np.isfinite(lo).any(axis=(0, 1)))
    assert not used.all() and used.any()
    py_lo, py_c, py_used = np.empty_like(lo), np.empty_like(c), np.empty_like(used)
    _corridor_obstacles.py_func(s_f, lat_f, exl_f, s_lo, valid, vru, cum_s, group_lat, 1.35, 15, 5, py_lo, py_c,
                                py_used)
    np.testing.assert_array_equal(py_lo, lo)
    np.testing.assert_array_equal(py_c, c)
    np.testing.assert_array_equal(py_used, used)


def test_scorer_comfort_pass_equals_the_numpy_bounds():
    """The scorer's compiled comfort term equals the bound test written with numpy (nan samples: no finding)."""
    from shield.proposals import _comfort

    rng = np.random.default_rng(9)
    a, j, y = (rng.normal(0, s, (300, 80)) for s in (0.6, 1.0, 0.1))
    for arr in (a, j, y):
        arr[rng.random(arr.shape) < 0.05] = np.nan
    with np.errstate(invalid="ignore"):
        bad = ((a > 2.4) | (-a > 4.0) | (np.abs(j) > 4.1) | (np.abs(y) > 0.6)).any(axis=1)
    out, py = np.empty(300), np.empty(300)
    _comfort(a, j, y, 2.4, 4.0, 4.1, 0.6, out)
    _comfort.py_func(a, j, y, 2.4, 4.0, 4.1, 0.6, py)
    assert np.array_equal(out, np.where(bad, 0.0, 1.0)) and np.array_equal(py, out)
    assert 0 < bad.sum() < 300


def test_sample_rollout_equals_its_numpy_definition():
    """sample_rollout's compiled pass equals the constant-acceleration sampling written with numpy, to the bit,
    on the proposals' 0.1 s grid, the MPC's 0.5 s one and times off the rollout grid and past its end."""
    from shield.longitudinal import sample_rollout

    def numpy_sample(dt, s, v, times):
        n = s.shape[1] - 1
        j = np.clip(np.floor(times / dt + 1e-9).astype(int), 0, n - 1)
        u = np.clip(times - dt * j, 0.0, dt)
        acc = (v[:, j + 1] - v[:, j]) / dt
        ss = np.clip(s[:, j] + v[:, j] * u + 0.5 * acc * u * u, s[:, j], s[:, j + 1])
        return ss, np.maximum(v[:, j] + acc * u, 0.0), acc

    rng = np.random.default_rng(4)
    v = np.abs(rng.normal(8, 3, (45, 41)))
    v[3] = 0.0
    s = np.cumsum(v * 0.2, axis=1)
    for times in (0.1 * np.arange(1, 81), 0.5 * np.arange(1, 17), np.array([0.05, 0.3, 7.9, 8.0, 9.0])):
        got, want = sample_rollout(0.2, s, v, times), numpy_sample(0.2, s, v, times)
        assert all(np.array_equal(a, b) for a, b in zip(got, want))


def test_candidate_poses_along_the_base_path_equal_their_numpy_definition():
    """_poses_along (one compiled pass) equals the numpy form it replaces to the bit: np.interp of the base
    path's knots at each candidate's arc length (before, inside, at and past the path's ends), the lateral
    offset along the normal, the heading wrapped by frames.wrap_angle."""
    from shield.geometry import wrap_angle
    from shield.proposals import _poses_along

    rng = np.random.default_rng(12)
    gs = np.arange(0.0, 121.0, 1.0)
    gh = np.cumsum(rng.normal(0, 0.05, gs.size)) + 3.0      # unwrapped, past pi
    gxy = np.cumsum(np.column_stack([np.cos(gh), np.sin(gh)]), axis=0)
    glim = np.where(gs < 60, 13.4, 8.9)
    s = np.sort(rng.uniform(-2.0, 125.0, (30, 80)), axis=1)
    s[0, :3] = [0.0, 60.0, 120.0]
    lat, dlat = rng.normal(0, 1.5, s.shape), rng.normal(0, 0.2, s.shape)
    cx, cy, ch = np.interp(s, gs, gxy[:, 0]), np.interp(s, gs, gxy[:, 1]), np.interp(s, gs, gh)
    want = np.stack([cx - lat * np.sin(ch), cy + lat * np.cos(ch), wrap_angle(ch + np.arctan(dlat))], axis=-1)
    poses, limits = np.empty(s.shape + (3,)), np.empty(s.shape)
    _poses_along(s, gs, np.ascontiguousarray(gxy[:, 0]), np.ascontiguousarray(gxy[:, 1]), gh, glim, lat, dlat,
                 poses, limits)
    assert np.array_equal(poses, want) and np.array_equal(limits, np.interp(s, gs, glim))


def test_collision_rule_distances_equal_their_numpy_definition():
    """collision_rule's compiled distance pass equals the batch written with numpy (bounding-circle bound, exact
    box distances below the hazard distance, one exact pair at the closest circles of an agent never that close,
    inf elsewhere and where invalid), to the bit."""
    from shield.geometry import box_corners, box_distance
    from shield.rules.collision import _hazard_distances

    rng = np.random.default_rng(13)
    t, n = 80, 12
    ego = np.column_stack([np.linspace(0, 60, t), np.zeros(t), np.full(t, 0.05)])
    agents = np.concatenate([rng.uniform(-5, 70, (n, 1, 2)) + np.cumsum(rng.normal(0, 0.3, (n, t, 2)), axis=1),
                             rng.uniform(-3, 3, (n, t, 1))], axis=-1)
    sizes = np.abs(rng.normal(3, 1.5, (n, 2))) + 0.3
    valid = rng.random((n, t)) > 0.1
    valid[0] = False
    hazard, length, width = 3.0, 5.176, 2.297
    # the numpy form
    r_ego, r_ag = 0.5 * np.hypot(length, width), 0.5 * np.hypot(sizes[:, 0], sizes[:, 1])
    dx, dy = agents[:, :, 0] - ego[None, :, 0], agents[:, :, 1] - ego[None, :, 1]
    lb = np.where(valid, np.sqrt(dx * dx + dy * dy) - r_ego - r_ag[:, None], np.inf)
    need = lb < hazard
    k_lb = np.argmin(lb, axis=1)
    lone = ~need.any(axis=1) & np.isfinite(lb[np.arange(n), k_lb])
    need[np.arange(n)[lone], k_lb[lone]] = True
    ni, ti = np.nonzero(need)
    want = np.full((n, t), np.inf)
    want[ni, ti] = box_distance(ego[ti], length, width, agents[ni, ti], sizes[ni, 0], sizes[ni, 1])
    assert need.any(axis=1)[1:].all() and (want < hazard).any() and lone.any()
    got = np.empty((n, t))
    _hazard_distances(ego, box_corners(ego, length, width), 0.5 * length, 0.5 * width, agents,
                      box_corners(agents, sizes[:, 0, None], sizes[:, 1, None]), sizes, valid, hazard, got)
    assert np.array_equal(got, want)
    # without the agents' corners (the shield's check): the loop computes those it needs, the same values
    lazy = np.empty((n, t))
    _hazard_distances(ego, box_corners(ego, length, width), 0.5 * length, 0.5 * width, agents,
                      np.zeros((0, 0, 4, 2)), sizes, valid, hazard, lazy)
    assert np.array_equal(lazy, want)


def test_path_vertex_poses_equal_the_interpolation_at_the_vertices():
    from shield.motion import PathFrame

    rng = np.random.default_rng(4)
    for _ in range(20):
        xy = np.cumsum(rng.uniform(0.01, 2.0, (30, 2)) * rng.choice([-1, 1], (30, 2)), axis=0)
        path = PathFrame(xy, np.unwrap(rng.uniform(-9, 9, 30)), np.concatenate([[0.0], np.cumsum(
            np.hypot(*np.diff(xy, axis=0).T))]))
        assert np.array_equal(path.vertex_poses(), path.at(path.cum_s))
    one = PathFrame(np.zeros((1, 2)), np.zeros(1), np.zeros(1))
    assert np.array_equal(one.vertex_poses(), one.at(one.cum_s))


def _scorer_columns(rng, k):
    """Score terms as the scorer makes them, with the edges the compiled passes must keep: zero gates, ties,
    progress beyond the reference and behind the ego, nan."""
    gate = rng.choice([0.0, 0.5, 1.0], k)
    ttc, comfort = rng.choice([0.0, 1.0], k), rng.choice([0.0, 1.0], k)
    speed = rng.uniform(0, 1, k)
    distance = rng.uniform(-5, 80, k)
    distance[: k // 4] = distance[0]                      # ties
    return gate, ttc, speed, comfort, distance


def test_scorer_combination_passes_equal_their_numpy_form():
    # _combine, _reference and _best_index as compiled loops: the same totals, progress, reference and chosen
    # candidate as numpy's expressions, bit for bit (the closed loop is compared bit for bit)
    from shield.config import ShieldConfig
    from shield.proposals import _best_of, _combine, _reference

    pc = ShieldConfig().proposals
    rng = np.random.default_rng(11)
    for k in (1, 2, 7, 45):
        gate, ttc, speed, comfort, distance = _scorer_columns(rng, k)
        for dist in (distance, np.where(rng.uniform(size=k) < 0.2, np.nan, distance)):
            ok = gate > 0
            want_ref = float(dist[ok].max()) if ok.any() else float(dist.max(initial=0.0))
            for mask in (ok, np.zeros(k, bool)):
                want = float(dist[mask].max()) if mask.any() else float(dist.max(initial=0.0))
                got = _reference(dist, mask)
                assert (np.isnan(want) and np.isnan(got)) or got == want
            ref = max(want_ref, 1.0) if not np.isnan(want_ref) else want_ref
            sc = _combine(pc, gate, ttc, speed, comfort, dist, ref)
            progress = np.minimum(np.maximum(dist / ref, 0.0), 1.0)
            wsum = pc.weight_progress + pc.weight_ttc + pc.weight_speed_limit + pc.weight_comfort
            total = gate * (pc.weight_progress * progress + pc.weight_ttc * ttc + pc.weight_speed_limit * speed
                            + pc.weight_comfort * comfort) / wsum
            np.testing.assert_array_equal(sc.progress, progress)
            np.testing.assert_array_equal(sc.total, total)
            lat = rng.choice([0.0, -1.5, 1.5, 3.5], k)
            frac = rng.choice([0.2, 0.6, 1.0], k)
            for t in (sc.total, np.zeros(k), np.where(rng.uniform(size=k) < 0.3, np.nan, sc.total)):
                key = t - pc.center_preference * np.abs(lat) - (t <= 0) * frac
                assert _best_of(t, lat, frac, pc.center_preference) == int(np.argmax(key))


def test_uniform_limit_and_grid_index_shortcuts_equal_their_definitions():
    from shield.motion import _grid_indices
    from shield.proposals import _uniform_uncapped

    for lim, cap in ((np.full(9, 13.4), np.full(9, np.inf)), (np.full(9, 13.4), np.r_[np.full(8, np.inf), 9.0]),
                     (np.r_[np.full(8, 13.4), 8.9], np.full(9, np.inf)), (np.full(3, np.nan), np.full(3, np.inf)),
                     (np.array([5.0]), np.array([np.nan]))):
        assert _uniform_uncapped(lim, cap) == bool(np.all(lim == lim[0]) and not np.isfinite(cap).any())
    pt = np.concatenate([[0.0], 0.1 * np.arange(1, 81)])       # the adapter's grid: now, then the predictions
    for t, on in ((0.5 * np.arange(1, 17), True), (0.1 * np.arange(81), True), (0.5 * np.arange(1, 17) + 1e-4, False),
                  (np.array([8.5]), False), (np.array([-0.1]), False)):
        qi = _grid_indices(t.tobytes(), pt.tobytes())
        assert (qi is not None) == on
        if on:
            assert np.abs(pt[qi] - t).max() < 1e-9 and not qi.flags.writeable


def test_standing_still_pass_equals_its_numpy_form():
    from shield.blockage import _standing_still, _standing_still_reference

    rng = np.random.default_rng(4)
    boxes = np.cumsum(rng.normal(0, 0.05, (40, 17, 3)), axis=1)
    boxes[::5] *= 20.0                                   # some move
    boxes[3, 7, 0] = np.nan                              # a missing sample that is still marked valid
    valid = rng.uniform(size=(40, 17)) > 0.1
    for thr in (0.2, 0.5, 3.0):
        out = np.zeros(40, bool)
        _standing_still(boxes, valid, thr, out)
        np.testing.assert_array_equal(out, _standing_still_reference(boxes, valid, thr))


def test_path_box_filter_equals_its_numpy_form():
    from shield.longitudinal import _near_box, _near_box_reference

    rng = np.random.default_rng(9)
    xy = np.cumsum(rng.uniform(0.5, 1.5, (60, 2)), axis=0)
    ac = rng.uniform(-20, 100, (30, 9, 3))
    av = rng.uniform(size=(30, 9)) > 0.2
    r = rng.uniform(2, 8, 30)
    for path in (xy, xy[:2], np.vstack([xy, [[np.nan, 3.0]]])):
        out = np.empty(30, bool)
        _near_box(path, ac, av, r, out)
        np.testing.assert_array_equal(out, _near_box_reference(path, ac, av, r))


def test_drivable_area_row_and_segment_passes_equal_their_numpy_forms():
    from shield.rules.drivable_area import _rows_beyond, _segments_near, _segments_near_reference

    rng = np.random.default_rng(12)
    for p_beyond, p_unknown in ((0.0, 0.0), (0.01, 0.05), (0.0, 0.3), (0.2, 0.2)):
        u = rng.uniform(size=(15, 164))
        dec = np.where(u < p_beyond, 1, np.where(u < p_beyond + p_unknown, 2, 0)).astype(np.int8)
        out = np.empty(15, bool)
        ask = _rows_beyond(dec, out)
        np.testing.assert_array_equal(out, (dec == 1).any(axis=1))
        assert ask == bool(((dec == 2) & ~out[:, None]).any())
    c = np.cumsum(rng.uniform(0, 2, (17, 2)), axis=0)
    seg = rng.uniform(-10, 40, (200, 2, 2))
    seg[5, 1, 0] = np.nan
    for pts in (c, c[:1], np.vstack([c, [[np.nan, 1.0]]])):
        out = np.empty(200, bool)
        _segments_near(pts, seg, 1.0, out)
        np.testing.assert_array_equal(out, _segments_near_reference(pts, seg, 1.0))


def test_scorer_speed_and_gate_passes_equal_their_numpy_forms():
    # the speed-limit term keeps numpy's pairwise summation order (rows of 1 .. 128 times), to the bit
    from shield.proposals import _apply_terms, _speed_scores, _speed_scores_reference

    rng = np.random.default_rng(13)
    for t in (1, 3, 7, 8, 9, 16, 17, 40, 41, 64, 80, 127, 128):
        speed = rng.uniform(0, 20, (12, t))
        lim = rng.choice([8.0, 13.4, np.nan, np.inf], (12, t))
        lim[0] = 0.5                       # always over the limit
        speed[1, 0] = np.nan
        dt = rng.uniform(0.05, 0.5, t)
        for scale in (2.23 * 8.0, 2.23 * 1e-3):
            out = np.empty(12)
            _speed_scores(speed, lim, dt, scale, out)
            np.testing.assert_array_equal(out, _speed_scores_reference(speed, lim, dt, scale))
    terms = rng.uniform(size=(50, 4)) < 0.3
    gate, ttc = rng.choice([0.5, 1.0], 50), np.ones(50)
    want_gate = gate * np.where(terms[:, 0], 0.0, 1.0) * np.where(terms[:, 1], 0.5, 1.0) * \
        np.where(terms[:, 2], 0.5, 1.0)
    _apply_terms(terms, gate, ttc)
    np.testing.assert_array_equal(gate, want_gate)
    np.testing.assert_array_equal(ttc, np.where(terms[:, 3], 0.0, 1.0))


def test_agents_along_path_kernel_is_the_numpy_definition():
    """PathObstacles' one pass over the agents projected on a path equals the numpy expressions it replaces,
    bit for bit: extents along and across a curved path, speeds by np.gradient over the coarse times, their
    values at the rollout steps, the validity window and the lead speed floored at 0 (with invalid samples and
    agents behind and beyond the path); its Python loop equals it compiled."""
    from shield.longitudinal import _along_path, _coarse_steps

    rng = np.random.default_rng(11)
    cum_s = np.cumsum(np.r_[0.0, rng.uniform(0.5, 1.5, 120)])
    path_h = np.cumsum(rng.normal(0, 0.02, cum_s.size))
    tc, _, i0, i1, u = _coarse_steps(41, 0.2)
    assert tc.size == i1.max() + 1 and (u > 0).any()   # steps between the coarse times
    n, c = 9, tc.size
    s = rng.uniform(-30, cum_s[-1] + 30, (n, 1)) + rng.normal(0, 3, (n, c)).cumsum(axis=1)
    lat, heading = rng.normal(0, 4, (n, c)), rng.uniform(-np.pi, np.pi, (n, c))
    sizes, av = rng.uniform(0.5, 12, (n, 2)), rng.random((n, c)) > 0.1
    s_end = float(cum_s[-1] + 10.0)
    dh = heading - np.interp(s, cum_s, path_h)
    cth, sth = np.abs(np.cos(dh)), np.abs(np.sin(dh))
    hl, hw = 0.5 * sizes[:, 0, None], 0.5 * sizes[:, 1, None]
    ext_s, ext_lat = hl * cth + hw * sth, hl * sth + hw * cth
    v = np.gradient(s, tc, axis=1)

    def up(x):
        return x[:, i0] + u * (x[:, i1] - x[:, i0])

    want = (ext_s, ext_lat, v, up(s), up(lat), up(ext_s), up(ext_lat),
            av[:, i0] & av[:, i1] & (up(s) > -10.0) & (up(s) < s_end), np.maximum(up(v), 0.0).T)
    for fn in (_along_path, _along_path.py_func):
        got = [np.empty((n, c)) for _ in range(3)] + [np.empty((n, i0.size)) for _ in range(4)] + \
            [np.empty((n, i0.size), np.bool_), np.empty((i0.size, n))]
        fn(s, lat, heading, sizes, av, cum_s, path_h, i0, i1, u, tc, s_end, *got)
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)
    assert 0 < want[7].sum() < want[7].size and (want[8] == 0).any() and (want[8] > 0).any()


def test_collision_summary_kernels_are_the_numpy_definitions():
    """The collision rule's per-agent summary in one compiled pass: np.argmin's time (the first minimum, the
    first nan), the distance and time there, the side (side_of) and level (classify), each equal to its numpy
    definition; side_of and classify on their own too, and their Python loops equal them compiled."""
    from shield.rules.collision import _closest, _levels_into, _sides_into, classify, side_of

    rng = np.random.default_rng(2)
    n, t = 40, 30
    d = rng.uniform(-0.5, 6.0, (n, t))
    d[rng.random((n, t)) < 0.3] = np.inf
    d[3], d[4, :5], d[5, 7] = np.inf, np.nan, np.nan          # never valid; nan first; nan later
    d[6, 2] = d[6, 9] = -1.0                                  # ties: the first
    d[7], d[8] = rng.uniform(2.0, 4.0, t), rng.uniform(1.0, 2.0, t)   # a hazard, a critical one
    times = 0.1 * np.arange(1, t + 1)
    ec = np.column_stack([rng.normal(0, 20, (t, 2)), rng.uniform(-np.pi, np.pi, t)])
    ac = np.concatenate([ec[None, :, :2] + rng.normal(0, 3, (n, t, 2)), rng.uniform(-3, 3, (n, t, 1))], axis=2)

    def sides_np(e, p, length, width):
        c, s = np.cos(e[:, 2]), np.sin(e[:, 2])
        rx, ry = p[:, 0] - e[:, 0], p[:, 1] - e[:, 1]
        lon, lat = c * rx + s * ry, -s * rx + c * ry
        return np.where(np.abs(lon) / length >= np.abs(lat) / width, np.where(lon >= 0, 0, 1),
                        np.where(lat >= 0, 2, 3))

    def levels_np(x, hazard, critical):
        return np.where(x <= 0.0, 3, np.where(x < critical, 2, np.where(x < hazard, 1, 0)))

    from shield.types import Level, Side
    assert (int(Side.FRONT), int(Side.REAR), int(Side.LEFT), int(Side.RIGHT)) == (0, 1, 2, 3)
    assert (int(Level.NONE), int(Level.HAZARD), int(Level.CRITICAL), int(Level.COLLISION)) == (0, 1, 2, 3)
    rows = np.arange(n)
    k = np.argmin(d, axis=1)
    want = (k, d[rows, k], np.where(np.isfinite(d[rows, k]), times[k], np.nan),
            sides_np(ec[k], ac[rows, k, :2], 4.8, 2.0), levels_np(d[rows, k], 3.0, 1.5))
    for fn in (_closest, _closest.py_func):
        got = (np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n, np.int64))
        fn(d, times, ec, ac, 4.8, 2.0, 3.0, 1.5, got[0], got[1], got[2], got[3], got[4])
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)
    assert set(want[3].tolist()) == {0, 1, 2, 3} and set(want[4].tolist()) == {0, 1, 2, 3}
    p = rng.normal(0, 20, (t, 2))
    np.testing.assert_array_equal(side_of(ec, 4.8, 2.0, p), sides_np(ec, p, 4.8, 2.0))
    np.testing.assert_array_equal(classify(d, 3.0, 1.5), levels_np(d, 3.0, 1.5))
    out = np.empty(t, np.int64)
    _sides_into.py_func(ec, 4.8, 2.0, p, out)
    np.testing.assert_array_equal(out, sides_np(ec, p, 4.8, 2.0))
    out = np.empty(n * t, np.int64)
    _levels_into.py_func(d.reshape(-1), 3.0, 1.5, out)
    np.testing.assert_array_equal(out, levels_np(d, 3.0, 1.5).reshape(-1))
