"""A built-in scenario through nuplan-devkit's own simulation loop (its controller, observations, history)
with our `rules` planner through the adapter, against our own simulator (skipped without nuplan-devkit)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("nuplan")

from align2act.nuplan import Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.pipeline.rules_planner import RulesPlanner  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402
from align2act.sim.simulator import simulate  # noqa: E402


@pytest.mark.slow
def test_left_turn_through_nuplan_matches_our_simulator():
    scenario = get_scenario("builtin/starting_left_turn/0")
    ego_np, history = simulate_in_nuplan(scenario, Align2ActRulesPlanner(), "nonreactive")
    ours = simulate(scenario, RulesPlanner(), "nonreactive")
    assert ego_np.shape == ours.ego_states.shape == (scenario.num_iterations, 11)
    assert len(history.data) == scenario.num_iterations - 1
    d = np.linalg.norm(ego_np[:, :2] - ours.ego_states[:, :2], axis=1)
    # Both engines agree to within 1 cm for the first 5 s; the small differences of the map's round trip
    # through nuPlan's API then grow with the turn (docs/nuplan.md reports the whole run).
    assert d[:50].max() < 0.01, d[:50].max()
    assert d.max() < 5.0
    assert np.abs(ego_np[:, 3] - ours.ego_states[:, 3]).max() < 0.5
    assert ego_np[-1, 0] != ego_np[0, 0]  # the ego moved
