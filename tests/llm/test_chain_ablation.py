"""The chain ablation (the paper's with/without-chain comparison): the answer format without the four chain
steps, from the data through training to the planner, which then prompts, decodes and parses without them."""

from __future__ import annotations

import json

import numpy as np
import pytest
import regex

from align2act.llm.chain import FRAME_MODES, Chain, ParseFailure, Proposal, grammar_regex, parse, render
from align2act.llm.data import DataConfig, build_samples, write_dataset
from align2act.llm.prompt import PromptConfig, build_prompt, instruction_text

POSES = np.column_stack([1.5 * np.arange(1, 17), 0.02 * np.arange(1, 17), 0.001 * np.arange(1, 17)])
NO_CHAIN = PromptConfig(chain=False, instruction_style="short", max_agents=8)


@pytest.mark.parametrize("mode", FRAME_MODES)
def test_an_answer_without_the_chain_round_trips_and_the_two_formats_do_not_mix(scenarios, mode):
    route = build_prompt(scenarios[1].scene_at(30)).route_centerline
    bare, full = render(None, POSES, mode, route), render(Chain(), POSES, mode, route)
    assert bare.startswith(f"Trajectory {mode}:") and full.endswith(bare)
    p = parse(bare, mode, route, chain=False)
    assert isinstance(p, Proposal) and p.chain is None and p.maneuver is None and p.hazards == ()
    np.testing.assert_allclose(p.poses, parse(full, mode, route).poses)
    assert isinstance(parse(bare, mode, route), ParseFailure)                # a chain model must write it
    assert "trajectory only" in parse(full, mode, route, chain=False).reason  # and one without must not
    bare_g, full_g = grammar_regex(mode, chain=False), grammar_regex(mode)
    assert regex.fullmatch(bare_g, bare) and not regex.fullmatch(bare_g, full)
    assert regex.fullmatch(full_g, full) and not regex.fullmatch(full_g, bare)


@pytest.mark.parametrize("style", ["short", "full"])
def test_the_instruction_asks_for_the_chain_only_when_it_is_written(style):
    with_chain = instruction_text(PromptConfig(instruction_style=style))
    without = instruction_text(PromptConfig(instruction_style=style, chain=False))
    assert "Plan" in with_chain and "Hazards" in with_chain
    assert "Plan" not in without and "Hazards" not in without and "Trajectory route_delta" in without


def test_data_without_the_chain_keeps_its_labels_and_says_so_in_its_card(scenarios, tokenizer, tmp_path):
    length = lambda s: len(tokenizer(s)["input_ids"])  # noqa: E731
    samples, card = build_samples(scenarios, 6, length, NO_CHAIN, config=DataConfig(frames_per_scenario=2))
    assert samples and all(s.output.startswith("Trajectory route_delta:") for s in samples)
    assert all(isinstance(s.chain, Chain) for s in samples)   # the labels, for scoring the model's trajectory
    assert card["prompt_config"]["chain"] is False
    write_dataset(samples, card, tmp_path / "d.jsonl")
    assert json.loads((tmp_path / "d.card.json").read_text())["prompt_config"]["chain"] is False
    assert "answer (trajectory): mean" in (tmp_path / "d.card.md").read_text()


@pytest.mark.slow
def test_a_model_trained_without_the_chain_plans_without_it(scenarios, tokenizer, tmp_path):
    from align2act.llm.default import load_default_proposer, load_prompt_config
    from align2act.llm.model import GenerationConfig
    from align2act.llm.train import TrainConfig, train
    from align2act.pipeline import Align2ActPlanner
    from align2act.sim.simulator import simulate

    length = lambda s: len(tokenizer(s)["input_ids"])  # noqa: E731
    samples, card = build_samples(scenarios, 12, length, NO_CHAIN, config=DataConfig(frames_per_scenario=2))
    write_dataset(samples, card, tmp_path / "d.jsonl")
    res = train(TrainConfig.from_dict(dict(data=str(tmp_path / "d.jsonl"), output_dir=str(tmp_path / "run"),
                                           model="tiny", max_steps=3, warmup_steps=1, progress=False, save_every=0,
                                           tokenizer_vocab=400)))
    assert load_prompt_config(res.output_dir) == NO_CHAIN   # written beside the model from the data's card
    proposer = load_default_proposer(model=str(res.output_dir), generation=GenerationConfig(max_new_tokens=200))
    out = proposer.propose(scenarios[1].scene_at(30))
    assert isinstance(out.proposal, Proposal) and out.proposal.chain is None   # the grammar holds untrained
    assert out.generation.text.startswith("Trajectory route_delta:")
    from align2act.llm.evaluate import evaluate
    rep = evaluate(proposer.generator, samples[:2], "route_delta", GenerationConfig(max_new_tokens=200), chain=False)
    assert rep.parse_failures == 0 and np.isfinite(rep.ade) and rep.accuracy == {}   # no chain fields to score
    planner = Align2ActPlanner("default", proposer=proposer)
    history = simulate(scenarios[1], planner, mode="nonreactive")
    llm_steps = [p.info for p in history.plans if p is not None and p.info.get("llm_call")]
    assert llm_steps and all(i["llm_parsed"] and "chain_check" not in i for i in llm_steps)  # nothing to verify
    assert planner.stats["chain_claims"] == 0 and planner.stats["parse_failures"] == 0
