"""align2act.core.idm: the one IDM (free road, following, standstill, variants, batching, bad parameters)."""

import numpy as np
import pytest

from align2act.core.idm import (
    IDMParams,
    desired_gap,
    free_road_accel,
    idm_accel,
    idm_rollout,
    interaction_accel,
)

NUPLAN = IDMParams(target_speed=10.0, min_gap=1.0, headway=1.5, accel_max=1.0, decel_max=2.0)


def test_free_road_accelerates_towards_the_target_and_holds_it():
    assert idm_accel(0.0, 10.0, np.inf, 0.0, NUPLAN) == pytest.approx(NUPLAN.accel_max)
    assert free_road_accel(5.0, 10.0, NUPLAN) == pytest.approx(1.0 - 0.5 ** 4)
    s, v = idm_rollout(0.0, 10.0, np.inf, 0.0, NUPLAN, 0.1, 600)
    assert np.all(np.diff(v[0]) >= 0) and v[0, -1] == pytest.approx(10.0, abs=0.05) and v[0].max() <= 10.0
    assert np.all(np.diff(s[0]) >= 0)


def test_above_the_target_plain_brakes_hard_gentle_at_most_b():
    plain = free_road_accel(10.0, 2.0, NUPLAN)
    gentle = free_road_accel(10.0, 2.0, IDMParams(gentle_above_target=True))
    assert plain == pytest.approx(1.0 - 5.0 ** 4)
    assert -2.0 <= gentle < 0.0
    assert idm_accel(10.0, 2.0, np.inf, 0.0, NUPLAN) == -NUPLAN.decel_max      # bounded by decel_max


@pytest.mark.parametrize("lead_speed", [4.0, 8.0])
def test_follows_a_leader_at_the_equilibrium_gap(lead_speed):
    # leader well below the target: the gap settles where free road and interaction balance,
    # s = s*(v, 0) / sqrt(1 - (v / v0)^4)
    gap0 = 40.0
    s, v = idm_rollout(lead_speed + 3.0, 10.0, gap0, lead_speed, NUPLAN, 0.1, 3000)
    gap_end = gap0 + lead_speed * 0.1 * 3000 - s[0, -1]
    eq = desired_gap(lead_speed, 0.0, NUPLAN) / np.sqrt(1.0 - (lead_speed / 10.0) ** 4)
    assert v[0, -1] == pytest.approx(lead_speed, abs=1e-3)
    assert gap_end == pytest.approx(eq, rel=2e-3)


def test_stops_behind_a_standing_leader_and_never_reverses():
    s, v = idm_rollout(12.0, 15.0, 30.0, 0.0, NUPLAN, 0.1, 400)
    assert v.min() >= 0.0 and v[0, -1] < 0.05
    assert s[0, -1] <= 30.0 - 0.1 + 1e-9          # never into the leader
    # inside the minimum gap: standing, it does not creep forward; moving, it brakes at full decel_max
    assert np.all(idm_accel(np.zeros(2), 10.0, np.array([0.5, 0.2]), 0.0, NUPLAN) <= 0.0)
    assert np.all(idm_accel(np.full(2, 3.0), 10.0, np.array([0.5, 0.2]), 0.0, NUPLAN) == -NUPLAN.decel_max)


def test_clamped_desired_gap_ignores_a_faster_leader():
    v, dv = 10.0, -20.0
    assert desired_gap(v, dv, NUPLAN) < NUPLAN.min_gap                          # nuPlan: unclamped
    p = IDMParams(clamp_dynamic_gap=True, gap_floor=1e-3)
    assert desired_gap(v, dv, p) == p.min_gap
    assert interaction_accel(v, dv, np.inf, p) == 0.0
    assert interaction_accel(v, 0.0, 5.0, p, min_gap=0.3) == pytest.approx(
        p.accel_max * ((0.3 + v * p.headway) / 5.0) ** 2)


def test_batched_equals_a_loop_of_single_calls():
    rng = np.random.default_rng(3)
    k = 25
    v0, vt = rng.uniform(0, 20, k), rng.uniform(2, 20, k)
    gap, lv = rng.uniform(0.2, 80, k), rng.uniform(0, 15, k)
    gap[::5] = np.inf
    for p in (NUPLAN, IDMParams(decel_max=3.0, gentle_above_target=True, clamp_dynamic_gap=True, gap_floor=1e-3)):
        batched = idm_accel(v0, vt, gap, lv, p)
        single = np.array([idm_accel(v0[i], vt[i], gap[i], lv[i], p) for i in range(k)])
        np.testing.assert_array_equal(batched, single)
        s, v = idm_rollout(v0, vt, gap, lv, p, 0.1, 50)
        for i in range(0, k, 4):
            si, vi = idm_rollout(v0[i], vt[i], gap[i], lv[i], p, 0.1, 50)
            np.testing.assert_array_equal(s[i], si[0])
            np.testing.assert_array_equal(v[i], vi[0])


@pytest.mark.parametrize("field,value", [("accel_max", 0.0), ("decel_max", -1.0), ("delta", np.nan),
                                         ("min_gap", -0.5), ("gap_floor", 0.0), ("target_speed", np.inf)])
def test_bad_parameters_are_named(field, value):
    with pytest.raises(ValueError, match=f"IDMParams.{field}"):
        IDMParams(**{field: value})
