import numpy as np
import pytest

from mpc import InitialState, MPCConfig, Reference, comfort_check, make_smoother, rollout
from mpc.model import lat_accel
from mpc.scenarios import AGGRESSIVE_KINDS, aggressive, cruise, lane_change, stop, turn

HARD = ("a_min", "a_max", "jerk", "delta", "delta_rate", "v_min")


def check_fine_bounds(res, init, cfg, tol=1e-6):
    fine = rollout(init, res.inputs, cfg.dt, cfg.vehicle, substeps=int(round(cfg.dt / 0.01)))
    assert np.all(np.isfinite(fine))
    assert fine[:, 3].min() >= -tol, "reversing between knots"
    assert fine[:, 4].min() >= cfg.a_min - tol and fine[:, 4].max() <= cfg.a_max + tol
    assert np.abs(fine[:, 5]).max() <= cfg.delta_max + tol
    assert np.abs(res.inputs[:, 0]).max() <= cfg.jerk_max + tol
    assert np.abs(res.inputs[:, 1]).max() <= cfg.delta_rate_max + tol
    # the returned knots are the rollout of the returned inputs
    k = int(round(cfg.dt / 0.01))
    assert np.allclose(fine[::k, :2], res.states[:, :2], atol=2e-2)
    return fine


def test_straight_constant_speed_reproduced_exactly(osqp80):
    osqp80.reset()
    ref, init = cruise(10.0)
    r = osqp80.solve(ref, init)
    assert r.success and not r.fallback and r.sqp_passes == 1
    assert r.times.shape == (81,) and r.states.shape == (81, 6) and r.inputs.shape == (80, 2)
    assert r.poses.shape == (81, 3)
    assert np.allclose(r.states[:, 0], 10.0 * r.times, atol=1e-6)
    assert np.allclose(r.states[:, 1:], [0, 0, 10, 0, 0], atol=1e-6)
    assert all(v == 0.0 for v in r.violations.values())


def test_stop_reference_stops_at_limit_without_reversing(osqp80):
    osqp80.reset()
    cfg = osqp80.cfg
    ref, init = stop(10.0, 35.0)
    r = osqp80.solve(ref, init)
    assert r.success and not r.fallback
    fine = check_fine_bounds(r, init, cfg)
    travelled = r.states[-1, 0]
    assert travelled <= 35.0 + 1e-3 and travelled >= 35.0 - 0.5
    assert r.states[-1, 3] < 0.05 and fine[:, 3].min() >= -1e-6
    assert np.all(np.diff(fine[:, 0]) >= -1e-9)  # never moves backwards
    assert r.violations["stop"] == 0.0


def test_stop_limit_tighter_than_reference(osqp80):
    osqp80.reset()
    ref, init = cruise(8.0)
    ref.stop_s = 30.0
    r = osqp80.solve(ref, init)
    assert r.states[:, 0].max() <= 30.0 + 1e-3 and r.states[-1, 3] < 0.1


def test_turn_at_10_respects_lateral_limit_by_slowing(osqp80):
    osqp80.reset()
    cfg = osqp80.cfg
    ref, init = turn(10.0, radius=12.0, straight=30.0)
    assert np.max(10.0 ** 2 / 12.0) > cfg.lat_accel_max  # the reference itself is infeasible
    r = osqp80.solve(ref, init)
    assert r.success and not r.fallback
    fine = check_fine_bounds(r, init, cfg)
    assert np.abs(lat_accel(fine, cfg.vehicle.wheelbase)).max() <= cfg.lat_accel_max + 0.1
    assert r.states[:, 3].min() < 8.0  # it slowed down
    assert abs(r.states[-1, 2] - np.pi / 2) < 0.2  # and still made the turn


@pytest.mark.parametrize("dt", [0.1, 0.5])
@pytest.mark.parametrize("case", ["cruise", "turn", "lane_change", "stop", "accel"])
def test_bounds_on_fine_rollout_and_comfort(case, dt, osqp80, osqp16):
    sm = osqp80 if dt == 0.1 else osqp16
    sm.reset()
    ref, init = {"cruise": cruise(12.0), "turn": turn(8.0, 20.0), "lane_change": lane_change(10.0, 3.5),
                 "stop": stop(12.0, 50.0), "accel": cruise(5.0, 1.0)}[case]
    r = sm.solve(ref, init)
    assert r.success and not r.fallback
    check_fine_bounds(r, init, sm.cfg)
    assert all(r.violations[k] == 0.0 for k in HARD)
    cc = comfort_check(r.times, r.states, sm.cfg.vehicle)
    assert cc["comfortable"], cc


def _next_call(res, ref, dt_call=0.1):
    """The receding-horizon call 0.1 s later: state advanced along the plan, reference shifted."""
    st = InitialState(*[float(np.interp(dt_call, res.times, res.states[:, i])) for i in range(6)])
    t = ref.times - dt_call
    keep = t > 1e-6
    return Reference(t[keep], ref.poses[keep], None if ref.speeds is None else ref.speeds[keep], ref.stop_s), st


@pytest.mark.parametrize("dt", [0.5, 0.1])
def test_warm_start_cuts_iterations(dt):
    # the second call of a receding sequence, warm (previous plan shifted by 0.1 s, duals too) against a
    # fresh solver on the same problem; both must reach the same plan
    sm = make_smoother(MPCConfig(dt=dt))
    warm, cold = 0, 0
    for ref, init in (lane_change(10.0, 3.5), turn(8.0, 20.0), lane_change(15.0, -3.5, width=0.8),
                      turn(10.0, 50.0, left=False), stop(10.0, 40.0)):
        sm.reset()
        ref2, st2 = _next_call(sm.solve(ref, init), ref)
        w = sm.solve(ref2, st2)
        c = make_smoother(MPCConfig(dt=dt)).solve(ref2, st2)
        assert w.success and c.success and w.sqp_passes == 1
        assert np.abs(w.states[:, :2] - c.states[:, :2]).max() < 0.05
        warm += w.iterations; cold += c.iterations
    assert warm < 0.75 * cold, (warm, cold)


@pytest.mark.parametrize("dt", [0.5, 0.1])
@pytest.mark.parametrize("kind", ["behind", "brake", "accel", "curvature"])
def test_receding_sequence_keeps_hard_bounds_on_fine_rollout(kind, dt):
    # infeasible references solved as a receding sequence: the ADMM tolerance once left v < 0 between knots
    # here (the projection could be cornered); every plan must hold every hard bound on the 0.01 s grid
    cfg = MPCConfig(dt=dt)
    sm = make_smoother(cfg)
    for v in (5.0, 12.0):
        ref, st = aggressive(kind, v)
        for _ in range(4):
            r = sm.solve(ref, st)
            assert not r.fallback, r.message
            check_fine_bounds(r, st, cfg)
            assert all(r.violations[k] == 0.0 for k in HARD)
            ref, st = _next_call(r, ref)


@pytest.mark.parametrize("backend", ["ipopt", "fatrop"])
@pytest.mark.parametrize("case", ["lane_change", "turn", "stop"])
def test_backends_agree_on_feasible_references(backend, case):
    ref, init = {"lane_change": lane_change(10.0, 3.5), "turn": turn(8.0, 25.0), "stop": stop(10.0, 40.0)}[case]
    a = make_smoother(MPCConfig(dt=0.5)).solve(ref, init)
    b = make_smoother(MPCConfig(dt=0.5, backend=backend)).solve(ref, init)
    assert a.success and b.success and not b.fallback, (a.status, b.status)
    assert np.abs(a.states[:, :2] - b.states[:, :2]).max() < 0.25
    assert np.abs(a.states[:, 3] - b.states[:, 3]).max() < 0.25
    check_fine_bounds(b, init, MPCConfig(dt=0.5))
    assert comfort_check(b.times, b.states)["comfortable"]


@pytest.mark.parametrize("kind", AGGRESSIVE_KINDS)
@pytest.mark.parametrize("backend", ["osqp", "ipopt"])
def test_infeasible_references_handled(kind, backend):
    cfg = MPCConfig(dt=0.5, backend=backend)
    sm = make_smoother(cfg)
    ref, init = aggressive(kind, 12.0)
    r = sm.solve(ref, init)
    assert np.all(np.isfinite(r.states)) and np.all(np.isfinite(r.inputs))
    assert r.states.shape == (17, 6)
    if not r.fallback:
        check_fine_bounds(r, init, cfg)
        assert all(r.violations[k] == 0.0 for k in HARD)
    else:
        assert not r.success and r.message


def test_garbage_inputs_never_raise(osqp16):
    bad = [
        Reference(np.array([0.5, 0.5, -1.0]), np.zeros((3, 3))),
        Reference(np.arange(1, 17) * 0.5, np.zeros((5, 3))),
        Reference("nonsense", None),
        Reference(np.arange(1, 17) * 0.5, np.zeros((16, 3)), speeds=np.full(16, np.nan), stop_s=float("nan")),
    ]
    for ref in bad:
        r = osqp16.solve(ref, InitialState(0, 0, 0, 5.0, -3.0, 0.9))
        assert np.all(np.isfinite(r.states)) and r.states[0, 4] >= -4.0 and abs(r.states[0, 5]) <= 0.6
    r = osqp16.solve(cruise(5.0)[0], InitialState(float("nan"), 0, 0, 5.0))
    assert np.all(np.isfinite(r.states))


def test_comfort_check_flags_violations():
    t = np.arange(81) * 0.1
    s = np.zeros((81, 6)); s[:, 3] = 10.0; s[:, 0] = 10 * t
    assert comfort_check(t, s)["comfortable"]
    s2 = s.copy(); s2[:, 4] = -6.0
    out = comfort_check(t, s2)
    assert not out["lon_accel_ok"] and not out["comfortable"]
    s3 = s.copy(); s3[:, 2] = 1.2 * t  # yaw rate 1.2 rad/s
    assert not comfort_check(t, s3)["yaw_rate_ok"]
    with pytest.raises(ValueError, match="states"):
        comfort_check(t, s[:, :3])


@pytest.mark.parametrize("dt", [0.5, 0.1])
def test_native_update_equals_osqps_public_update(dt):
    # the smoother writes the QP data into osqp's compiled solver directly and solves it there (sparing the
    # Python class's bookkeeping for derivatives and its namespace of the solve's info); a smoother forced onto
    # OSQP.update and OSQP.solve must plan the same, bit for bit, over
    # receding sequences that warm-start, stop and take second SQP passes
    native, public = make_smoother(MPCConfig(dt=dt)), make_smoother(MPCConfig(dt=dt))
    assert native._native is not None  # osqp 1.x: the direct path is the one under test
    public._native = None
    passes = 0
    for ref, init in (lane_change(10.0, 3.5), turn(10.0, 20.0), stop(10.0, 30.0), aggressive("curvature", 12.0)):
        for sm in (native, public):
            sm.reset()
        for _ in range(4):
            a, b = native.solve(ref, init), public.solve(ref, init)
            assert (a.status, a.iterations, a.sqp_passes) == (b.status, b.iterations, b.sqp_passes)
            np.testing.assert_array_equal(a.states, b.states)
            np.testing.assert_array_equal(a.inputs, b.inputs)
            passes += a.sqp_passes
            ref, init = _next_call(a, ref)
    assert passes > 16  # some calls took a second pass (two updates in one solve)
