"""Fine-tuning / training: loss on the answer tokens only, AdamW, linear warm-up then cosine decay to
`min_lr`, gradient accumulation and clipping, a progress bar, resumable checkpoints (safetensors + JSON,
no pickles) and a seed.

Devices: the loop runs through Hugging Face `accelerate` (its `Accelerator`): on the CPU as one process; on a
GPU with the model and batches there and bf16 autocast (`mixed_precision: auto`); on several GPUs as data
parallel processes with `accelerate launch -m align2act train --config ...` (each process takes every
P-th micro-batch; gradient accumulation and clipping are accelerate's). Only the main process writes files.
A model folder loads in `dtype` straight onto the process's device (no fp32 copy in host memory).

Three kinds of model (`model:` in the YAML):
- `embedded`: a new LLaMA from `model_config` with a tokenizer trained on the corpus (full training);
- `tiny`: the test-sized LLaMA (same, smaller);
- a path to any HF causal LM folder (e.g. the converted SmolLM2 or LLaMA-2-7B) — usually with `lora: {...}`.
"""

from __future__ import annotations

import json
import math
import random
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ..atomic import atomic_output, write_atomic
from .config import TrainConfig
from .data import read_dataset
from .model import encode_pieces, resolve_dtype, tiny_llama


@dataclass
class TrainResult:
    output_dir: Path
    steps: int
    losses: list[float]  # mean loss per optimizer step
    seconds: float
    trainable_parameters: int
    model: object = None
    tokenizer: object = None


def lr_at(step: int, total: int, warmup: int, lr: float, min_lr: float) -> float:
    """Linear warm-up to `lr` over `warmup` steps, then cosine to `min_lr` at `total`."""
    if warmup > 0 and step < warmup:
        return lr * (step + 1) / warmup
    span = max(1, total - warmup)
    progress = min(1.0, (step - warmup) / span)
    return min_lr + 0.5 * (lr - min_lr) * (1 + math.cos(math.pi * progress))


def tokenize_records(records: list[dict], tokenizer, max_tokens: int) -> list[tuple[list[int], list[int]]]:
    """(input_ids, labels) per record; labels are -100 on the prompt (loss only on the answer)."""
    out = []
    for r in records:
        p, s, a = encode_pieces(tokenizer, r["instruction"], r["input"], r["output"])
        ids = p + s + a
        if len(ids) > max_tokens:
            continue
        out.append((ids, [-100] * (len(p) + len(s)) + a))
    return out


def _build_model(cfg: TrainConfig, records: list[dict], device=None):
    from transformers import AutoTokenizer, LlamaConfig, LlamaForCausalLM

    if cfg.model in ("embedded", "tiny"):
        if cfg.tokenizer:
            tok = AutoTokenizer.from_pretrained(cfg.tokenizer)
        else:
            from .tokenizer import train_tokenizer
            tok = train_tokenizer((r["instruction"] + "\n" + r["input"] + "\n" + r["output"] for r in records),
                                  vocab_size=cfg.tokenizer_vocab)
        if cfg.model == "tiny":
            model = tiny_llama(tok, seed=cfg.seed)
        else:
            torch.manual_seed(cfg.seed)
            mc = dict(cfg.model_config)
            mc.setdefault("max_position_embeddings", 4096)
            lcfg = LlamaConfig(vocab_size=len(tok), eos_token_id=tok.eos_token_id, pad_token_id=tok.pad_token_id,
                               bos_token_id=None, tie_word_embeddings=True, **mc)
            model = LlamaForCausalLM(lcfg)
        return model.to(resolve_dtype(cfg.dtype)), tok
    from .model import load_model
    # straight onto the GPU in `dtype` when there is one (a 7B model never sits in host memory in fp32)
    device_map = {"": str(device)} if device is not None and device.type != "cpu" else None
    model, tok = load_model(cfg.model, cfg.dtype, add_biases=cfg.add_biases, device_map=device_map)
    if cfg.tokenizer:
        tok = AutoTokenizer.from_pretrained(cfg.tokenizer)
    return model, tok


def _save_optimizer(opt: torch.optim.Optimizer, path: Path) -> None:
    from safetensors.torch import save_file

    sd = opt.state_dict()
    tensors = {}
    for idx, st in sd["state"].items():
        for k, v in st.items():
            tensors[f"{idx}.{k}"] = v if torch.is_tensor(v) else torch.tensor(v)
    with atomic_output(path / "optimizer.safetensors") as tmp:
        save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp))
    write_atomic(path / "optimizer_groups.json", json.dumps(sd["param_groups"]))


def _load_optimizer(opt: torch.optim.Optimizer, path: Path) -> None:
    from safetensors.torch import load_file

    tensors = load_file(str(path / "optimizer.safetensors"))
    groups = json.loads((path / "optimizer_groups.json").read_text())
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": groups})


def _trainable_state(model) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone().contiguous() for n, p in model.named_parameters() if p.requires_grad}


def save_checkpoint(model, opt, step: int, losses: list[float], path: Path) -> None:
    from safetensors.torch import save_file

    path.mkdir(parents=True, exist_ok=True)
    state = _trainable_state(model)
    # tied embeddings share storage: safetensors refuses shared tensors, clones avoid that
    with atomic_output(path / "trainable.safetensors") as tmp:
        save_file(state, str(tmp))
    _save_optimizer(opt, path)
    with atomic_output(path / "rng.safetensors") as tmp:
        save_file({"cpu": torch.get_rng_state()}, str(tmp))
    # last: marks the checkpoint complete
    write_atomic(path / "state.json", json.dumps({"step": step, "losses": losses}))


def load_checkpoint(model, opt, path: Path) -> tuple[int, list[float]]:
    from safetensors.torch import load_file

    state = load_file(str(path / "trainable.safetensors"))
    params = dict(model.named_parameters())
    with torch.no_grad():
        for n, v in state.items():
            if n not in params:
                raise ValueError(f"checkpoint {path}: parameter {n!r} is not in the model")
            params[n].copy_(v)
    _load_optimizer(opt, path)
    torch.set_rng_state(load_file(str(path / "rng.safetensors"))["cpu"])
    meta = json.loads((path / "state.json").read_text())
    return int(meta["step"]), list(meta["losses"])


def _batches(examples, batch_size: int, pad_id: int):
    for i in range(0, len(examples), batch_size):
        chunk = examples[i: i + batch_size]
        n = max(len(ids) for ids, _ in chunk)
        ids = torch.full((len(chunk), n), pad_id, dtype=torch.long)
        lab = torch.full((len(chunk), n), -100, dtype=torch.long)
        att = torch.zeros((len(chunk), n), dtype=torch.long)
        for j, (a, b) in enumerate(chunk):
            ids[j, : len(a)] = torch.tensor(a)
            lab[j, : len(b)] = torch.tensor(b)
            att[j, : len(a)] = 1
        yield ids, lab, att


def make_accelerator(cfg: TrainConfig):
    """accelerate's Accelerator for `cfg`: gradient accumulation, and bf16 autocast on a GPU that has it
    (`mixed_precision: auto`) — never on the CPU, where it is slow and the default is full precision."""
    from accelerate import Accelerator

    mixed = cfg.mixed_precision
    if mixed == "auto":
        mixed = "bf16" if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else "no"
    return Accelerator(gradient_accumulation_steps=cfg.grad_accum, mixed_precision=mixed,
                       cpu=cfg.device == "cpu")


def train(cfg: TrainConfig, records: list[dict] | None = None) -> TrainResult:
    """Train per `cfg`; returns the losses and where the model/adapter was saved."""
    t0 = time.perf_counter()
    accel = make_accelerator(cfg)
    main, nproc = accel.is_main_process, accel.num_processes
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    records = read_dataset(cfg.data) if records is None else records
    if not records:
        raise ValueError("train: no training records")
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    model, tok = _build_model(cfg, records, accel.device)
    if tok.pad_token_id is None:
        tok.pad_token = tok.eos_token
    if cfg.lora is not None:
        from .lora import apply_lora
        model = apply_lora(model, cfg.lora)
    from .lora import report_trainable
    trainable = report_trainable(model, print if main else (lambda *_: None))
    examples = tokenize_records(records, tok, cfg.max_tokens)
    if not examples:
        raise ValueError(f"train: every record is longer than max_tokens = {cfg.max_tokens}")
    micro_per_epoch = math.ceil(len(examples) / cfg.batch_size)
    steps_per_epoch = max(1, micro_per_epoch // (cfg.grad_accum * nproc))  # one step: accum x processes
    total = int(math.ceil(steps_per_epoch * cfg.epochs))
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps)
    warmup = cfg.warmup_steps if cfg.warmup_steps is not None else int(round(cfg.warmup_epochs * steps_per_epoch))
    warmup = min(warmup, max(0, total - 1))
    params = [p for p in model.parameters() if p.requires_grad]
    decay = [p for p in params if p.ndim >= 2]
    no_decay = [p for p in params if p.ndim < 2]
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr)
    ckpt = out / "checkpoint"
    step, losses = 0, []
    if cfg.resume and (ckpt / "state.json").exists():
        step, losses = load_checkpoint(model, opt, ckpt)
    if main:
        write_atomic(out / "train_config.json", json.dumps(asdict(cfg), indent=2))
    model, opt = accel.prepare(model, opt)
    model.train()
    bar = None
    if cfg.progress and main:
        from tqdm import tqdm
        bar = tqdm(total=total, initial=step, desc="train", unit="step")
    epoch = step // steps_per_epoch
    stop_at = total if cfg.stop_after is None else min(total, step + cfg.stop_after)
    while step < stop_at:
        order = np.random.default_rng(cfg.seed + epoch).permutation(len(examples))
        batches = list(_batches([examples[i] for i in order], cfg.batch_size, tok.pad_token_id))
        first = (step - epoch * steps_per_epoch) * cfg.grad_accum  # resume mid-epoch
        micro, acc_loss = 0, 0.0
        for b in range(first, steps_per_epoch * cfg.grad_accum):
            # this process's share: micro-batch b of every process is b * P + rank in the epoch's order
            ids, lab, att = (t.to(accel.device) for t in batches[(b * nproc + accel.process_index) % len(batches)])
            with accel.accumulate(model):  # gradients are synchronised on the last micro-batch only
                loss = model(input_ids=ids, attention_mask=att, labels=lab).loss
                accel.backward(loss)  # divided by grad_accum inside
                acc_loss += float(loss.detach()) / cfg.grad_accum
                micro += 1
                if accel.sync_gradients:  # the last micro-batch of this optimizer step
                    for g in opt.param_groups:
                        g["lr"] = lr_at(step, total, warmup, cfg.lr, cfg.min_lr)
                    accel.clip_grad_norm_(params, cfg.grad_clip)
                opt.step()  # accelerate's optimizer steps only when the gradients were synchronised
                opt.zero_grad(set_to_none=True)
            if micro < cfg.grad_accum:
                continue
            if nproc > 1:  # the step's loss over every process
                acc_loss = float(accel.reduce(torch.tensor(acc_loss, device=accel.device), reduction="mean"))
            losses.append(acc_loss)
            micro, acc_loss = 0, 0.0
            step += 1
            if bar is not None:
                bar.update(1)
                if step % cfg.log_every == 0:
                    bar.set_postfix(loss=f"{np.mean(losses[-cfg.log_every:]):.3f}")
            if cfg.save_every and step % cfg.save_every == 0 and main:
                save_checkpoint(accel.unwrap_model(model), opt, step, losses, ckpt)
            if step >= stop_at:
                break
        epoch += 1
    if bar is not None:
        bar.close()
    accel.wait_for_everyone()
    model = accel.unwrap_model(model).eval()
    final = out / ("adapter" if cfg.lora is not None else "model")
    if main:
        save_checkpoint(model, opt, step, losses, ckpt)
        if cfg.lora is not None:
            from .lora import save_adapter
            save_adapter(model, final)
        else:
            model.save_pretrained(final, safe_serialization=True)
        tok.save_pretrained(final)
        _save_data_prompt_config(cfg.data, final)
        write_atomic(out / "losses.json", json.dumps(losses))
        _plot_losses(losses, out / "loss.png")
    accel.wait_for_everyone()
    return TrainResult(final, step, losses, time.perf_counter() - t0, trainable, model, tok)


def _save_data_prompt_config(data: str | Path | None, model_dir: Path) -> None:
    """The prompt format the data was built with (its card's prompt_config), beside the trained model: the
    planner prompts and parses with it (frame, instruction style, with or without the chain)."""
    card = Path(data).with_suffix(".card.json") if data else None
    if card is None or not card.is_file():
        return
    from ..core.config import from_mapping
    from .default import save_prompt_config
    from .prompt import PromptConfig

    try:
        data_card = json.loads(card.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{card}: the data's card cannot be read as JSON ({exc}); the model is saved in "
                         f"{model_dir} without its prompt_config.json") from None
    if "prompt_config" in data_card:
        save_prompt_config(model_dir, from_mapping(PromptConfig, data_card["prompt_config"], source=str(card)))


def _plot_losses(losses: list[float], path: Path) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:  # noqa: BLE001 - the plot is a convenience
        return
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(np.arange(1, len(losses) + 1), losses, lw=1)
    ax.set_xlabel("optimizer step")
    ax.set_ylabel("loss (answer tokens)")
    ax.set_yscale("log")
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
