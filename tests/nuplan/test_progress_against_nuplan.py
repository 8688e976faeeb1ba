"""Our ego_progress_along_expert_route against nuPlan's own metric (EgoProgressAlongExpertRouteStatistics) on
the same ego states, on built-in scenarios through the nuPlan map adapter (skipped without nuplan-devkit)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("nuplan")

from nuplan.planning.metrics.evaluation_metrics.common.ego_progress_along_expert_route import (  # noqa: E402
    EgoProgressAlongExpertRouteStatistics,
)
from nuplan.planning.metrics.utils.state_extractors import extract_ego_center  # noqa: E402

from align2act.metrics.geometry import ego_centers  # noqa: E402
from align2act.metrics.progress import ego_progress_along_expert_route, progress_against_expert  # noqa: E402
from align2act.nuplan import Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.scenario import NuplanScenarioAdapter, ego_state, vehicle_parameters  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.pipeline.rules_planner import RulesPlanner  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402
from align2act.sim.simulator import simulate  # noqa: E402

TOL = 1e-6


def nuplan_progress(adapter: NuplanScenarioAdapter, ego_rows: np.ndarray) -> dict[str, float]:
    """nuPlan's metric on ego states `(S, 11)` (ours, rear axle): its statistics by name."""
    params = vehicle_parameters(adapter.scenario)
    egos = [ego_state(row, int(round(k * adapter.scenario.dt * 1e6)), params) for k, row in enumerate(ego_rows)]
    history = SimpleNamespace(extract_ego_state=egos, map_api=adapter.map_api)  # what the metric reads
    metric = EgoProgressAlongExpertRouteStatistics("ego_progress_along_expert_route", "Planning", 2.0)
    return {s.name: s.value for s in metric.compute(history, adapter)[0].statistics}


def assert_same(ours, theirs: dict[str, float]) -> None:
    assert ours.score == pytest.approx(theirs["ego_expert_progress_along_route_ratio"], abs=TOL)
    assert ours.expert_progress_m == pytest.approx(theirs["expert_total_progress_along_route"], abs=TOL)
    if "ego_total_progress_along_route" in theirs:
        assert ours.ego_progress_m == pytest.approx(theirs["ego_total_progress_along_route"], abs=TOL)


@pytest.mark.parametrize("name", ["builtin/starting_left_turn/0", "builtin/starting_right_turn/1",
                                  "builtin/changing_lane/0", "builtin/traversing_pickup_dropoff/2"])
def test_equal_on_egos_derived_from_the_expert(name):
    # Egos that leave the expert's lane sideways, lag behind it, or reverse: no simulation needed.
    scn = get_scenario(name)
    adapter = NuplanScenarioAdapter(scn)
    lo, n = scn.start_index, scn.num_iterations
    expert = scn.ego_states[lo:lo + n]
    left = expert.copy()
    left[:, 1] += 3.5 * np.cos(expert[:, 2])
    left[:, 0] -= 3.5 * np.sin(expert[:, 2])
    slow = expert[np.arange(n) // 2]
    reverse = expert[::-1].copy()
    for ego in (expert, left, slow, reverse):
        ours = progress_against_expert(scn.map, ego_centers(ego, scn.vehicle)[:, :2],
                                       ego_centers(expert, scn.vehicle)[:, :2])
        assert_same(ours, nuplan_progress(adapter, ego))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["builtin/starting_left_turn/0", "builtin/high_lateral_acceleration/0"])
def test_equal_on_our_simulators_history(name):
    scn = get_scenario(name)
    history = simulate(scn, RulesPlanner(), "nonreactive")
    assert_same(ego_progress_along_expert_route(history, scn),
                nuplan_progress(NuplanScenarioAdapter(scn), history.ego_states))


@pytest.mark.slow
def test_equal_on_nuplans_own_simulation_of_the_left_turn():
    # nuPlan's SimulationHistory as its metric engine gets it. The rules ego cuts the turn's inner edge and
    # ends in a roadblock the expert never reached: credited nothing after leaving the connector.
    scn = get_scenario("builtin/starting_left_turn/0")
    adapter = NuplanScenarioAdapter(scn)
    _, history = simulate_in_nuplan(adapter, Align2ActRulesPlanner(), "nonreactive")
    metric = EgoProgressAlongExpertRouteStatistics("ego_progress_along_expert_route", "Planning", 2.0)
    theirs = {s.name: s.value for s in metric.compute(history, adapter)[0].statistics}
    ego_c = np.array([[p.x, p.y] for p in extract_ego_center(history.extract_ego_state)])
    expert_c = np.array([[p.x, p.y] for p in extract_ego_center(list(adapter.get_expert_ego_trajectory()))])
    ours = progress_against_expert(scn.map, ego_c, expert_c)
    assert_same(ours, theirs)
    assert ours.score < 0.9
