"""The Align2Act pipeline end to end in the simulator, with bad proposals that the shield and MPC must catch.

The proposals below are written in the chain grammar and parsed by the real parser, the way an LLM's
answer is; they stand in for the model's *output*, not for any stage under test."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from align2act.llm.chain import Chain, parse, render
from align2act.metrics import evaluate
from align2act.pipeline import Align2ActPlanner, PipelineConfig, load_pipeline_config
from align2act.scenarios.registry import get_scenario
from align2act.sim.planners import get_planner
from align2act.sim.simulator import simulate


class TextProposer:
    """Feeds fixed answer texts through the real parser, like a model that always says the same thing."""

    def __init__(self, poses_fn):
        self.poses_fn = poses_fn
        self.calls = 0

    def propose(self, scene):
        self.calls += 1
        text = render(Chain(), self.poses_fn(scene))
        return SimpleNamespace(proposal=parse(text, "ego"), ok=True, generation=SimpleNamespace(text=text))


def _straight(speed):
    t = 0.5 * np.arange(1, 17)
    return lambda scene: np.column_stack([speed * t, np.zeros(16), np.zeros(16)])


def test_config_rejects_unknown_fields_and_loads_named_ablations():
    with pytest.raises(ValueError, match="shild: unknown key"):
        PipelineConfig.from_dict({"shild": True})
    with pytest.raises(ValueError, match="llm.temp: unknown key"):
        PipelineConfig.from_dict({"llm": {"temp": 0.3}})
    assert load_pipeline_config("no_llm").llm.enabled is False
    assert load_pipeline_config("llm_only").shield.enabled is False


def test_error_blend_behind_the_mpc_comes_from_the_pipeline_config():
    assert Align2ActPlanner("no_llm").rules_config.proposals.error_blend_curvature == 0.1
    assert Align2ActPlanner("no_mpc").rules_config.proposals.error_blend_curvature == 0.0   # shield's default
    off = {"llm": {"enabled": False}, "mpc_error_blend_curvature": 0.0}
    assert Align2ActPlanner(off).rules_config.proposals.error_blend_curvature == 0.0
    gentle = {"llm": {"enabled": False}, "mpc_error_blend_curvature": 0.05}
    assert Align2ActPlanner(gentle).rules_config.proposals.error_blend_curvature == 0.05


def test_registered_in_the_simulator():
    assert isinstance(get_planner("align2act", config="no_llm"), Align2ActPlanner)


@pytest.mark.slow
def test_shield_and_mpc_stop_a_proposal_that_drives_into_the_lead_car():
    sc = get_scenario("handbuilt/straight_lead_car")
    proposer = TextProposer(_straight(15.0))  # full speed ahead, straight through the braking lead car
    raw = simulate(sc, Align2ActPlanner("llm_only", proposer=TextProposer(_straight(15.0))), mode="nonreactive")
    assert evaluate(raw, sc).terms["no_ego_at_fault_collisions"] == 0.0  # the raw proposal crashes
    planner = Align2ActPlanner({"llm": {"replan_every": 5}}, proposer=proposer)
    shielded = simulate(sc, planner, mode="nonreactive")
    m = evaluate(shielded, sc)
    assert m.terms["no_ego_at_fault_collisions"] == 1.0
    assert not shielded.failures
    assert proposer.calls == pytest.approx(149 / 5, abs=1)
    assert planner.stats["shield_interventions"] > 0
    assert planner.stats["shield_exceptions"] == 0 and planner.stats["mpc_exceptions"] == 0


@pytest.mark.slow
def test_garbage_proposals_never_crash_or_freeze_the_ego():
    sc = get_scenario("handbuilt/straight_lead_car")

    def garbage(scene):
        rng = np.random.default_rng(scene.iteration)
        return rng.normal(0, 50, (16, 3))

    planner = Align2ActPlanner({"llm": {"replan_every": 1}}, proposer=TextProposer(garbage))
    history = simulate(sc, planner, mode="nonreactive")
    assert not history.failures
    # garbage is the input's fault: it is corrected by the rules, never by a stage's exception guard
    assert planner.stats["shield_exceptions"] == 0 and planner.stats["mpc_exceptions"] == 0
    assert history.planner_stats == planner.stats
    plans = [p for p in history.plans if p is not None]
    assert len(plans) == 149
    # Never an all-zero "stop here now" plan while moving: the first plan keeps the current speed's reach.
    first = plans[0]
    assert np.linalg.norm(first.poses[10, :2] - first.poses[0, :2]) > 0.5
    assert all(np.all(np.isfinite(p.poses)) for p in plans)


@pytest.mark.slow
def test_rule_fallback_pipeline_scores_on_the_handbuilt_scenarios():
    for sid in ("handbuilt/straight_lead_car", "handbuilt/red_light_intersection"):
        sc = get_scenario(sid)
        history = simulate(sc, Align2ActPlanner("no_llm"), mode="nonreactive")
        m = evaluate(history, sc)
        assert m.terms["no_ego_at_fault_collisions"] == 1.0 and m.terms["drivable_area_compliance"] == 1.0
        assert history.planner_stats["shield_exceptions"] == 0 and history.planner_stats["mpc_exceptions"] == 0
        assert m.cls >= 0.75, (sid, m.terms)


@pytest.mark.slow
def test_unparsable_answers_fall_back_without_calling_the_model_every_step():
    sc = get_scenario("handbuilt/straight_lead_car")

    class Broken:
        calls = 0

        def propose(self, scene):
            Broken.calls += 1
            text = "Plan: follow_lane keep\nTrajectory ego:\n1 2"  # truncated: 1 pose of 16
            return SimpleNamespace(proposal=parse(text, "ego"), ok=False, generation=SimpleNamespace(text=text))

    planner = Align2ActPlanner({"llm": {"replan_every": 10}}, proposer=Broken())
    history = simulate(sc, planner, mode="nonreactive")
    assert Broken.calls == 15  # iterations 0, 10, ..., 140: not once per step
    assert planner.stats["parse_failures"] == 15 and planner.stats["rule_fallbacks"] == 149
    assert not history.failures and all(p.info["source"] == "rules" for p in history.plans)
