"""Training through accelerate on the CPU: one optimizer step of `train` equals the same step written out by
hand (accumulated micro-batches, clipping, AdamW at the schedule's lr); the device and precision choice."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from align2act.llm.data import DataConfig, build_samples, read_dataset, write_dataset
from align2act.llm.model import tiny_llama
from align2act.llm.tokenizer import train_tokenizer
from align2act.llm.train import TrainConfig, _batches, lr_at, make_accelerator, tokenize_records, train


@pytest.fixture(scope="module")
def data(scenarios, tokenizer, tmp_path_factory):
    length = lambda s: len(tokenizer(s)["input_ids"])  # noqa: E731
    samples, card = build_samples(scenarios, 8, length, config=DataConfig(frames_per_scenario=4))
    path = tmp_path_factory.mktemp("accel") / "data.jsonl"
    write_dataset(samples, card, path)
    return path


def test_cpu_has_no_mixed_precision():
    acc = make_accelerator(TrainConfig(device="cpu", grad_accum=3))
    assert acc.device.type == "cpu" and acc.mixed_precision == "no" and acc.gradient_accumulation_steps == 3
    if not torch.cuda.is_available():
        assert make_accelerator(TrainConfig()).device.type == "cpu"


def test_a_step_through_accelerate_equals_the_step_by_hand(data, tmp_path):
    cfg = TrainConfig.from_dict(dict(data=str(data), output_dir=str(tmp_path / "run"), model="tiny", max_steps=1,
                                     lr=3e-3, min_lr=3e-4, warmup_steps=0, grad_accum=2, grad_clip=0.5,
                                     progress=False, save_every=0, tokenizer_vocab=400))
    res = train(cfg)
    assert res.steps == 1 and (res.output_dir / "model.safetensors").is_file()

    records = read_dataset(data)
    tok = train_tokenizer((r["instruction"] + "\n" + r["input"] + "\n" + r["output"] for r in records),
                          vocab_size=400)
    torch.manual_seed(cfg.seed)
    model = tiny_llama(tok, seed=cfg.seed).train()
    examples = tokenize_records(records, tok, cfg.max_tokens)
    order = np.random.default_rng(cfg.seed).permutation(len(examples))
    batches = list(_batches([examples[i] for i in order], 1, tok.pad_token_id))
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW([{"params": [p for p in params if p.ndim >= 2], "weight_decay": cfg.weight_decay},
                             {"params": [p for p in params if p.ndim < 2], "weight_decay": 0.0}],
                            lr=lr_at(0, 1, 0, cfg.lr, cfg.min_lr))
    loss_sum = 0.0
    for ids, lab, att in batches[:2]:
        loss = model(input_ids=ids, attention_mask=att, labels=lab).loss / 2
        loss.backward()
        loss_sum += float(loss.detach())
    torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
    opt.step()
    assert res.losses == pytest.approx([loss_sum], rel=1e-6)
    trained = dict(res.model.named_parameters())
    initial = tiny_llama(tok, seed=cfg.seed).state_dict()
    moved = 0.0
    for name, p in model.named_parameters():
        torch.testing.assert_close(trained[name], p, atol=1e-6, rtol=1e-5)
        moved = max(moved, float((p.detach() - initial[name]).abs().max()))
    assert moved > 1e-4  # the step did change the weights
