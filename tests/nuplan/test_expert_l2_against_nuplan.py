"""Our ego_expert_l2_error / ego_expert_l2_error_with_yaw against nuPlan's own metric classes
(EgoExpertL2ErrorStatistics, EgoExpertL2ErrorWithYawStatistics, with the parameters of their yamls) on the same
ego and expert states, through the scenario adapter (skipped without nuplan-devkit)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("nuplan")

from nuplan.planning.metrics.evaluation_metrics.common.ego_expert_l2_error import (  # noqa: E402
    EgoExpertL2ErrorStatistics,
)
from nuplan.planning.metrics.evaluation_metrics.common.ego_expert_l2_error_with_yaw import (  # noqa: E402
    EgoExpertL2ErrorWithYawStatistics,
)
from nuplan.planning.metrics.utils.expert_comparisons import compute_traj_errors  # noqa: E402

from align2act.importers.nuplan import ego_state_row  # noqa: E402
from align2act.metrics.expert_l2 import (  # noqa: E402
    ego_expert_l2_error,
    ego_expert_l2_error_with_yaw,
    ego_expert_l2_metrics,
)
from align2act.nuplan import Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.scenario import NuplanScenarioAdapter, ego_state, vehicle_parameters  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.pipeline.rules_planner import RulesPlanner  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402
from align2act.sim.simulator import simulate  # noqa: E402

TOL = 1e-9
# nuPlan's low_level/ego_expert_l2_error*_statistics.yaml
NUPLAN_METRICS = {
    "ego_expert_l2_error": lambda: EgoExpertL2ErrorStatistics("ego_expert_L2_error", "Planning", discount_factor=1),
    "ego_expert_l2_error_with_yaw": lambda: EgoExpertL2ErrorWithYawStatistics(
        "ego_expert_l2_error_with_yaw", "Planning", discount_factor=1, heading_diff_weight=2.5),
}


def nuplan_values(history, adapter: NuplanScenarioAdapter) -> dict[str, dict]:
    """nuPlan's two metrics on a history (anything with `extract_ego_state`): per metric its statistics
    {"max", "mean", "p90"} by type, the time series, and its metric score."""
    out = {}
    for name, make in NUPLAN_METRICS.items():
        (result,) = make().compute(history, adapter)
        stats = {s.type.value.lower(): float(s.value) for s in result.statistics}
        out[name] = {"stats": stats, "series": np.array(result.time_series.values, dtype=float),
                     "score": result.metric_score}
    return out


def history_of(adapter: NuplanScenarioAdapter, ego_rows: np.ndarray):
    """A stand-in for nuPlan's SimulationHistory holding ego states `(S, 11)` (ours, rear axle)."""
    params = vehicle_parameters(adapter.scenario)
    dt = adapter.scenario.dt
    return SimpleNamespace(extract_ego_state=[ego_state(row, int(round(k * dt * 1e6)), params)
                                              for k, row in enumerate(ego_rows)])


def assert_same(ours: dict, theirs: dict) -> None:
    for name, t in theirs.items():
        assert t["score"] is None  # no score: not part of nuPlan's weighted average
        r = ours[name]
        np.testing.assert_allclose(r.errors, t["series"], rtol=0, atol=TOL)
        for k in ("max", "mean", "p90"):
            assert getattr(r, k) == pytest.approx(t["stats"][k], abs=TOL), (name, k)


def ours_on(ego: np.ndarray, expert: np.ndarray, vehicle) -> dict:
    return {"ego_expert_l2_error": ego_expert_l2_error(ego, expert, vehicle),
            "ego_expert_l2_error_with_yaw": ego_expert_l2_error_with_yaw(ego, expert, vehicle)}


def derived_egos(expert: np.ndarray) -> list[np.ndarray]:
    """Egos that leave the expert sideways, lag behind it, turn away from it, reverse it, or drive with a
    heading across +-pi from it."""
    n = len(expert)
    left = expert.copy()
    left[:, 1] += 3.5 * np.cos(expert[:, 2])
    left[:, 0] -= 3.5 * np.sin(expert[:, 2])
    slow = expert[np.arange(n) // 2]
    turned = expert.copy()
    turned[:, 2] += np.linspace(0.0, 0.6, n)
    flipped = expert.copy()
    flipped[:, 2] += np.pi + 1e-3 * np.sin(np.arange(n))
    return [expert, left, slow, turned, flipped, expert[::-1].copy()]


@pytest.mark.parametrize("name", ["builtin/starting_left_turn/0", "builtin/stopping_with_lead/0",
                                  "builtin/changing_lane/0"])
def test_equal_on_egos_derived_from_the_expert(name):
    scn = get_scenario(name)
    adapter = NuplanScenarioAdapter(scn)
    lo, n = scn.start_index, scn.num_iterations
    expert = scn.ego_states[lo:lo + n]
    for ego in derived_egos(expert):
        for s in (n - 1, n):  # nuPlan's history length (N - 1 states) and ours (N)
            assert_same(ours_on(ego[:s], expert, scn.vehicle), nuplan_values(history_of(adapter, ego[:s]), adapter))


def test_discounting_equals_nuplans_helper():
    # nuPlan's metric classes cannot run with discount_factor != 1 (its discounted errors come back (1, S) and
    # its TimeSeries then fails its length check): its helper gives the discounted errors.
    scn = get_scenario("builtin/starting_left_turn/0")
    adapter = NuplanScenarioAdapter(scn)
    lo, n = scn.start_index, scn.num_iterations
    expert = scn.ego_states[lo:lo + n]
    ego = derived_egos(expert)[3][:n - 1]
    e_states = history_of(adapter, ego).extract_ego_state
    x_states = list(adapter.get_expert_ego_trajectory())
    with pytest.raises(AssertionError):  # TimeSeries: len(time_stamps) == len(values)
        EgoExpertL2ErrorStatistics("ego_expert_L2_error", "Planning", discount_factor=0.9).compute(
            SimpleNamespace(extract_ego_state=e_states), adapter)
    for gamma in (0.9, 0.99):
        theirs = compute_traj_errors([e.center.point for e in e_states], [x.center.point for x in x_states],
                                     discount_factor=gamma)
        np.testing.assert_allclose(ego_expert_l2_error(ego, expert, scn.vehicle, discount_factor=gamma).errors,
                                   np.ravel(theirs), rtol=0, atol=TOL)
        theirs = compute_traj_errors([e.center for e in e_states], [x.center for x in x_states],
                                     discount_factor=gamma, heading_diff_weight=2.5)
        ours = ego_expert_l2_error_with_yaw(ego, expert, scn.vehicle, discount_factor=gamma)
        np.testing.assert_allclose(ours.errors, np.ravel(theirs), rtol=0, atol=TOL)


@pytest.mark.slow
def test_equal_on_nuplans_own_simulation_and_on_our_simulators_history():
    # nuPlan's SimulationHistory as its metric engine gets it (N - 1 states), and our simulator's history
    scn = get_scenario("builtin/starting_left_turn/0")
    adapter = NuplanScenarioAdapter(scn)
    ego_np, history = simulate_in_nuplan(adapter, Align2ActRulesPlanner(), "nonreactive")
    lo = scn.start_index
    expert = scn.ego_states[lo:lo + scn.num_iterations]
    theirs = nuplan_values(history, adapter)
    ego_rows = np.array([ego_state_row(e) for e in history.extract_ego_state])
    assert_same(ours_on(ego_rows, expert, scn.vehicle), theirs)
    assert theirs["ego_expert_l2_error"]["stats"]["max"] > 1.0  # the rules ego drives its own way
    ours_history = simulate(scn, RulesPlanner(), "nonreactive")
    assert_same(ego_expert_l2_metrics(ours_history, scn),
                nuplan_values(history_of(adapter, ours_history.ego_states), adapter))
