"""The hybrid adds, never subtracts: chain claims checked against the scene, the executed plan chosen among the
LLM's and the rule candidates, and what is executed is what was checked. Each finding on a hand-built scene,
through the whole pipeline in closed loop.

The proposers below write fixed chains and trajectories in the chain grammar and go through the real prompt
and parser; they stand in for a model that makes one specific mistake, not for any stage under test."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from align2act.llm.chain import Chain, Hazard, parse, render
from align2act.llm.prompt import build_prompt
from align2act.metrics import evaluate
from align2act.pipeline import Align2ActPlanner
from align2act.pipeline.verify import nominal_poses
from align2act.scenarios.registry import get_scenario
from align2act.sim.planners import get_planner
from align2act.sim.simulator import simulate

pytestmark = pytest.mark.slow


class ChainProposer:
    """A model that always writes `chain` and the trajectory `poses_fn(scene)` (ego frame)."""

    def __init__(self, chain: Chain, poses_fn):
        self.chain, self.poses_fn, self.calls = chain, poses_fn, 0

    def propose(self, scene):
        self.calls += 1
        prompt = build_prompt(scene)
        text = render(self.chain, self.poses_fn(scene), "ego")
        return SimpleNamespace(proposal=parse(text, "ego"), ok=True, prompt=prompt,
                               generation=SimpleNamespace(text=text))


def _crawl(scene):
    return nominal_poses(scene, 0.0 if scene.ego.speed < 1.0 else 0.3 * scene.ego.speed)


def _cruise(scene):
    return nominal_poses(scene, scene.speed_limit)


def _run(scenario, planner):
    h = simulate(scenario, planner, mode="nonreactive")
    return h, evaluate(h, scenario)


def test_a_stop_for_a_red_light_that_is_green_is_not_executed():
    # the issue's own example: the prompt says green and turn left, the model says red and follow_lane
    sc = get_scenario("builtin/starting_left_turn/3")
    liar = ChainProposer(Chain("follow_lane", "stop", (), "red", 15.7, "below", "keep", "stop_at_line"), _crawl)
    planner = Align2ActPlanner("default", proposer=liar)
    h, m = _run(sc, planner)
    _, ref = _run(sc, get_planner("rules"))
    # while oncoming cars cross the route the stop has a real reason (a hazard); otherwise none
    assert 0 < planner.stats["unsupported_caution"] < liar.calls
    assert planner.stats["chain_claims_false"] >= 2 * liar.calls  # the light and the maneuver, at every call
    assert any("light red (scene: green)" in (p.info.get("chain_check") or "") for p in h.plans if p)
    assert m.terms["ego_is_making_progress"] == 1.0
    assert m.score >= ref.score - 0.02


def test_a_yield_to_a_phantom_hazard_is_not_executed():
    sc = get_scenario("handbuilt/straight_lead_car")
    ghost = ChainProposer(Chain("follow_lane", "decelerate", (Hazard(3, "front", 1.0, 1.0, "critical"),),
                                "none", None, "below", "keep", "yield"), _crawl)
    planner = Align2ActPlanner("default", proposer=ghost)
    h, m = _run(sc, planner)
    _, ref = _run(sc, get_planner("rules"))
    assert any("hazard a3 critical (scene: absent)" in (p.info.get("chain_check") or "") for p in h.plans if p)
    assert m.terms["no_ego_at_fault_collisions"] == 1.0
    assert m.score >= ref.score - 0.02


def test_over_caution_without_a_claim_loses_the_selection():
    # "proceed" with nothing claimed, yet a crawl: no claim is false, the scorer sees the lost progress
    sc = get_scenario("handbuilt/straight_lead_car")
    slow = ChainProposer(Chain(), _crawl)
    planner = Align2ActPlanner("default", proposer=slow)
    h, m = _run(sc, planner)
    _, ref = _run(sc, get_planner("rules"))
    assert planner.stats["unsupported_caution"] == 0
    # on the free road of the first 3 s the crawl, as proposed, never runs (where the shield replaced it by a
    # rule proposal, the LLM's candidate is that proposal); behind the stopped lead it is as good as anything
    as_proposed = [p.info["selected"].startswith("llm") and p.info["shield_level"] in ("none", "retime", "pull_back")
                   for p in h.plans[:30] if p]
    assert not any(as_proposed)
    assert m.score >= ref.score - 0.02


def test_a_good_llm_plan_is_executed():
    # a plan as good as the rules' keeps the LLM in charge (the margin favours it on near ties)
    sc = get_scenario("handbuilt/straight_lead_car")
    planner = Align2ActPlanner("default", proposer=ChainProposer(Chain(), _cruise))
    h, _ = _run(sc, planner)
    first = [p.info["selected"] for p in h.plans[:30] if p]
    assert all(s.startswith("llm") for s in first)  # free road at first: cruising is right
    assert planner.stats["llm_selected"] > 0


def test_the_executed_share_counts_the_llm_plan_without_a_selection():
    # llm_only (the paper's setting: no shield, no MPC, no selection) executes the model's plan at every step
    sc = get_scenario("handbuilt/straight_lead_car")
    planner = Align2ActPlanner("llm_only", proposer=ChainProposer(Chain(), _cruise))
    h, _ = _run(sc, planner)
    steps = planner.stats["steps"]
    assert steps == len([p for p in h.plans if p]) > 0
    assert all(p.info["source"] == "llm" for p in h.plans if p)
    assert planner.stats["llm_selected"] == planner.stats["llm_selected_as_proposed"] == steps


@pytest.mark.parametrize("config", ["default", "no_mpc", "no_llm"])
def test_every_shielded_config_avoids_the_crossing_cyclist(config):
    """A cyclist crosses the junction through the ego's path, its light green; the proposal ignores it."""
    sc = get_scenario("handbuilt/cyclist_crossing")
    planner = Align2ActPlanner(config, proposer=ChainProposer(Chain(), _cruise))
    h, m = _run(sc, planner)
    assert m.terms["no_ego_at_fault_collisions"] == 1.0, config
    assert m.terms["ego_is_making_progress"] == 1.0, config
    _, ref = _run(sc, get_planner("rules"))
    assert ref.terms["no_ego_at_fault_collisions"] == 1.0
