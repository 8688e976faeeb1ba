"""The fast LLaMA decode path (align2act.llm.fast) against transformers: logits, greedy and sampled answers,
prefix cache, backend selection; and the grammar's best-tokens-first check against an exhaustive one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from align2act.llm.constrained import GrammarLogitsProcessor
from align2act.llm.fast import FastLlama, unsupported
from align2act.llm.model import GenerationConfig, Generator, encode_pieces, tiny_llama


@pytest.fixture(scope="module")
def embedded():
    from align2act.llm.default import EMBEDDED_DIR
    from align2act.llm.model import load_model

    if not (EMBEDDED_DIR / "config.json").is_file():
        pytest.skip("this build ships no embedded model")
    return load_model(EMBEDDED_DIR)


def _logit_pairs(model, ids: list[int], steps: list[int], engine: str = "auto"):
    """(transformers, fast) next-token logits after a prefill of `ids`, then after each token of `steps`."""
    gen = Generator(model, None)
    assert gen.backend(GenerationConfig(backend="fast")) == "fast"
    gen._fast = FastLlama(model, engine=engine)
    assert gen._fast.engine == ("numpy" if engine == "auto" else engine)  # a float32 model on the CPU
    ref, fast = gen._new_cache("transformers", 8), gen._new_cache("fast", 8)  # 8: the fast cache must grow
    out = [(gen._forward(ids, ref), gen._forward(ids, fast))]
    for t in steps:
        out.append((gen._forward([t], ref), gen._forward([t], fast)))
    return out


def _random_biases(model, seed: int = 1) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for mod in model.modules():
            if isinstance(mod, torch.nn.Linear) and mod.bias is not None:
                mod.bias.copy_(torch.randn(mod.bias.shape, generator=g) * 0.5)


@pytest.mark.parametrize("engine", ["numpy", "torch"])
@pytest.mark.parametrize("biases,tied", [(False, True), (True, True), (True, False)])
def test_logits_match_a_random_tiny_llama(tokenizer, biases, tied, engine):
    model = tiny_llama(tokenizer, attention_bias=biases, mlp_bias=biases, heads=4, kv_heads=2, seed=3)
    if not tied:  # an untied head: its own weights
        model.config.tie_word_embeddings = False
        model.lm_head.weight = torch.nn.Parameter(torch.randn_like(model.lm_head.weight) * 0.05)
    if biases:
        _random_biases(model)
    ids = list(range(3, 40))
    pairs = _logit_pairs(model, ids, [5, 9, 11, 2, 17], engine)
    for ref, fast in pairs:
        assert ref.shape == fast.shape == (1, len(tokenizer))
        torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)
    assert (pairs[0][0] - pairs[1][0]).abs().max() > 1e-3  # the steps do change the logits


def test_logits_match_the_embedded_model(embedded):
    model, tok = embedded
    ids = [int(i) for i in torch.randint(2, len(tok), (300,), generator=torch.Generator().manual_seed(0))]
    for ref, fast in _logit_pairs(model, ids, [7, 30, 100]):
        torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("backend", ["numpy", "torch", "transformers"])
def test_all_logits_of_a_batch_equal_one_token_at_a_time(tokenizer, backend):
    """Draft checking reads every row of a several-token forward: each must be what the token alone gives."""
    model = tiny_llama(tokenizer, attention_bias=True, heads=4, kv_heads=2, seed=4)
    gen = Generator(model, None)
    kind = "transformers" if backend == "transformers" else "fast"
    if kind == "fast":
        gen._fast = FastLlama(model, engine=backend)
    prompt, more = list(range(3, 30)), [7, 12, 5, 40]
    one, batch = gen._new_cache(kind, 8), gen._new_cache(kind, 8)
    gen._forward(prompt, one), gen._forward(prompt, batch)
    singles = torch.cat([gen._forward([t], one) for t in more])
    rows = gen._forward(more, batch, all_logits=True)
    assert rows.shape == (len(more), len(tokenizer))
    torch.testing.assert_close(rows, singles, atol=1e-5, rtol=1e-5)
    batch.crop_to(len(prompt) + 1)  # a rejected draft leaves the cache: what follows is as if never fed
    torch.testing.assert_close(gen._forward([more[1]], batch), singles[1:2], atol=1e-5, rtol=1e-5)


def test_numpy_engine_needs_float32_on_the_cpu(tokenizer):
    model = tiny_llama(tokenizer).to(torch.bfloat16)
    assert FastLlama(model).engine == "torch"  # auto: torch decodes other dtypes
    with pytest.raises(ValueError, match="float32 model on the CPU"):
        FastLlama(model, engine="numpy")
    with pytest.raises(ValueError, match="engine 'jax'"):
        FastLlama(tiny_llama(tokenizer), engine="jax")


def test_ngram_draft_follows_the_longest_recent_match():
    from align2act.llm.draft import NgramDraft

    prev = [1, 2, 3, 4, 5, 9, 2, 3, 7, 8]
    d = NgramDraft([prev, [20, 21, 22]])
    assert d.propose([2, 3], 2, position=2) == [4, 5]  # the occurrence nearest to the answer's position
    assert d.propose([2, 3], 2, position=9) == [7, 8]
    assert d.propose([0, 9, 2], 3) == [3, 7, 8]  # the 2-gram (9, 2) is the longest that matches
    assert d.propose([21], 5) == [22]  # the second source (the prompt) when the first has nothing
    assert d.propose([99], 3) == [] and d.propose([2], 0) == [] and NgramDraft([[], []]).propose([1], 2) == []


def test_lora_is_merged_into_a_copy(tokenizer):
    from align2act.llm.lora import LoraSettings, apply_lora

    model = apply_lora(tiny_llama(tokenizer, attention_bias=True, mlp_bias=True), LoraSettings(rank=4))
    with torch.no_grad():  # a trained adapter: B is zero when freshly initialised
        for name, p in model.named_parameters():
            if "lora_B" in name or "modules_to_save" in name:
                p.add_(torch.randn_like(p) * 0.1)
    model.eval()
    for ref, fast in _logit_pairs(model, list(range(3, 30)), [4, 8]):
        torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)
    assert any("lora_A" in n for n, _ in model.named_parameters())  # the caller's model is still unmerged


def test_unsupported_models_fall_back_or_are_refused(tokenizer):
    from transformers import LlamaConfig, LlamaForCausalLM

    cfg = LlamaConfig(vocab_size=len(tokenizer), hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                      num_attention_heads=2, num_key_value_heads=2,
                      rope_parameters={"rope_type": "dynamic", "factor": 2.0, "rope_theta": 10000.0})
    model = LlamaForCausalLM(cfg).eval()
    assert "dynamic" in unsupported(model)
    assert Generator(model, tokenizer).backend(GenerationConfig(backend="auto")) == "transformers"
    with pytest.raises(ValueError, match="backend 'fast'.*dynamic"):
        Generator(model, tokenizer).backend(GenerationConfig(backend="fast"))
    with pytest.raises(ValueError, match="fast decode path"):
        FastLlama(model)
    assert Generator(tiny_llama(tokenizer), tokenizer).backend(GenerationConfig(backend="transformers")) == \
        "transformers"


def test_prefix_cache_and_threads_on_the_fast_path(tokenizer, samples):
    model = tiny_llama(tokenizer)
    cfg = dict(max_new_tokens=30, constrained=False, backend="fast", num_threads=1)
    cached = Generator(model, tokenizer, GenerationConfig(prefix_cache=True, **cfg))
    plain = Generator(model, tokenizer, GenerationConfig(prefix_cache=False, **cfg))
    ref = Generator(model, tokenizer, GenerationConfig(prefix_cache=True, **{**cfg, "backend": "transformers"}))
    torch.set_num_threads(2)
    try:
        for s in samples[:3]:
            a = cached.generate(s.prompt.instruction, s.prompt.input)
            b = plain.generate(s.prompt.instruction, s.prompt.input)
            c = ref.generate(s.prompt.instruction, s.prompt.input)
            assert a.token_ids == b.token_ids == c.token_ids and len(a.token_ids) == 30
            assert a.backend == b.backend == "fast" and c.backend == "transformers"
        assert torch.get_num_threads() == 2  # restored after each call
    finally:
        torch.set_num_threads(1)
    assert a.prefix_cached and not b.prefix_cached
    assert cached._prefix_cache.get_seq_length() == len(encode_pieces(tokenizer, s.prompt.instruction, "")[0])


def _builtin_prompts(n: int, prompt_config):
    """`n` prompts from the builtin scenario generator, two frames per scenario type."""
    from align2act.llm.data import candidate_frames
    from align2act.llm.prompt import build_prompt
    from align2act.scenarios.generator import _builders, generate

    out = []
    for i, kind in enumerate(sorted(_builders())):
        sc = generate(kind, 2000 + i)
        for f in candidate_frames(sc, 2):
            out.append(build_prompt(sc.scene_at(f), prompt_config))
    assert len(out) >= n
    return out[:n]


@pytest.mark.slow
def test_greedy_constrained_answers_are_token_identical_on_builtin_prompts(embedded):
    from align2act.llm.chain import Proposal, parse
    from align2act.llm.default import EMBEDDED_DIR, load_prompt_config

    model, tok = embedded
    pc = load_prompt_config(EMBEDDED_DIR)
    prompts = _builtin_prompts(24, pc)
    ref = Generator(model, tok, GenerationConfig(backend="transformers"), frame_mode=pc.frame_mode)
    fast = Generator(model, tok, GenerationConfig(backend="fast"), frame_mode=pc.frame_mode)
    for p in prompts:
        a = ref.generate(p.instruction, p.input)
        b = fast.generate(p.instruction, p.input)
        assert b.backend == "fast" and a.backend == "transformers"
        assert a.token_ids == b.token_ids, (a.text, b.text)
        assert a.stopped == b.stopped
        assert isinstance(parse(b.text, pc.frame_mode, p.route_centerline), Proposal)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["fast", "transformers"])
def test_draft_tokens_leave_greedy_answers_unchanged(embedded, backend):
    """Consecutive frames of three scenarios, decoded with and without drafts: the same tokens, and most of
    them accepted from drafts (the forwards they save are the point)."""
    from align2act.llm.default import EMBEDDED_DIR, load_prompt_config
    from align2act.llm.prompt import build_prompt
    from align2act.scenarios.registry import get_scenario

    model, tok = embedded
    pc = load_prompt_config(EMBEDDED_DIR)
    prompts = [build_prompt(get_scenario(sid).scene_at(f), pc)
               for sid in ("builtin/starting_left_turn/3", "builtin/following_lane_with_lead/2")
               for f in (20, 30, 40)]
    plain = Generator(model, tok, GenerationConfig(backend=backend, draft_tokens=0), frame_mode=pc.frame_mode)
    drafted = Generator(model, tok, GenerationConfig(backend=backend, draft_tokens=4), frame_mode=pc.frame_mode)
    new = accepted = 0
    for p in prompts:
        a, b = plain.generate(p.instruction, p.input), drafted.generate(p.instruction, p.input)
        assert a.token_ids == b.token_ids and a.stopped == b.stopped, (a.text, b.text)
        assert a.drafted == a.accepted == 0 and b.accepted <= b.drafted
        new, accepted = new + b.new_tokens, accepted + b.accepted
    assert accepted > 0.3 * new


@pytest.mark.slow
def test_sampling_stays_seeded_on_the_fast_path(embedded):
    from align2act.llm.default import EMBEDDED_DIR, load_prompt_config

    model, tok = embedded
    pc = load_prompt_config(EMBEDDED_DIR)
    p = _builtin_prompts(3, pc)[2]
    cfg = dict(temperature=1.0, top_p=0.75, seed=5)
    fast = Generator(model, tok, GenerationConfig(backend="fast", **cfg), frame_mode=pc.frame_mode)
    ref = Generator(model, tok, GenerationConfig(backend="transformers", **cfg), frame_mode=pc.frame_mode)
    a, b = fast.generate(p.instruction, p.input), fast.generate(p.instruction, p.input)
    assert a.token_ids == b.token_ids == ref.generate(p.instruction, p.input).token_ids
    other = fast.generate(p.instruction, p.input, GenerationConfig(backend="fast", **{**cfg, "seed": 6}))
    greedy = fast.generate(p.instruction, p.input, GenerationConfig(backend="fast"))
    assert other.token_ids != a.token_ids or greedy.token_ids != a.token_ids  # the seed and temperature matter


def _exhaustive_allowed(proc: GrammarLogitsProcessor, text: str, scores: np.ndarray, keep: int) -> list[int]:
    """Every token checked in (score desc, id asc) order: the definition `allowed` must meet."""
    out = [proc.eos] if proc.pattern.fullmatch(text) is not None else []
    want = keep + len(out)
    order = sorted(range(len(scores)), key=lambda i: (-scores[i], i))
    for i in order:
        if i in proc.usable_ids and proc.pattern.fullmatch(text + proc.strings[i], partial=True) is not None:
            out.append(i)
            if len(out) >= want:
                break
    return out or [proc.eos]


def test_grammar_text_of_is_incremental_and_exact(tokenizer, samples):
    proc = GrammarLogitsProcessor(tokenizer)
    ids = tokenizer(samples[0].output, add_special_tokens=False)["input_ids"][:30]
    for n in (5, 6, 20, 3, 30, 0, 30):  # growing, shrinking, unrelated
        assert proc.text_of(ids[:n]) == "".join(proc.strings[i] for i in ids[:n])
    assert proc.text_of(ids[10:14]) == "".join(proc.strings[i] for i in ids[10:14])


@pytest.mark.parametrize("keep", [1, 32])
def test_grammar_best_tokens_first_equals_the_exhaustive_check(tokenizer, samples, keep):
    proc = GrammarLogitsProcessor(tokenizer)
    rng = np.random.default_rng(0)
    texts = ["", "Plan: ", samples[0].output[:40], samples[1].output[:120], samples[2].output[:-3],
             samples[2].output]
    for text in texts:
        for _ in range(4):
            scores = rng.normal(size=len(tokenizer)).astype(np.float32)
            proc.reset()
            assert proc.allowed(text, scores, keep) == _exhaustive_allowed(proc, text, scores, keep), text
    # the model's best tokens are all disallowed: the fallback over every candidate finds the allowed ones
    scores = np.zeros(len(tokenizer), np.float32)
    bad = [i for i in proc.usable_ids if not proc._ok("Plan: " + proc.strings[i])]
    scores[bad] = 10.0
    assert len(bad) > GrammarLogitsProcessor._TOP
    got = proc.allowed("Plan: ", scores, keep)
    assert got == _exhaustive_allowed(proc, "Plan: ", scores, keep) and not set(got) & set(bad)
