"""LLM stage benchmark: prompt tokens, answer tokens, ms per token, ms per plan (p50 / p95), with and without
constrained decoding and prefix caching, for every model available, in one run; plus the token cost of the
candidate pose formats.

    .venv/bin/python benchmarks/bench_llm.py [--models tiny,embedded,smollm2] [--plans 4] [--threads 2]
    .venv/bin/python benchmarks/bench_llm.py --backends [--plans 20]   # the decode paths side by side only

Models: `tiny` (random LLaMA, corpus tokenizer: the decode-loop overhead), `embedded` (the committed embedded
default, or --embedded PATH), `smollm2` (the converted SmolLM2-135M-Instruct, when converted). The
baseline in each model's block is plain greedy decoding (no grammar, no prefix cache).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def scenes_and_answers(n: int, prompt_config=None):
    """(scene, labelled sample) pairs, prompted with `prompt_config` (a model is prompted as it was trained)."""
    from align2act.llm.data import candidate_frames
    from align2act.llm.labels import sample_from_scenario
    from align2act.llm.prompt import PromptConfig
    from align2act.scenarios.generator import _builders, generate

    out = []
    for i, ty in enumerate(sorted(_builders())):
        sc = generate(ty, 1000 + i)
        f = candidate_frames(sc, 2)[0]
        s = sample_from_scenario(sc, f, prompt_config or PromptConfig())
        if s is not None:
            out.append((sc.scene_at(f), s))
        if len(out) >= n:
            break
    return out


def pose_format_tokens(tokenizer, samples) -> dict[str, float]:
    """Mean tokens for the 16 poses in each candidate format."""
    from align2act.llm.chain import render_trajectory

    L = lambda s: len(tokenizer(s, add_special_tokens=False)["input_ids"])  # noqa: E731
    res = {"json [[x.xx, y.yy, h.hh], ...]": [], "int dm/crad lines (ego)": [], "int dm lines (route)": []}
    for _, s in samples:
        p = s.poses
        as_json = "[" + ", ".join(f"[{x:.2f}, {y:.2f}, {h:.2f}]" for x, y, h in p) + "]"
        res["json [[x.xx, y.yy, h.hh], ...]"].append(L(as_json))
        res["int dm/crad lines (ego)"].append(L(render_trajectory(p, "ego")))
        res["int dm lines (route)"].append(L(render_trajectory(p, "route", s.prompt.route_centerline)))
    return {k: float(np.mean(v)) for k, v in res.items()}


def bench_model(name, model, tok, samples, plans: int, max_new: int, frame_mode: str = "ego") -> None:
    from align2act.llm.chain import Proposal, parse
    from align2act.llm.model import GenerationConfig, Generator, encode_pieces

    L = lambda s: len(tok(s, add_special_tokens=False)["input_ids"])  # noqa: E731
    p0, _, _ = encode_pieces(tok, samples[0][1].prompt.instruction, "")
    prompt_tokens = [sum(len(x) for x in encode_pieces(tok, s.prompt.instruction, s.prompt.input)[:2])
                     for _, s in samples]
    answer_tokens = [L(s.output) for _, s in samples]
    print(f"\n== {name}: {sum(p.numel() for p in model.parameters()) / 1e6:.1f} M parameters, vocab {len(tok)}")
    print(f"prompt tokens mean {np.mean(prompt_tokens):.0f} (instruction prefix {len(p0)}), "
          f"label answer tokens mean {np.mean(answer_tokens):.0f} max {max(answer_tokens)}")
    print(f"pose formats (tokens for 16 poses): {pose_format_tokens(tok, samples)}")
    print(f"{'constrained':>11} {'prefix':>6} | {'ms/plan p50':>11} {'p95':>7} | {'ms/token':>8} | {'new tok':>7} | "
          f"{'prefill ms':>10} | parsed")
    for constrained, cache in ((False, False), (False, True), (True, False), (True, True)):
        cfg = GenerationConfig(max_new_tokens=max_new, constrained=constrained, prefix_cache=cache)
        gen = Generator(model, tok, cfg, frame_mode=frame_mode)
        gen.generate(samples[0][1].prompt.instruction, samples[0][1].prompt.input)  # warm-up (and cache fill)
        ms, per_tok, new, prefill, ok = [], [], [], [], 0
        for k in range(plans):
            s = samples[k % len(samples)][1]
            r = gen.generate(s.prompt.instruction, s.prompt.input)
            ms.append(r.seconds * 1000)
            per_tok.append((r.seconds - r.prefill_seconds) * 1000 / max(1, r.new_tokens))
            new.append(r.new_tokens)
            prefill.append(r.prefill_seconds * 1000)
            ok += isinstance(parse(r.text, frame_mode, s.prompt.route_centerline), Proposal)
        print(f"{str(constrained):>11} {str(cache):>6} | {np.percentile(ms, 50):11.0f} {np.percentile(ms, 95):7.0f} | "
              f"{np.median(per_tok):8.2f} | {np.mean(new):7.0f} | {np.median(prefill):10.0f} | {ok}/{plans}")


def planner_prompts(plans: int, prompt_config) -> list:
    """Prompts as a planner asks them: consecutive frames one second apart, a few scenarios in turn."""
    from align2act.llm.prompt import build_prompt
    from align2act.scenarios.registry import get_scenario

    sids = ("builtin/starting_left_turn/3", "builtin/following_lane_with_lead/2",
            "builtin/waiting_for_pedestrian_to_cross/1", "builtin/high_magnitude_speed/4")
    per = max(1, -(-plans // len(sids)))
    out = []
    for sid in sids:
        sc = get_scenario(sid)
        out += [build_prompt(sc.scene_at(f), prompt_config) for f in range(20, 20 + 10 * per, 10)]
    return out[:plans]


def bench_backends(name, model, tok, prompts, frame_mode: str = "ego") -> None:
    """The decode paths side by side on the same prompts, interleaved prompt by prompt (a shared machine's
    load then hits all of them alike): transformers with torch's default threads (the path before the fast
    one), transformers on one thread, the fast path's torch engine (the default before the numpy one), the
    numpy engine without and with draft tokens (the default). Constrained greedy decoding with the prefix
    cache, as the planner runs it, on prompts one second apart; the answers must be token-identical."""
    import torch

    from align2act.llm.model import GenerationConfig, Generator

    paths = {"transformers, torch threads": ("auto", GenerationConfig(backend="transformers", num_threads=None,
                                                                      draft_tokens=0)),
             "transformers, 1 thread": ("auto", GenerationConfig(backend="transformers", draft_tokens=0)),
             "fast torch, 1 thread": ("torch", GenerationConfig(backend="fast", draft_tokens=0)),
             "fast numpy, no drafts": ("numpy", GenerationConfig(backend="fast", draft_tokens=0)),
             "fast numpy + drafts (default)": ("auto", GenerationConfig(backend="fast"))}
    gens = {k: Generator(model, tok, c, frame_mode=frame_mode, fast_engine=e) for k, (e, c) in paths.items()}
    for g in gens.values():  # warm-up (and prefix cache fill)
        g.generate(prompts[0].instruction, prompts[0].input)
    plan_ms = {k: [] for k in gens}
    tok_ms = {k: [] for k in gens}
    accepted = {k: [] for k in gens}
    same = 0
    for p in prompts:
        ids = []
        for key, g in gens.items():
            r = g.generate(p.instruction, p.input)
            plan_ms[key].append(r.seconds * 1000)
            tok_ms[key].append((r.seconds - r.prefill_seconds) * 1000 / max(1, r.new_tokens))
            accepted[key].append(r.accepted / max(1, r.new_tokens))
            ids.append(r.token_ids)
        same += all(i == ids[0] for i in ids)
    print(f"\n== {name}: decode paths, {len(prompts)} plans, torch default threads {torch.get_num_threads()}; "
          f"token-identical answers {same}/{len(prompts)}")
    base = "transformers, torch threads"
    print(f"{'path':>30} | {'ms/token p50':>12} {'p95':>7} | {'ms/plan p50':>11} {'p95':>7} | drafted share | "
          f"x faster (plan p50)")
    for key in gens:
        t, p = np.array(tok_ms[key]), np.array(plan_ms[key])
        print(f"{key:>30} | {np.median(t):12.2f} {np.percentile(t, 95):7.2f} | {np.median(p):11.0f} "
              f"{np.percentile(p, 95):7.0f} | {np.mean(accepted[key]):13.2f} | "
              f"{np.median(plan_ms[base]) / np.median(p):.2f}")


def load_seconds() -> dict[str, float]:
    """Seconds to import transformers and load the embedded model, in a fresh interpreter each."""
    import subprocess

    code = ("import time; t0 = time.perf_counter(); from align2act.llm.default import load_default_proposer; "
            "p = load_default_proposer(); print(time.perf_counter() - t0)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    return {"load_default_proposer (fresh process)": float(out.stdout.split()[-1])}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default="tiny,embedded,smollm2")
    ap.add_argument("--plans", type=int, default=4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-new-tokens", type=int, default=400)
    ap.add_argument("--embedded", default=None, help="model folder (default: the embedded default)")
    ap.add_argument("--backends", action="store_true",
                    help="only the embedded model's decode paths side by side (old vs new) and its load time")
    args = ap.parse_args()
    import torch

    if args.backends:
        from align2act.llm.default import EMBEDDED_DIR, load_prompt_config
        from align2act.llm.model import load_model

        path = Path(args.embedded) if args.embedded else EMBEDDED_DIR
        print(load_seconds())
        model, tok = load_model(path)
        pc = load_prompt_config(path)
        bench_backends("embedded", model, tok, planner_prompts(max(args.plans, 4), pc), pc.frame_mode)
        return

    torch.set_num_threads(args.threads)
    samples = scenes_and_answers(max(args.plans, 4))
    print(f"{len(samples)} scenes from the builtin generator; torch threads {args.threads}")
    for name in args.models.split(","):
        t0 = time.perf_counter()
        if name == "tiny":
            from align2act.llm.model import tiny_llama
            from align2act.llm.tokenizer import train_tokenizer
            tok = train_tokenizer([s.prompt.text() + s.output for _, s in samples], vocab_size=512)
            model = tiny_llama(tok)
        elif name == "embedded":
            from align2act.llm.default import EMBEDDED_DIR, load_prompt_config
            path = Path(args.embedded) if args.embedded else EMBEDDED_DIR
            if not (path / "config.json").exists():
                print(f"\n== embedded: no model at {path}; skipped")
                continue
            from align2act.llm.model import load_model
            model, tok = load_model(path)
            model_samples = scenes_and_answers(max(args.plans, 4), load_prompt_config(path))
        elif name == "smollm2":
            from align2act.llm.model import load_model
            from align2act.llm.smollm2 import converted_path
            path = converted_path()
            if not (path / "config.json").exists():
                print(f"\n== smollm2: not converted ({path}); run `align2act llm convert-smollm2`; skipped")
                continue
            model, tok = load_model(path)
        else:
            raise SystemExit(f"--models: unknown model {name!r}")
        print(f"(loaded {name} in {time.perf_counter() - t0:.1f} s)")
        if name == "embedded":
            bench_model(name, model, tok, model_samples, args.plans, args.max_new_tokens,
                        load_prompt_config(path).frame_mode)
        else:
            bench_model(name, model, tok, samples, args.plans, args.max_new_tokens)


if __name__ == "__main__":
    main()
