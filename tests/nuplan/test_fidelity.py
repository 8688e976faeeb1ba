"""benchmarks/nuplan_fidelity.py on one scenario (skipped without nuplan-devkit): a SimulationLog of nuPlan's own
loop written and read back as run_simulation's logs are, compared with our simulator; our metrics on nuPlan's
ego states give nuPlan's own progress metric (its expert over all N iterations, its ego over N - 1)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("nuplan")

from nuplan.planning.metrics.evaluation_metrics.common.ego_progress_along_expert_route import (  # noqa: E402
    EgoProgressAlongExpertRouteStatistics,
)
from nuplan.planning.simulation.simulation_log import SimulationLog  # noqa: E402

from align2act.nuplan import Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.scenario import NuplanScenarioAdapter  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "nuplan_fidelity.py"
_SPEC = importlib.util.spec_from_file_location("nuplan_fidelity", _PATH)
fidelity = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(fidelity)


def test_ids_and_modes():
    assert fidelity.scenario_id("builtin-starting_left_turn-3") == "builtin/starting_left_turn/3"
    assert fidelity.scenario_id("some/file.a2a.npz") == "some/file.a2a.npz"
    assert fidelity.mode_of(Path("/x/closed_loop_nonreactive_agents/rules_nr")) == "nonreactive"
    assert fidelity.mode_of(Path("/x/closed_loop_reactive_agents/r")) == "reactive"
    assert fidelity.mode_of(Path("/x/y")) is None


@pytest.mark.slow
def test_one_scenario_through_both_engines(tmp_path):
    scenario = get_scenario("builtin/stopping_with_lead/0")
    adapter = NuplanScenarioAdapter(scenario)
    planner = Align2ActRulesPlanner()
    ego_np, history = simulate_in_nuplan(adapter, planner, "nonreactive")
    path = tmp_path / "log.msgpack.xz"
    SimulationLog(file_path=path, scenario=adapter, planner=planner, simulation_history=history).save_to_file()
    token, ego, run_scenario = fidelity.load_log(path)
    assert token == scenario.token
    np.testing.assert_array_equal(ego, ego_np)
    assert fidelity.same_scenario(run_scenario, scenario)

    metric = EgoProgressAlongExpertRouteStatistics("ego_progress_along_expert_route", "Planning", 2.0)
    (result,) = metric.compute(SimpleNamespace(extract_ego_state=[s.ego_state for s in history.data],
                                               map_api=adapter.map_api), adapter)
    nuplan = {"ego_progress_along_expert_route": result.metric_score, "cls": None}
    row = fidelity.compare_scenario(token, ego, nuplan, "rules", "nonreactive", run_scenario)
    assert row["scenario"] == "builtin/stopping_with_lead/0" and row["scenario_as_run"]
    assert row["n_compared"] == scenario.num_iterations - 1 and row["n_ours"] == scenario.num_iterations
    assert row["max_xy_m"] < 1e-6 and row["first_above_1cm"] is None
    assert row["ego_progress_along_expert_route:ours_on_nuplan_states"] == pytest.approx(result.metric_score,
                                                                                         abs=1e-9)
    assert row["ego_progress_along_expert_route:ours_first_n1"] == pytest.approx(result.metric_score, abs=1e-9)
    # `evaluate` scores the span nuPlan scores (the iterations where the planner ran): ours is nuPlan's
    assert row["ego_progress_along_expert_route:ours"] == pytest.approx(result.metric_score, abs=1e-9)
    assert "ego_progress_along_expert_route" not in fidelity.differing_terms(row, "ours_on_nuplan_states")
    text = fidelity.summarize([row])
    assert "`builtin/stopping_with_lead/0`" in text and "without changing_lane" in text
    assert "no_ego_at_fault_collisions" in fidelity.differing_terms(row)  # nuPlan's side missing: reported
