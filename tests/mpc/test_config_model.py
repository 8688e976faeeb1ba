import numpy as np
import pytest

from mpc import InitialState, MPCConfig, VehicleParameters, rollout
from mpc.common import _jerk_floor, project_inputs, stoppable
from mpc.model import chain, discrete, linearize, linearize_complex_step
from mpc.osqp_smoother import _shift_map


def test_vehicle_defaults_are_pacifica():
    p = VehicleParameters()
    assert (p.length, p.width, p.wheelbase, p.rear_axle_to_center) == (5.176, 2.297, 3.089, 1.461)


def test_config_defaults_and_yaml(tmp_path):
    c = MPCConfig()
    assert (c.a_min, c.a_max, c.jerk_max, c.delta_max, c.delta_rate_max) == (-4.0, 2.3, 4.0, 0.6, 0.5)
    assert (c.lat_accel_max, c.yaw_rate_max, c.yaw_accel_max) == (4.5, 0.9, 1.8)
    assert c.backend == "osqp" and c.n_steps == 80 and MPCConfig(dt=0.5).n_steps == 16
    assert MPCConfig.from_yaml("casadi").backend in ("ipopt", "fatrop")
    f = tmp_path / "bad.yaml"
    f.write_text("backend: osqp\nw_lonn: 3\n")
    with pytest.raises(ValueError, match="w_lonn"):
        MPCConfig.from_yaml(f)
    with pytest.raises(ValueError, match="wheelbas"):
        MPCConfig.from_dict({"vehicle": {"wheelbas": 3.0}})
    with pytest.raises(ValueError, match="backend"):
        MPCConfig(backend="cvxpy")
    with pytest.raises(ValueError, match="horizon_s / dt"):
        MPCConfig(dt=0.3)
    with pytest.raises(ValueError, match="osqp_check_every"):
        MPCConfig(osqp_check_every=0)
    with pytest.raises(ValueError, match="osqp_scaling"):
        MPCConfig(osqp_scaling=-1)


def test_jacobians_match_finite_differences():
    rng = np.random.default_rng(1)
    xb = rng.normal(size=(10, 6)) * [5, 5, 0.5, 3, 1, 0.2] + [0, 0, 0, 8, 0, 0]
    ub = rng.normal(size=(10, 2)) * [1, 0.2]
    F, A, B = linearize(xb, ub, 0.5, 3.089)
    e = 1e-6
    for i in range(6):
        xp = xb.copy(); xp[:, i] += e
        Fp = np.stack(discrete(tuple(xp.T), tuple(ub.T), 0.5, 3.089), -1)
        assert np.allclose((Fp - F) / e, A[:, :, i], atol=1e-4)
    for j in range(2):
        up = ub.copy(); up[:, j] += e
        Fp = np.stack(discrete(tuple(xb.T), tuple(up.T), 0.5, 3.089), -1)
        assert np.allclose((Fp - F) / e, B[:, :, j], atol=1e-4)


def test_rollout_converges_and_matches_closed_forms():
    u = np.tile([[0.5, 0.02]], (16, 1))
    coarse = rollout(InitialState(0, 0, 0, 10), u, 0.5, substeps=1)
    fine = rollout(InitialState(0, 0, 0, 10), u, 0.5, substeps=50)
    assert np.abs(coarse[-1] - fine[-1]).max() < 2e-2  # one Simpson step per 0.5 s: cm over 8 s
    T = 8.0
    assert np.isclose(fine[-1, 3], 10 + 0.5 * 0.5 * T * T)  # v exact under constant jerk
    assert np.isclose(fine[-1, 5], 0.02 * T)
    straight = chain(np.array([1.0, 2.0, 0.3, 5.0, 0.0, 0.0]), np.zeros((10, 2)), 0.1, 3.089)
    assert np.allclose(straight[-1, :2], [1 + 5 * np.cos(0.3), 2 + 5 * np.sin(0.3)])


@pytest.mark.parametrize("substeps", [1, 3])
def test_analytic_jacobians_match_complex_step(substeps):
    rng = np.random.default_rng(2)
    xb = rng.normal(size=(20, 6)) * [5, 5, 2.0, 4, 2, 0.4] + [0, 0, 0, 6, 0, 0]
    ub = rng.normal(size=(20, 2)) * [2, 0.3]
    for got, want in zip(linearize(xb, ub, 0.1 * substeps, 3.089, substeps),
                         linearize_complex_step(xb, ub, 0.1 * substeps, 3.089, substeps)):
        assert np.allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("dt", [0.1, 0.5])
def test_jerk_floor_keeps_speed_nonnegative_and_stoppable(dt):
    rng = np.random.default_rng(3)
    jm = 4.0
    n_edge = 0
    for _ in range(400):
        a = rng.uniform(-4.0, 2.3)
        v = rng.uniform(0.0, 3.0) * rng.integers(0, 2)
        if not stoppable(v, a, dt, jm):  # move onto the set's edge: the hardest starting points
            v = a * a / (2 * jm) + jm * dt * dt / 8 if a < -jm * dt else max(-0.5 * a * dt, 0.0)
            n_edge += 1
        assert stoppable(v, a, dt, jm, tol=1e-9)
        j = _jerk_floor(v, a, dt, jm)
        assert j <= jm + 1e-9
        t = np.linspace(0, dt, 201)
        assert (v + a * t + 0.5 * j * t * t).min() >= -1e-9
        assert stoppable(v + a * dt + 0.5 * j * dt * dt, a + j * dt, dt, jm, tol=1e-9)
    assert n_edge > 50


def test_projection_is_identity_on_feasible_plan_and_fixes_a_cornered_one():
    cfg = MPCConfig()
    x0 = np.array([0, 0, 0, 5.0, 0.0, 0.0])
    u = np.column_stack([np.r_[np.full(10, -4.0), np.full(10, 4.0), np.zeros(60)], np.full(80, 0.01)])
    target = chain(x0, u, cfg.dt, cfg.vehicle.wheelbase)
    assert np.allclose(project_inputs(x0, u, cfg, target=target), u, atol=1e-9)
    # brake hard until nearly stopped, then release too late: v would go negative
    u2 = np.column_stack([np.r_[np.full(5, -4.0), np.zeros(25), np.full(5, 4.0), np.zeros(45)], np.zeros(80)])
    bad = chain(x0, u2, cfg.dt, cfg.vehicle.wheelbase)
    assert bad[:, 3].min() < 0
    fixed = chain(x0, project_inputs(x0, u2, cfg, target=bad), cfg.dt, cfg.vehicle.wheelbase)
    fine = rollout(x0, project_inputs(x0, u2, cfg, target=bad), cfg.dt, substeps=10)
    assert fine[:, 3].min() >= -1e-9 and fixed[:, 4].min() >= cfg.a_min - 1e-9
    assert np.all(fixed[40:, 3] < 1e-9)  # and it stays stopped (the target wants to reverse), no chatter


def test_shift_map_interpolates_in_time():
    y = np.arange(10.0)  # one entry per knot
    dest, i0, i1, w = _shift_map(10, 1, 0, 1.0)
    out = np.empty(10); out[dest] = (1 - w) * y[i0] + w * y[i1]
    assert np.allclose(out, np.r_[np.arange(1.0, 10.0), 9.0])  # whole-knot shift, end held
    dest, i0, i1, w = _shift_map(5, 2, 4, 0.2)  # 2 entries per knot, block starting at row 4
    z = np.arange(14.0)
    out = np.zeros(14); out[dest] = (1 - w) * z[i0] + w * z[i1]
    assert np.allclose(out[4:12:2], z[4:12:2] + 0.4) and out[12] == z[12] and np.all(out[:4] == 0)
