"""nuPlan's own planners inside our simulator (`align2act.nuplan.foreign`, planner spec `nuplan:<config>`): the same
nuPlan planner run by nuplan-devkit's simulation loop and by ours gives the same ego (skipped without
nuplan-devkit). docs/nuplan.md ("nuPlan's planners under both engines") has the whole split."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("nuplan")

from nuplan.planning.simulation.planner.idm_planner import IDMPlanner  # noqa: E402
from nuplan.planning.simulation.planner.log_future_planner import LogFuturePlanner  # noqa: E402

from align2act.nuplan.foreign import NuplanPlanner, nuplan_planner_config  # noqa: E402
from align2act.nuplan.scenario import NuplanScenarioAdapter  # noqa: E402
from align2act.nuplan.simulation import simulate_in_nuplan  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402
from align2act.sim.planners import get_planner  # noqa: E402
from align2act.sim.simulator import simulate  # noqa: E402


def _gap(ours, theirs):
    n = theirs.shape[0]
    return float(np.hypot(*(ours.ego_states[:n, :2] - theirs[:, :2]).T).max())


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["nonreactive", "reactive"])
def test_nuplans_idm_planner_drives_the_same_in_both_loops(mode):
    scenario = get_scenario("builtin/starting_left_turn/0")
    ours = simulate(scenario, get_planner("nuplan", config="idm_planner", scenario=scenario), mode)
    assert not ours.failures
    assert all(p.info["planner"] == "nuplan:idm_planner" for p in ours.plans if p)
    # idm_planner.yaml's values
    theirs, _ = simulate_in_nuplan(scenario, IDMPlanner(10, 1.0, 1.5, 1.0, 3.0, 16, 0.5, 40), mode)
    assert theirs[-1, 0] - theirs[0, 0] > 10.0 or abs(theirs[-1, 1] - theirs[0, 1]) > 10.0  # it drove the turn
    assert _gap(ours, theirs) < 1e-6


@pytest.mark.slow
def test_a_planner_that_needs_the_scenario_gets_it():
    # nuPlan's log-future planner (16 poses, 0.5 s apart: the expert's future as nuPlan samples it)
    scenario = get_scenario("builtin/stopping_with_lead/0")
    ours = simulate(scenario, get_planner("nuplan", config="log_future_planner", scenario=scenario), "nonreactive")
    theirs, _ = simulate_in_nuplan(scenario, LogFuturePlanner(NuplanScenarioAdapter(scenario), 16, 8.0),
                                   "nonreactive")
    assert not ours.failures and _gap(ours, theirs) < 1e-6


def test_a_planner_input_is_what_nuplans_loop_hands_over():
    scenario = get_scenario("builtin/starting_left_turn/0")
    planner = NuplanPlanner("idm_planner", scenario)
    seen = []

    class Spy(IDMPlanner):
        def compute_planner_trajectory(self, current_input):
            seen.append(current_input)
            return super().compute_planner_trajectory(current_input)

    planner.planner = Spy(10, 1.0, 1.5, 1.0, 3.0, 16, 0.5, 40)
    history = simulate(scenario, planner, "nonreactive", max_agents=64)
    adapter = NuplanScenarioAdapter(scenario)
    k = 30
    inp = seen[k]
    ego, obs = inp.history.current_state
    assert inp.iteration.index == k and len(inp.history) == 21   # 2 s of history at 0.1 s, as nuPlan's buffer
    np.testing.assert_allclose(ego.rear_axle.serialize(), history.ego_states[k, :3], atol=1e-12)
    # the agents of the log at that iteration (non-reactive), with nuPlan's tokens and boxes
    expected = {o.track_token: o for o in adapter.get_tracked_objects_at_iteration(k).tracked_objects.tracked_objects}
    got = {o.track_token: o for o in obs.tracked_objects.tracked_objects}
    assert got.keys() == expected.keys() and len(got) > 0
    for token, o in got.items():
        e = expected[token]
        assert o.tracked_object_type == e.tracked_object_type
        np.testing.assert_allclose([*o.center, o.box.length, o.box.width], [*e.center, e.box.length, e.box.width],
                                   atol=1e-9)
    lights = {(d.lane_connector_id, d.status) for d in inp.traffic_light_data}
    assert lights == {(d.lane_connector_id, d.status) for d in adapter.get_traffic_light_status_at_iteration(k)}
    assert lights  # this junction has lights


def test_bad_planner_configs_are_named():
    with pytest.raises(ValueError, match="no config 'not_a_planner'.*idm_planner"):
        nuplan_planner_config("not_a_planner")
    with pytest.raises(ValueError, match="not found"):
        nuplan_planner_config("/nowhere/planner.yaml")
    with pytest.raises(ValueError, match="requires the scenario"):
        NuplanPlanner("log_future_planner")
