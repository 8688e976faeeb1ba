"""The committed embedded default model, end to end: it loads offline, writes parseable answers under the
grammar constraint, and drives a built-in scenario through the full pipeline."""

from __future__ import annotations

import pytest

from align2act.llm.default import EMBEDDED_DIR

pytestmark = pytest.mark.skipif(not (EMBEDDED_DIR / "config.json").is_file(), reason="no embedded model in this build")


@pytest.fixture(scope="module")
def proposer():
    import torch

    torch.set_num_threads(1)
    from align2act.llm.default import load_default_proposer

    return load_default_proposer()


@pytest.mark.slow
def test_embedded_model_answers_parse(proposer):
    from align2act.scenarios.registry import get_scenario

    sc = get_scenario("builtin/following_lane_with_lead/0")
    for frame in (sc.start_index, sc.start_index + 50):
        result = proposer.propose(sc.scene_at(frame))
        assert result.ok, result.proposal
        assert result.proposal.poses.shape == (16, 3)
        assert result.generation.new_tokens <= 200  # DESIGN §10: at most 200 tokens per plan


@pytest.mark.slow
def test_full_pipeline_with_the_embedded_model(proposer):
    from align2act.metrics import evaluate
    from align2act.pipeline import Align2ActPlanner
    from align2act.scenarios.registry import get_scenario
    from align2act.sim.simulator import simulate

    sc = get_scenario("handbuilt/straight_lead_car")
    planner = Align2ActPlanner({"llm": {"replan_every": 20}}, proposer=proposer)
    history = simulate(sc, planner, mode="nonreactive")
    m = evaluate(history, sc)
    assert not history.failures
    assert planner.stats["llm_calls"] == 8 and planner.stats["parse_failures"] == 0
    assert m.terms["no_ego_at_fault_collisions"] == 1.0
    assert sum(p.info["source"] == "llm" for p in history.plans) > 100  # the LLM's plans drive, not the fallback
