"""The MPC's plan reaches the tracker on the 0.1 s plan grid: a plan on a coarser knot grid (the default N = 16 at
0.5 s) is rolled out with its own held inputs, so the poses between knots lie on the bicycle's curve."""
from __future__ import annotations

import numpy as np
import pytest

import mpc
from align2act.pipeline import Align2ActPlanner, PipelineConfig
from align2act.planning import PLAN_TIMES

NO_LLM = {"llm": {"enabled": False}}


def _result(dt: float, n: int) -> mpc.MPCResult:
    """A plan that turns within the comfort bounds: steer ramps to 0.1 rad at ~10 m/s (yaw rate ~0.33 rad/s)."""
    x0 = np.array([0.0, 0.0, 0.0, 10.0, 0.5, 0.0])
    inputs = np.column_stack([np.full(n, -0.05), np.where(np.arange(n) * dt < 1.0, 0.1, 0.0)])
    states = mpc.rollout(x0, inputs, dt, substeps=1)
    return mpc.MPCResult(times=dt * np.arange(n + 1), states=states, inputs=inputs, status="solved",
                         success=True, fallback=False, iterations=10, solve_time_s=0.0, sqp_passes=1)


def test_the_pipeline_smooths_on_sixteen_knots_by_default():
    assert PipelineConfig().mpc.dt == 0.5 and round(PipelineConfig().mpc.horizon_s / PipelineConfig().mpc.dt) == 16
    assert mpc.MPCConfig().dt == 0.1   # the smoother itself keeps its own default; only the pipeline picks N = 16


def test_a_coarse_plan_is_rolled_out_between_its_knots_not_interpolated():
    res = _result(0.5, 16)
    poses, speeds = Align2ActPlanner(NO_LLM)._on_plan_grid(res)
    assert poses.shape == (len(PLAN_TIMES), 3) and speeds.shape == (len(PLAN_TIMES),)
    # every fifth pose is a knot of the plan (the 0.1 s steps and the one 0.5 s step agree to a millimetre)
    np.testing.assert_allclose(poses[::5, :2], res.states[:, :2], atol=1e-3)
    # between the knots the poses follow the bicycle driven finely with the same inputs
    fine = mpc.rollout(res.states[0], res.inputs, 0.5, substeps=50)[::10]
    np.testing.assert_allclose(poses[:, :2], fine[:, :2], atol=1e-3)
    np.testing.assert_allclose(speeds, fine[:, 3], atol=1e-9)
    # a straight line between knots would cut the curve's corners by centimetres: the test can tell them apart
    chords = np.column_stack([np.interp(PLAN_TIMES, res.times, res.states[:, i]) for i in range(2)])
    assert np.max(np.linalg.norm(chords - fine[:, :2], axis=1)) > 0.02
    assert np.all(np.abs(poses[:, 2]) <= np.pi)


@pytest.mark.parametrize("dt,n", [(0.1, 80), (0.25, 32)])
def test_a_plan_on_the_plan_grid_or_an_odd_grid_is_interpolated_as_it_is(dt, n):
    res = _result(dt, n)
    poses, speeds = Align2ActPlanner(NO_LLM)._on_plan_grid(res)
    for i in range(3):
        np.testing.assert_array_equal(poses[:, i], np.interp(PLAN_TIMES, res.times, res.states[:, i]))
    np.testing.assert_array_equal(speeds, np.maximum(np.interp(PLAN_TIMES, res.times, res.states[:, 3]), 0.0))
