"""Reasoning faithfulness: the verify.py additions (hazard sets, the action against the trajectory), the counts
per call and their sums and rates, and the whole path through the pipeline planner in closed loop."""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace

import numpy as np
import pytest

from align2act.llm.chain import Chain, Hazard, parse, render
from align2act.llm.prompt import build_prompt
from align2act.pipeline import Align2ActPlanner
from align2act.pipeline.verify import check_action, nominal_poses, trajectory_motion, verify_chain
from align2act.reporting import faithfulness
from align2act.reporting.jobstats import job_extras
from align2act.scenarios.registry import get_scenario
from align2act.sim.simulator import simulate

T = np.linspace(0.0, 8.0, 17)


def test_trajectory_motion_and_the_action_check():
    standing = np.zeros((17, 3))
    moving = np.column_stack([5.0 * T, np.zeros(17), np.zeros(17)])
    braking = np.column_stack([np.minimum(5.0 * T, 20.0), np.zeros(17), np.zeros(17)])  # stands after 4 s
    assert trajectory_motion(T, standing) == "stops" and trajectory_motion(T, moving) == "moves"
    assert trajectory_motion(T, braking) == "stops"
    assert check_action("stop", T, standing).ok and not check_action("stop", T, moving).ok
    assert check_action("proceed", T, moving).ok and not check_action("proceed", T, braking).ok
    assert check_action("turn_left", T, standing).actual == "stops"
    assert check_action("follow", T, standing) is None and check_action("yield", T, moving) is None
    with pytest.raises(ValueError, match="increasing times"):
        trajectory_motion(np.zeros(1), np.zeros((1, 3)))


def test_hazard_sets_are_scene_ids_and_a_phantom_is_its_own_id():
    sc = get_scenario("handbuilt/straight_lead_car")
    scene = sc.scene_at(sc.start_index + 70)  # the lead car brakes 29 m ahead
    ids = build_prompt(scene).agent_ids
    path = nominal_poses(scene, scene.ego.speed)
    lead = verify_chain(scene, Chain(hazards=(Hazard(0, "front", 2.0, 3.0, "hazard"),), action="follow"), ids, path)
    assert lead.hazards_claimed == (int(ids[0]),) and lead.hazards_actual == (int(ids[0]),)
    ghost = verify_chain(scene, Chain(hazards=(Hazard(5, "front", 1.0, 1.0, "critical"),)), ids, path)
    assert ghost.hazards_claimed == (-6,) and ghost.hazards_actual == (int(ids[0]),)
    # the chain says proceed and its trajectory moves: the action holds; the same words over a stop do not
    assert ghost.action.ok and ghost.action.claimed == "proceed (moves)"
    assert not verify_chain(scene, Chain(), ids, np.zeros((16, 3))).action.ok
    d = json.loads(json.dumps(ghost.to_dict()))
    assert d["hazards_claimed"] == [-6] and {c["field"] for c in d["checks"]} >= {"light", "hazard", "speed_state"}


def _ver(checks, claimed=(), actual=(), action_ok=None, unsupported=False):
    return {"checks": [{"field": f, "claimed": "x", "actual": "y", "ok": ok} for f, ok in checks],
            "action": None if action_ok is None else {"field": "action", "claimed": "stop (stops)", "actual": "stops",
                                                      "ok": action_ok},
            "hazards_claimed": list(claimed), "hazards_actual": list(actual), "unsupported": unsupported}


def test_counts_sum_over_calls_and_jobs_and_give_precision_and_recall():
    a = faithfulness.empty()
    faithfulness.count_call(a, _ver([("light", True), ("stop_line", False), ("hazard", False)], claimed=(1, 2),
                                     actual=(2, 3, 4), action_ok=True), {"ok": False})
    faithfulness.count_call(a, None, parsed=False)  # an answer that did not parse
    faithfulness.count_call(a, None)  # parsed, but nothing to check it against
    b = faithfulness.count_call(faithfulness.empty(), _ver([("light", False)], claimed=(5,), actual=(5,),
                                                           action_ok=False, unsupported=True), {"ok": True})
    total = faithfulness.merge([a, None, b])
    assert total["calls"] == 4 and total["parse_failures"] == 1 and total["verified_calls"] == 2
    assert total["unverified_calls"] == 1
    assert total["fields"]["light"] == {"checked": 2, "false": 1}
    assert total["fields"]["action"] == {"checked": 2, "false": 1}
    assert total["hazards"] == {"claimed": 3, "actual": 4, "true_positive": 2}
    r = faithfulness.rates(total)
    assert r["hazard_precision"] == pytest.approx(2 / 3) and r["hazard_recall"] == pytest.approx(2 / 4)
    assert r["light_correct"] == 0.5 and r["stop_line_correct"] == 0.0 and r["maneuver_correct"] is None
    assert r["action_executed_correct"] == 0.5 and r["unsupported_caution_share"] == 0.5


class ChainProposer:
    """A model that always writes `chain` with the trajectory `poses_fn(scene)`, through the real prompt and
    parser (the stand-in for a model making one known mistake; the stages under test are all real)."""

    def __init__(self, chain, poses_fn):
        self.chain, self.poses_fn = chain, poses_fn

    def propose(self, scene):
        prompt = build_prompt(scene)
        text = render(self.chain, self.poses_fn(scene), "ego")
        return SimpleNamespace(proposal=parse(text, "ego"), ok=True, prompt=prompt,
                               generation=SimpleNamespace(text=text, seconds=0.25), prompt_s=0.01, parse_s=0.002)


@pytest.mark.slow
def test_a_model_that_calls_a_red_light_green_is_caught_in_every_call():
    # 4 LLM calls (one every 10 steps); a copy: the registry's scenario is shared by the other tests
    sc = dataclasses.replace(get_scenario("handbuilt/red_light_intersection"), num_iterations=40)
    liar = ChainProposer(Chain("follow_lane", "keep", (), "green", None, "below", "keep", "proceed"),
                         lambda scene: nominal_poses(scene, max(scene.ego.speed, 5.0)))
    history = simulate(sc, Align2ActPlanner("default", proposer=liar), mode="nonreactive")
    extras = job_extras(history, sc, trace=True)
    acc = extras["faithfulness"]
    assert acc["calls"] == history.planner_stats["llm_calls"] == 4 and acc["verified_calls"] == 4
    assert acc["fields"]["light"] == {"checked": 4, "false": 4}  # the light is red in the scene
    assert acc["fields"]["stop_line"]["false"] == 4  # "no stop line" while one is ahead
    # the model's own plan drives on (proceed holds for it); the shield stops the ego for the red light
    assert acc["fields"]["action"] == {"checked": 4, "false": 0}
    assert acc["action_executed"]["checked"] == 4 and acc["action_executed"]["false"] >= 1
    assert extras["red_light_violations"] == []
    samples = extras["stage_samples_ms"]
    assert samples["llm"] == [250.0] * 4 and len(samples["step"]) == history.num_iterations - 1
    assert sum(extras["shield_levels"].values()) == history.num_iterations - 1
    trace = json.loads(json.dumps(extras["trace"], allow_nan=False))
    assert [c["iteration"] for c in trace["calls"]] == [0, 10, 20, 30]
    assert all("light green (scene: red)" in c["chain_check"] for c in trace["calls"])
    first = trace["frames"][0]
    assert first["source"] == "llm" and len(first["proposal"]) == 16 and len(first["plan"]) == 17
