"""A built-in scenario through nuplan-devkit's own simulation loop (its controller, observations, history)
with our `rules` planner through the adapter, against our own simulator (skipped without nuplan-devkit).

nuPlan simulates N - 1 ego states for a scenario of N iterations (it does not execute the last planner call's
trajectory), ours N: the first N - 1 are compared. docs/nuplan.md ("Closed-loop agreement") has the numbers."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("nuplan")

from align2act.importers.common import chain_centerline  # noqa: E402
from align2act.nuplan import Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.scene import SceneBuilder  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.pipeline.rules_planner import RulesPlanner  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402
from align2act.sim.simulator import simulate  # noqa: E402


@pytest.mark.slow
def test_left_turn_through_nuplan_matches_our_simulator(monkeypatch):
    scenario = get_scenario("builtin/starting_left_turn/0")
    lengths = []
    build = SceneBuilder.build

    def recording_build(self, current_input):
        scene = build(self, current_input)
        lengths.append(len(scene.ego_history))
        return scene

    monkeypatch.setattr(SceneBuilder, "build", recording_build)
    planner = Align2ActRulesPlanner()
    ego_np, history = simulate_in_nuplan(scenario, planner, "nonreactive")
    n = scenario.num_iterations - 1
    assert ego_np.shape == (n, 11)
    assert len(history.data) == n
    assert ego_np[-1, 0] != ego_np[0, 0]  # the ego moved
    # the route is kept through the turn (the ego's centre crosses into the outer lane of the exit roadblock)
    assert planner.planner_stats["route_changes"] == 0
    assert set(lengths) == {21}  # 2 s of history, as our simulator gives it (nuPlan's buffer holds 2.1 s)

    # the built-in route's centerline is its lanes' centerlines, as the adapter rebuilds it from nuPlan's route
    # roadblocks: identical planner inputs, the same ego states over the whole run
    assert np.array_equal(scenario.route.centerline[:, :2], chain_centerline(scenario.map,
                                                                             list(scenario.route.lane_ids)))
    ours = simulate(scenario, RulesPlanner(), "nonreactive").ego_states[:n]
    assert np.abs(ego_np - ours).max() < 1e-4, np.abs(ego_np - ours).max()
