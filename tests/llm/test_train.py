"""A short LoRA run and a short full run on the tiny model: the loss goes down, save, load, plan; resume."""

from __future__ import annotations

import subprocess
import sys

import datasets
import pytest

from align2act.llm.chain import Proposal
from align2act.llm.data import DataConfig, build_samples, read_dataset, write_dataset
from align2act.llm.model import GenerationConfig, Generator, encode_pieces, tiny_llama
from align2act.llm.train import TrainConfig, lr_at, tokenize_records, train


@pytest.fixture(scope="module")
def dataset(scenarios, tokenizer, tmp_path_factory):
    length = lambda s: len(tokenizer(s)["input_ids"])  # noqa: E731
    samples, card = build_samples(scenarios, 24, length, config=DataConfig(frames_per_scenario=6))
    path = tmp_path_factory.mktemp("data") / "data.jsonl"
    write_dataset(samples, card, path)
    return path, card


def test_data_build_card_and_datasets(dataset):
    path, card = dataset
    recs = read_dataset(path)
    assert len(recs) == card["samples"] == 24
    # stratified: the three synthetic types are balanced
    assert sorted(card["per_type"].values()) == [8, 8, 8]
    assert sum(card["token_length"]["counts"]) == 24
    pt, at = card["prompt_tokens"], card["answer_tokens"]
    assert 0 < at["mean"] < pt["mean"] and abs(pt["mean"] + at["mean"] - card["token_length"]["mean"]) < 1e-6
    assert "answer (chain + trajectory): mean" in path.with_suffix(".card.md").read_text()
    ds = datasets.load_dataset("json", data_files=str(path), split="train")
    assert set(["instruction", "input", "output"]) <= set(ds.column_names) and len(ds) == 24
    assert path.with_suffix(".card.md").read_text().startswith("# Dataset card")


def test_token_length_filter(scenarios, tokenizer):
    length = lambda s: len(tokenizer(s)["input_ids"])  # noqa: E731
    samples, card = build_samples(scenarios, 10, length, config=DataConfig(max_tokens=10))
    assert samples == [] and card["dropped_too_long"] > 0


def test_loss_only_on_answer_tokens(dataset, tokenizer):
    rec = read_dataset(dataset[0])[0]
    ids, labels = tokenize_records([rec], tokenizer, 10_000)[0]
    p, s, a = encode_pieces(tokenizer, rec["instruction"], rec["input"], rec["output"])
    assert labels[: len(p) + len(s)] == [-100] * (len(p) + len(s)) and labels[len(p) + len(s):] == a


def test_lr_schedule():
    assert lr_at(0, 100, 10, 5e-5, 5e-6) == pytest.approx(5e-6)
    assert lr_at(9, 100, 10, 5e-5, 5e-6) == pytest.approx(5e-5)
    assert lr_at(100, 100, 10, 5e-5, 5e-6) == pytest.approx(5e-6)
    assert 5e-6 < lr_at(55, 100, 10, 5e-5, 5e-6) < 5e-5


def _cfg(dataset, tmp_path, **kw):
    base = dict(data=str(dataset[0]), output_dir=str(tmp_path / "run"), model="tiny", epochs=2, lr=3e-3,
                min_lr=3e-4, warmup_steps=1, grad_accum=2, progress=False, save_every=0, tokenizer_vocab=400)
    base.update(kw)
    return TrainConfig.from_dict(base)


@pytest.mark.slow
def test_lora_run_loss_down_save_load_plan(dataset, tmp_path, scenarios):
    res = train(_cfg(dataset, tmp_path, lora={}, lr=2e-2, epochs=4))
    first, last = sum(res.losses[:3]) / 3, sum(res.losses[-3:]) / 3
    assert last < first - 0.3, res.losses
    assert (res.output_dir / "adapter_model.safetensors").exists() and (tmp_path / "run" / "loss.png").exists()
    from transformers import AutoTokenizer

    from align2act.llm.lora import load_adapter
    tok = AutoTokenizer.from_pretrained(res.output_dir)
    model = load_adapter(tiny_llama(tok, seed=0), res.output_dir)
    from align2act.llm.propose import LLMProposer
    out = LLMProposer(Generator(model, tok, GenerationConfig(max_new_tokens=300))).propose(scenarios[0].scene_at(40))
    assert isinstance(out.proposal, Proposal)


@pytest.mark.slow
def test_full_run_and_resume(dataset, tmp_path):
    a = train(_cfg(dataset, tmp_path, max_steps=5, stop_after=3))  # interrupted
    assert a.steps == 3 and len(a.losses) == 3
    b = train(_cfg(dataset, tmp_path, max_steps=5))  # resumes from the checkpoint at step 3
    assert b.steps == 5 and b.losses[:3] == a.losses
    assert (b.output_dir / "model.safetensors").exists()
    fresh = train(_cfg(dataset, tmp_path / "other", max_steps=5))
    assert fresh.losses[:3] == pytest.approx(a.losses)  # seeded
    assert fresh.losses[3:] == pytest.approx(b.losses[3:], rel=1e-4)  # resume == uninterrupted


def test_train_config_validates(tmp_path):
    with pytest.raises(ValueError, match="learning_rate: unknown key"):
        TrainConfig.from_dict({"learning_rate": 1})
    with pytest.raises(ValueError, match="dtype"):
        TrainConfig.from_dict({"dtype": "fp8"})


def test_config_paths_expand_the_home_folder(tmp_path):
    import os
    cfg = TrainConfig.from_dict({"data": "~/d.jsonl", "output_dir": "~/runs/x", "model": "~/.cache/m"})
    home = os.path.expanduser("~")
    assert (cfg.data, cfg.output_dir, cfg.model) == (f"{home}/d.jsonl", f"{home}/runs/x", f"{home}/.cache/m")
    assert TrainConfig.from_dict({"model": "embedded"}).model == "embedded"


def test_shipped_configs_load():
    from pathlib import Path
    root = Path(__file__).resolve().parents[2] / "align2act" / "configs" / "train"
    paper = TrainConfig.load(root / "paper_llama2_7b.yaml")
    assert (paper.lr, paper.min_lr, paper.weight_decay, paper.grad_clip, paper.grad_accum, paper.batch_size,
            paper.dtype, paper.epochs, paper.warmup_epochs, paper.lora.rank, paper.lora.alpha) == \
        (5e-5, 5e-6, 0.02, 2.0, 2, 1, "bf16", 6, 1.0, 16, 16)
    assert TrainConfig.load("embedded_cpu").lora is None   # by name: the configs ship in the package
    assert TrainConfig.load(root / "smollm2_lora_cpu.yaml").lora.alpha == 32
    facts = TrainConfig.load("embedded_cpu_facts")
    assert (facts.data, facts.max_steps, facts.lora) == ("data/train_facts.jsonl", 1100, None)


def test_import_align2act_llm_is_torch_free():
    code = ("import sys, align2act, align2act.llm, align2act.llm.prompt, align2act.llm.chain, align2act.llm.labels, "
            "align2act.llm.data, align2act.commands.llm; print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_cli_registers_commands():
    import argparse

    from align2act.commands import llm as cmd
    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers(dest="command"))
    a = parser.parse_args(["data", "build", "--split", "builtin-train", "--n", "5", "--out", "x.jsonl"])
    assert a.func is cmd._data_build and a.n == 5 and a.split == ["builtin-train"]
    mixed = parser.parse_args(["data", "build", "--split", "builtin-train", "builtin-longtail-train", "--out", "x"])
    assert mixed.split == ["builtin-train", "builtin-longtail-train"]
    assert parser.parse_args(["train", "--config", "c.yaml"]).func is cmd._train
    assert parser.parse_args(["llm", "convert-smollm2"]).func is cmd._convert
    assert parser.parse_args(["llm", "generate", "--scenario", "handbuilt/x"]).func is cmd._generate


@pytest.mark.skipif(
    not __import__("os").environ.get("ALIGN2ACT_SMOLLM2_TEST"),
    reason="opt-in (ALIGN2ACT_SMOLLM2_TEST=1, ~2 min): needs `align2act llm convert-smollm2` run once")
def test_smollm2_lora_route_end_to_end(dataset, tmp_path, scenarios):
    """The pretrained-base route: SmolLM2-135M-Instruct + LoRA, a short run, save, load, plan."""
    from align2act.llm.smollm2 import converted_path
    base = converted_path()
    if base is None or not (base / "config.json").exists():
        pytest.skip("SmolLM2 not converted (align2act llm convert-smollm2)")
    res = train(_cfg(dataset, tmp_path, model=str(base), lora={}, lr=2e-4, max_steps=2, grad_accum=1,
                     max_tokens=4096))
    assert res.steps == 2 and all(x == x for x in res.losses)   # finite losses
    assert (res.output_dir / "adapter_model.safetensors").exists()
    from align2act.llm.lora import load_adapter
    from align2act.llm.model import load_model
    from align2act.llm.propose import LLMProposer
    model, tok = load_model(base)
    model = load_adapter(model, res.output_dir)
    out = LLMProposer(Generator(model, tok, GenerationConfig(max_new_tokens=400))).propose(scenarios[0].scene_at(40))
    assert isinstance(out.proposal, Proposal)   # constrained decoding: parses even after two steps


SHARED_SN = __import__("pathlib").Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "scenarionet"


@pytest.mark.slow
@pytest.mark.skipif(not SHARED_SN.is_dir(), reason="../shared ScenarioNet files not present")
def test_data_build_includes_scenarionet_logs(tokenizer, tmp_path):
    from align2act.llm.data import scenarios_from_paths
    from align2act.scenario_io import save_scenario
    pkls = sorted(SHARED_SN.glob("*/*.pkl"))
    scs = list(scenarios_from_paths(pkls))
    assert len(scs) == len(pkls) and all(len(s.timestamps) > 20 for s in scs)
    save_scenario(scs[0], tmp_path / "one.a2a.npz")          # our format and folders work too
    assert [s.token for s in scenarios_from_paths([tmp_path])] == [scs[0].token]
    length = lambda s: len(tokenizer(s)["input_ids"])  # noqa: E731
    samples, card = build_samples(scs, 6, length, config=DataConfig(frames_per_scenario=2, max_tokens=100_000))
    assert samples and {s.scenario_token for s in samples} <= {s.token for s in scs}
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(ValueError, match="expected a .a2a.npz"):
        list(scenarios_from_paths([tmp_path / "x.txt"]))


def test_long_tail_train_scenarios_mix_into_the_data():
    """Two splits read one scenario of each in turn: samples of both splits' types, stratified by type, and
    none of the long-tail test seeds (the train seeds are disjoint)."""
    from align2act.llm.data import scenarios_from_splits
    from align2act.scenarios.kinds.longtail import LONGTAIL_TYPES
    from align2act.scenarios.registry import list_scenarios

    source = scenarios_from_splits(["builtin-train", "builtin-longtail-train"], seed=1, train_size=28)
    first = [next(source) for _ in range(6)]
    kinds = [sc.scenario_type in LONGTAIL_TYPES for sc in first]
    assert kinds == [False, True] * 3  # in turn
    samples, card = build_samples(scenarios_from_splits(["builtin-train", "builtin-longtail-train"], seed=1,
                                                        train_size=28), 48, lambda t: len(t.split()),
                                  config=DataConfig(1))  # words for tokens: no sample is dropped as too long
    types = {s.scenario_type for s in samples}
    assert types & set(LONGTAIL_TYPES) and types - set(LONGTAIL_TYPES)
    test_seeds = {int(sid.rsplit("/", 1)[1]) for sid in list_scenarios("builtin-longtail")}
    seeds = {int(s.scenario_token.rsplit("-", 1)[1]) for s in samples if s.scenario_type in LONGTAIL_TYPES}
    assert seeds and not seeds & test_seeds  # tokens are builtin-<type>-<seed>
    with pytest.raises(ValueError, match="unknown split"):
        list(scenarios_from_splits(["builtin-train", "builtin-nope"]))
