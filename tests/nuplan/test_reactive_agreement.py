"""Reactive mode: a built-in scenario through nuplan-devkit's own simulation loop with its IDM agents and our
`rules` planner through the adapter, against our simulator with our IDM agents (skipped without
nuplan-devkit). The ego and every agent nuPlan simulates agree over the whole run; docs/nuplan.md
("Closed-loop agreement", "Reactive mode") has the numbers and the deliberate differences."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("nuplan")

from align2act.nuplan import Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.pipeline.rules_planner import RulesPlanner  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402
from align2act.sim.agents import IDMAgents  # noqa: E402
from align2act.sim.simulator import simulate  # noqa: E402
from align2act.types import AgentType  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("sid, ego_tol", [
    ("builtin/following_lane_with_lead/0", 1e-6),
    # left turns: the ego of either loop within the 1e-4 m of the non-reactive runs (docs/nuplan.md)
    # an oncoming agent whose lane's limit is above IDM's default target: nuPlan's agent starts at that limit
    ("builtin/starting_left_turn/1", 2e-4),
    # an oncoming agent at the very end of its first lane: nuPlan's path rebuild restarts it at the lane's
    # second-to-last vertex, about a metre back (trim_path_up_to_progress keeps the last two points)
    ("builtin/starting_left_turn/5", 2e-4),
])
def test_reactive_run_through_nuplan_matches_our_simulator(sid, ego_tol):
    scenario = get_scenario(sid)
    ego_np, history = simulate_in_nuplan(scenario, Align2ActRulesPlanner(), "reactive")
    n = scenario.num_iterations - 1
    ours = simulate(scenario, RulesPlanner(), "reactive")
    assert np.hypot(*(ego_np[-1, :2] - ego_np[0, :2])) > 20.0  # the ego drove
    ego_gap = np.hypot(*(ego_np[:, :2] - ours.ego_states[:n, :2]).T)
    assert ego_gap.max() < ego_tol, ego_gap.max()

    column = {f"agent-{int(i)}": j for j, i in enumerate(scenario.agents.ids)}
    idm = IDMAgents(scenario)
    assert idm.idm_mask.sum() >= 2
    worst = 0.0
    for i, sample in enumerate(history.data):
        seen = {o.track_token: o for o in sample.observation.tracked_objects.tracked_objects}
        # the vehicles nuPlan drives are ours (the others we replay: off-map ones, which nuPlan drops)
        vehicles = {t for t, o in seen.items() if o.tracked_object_type.name == "VEHICLE"}
        driven = {t for t, j in column.items() if idm.idm_mask[j] and ours.agent_valid[i, j]}
        assert vehicles == driven, (i, vehicles ^ driven)
        for token, obj in seen.items():
            j = column[token]
            assert ours.agent_valid[i, j]
            if scenario.agents.types[j] == AgentType.VEHICLE:
                c = obj.center
                worst = max(worst, float(np.hypot(c.x - ours.agent_states[i, j, 0], c.y - ours.agent_states[i, j, 1])))
                assert abs(np.hypot(obj.velocity.x, obj.velocity.y) - np.hypot(*ours.agent_states[i, j, 3:5])) < 1e-6
    assert worst < 1e-6, worst
