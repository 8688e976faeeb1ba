"""Tiny random LLaMA: decoding, constrained grammar, prefix-cache reuse, LoRA shapes and adapters."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from align2act.llm.chain import ParseFailure, Proposal, parse
from align2act.llm.constrained import GrammarLogitsProcessor
from align2act.llm.lora import (
    LoraSettings,
    apply_lora,
    count_parameters,
    llama2_7b_config,
    load_adapter,
    lora_parameter_count,
    save_adapter,
)
from align2act.llm.model import GenerationConfig, Generator, encode_pieces, tiny_llama, zero_new_biases
from align2act.llm.prompt import PromptConfig
from align2act.llm.propose import LLMProposer
from tests.builders import synthetic_scenario


@pytest.fixture(scope="module")
def model(tokenizer):
    return tiny_llama(tokenizer)


@pytest.mark.slow
def test_constrained_greedy_always_parses(model, tokenizer, samples):
    gen = Generator(model, tokenizer, GenerationConfig(max_new_tokens=400))
    for s in samples[:3]:
        r = gen.generate(s.prompt.instruction, s.prompt.input)
        assert isinstance(parse(r.text), Proposal), (r.text[-200:], r.stopped)
        assert r.stopped in ("eos", "grammar_complete")


def test_unconstrained_random_model_fails_to_parse(model, tokenizer, samples):
    gen = Generator(model, tokenizer, GenerationConfig(max_new_tokens=40, constrained=False))
    r = gen.generate(samples[0].prompt.instruction, samples[0].prompt.input)
    assert isinstance(parse(r.text), ParseFailure)


@pytest.mark.slow
def test_prefix_cache_gives_the_same_answer(model, tokenizer, samples):
    cached = Generator(model, tokenizer, GenerationConfig(max_new_tokens=60, constrained=False, prefix_cache=True))
    plain = Generator(model, tokenizer, GenerationConfig(max_new_tokens=60, constrained=False, prefix_cache=False))
    for s in samples[:3]:
        a = cached.generate(s.prompt.instruction, s.prompt.input)
        b = plain.generate(s.prompt.instruction, s.prompt.input)
        assert a.token_ids == b.token_ids
    assert a.prefix_cached and not b.prefix_cached
    assert cached._prefix_cache.get_seq_length() == len(encode_pieces(tokenizer, s.prompt.instruction, "")[0])


@pytest.mark.slow
def test_sampling_is_seeded_and_constrained(model, tokenizer, samples):
    cfg = GenerationConfig(temperature=1.0, top_p=0.75, seed=3, max_new_tokens=400)
    gen = Generator(model, tokenizer, cfg)
    a = gen.generate(samples[1].prompt.instruction, samples[1].prompt.input)
    b = gen.generate(samples[1].prompt.instruction, samples[1].prompt.input)
    assert a.text == b.text and isinstance(parse(a.text), Proposal)


def test_logits_processor_works_with_hf_generate(model, tokenizer, samples):
    s = samples[0]
    p, sfx, _ = encode_pieces(tokenizer, s.prompt.instruction, s.prompt.input)
    ids = torch.tensor([p + sfx])
    proc = GrammarLogitsProcessor(tokenizer, prompt_length=ids.shape[1])
    out = model.generate(ids, max_new_tokens=30, do_sample=False, logits_processor=[proc],
                         pad_token_id=tokenizer.pad_token_id)
    text = tokenizer.decode(out[0, ids.shape[1]:], skip_special_tokens=True)
    assert text.startswith("Plan: ") or "Plan: ".startswith(text)


@pytest.mark.slow
def test_route_mode_proposer(model, tokenizer):
    sc = synthetic_scenario("lane_change")
    proposer = LLMProposer(Generator(model, tokenizer, GenerationConfig(max_new_tokens=300)),
                           PromptConfig(frame_mode="route"))
    res = proposer.propose(sc.scene_at(40))
    assert res.ok and res.proposal.frame_mode == "route" and res.proposal.poses.shape == (16, 3)


@pytest.mark.slow
def test_route_delta_constrained_decoding_parses(model, tokenizer):
    sc = synthetic_scenario("cruise")
    gen = Generator(model, tokenizer, GenerationConfig(max_new_tokens=300), frame_mode="route_delta")
    res = LLMProposer(gen, PromptConfig(frame_mode="route_delta")).propose(sc.scene_at(30))
    assert res.ok, (res.proposal, res.generation.text[-200:])
    assert res.generation.text.splitlines()[4] == "Trajectory route_delta:"
    p = res.proposal
    assert p.frame_mode == "route_delta" and p.poses.shape == (16, 3) and np.all(np.isfinite(p.poses))
    # the parser summed the written steps into progress
    steps = [int(ln.split()[0]) for ln in res.generation.text.splitlines()[5:21]]
    assert np.allclose(p.route_poses[:, 0], np.cumsum(steps) / 10.0)


def test_lora_count_formula_matches_peft(tokenizer):
    base = tiny_llama(tokenizer, attention_bias=True, mlp_bias=True)
    zero_new_biases(base)
    expected = lora_parameter_count(base.config, LoraSettings())
    pm = apply_lora(base, LoraSettings())
    assert count_parameters(pm)[0] == expected
    # the paper's shape: LLaMA-2-7B, rank 16 on q k v o gate up down + RMSNorms = 40.2 M; with biases 41.6 M
    assert lora_parameter_count(llama2_7b_config()) == 40_243_200
    assert round(lora_parameter_count(llama2_7b_config(biases=True)) / 1e6, 1) == 41.6


def test_lora_count_on_meta_llama2_7b():
    from transformers import LlamaForCausalLM

    with torch.device("meta"):
        m = LlamaForCausalLM(llama2_7b_config())
        pm = apply_lora(m, LoraSettings())
    assert count_parameters(pm)[0] == lora_parameter_count(llama2_7b_config())


def test_adapter_round_trip_keeps_norms(tokenizer, tmp_path, samples):
    base = tiny_llama(tokenizer, seed=5)
    pm = apply_lora(base, LoraSettings())
    with torch.no_grad():
        for p in pm.parameters():
            if p.requires_grad:
                p.add_(torch.randn_like(p) * 0.05)
    x = torch.tensor([encode_pieces(tokenizer, "a", samples[0].prompt.input)[1][:50]])
    pm.eval()
    ref = pm(x).logits
    save_adapter(pm, tmp_path / "ad")
    assert (tmp_path / "ad" / "adapter_model.safetensors").exists()
    assert not list((tmp_path / "ad").glob("*.bin"))
    loaded = load_adapter(tiny_llama(tokenizer, seed=5), tmp_path / "ad").eval()
    assert torch.allclose(loaded(x).logits, ref, atol=1e-5)
    with pytest.raises(ValueError, match="adapter"):
        load_adapter(tiny_llama(tokenizer), tmp_path / "missing")


def test_generation_config_validates():
    with pytest.raises(ValueError, match="top_p"):
        GenerationConfig(top_p=0)
    with pytest.raises(ValueError, match="temperature"):
        GenerationConfig(temperature=-1)


@pytest.mark.slow
def test_evaluate_reports_cv_baseline_and_parse_rate(model, tokenizer, samples):
    from align2act.llm.evaluate import constant_velocity_poses, displacement_errors, evaluate

    rep = evaluate(Generator(model, tokenizer, GenerationConfig(max_new_tokens=400)), samples[:2])
    assert rep.samples == 2 and rep.parse_failures == 0
    assert np.isfinite(rep.ade) and np.isfinite(rep.cv_ade) and set(rep.accuracy) >= {"maneuver", "action"}
    s = samples[0]
    assert displacement_errors(s.poses, s.poses) == (0.0, 0.0)
    assert constant_velocity_poses(10.0)[-1, 0] == pytest.approx(80.0)


def test_grammar_processor_allows_only_grammar_continuations(tokenizer):
    proc = GrammarLogitsProcessor(tokenizer)
    scores = np.zeros(len(tokenizer))
    allowed = proc.allowed("Plan: ", scores, keep=10_000)
    texts = [proc.strings[i] for i in allowed]
    assert texts and all(any(m.startswith(t) or t.startswith(m) for m in
                             ("follow_lane", "change_lane_left", "change_lane_right", "turn_left", "turn_right",
                              "stop", "start", "pass_left", "pass_right", "nudge_left", "nudge_right"))
                         for t in texts)
    assert not any(t.startswith(("x", "go", "Plan")) for t in texts)
    assert tokenizer.eos_token_id not in allowed
    ids = tokenizer("Plan: stop stop", add_special_tokens=False)["input_ids"]
    assert not proc.is_complete(ids) and proc.can_continue(ids)


def test_generator_grammar_follows_a_frame_mode_change():
    from align2act.llm.model import GenerationConfig, Generator, tiny_llama
    from align2act.llm.tokenizer import train_tokenizer

    tok = train_tokenizer(["Trajectory ego: 1 2 3\nTrajectory route_delta: 4 5\n"] * 4, vocab_size=300)
    gen = Generator(tiny_llama(tok), tok, GenerationConfig(max_new_tokens=4), frame_mode="ego")
    first = gen._grammar()
    gen.frame_mode = "route_delta"
    second = gen._grammar()
    assert second is not first and gen._processor_mode == "route_delta"


def test_stated_facts_are_read_from_the_prompt_and_tie_the_traffic_step():
    from align2act.llm.chain import StatedFacts, grammar_regex, stated_facts

    assert stated_facts("Ego: 0 0 0\nLight: green stop_line 183\nSpeed limit: 134") == StatedFacts("green", 183)
    assert stated_facts("Light: none\nSpeed limit: 134") == StatedFacts("none", None)
    assert stated_facts("Speed limit: 134") is None
    import regex

    tied = regex.compile(grammar_regex("route_delta", facts=StatedFacts("green", 183)))
    free = regex.compile(grammar_regex("route_delta"))
    head = "Plan: follow_lane keep\nHazards: none\n"
    for line, ok in (("Traffic: light green 183; speed below; lane keep", True),
                     ("Traffic: light red 157; speed below; lane keep", False),   # contradicts the prompt
                     ("Traffic: light green 157; speed below; lane keep", False),  # another stop line
                     ("Traffic: light green; speed at; lane keep", False)):
        assert (tied.fullmatch(head + line + "\n", partial=True) is not None) == ok, line
        assert free.fullmatch(head + line + "\n", partial=True) is not None


@pytest.mark.slow
def test_constrained_decoding_repeats_the_stated_light(model, tokenizer, samples):
    """Even a random model writes the light and stop line its prompt states (and parses); switched off, the
    grammar lets it write any."""
    from align2act.llm.chain import stated_facts

    gen = Generator(model, tokenizer, GenerationConfig(max_new_tokens=400))
    for s in samples[:3]:
        facts = stated_facts(s.prompt.input)
        p = parse(gen.generate(s.prompt.instruction, s.prompt.input).text)
        assert isinstance(p, Proposal)
        assert p.chain.light == facts.light
        assert (None if p.chain.stop_line is None else round(10 * p.chain.stop_line)) == facts.stop_line_dm
