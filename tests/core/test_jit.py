"""The compiled loops (align2act.core.jit) give what their own Python source gives, run as plain Python."""

import subprocess
import sys

import numpy as np
import pytest

from align2act.core import polyline
from align2act.core.geometry import box_corners
from align2act.core.jit import jit
from align2act.core.types import STOPPED_SPEED
from align2act.sim import batch_tracking
from shield import EgoSpec, Map, RouteCenterline, ShieldConfig, corrections, longitudinal, proposals
from shield.check import PreparedScene
from shield.geometry import box_distance, path_crossings, segment_crossings
from shield.motion import derive_motion
from shield.proposals import generate_rule_proposals
from shield.types import LightState
from tests.builders import H, moving_agents, one_agent, red_light, road_map
from tests.sim.test_batch_tracking import _plans, _state


def test_jit_compiles_on_first_call_and_keeps_the_python_function():
    def f(x, n):
        total = 0.0
        for i in range(n):
            total += x * i
        return total

    k = jit(f)
    assert k.py_func is f and k._compiled is None
    assert k(0.5, 10) == f(0.5, 10) == 22.5
    assert k._compiled is not None


@pytest.mark.parametrize("k", range(6))
def test_compiled_tracker_equals_its_python_reference(monkeypatch, k):
    rng = np.random.default_rng(k)
    plans = _plans() + rng.normal(scale=0.05, size=_plans().shape) * (k > 0)
    state = _state(v=rng.uniform(0.0, 15.0), steer=rng.uniform(-0.1, 0.1), accel=rng.uniform(-1.0, 1.0))
    compiled = batch_tracking.track_plans(state, plans, 60)
    monkeypatch.setattr(batch_tracking, "_track_loop", batch_tracking._track_loop.py_func)
    np.testing.assert_allclose(batch_tracking.track_plans(state, plans, 60), compiled, rtol=0, atol=1e-10)


def _map(name):
    """The test road; for one scene its limit drops from 13 to 6 m/s at x = 50 m (a target along the path)."""
    m = road_map()
    if name != "slower_limit_ahead":
        return m
    cl = m.route.centerline
    return Map(RouteCenterline(cl, np.where(cl[:, 0] < 50.0, 13.0, 6.0)), m.boundaries, m.drivable_area)


def _yellow(x=45.0):
    return red_light(x, states=np.where(H < 3.0, LightState.YELLOW, LightState.RED))


SCENES = {  # ego, agents, lights: a free road, a stopped car, a slower leader, a red and a yellow light, a crowd
    "free": (EgoSpec(np.zeros(3), 8.0, 0.0), None, None),
    "stopped_car": (EgoSpec(np.zeros(3), 8.0, 0.0), one_agent(40.0), None),
    "slow_lead": (EgoSpec(np.zeros(3), 10.0, 0.5), one_agent(25.0, vx=5.0), None),
    "red_light": (EgoSpec(np.zeros(3), 9.0, 0.0), None, red_light(60.0)),
    "yellow_light": (EgoSpec(np.zeros(3), 11.0, 0.0), one_agent(90.0, vx=3.0), _yellow()),
    "slower_limit_ahead": (EgoSpec(np.zeros(3), 12.0, 0.0), one_agent(120.0), None),
    "crowd": (EgoSpec(np.zeros(3), 7.0, -0.3), moving_agents([(30.0, 0.0, 0.0, 2.0, 0, (4.5, 2.0)),
                                                            (18.0, 3.5, 0.0, 6.0, 0, (4.5, 2.0)),
                                                            (22.0, 2.6, -1.57, 0.0, 1, (0.6, 0.6))]), None),
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_compiled_idm_rollout_equals_its_python_reference(monkeypatch, name):
    """The rule proposals (constant and along-the-path targets, agents, lines) and a re-timing (a stop at the
    path's end, s_max), compiled and as Python."""
    ego, agents, lights = SCENES[name]
    cfg = ShieldConfig()
    t = 0.5 * np.arange(1, 17)
    x = np.minimum(ego.speed * t - 0.5 * t * t, 0.5 * ego.speed ** 2)      # braking at 1 m/s^2 to a stop
    poses = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)     # the re-timing stops at its end

    def run():
        prep = PreparedScene(ego, agents, lights, _map(name))
        cand = generate_rule_proposals(prep, cfg)
        motion = derive_motion(prep.pose0, prep.v0, prep.a0, t, poses)
        return cand, corrections.retime(prep, t, poses, motion, cfg)

    cand, retimed = run()
    monkeypatch.setattr(longitudinal, "_idm_loop", longitudinal._idm_loop.py_func)
    ref_cand, ref_retimed = run()
    np.testing.assert_allclose(cand.poses, ref_cand.poses, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cand.speeds, ref_cand.speeds, rtol=0, atol=1e-9)
    for (f, p), (rf, rp) in zip(retimed, ref_retimed, strict=True):
        assert f == rf
        np.testing.assert_allclose(p, rp, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_compiled_scorer_agent_terms_equal_their_python_reference(monkeypatch, name):
    ego, agents, lights = SCENES[name]
    cfg = ShieldConfig()
    prep = PreparedScene(ego, agents, lights, _map(name))
    cand = generate_rule_proposals(prep, cfg)
    # every candidate also shifted towards the agents: hits, near misses and short TTCs happen
    poses = np.concatenate([cand.poses, cand.poses + [0.0, 2.5, 0.0], cand.poses * [1.6, 1.0, 1.0]])
    compiled = proposals.score_proposals(prep, cand.times, poses, cfg)
    monkeypatch.setattr(proposals, "_agent_terms", proposals._agent_terms.py_func)
    ref = proposals.score_proposals(prep, cand.times, poses, cfg)
    for field in ("total", "gate", "ttc"):
        np.testing.assert_array_equal(getattr(compiled, field), getattr(ref, field))
    if agents is not None and name != "free":
        assert (compiled.gate < 1).any() or (compiled.ttc < 1).any()     # the shifted candidates are caught


def test_compiled_box_distance_equals_shapely():
    """The batch box distance (compiled) and the one-pair kernel the scorer calls equal shapely's distance of
    the two rectangles, and the batch's Python loop the compiled one."""
    import shapely

    from shield.geometry import _box_distances

    rng = np.random.default_rng(3)
    a = np.column_stack([rng.uniform(-5, 5, 400), rng.uniform(-5, 5, 400), rng.uniform(-np.pi, np.pi, 400)])
    b = np.column_stack([rng.uniform(-5, 5, 400), rng.uniform(-5, 5, 400), rng.uniform(-np.pi, np.pi, 400)])
    la, wa, lb, wb = 4.8, 2.0, rng.uniform(0.5, 12.0, 400), rng.uniform(0.5, 3.0, 400)
    got = box_distance(a, la, wa, b, lb, wb)
    pa, pb = box_corners(a, la, wa), box_corners(b, lb, wb)
    want = shapely.distance(shapely.polygons(pa), shapely.polygons(pb))
    np.testing.assert_allclose(got, want, atol=1e-9)
    one = [proposals._box_distance(pa[i], a[i, 0], a[i, 1], np.cos(a[i, 2]), np.sin(a[i, 2]), 0.5 * la, 0.5 * wa,
                                   pb[i], b[i, 0], b[i, 1], np.cos(b[i, 2]), np.sin(b[i, 2]), 0.5 * lb[i], 0.5 * wb[i])
           for i in range(400)]
    np.testing.assert_array_equal(one, got)
    py = np.empty(400)
    _box_distances.py_func(pa, a, np.full(400, 2.4), np.full(400, 1.0), pb, b, 0.5 * lb, 0.5 * wb, py)
    np.testing.assert_allclose(py, got, atol=1e-12)
    assert 0 < (got == 0).sum() < 400                             # overlapping and separate pairs


@pytest.mark.parametrize("times", [0.1 * np.arange(1, 41), np.array([0.1, 0.25, 0.3, 0.7, 1.5, 1.6])])
def test_stopped_at_reads_the_speed_as_np_gradient_does(times):
    rng = np.random.default_rng(5)
    dt = np.diff(np.concatenate([[0.0], times]))
    centres = np.cumsum(rng.uniform(0.0, 0.1, (3, times.size, 3)) * dt[:, None], axis=1)   # 0-0.1 m/s: about the limit
    valid = rng.uniform(size=(3, times.size)) > 0.1
    speed = np.hypot(*np.moveaxis(np.gradient(centres[..., :2], times, axis=1), -1, 0))
    expected = valid & (speed <= STOPPED_SPEED)
    got = np.array([[proposals._stopped_at(centres, valid, times, bool((np.diff(times) == times[1] - times[0]).all()),
                                           n, t, STOPPED_SPEED) for t in range(times.size)] for n in range(3)])
    np.testing.assert_array_equal(got, expected)
    assert 0 < expected.sum() < expected.size


def test_compiled_path_crossings_equal_segment_crossings():
    rng = np.random.default_rng(11)
    path = np.cumsum(rng.normal(size=(60, 2)), axis=0)
    segs = rng.uniform(path.min(0), path.max(0), (300, 2, 2))
    expected, _ = segment_crossings(path[:-1, None], path[1:, None], segs[None, :, 0], segs[None, :, 1])
    np.testing.assert_array_equal(path_crossings(path, segs), expected)
    np.testing.assert_array_equal(path_crossings.py_func(path, segs), expected)
    assert 0 < expected.sum() < expected.size


@pytest.mark.parametrize("ends", ["extend", "clamp", "lines"])
@pytest.mark.parametrize("lateral", ["line", "foot"])
@pytest.mark.parametrize("search", ["all", "budget", "near"])
def test_compiled_projection_equals_its_python_reference(monkeypatch, ends, lateral, search):
    rng = np.random.default_rng(5)
    line = np.cumsum(rng.normal(size=(70, 2)), axis=0)
    q = line[rng.integers(0, 70, 40)] + rng.normal(scale=3.0, size=(40, 2))
    q[0] = np.nan  # a NaN point stays NaN, as numpy's argmin leaves it
    kw = {"all": {}, "budget": {"budget": 100}, "near": {"near": rng.integers(0, 70, 40)}}[search]
    got = polyline.project_to_polyline(q, line, ends=ends, lateral=lateral, **kw)
    monkeypatch.setattr(polyline, "_project_loop", polyline._project_loop.py_func)
    ref = polyline.project_to_polyline(q, line, ends=ends, lateral=lateral, **kw)
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a, b)
    assert np.isnan(got[0][0]) and np.isfinite(got[0][1:]).all()


def test_warm_up_compiles_every_planner_kernel_in_a_fresh_process():
    """Before a timed step (simulate with a step time limit), every kernel the planners use is ready."""
    code = ("from align2act.sim.warmup import warm_up_kernels; warm_up_kernels(); "
            "from align2act.sim import batch_tracking; from shield import geometry, longitudinal, proposals; "
            "from align2act.core import polyline; "
            "ks = (batch_tracking._track_loop, longitudinal._idm_loop, proposals._agent_terms, "
            "geometry.path_crossings, polyline._project_loop); print([k._compiled is not None for k in ks])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "[True, True, True, True, True]", out.stderr[-2000:]
