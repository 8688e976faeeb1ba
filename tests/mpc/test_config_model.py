import numpy as np
import pytest

from mpc import InitialState, MPCConfig, VehicleParameters, rollout
from mpc.model import chain, discrete, linearize


def test_vehicle_defaults_are_pacifica():
    p = VehicleParameters()
    assert (p.length, p.width, p.wheelbase, p.rear_axle_to_center) == (5.176, 2.297, 3.089, 1.461)


def test_config_defaults_and_yaml(tmp_path):
    c = MPCConfig()
    assert (c.a_min, c.a_max, c.jerk_max, c.delta_max, c.delta_rate_max) == (-4.0, 2.3, 4.0, 0.6, 0.5)
    assert (c.lat_accel_max, c.yaw_rate_max, c.yaw_accel_max) == (4.5, 0.9, 1.8)
    assert c.backend == "osqp" and c.n_steps == 80 and MPCConfig(dt=0.5).n_steps == 16
    assert MPCConfig.from_yaml("configs/mpc/default.yaml") == c
    assert MPCConfig.from_yaml("configs/mpc/casadi.yaml").backend in ("ipopt", "fatrop")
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
