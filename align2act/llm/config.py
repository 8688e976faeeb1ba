"""The LLM's settings: decoding, LoRA, training. Torch-free dataclasses, loaded with the project's one config
loader (`align2act.core.config`): types and ranges checked, unknown keys rejected, a YAML file holds only
what differs from these defaults. The prompt's settings are `prompt.PromptConfig`."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.config import load, overlay, setting, validate

DTYPE_NAMES = ("fp32", "float32", "bf16", "bfloat16")


@dataclass(frozen=True)
class GenerationConfig:
    max_new_tokens: int = setting(400, ge=1)
    temperature: float = setting(0.0, ge=0)  # 0 = greedy (the paper)
    top_p: float = setting(0.75, gt=0, le=1)  # nucleus sampling when temperature > 0 (the paper: 0.75)
    constrained: bool = True  # the Align2ActChain grammar is enforced while decoding
    # ... with the light and stop line the prompt states as the only Traffic step it allows (needs `constrained`):
    # a stated fact is repeated, never contradicted; the model still decides the rest
    tie_stated_facts: bool = True
    prefix_cache: bool = True  # the fixed instruction's KV cache is computed once and reused
    # greedy only: up to this many draft tokens (from the previous answer and the prompt, `draft.NgramDraft`)
    # are checked in each forward; the answer is the same as without (the model's own choice is kept)
    draft_tokens: int = setting(4, ge=0)
    seed: int = 0
    # fast: our LLaMA decode path (align2act.llm.fast); transformers: the reference; auto: fast where it applies
    backend: str = setting("auto", choices=("auto", "fast", "transformers"))
    # torch intra-op threads while decoding (restored after each call); one suits a small model's tiny
    # matrix products and a shared machine, where extra threads mostly wait for each other. None: torch's own
    num_threads: int | None = setting(1, ge=1)

    def __post_init__(self) -> None:
        validate(self)


ATTENTION = ("q_proj", "k_proj", "v_proj", "o_proj")
MLP = ("gate_proj", "up_proj", "down_proj")


@dataclass(frozen=True)
class LoraSettings:
    """LoRA as in the paper (rank 16 on the attention and MLP projections, RMSNorm weights, biases)."""

    rank: int = setting(16, ge=1)
    alpha: float = setting(16.0, gt=0)
    dropout: float = setting(0.05, ge=0, lt=1)
    target_modules: tuple[str, ...] = setting(ATTENTION + MLP, min_len=1)
    train_norms: bool = True  # RMSNorm weights trained (through peft's modules_to_save)
    bias: str = setting("all", choices=("none", "all", "lora_only"))

    def __post_init__(self) -> None:
        validate(self)


@dataclass
class TrainConfig:
    __config_dir__ = "train"  # named configs: align2act/configs/train/<name>.yaml

    data: str = "data.jsonl"
    output_dir: str = "runs/llm"
    model: str = "embedded"  # embedded | tiny | path to an HF model folder
    model_config: dict[str, bool | int | float | str] = field(default_factory=lambda: {
        "hidden_size": 256, "intermediate_size": 768, "num_hidden_layers": 4, "num_attention_heads": 8,
        "num_key_value_heads": 4})
    tokenizer: str | None = None  # a tokenizer folder; None = the model's own, or trained on the corpus
    tokenizer_vocab: int = setting(1024, ge=1)
    lora: LoraSettings | None = None  # None: every weight is trained; a mapping (even {}): LoRA
    add_biases: bool = False  # load a LLaMA with attention_bias/mlp_bias = True (zero-initialised)
    max_tokens: int = setting(2048, ge=1)
    epochs: float = setting(6.0, gt=0)
    max_steps: int | None = setting(None, ge=1)  # optimizer steps; caps epochs
    stop_after: int | None = setting(None, ge=1)  # stop (with a checkpoint) after this many steps now
    batch_size: int = setting(1, ge=1)
    grad_accum: int = setting(2, ge=1)
    lr: float = setting(5e-5, gt=0)
    min_lr: float = setting(5e-6, gt=0)
    weight_decay: float = setting(0.02, ge=0)
    grad_clip: float = setting(2.0, gt=0)
    warmup_epochs: float = setting(1.0, ge=0)
    warmup_steps: int | None = setting(None, ge=0)  # overrides warmup_epochs
    dtype: str = setting("fp32", choices=DTYPE_NAMES)  # weights as loaded (bf16: a large model's memory halved)
    # auto: bf16 autocast on a GPU with bf16, none on the CPU (accelerate's mixed_precision)
    mixed_precision: str = setting("auto", choices=("auto", "no", "bf16", "fp16"))
    device: str = setting("auto", choices=("auto", "cpu"))  # auto: accelerate's device (a GPU when present)
    seed: int = 0
    save_every: int = setting(200, ge=0)  # optimizer steps between checkpoints (0: only at the end)
    log_every: int = setting(10, ge=1)
    num_threads: int | None = setting(None, ge=1)
    resume: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        validate(self)
        for name in ("data", "output_dir", "model"):  # paths may start with ~ (e.g. ~/.cache/align2act/...)
            value = getattr(self, name)
            if isinstance(value, str) and value.startswith("~"):
                setattr(self, name, os.path.expanduser(value))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        return load(cls, dict(data))

    @classmethod
    def load(cls, path: str | Path, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
        """A YAML file (or a name under align2act/configs/train/) over the defaults, then `overrides`."""
        config = load(cls, path)
        return overlay(config, overrides) if overrides else config
