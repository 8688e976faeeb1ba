import numpy as np
import pytest

from align2act.planning import Plan, Planner
from align2act.sim import LogReplayPlanner, get_planner, simulate
from align2act.sim.planners import ConstantVelocityPlanner
from align2act.types import EgoIndex
from tests.builders import straight_lead_scenario


class CountingPlanner(ConstantVelocityPlanner):
    def __init__(self):
        self.calls = 0
        self.iterations = []

    def plan(self, scene):
        self.calls += 1
        self.iterations.append(scene.iteration)
        assert scene.history_times[0] == pytest.approx(-2.0) and len(scene.ego_history) == 21
        return super().plan(scene)


class BadPlanner(Planner):
    """Fails in a chosen way at the chosen iterations, else plans constant velocity."""

    name = "bad"

    def __init__(self, how, at=None):
        self.how, self.at = how, at
        self.good = ConstantVelocityPlanner()

    def plan(self, scene):
        if self.at is None or scene.iteration in self.at:
            if self.how == "raise":
                raise RuntimeError("boom")
            plan = self.good.plan(scene)
            if self.how == "nan":
                plan.poses[5, 0] = np.nan
                return plan
            if self.how == "short":
                return Plan(plan.times[:11], plan.poses[:11])
            if self.how == "few":
                return Plan(plan.times[:1], plan.poses[:1])
            if self.how == "none":
                return None
        return self.good.plan(scene)


@pytest.fixture(scope="module")
def scenario():
    return straight_lead_scenario(lead_gap=300.0)


def test_150_iterations_give_149_planner_calls(scenario):
    planner = CountingPlanner()
    h = simulate(scenario, planner)
    assert scenario.num_iterations == 150
    assert planner.calls == 149 and planner.iterations == list(range(149))
    assert h.num_iterations == 150 and h.ego_states.shape == (150, 11)
    assert len(h.plans) == 149 and h.planner_runtimes_s.shape == (149,)
    assert np.all(h.planner_runtimes_s > 0)
    assert h.agent_states.shape == (150, 1, 5) and h.light_states.shape[0] == 150
    np.testing.assert_allclose(h.times, 0.1 * np.arange(150))


@pytest.mark.parametrize("how", ["raise", "nan", "short", "few", "none"])
def test_failing_planner_is_recorded_and_the_ego_brakes(scenario, how):
    h = simulate(scenario, BadPlanner(how))
    assert len(h.failures) == 149 and all(p is None for p in h.plans)
    assert [f.iteration for f in h.failures] == list(range(149))
    assert np.all(np.isfinite(h.ego_states))
    # No valid plan ever: comfortable braking along the heading to a stop.
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] < 0.3
    assert np.all(h.ego_states[:, EgoIndex.ACCELERATION_X] > -3.5)
    assert np.abs(h.ego_states[:, EgoIndex.Y]).max() < 0.05
    reason = h.failures[0].reason
    expected = {"raise": "boom", "nan": "non-finite", "short": "shorter than 8.0", "few": "at least 2",
                "none": "not a Plan"}[how]
    assert expected in reason


@pytest.mark.slow
def test_intermittent_failure_continues_on_the_last_plan(scenario):
    fail_at = set(range(30, 45))
    h = simulate(scenario, BadPlanner("raise", at=fail_at))
    assert [f.iteration for f in h.failures] == sorted(fail_at)
    ok = simulate(scenario, ConstantVelocityPlanner())
    # The last valid plan keeps the ego going as before (constant speed), not braking.
    np.testing.assert_allclose(h.ego_states[:, :2], ok.ego_states[:, :2], atol=0.05)


def test_log_replay_in_open_loop_reproduces_the_log(scenario):
    h = simulate(scenario, LogReplayPlanner(scenario), mode="open_loop")
    np.testing.assert_array_equal(h.ego_states, scenario.expert_states())
    np.testing.assert_array_equal(h.agent_states, scenario.agents.states[20:170])
    assert not h.failures and all(p is not None for p in h.plans)
    # The plan starts at the current state and follows the log's next 8 s.
    np.testing.assert_allclose(h.plans[10].poses[1:], scenario.ego_states[31:111, :3])


def test_log_replay_closed_loop_stays_on_the_expert(scenario):
    for controller in ("two_stage", "perfect"):
        h = simulate(scenario, get_planner("log_replay"), mode="nonreactive", controller=controller)
        err = np.hypot(*(h.ego_states[:, :2] - scenario.expert_states()[:, :2]).T)
        assert err.max() < 0.2, (controller, err.max())


def test_bad_arguments_are_named(scenario):
    with pytest.raises(ValueError, match="unknown mode 'closed'"):
        simulate(scenario, ConstantVelocityPlanner(), mode="closed")
    with pytest.raises(ValueError, match="planner: expected"):
        simulate(scenario, object())
