"""A built-in scenario through nuplan-devkit's own simulation loop (its controller, observations, history)
with our `rules` planner through the adapter, against our own simulator (skipped without nuplan-devkit).

nuPlan simulates N - 1 ego states for a scenario of N iterations (it does not execute the last planner call's
trajectory), ours N: the first N - 1 are compared. docs/nuplan.md ("Closed-loop agreement") has the numbers."""

from __future__ import annotations

import copy

import numpy as np
import pytest

pytest.importorskip("nuplan")

from align2act.importers.common import chain_centerline  # noqa: E402
from align2act.nuplan import Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.scene import SceneBuilder  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.pipeline.rules_planner import RulesPlanner  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402
from align2act.scene import Route  # noqa: E402
from align2act.sim.simulator import simulate  # noqa: E402


def lane_chain_route(scenario):
    """The scenario with its route centerline replaced by its route lanes' centerlines: what the adapter can
    build from nuPlan's route roadblocks (the built-in generator's route is its own resampled path, which
    differs from the lanes by up to 2.6 mm in turns)."""
    out = copy.copy(scenario)
    r = scenario.route
    out.route = Route(r.lane_ids, chain_centerline(scenario.map, list(r.lane_ids)), r.instruction, r.goal)
    return out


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

    # identical planner inputs (the route's centerline from the lanes in both engines): the same ego states
    same = simulate(lane_chain_route(scenario), RulesPlanner(), "nonreactive").ego_states[:n]
    assert np.abs(ego_np - same).max() < 1e-4, np.abs(ego_np - same).max()

    # the scenario as it is: the planner's route differs by the generator's resampling (up to 1.5 mm here)
    ours = simulate(scenario, RulesPlanner(), "nonreactive").ego_states[:n]
    d = np.linalg.norm(ego_np[:, :2] - ours[:, :2], axis=1)
    assert d[:50].max() < 0.01, d[:50].max()
    assert d.max() < 1.0, d.max()
    assert np.abs(ego_np[:, 3] - ours[:, 3]).max() < 0.1
