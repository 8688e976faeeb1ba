"""Model card of a trained model: data, training steps, loss curve (PNG), held-out scores, speed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..atomic import atomic_output, write_atomic


def plot_losses(losses: list[float], path: Path, smooth: int = 20) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loss = np.asarray(losses, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(np.arange(1, len(loss) + 1), loss, color="#bbbbbb", lw=0.8, label="per step")
    if len(loss) >= smooth:
        k = np.ones(smooth) / smooth
        ax.plot(np.arange(smooth, len(loss) + 1), np.convolve(loss, k, mode="valid"), color="#4c72b0",
                label=f"mean of {smooth}")
    ax.set_yscale("log")
    ax.set_xlabel("optimizer step")
    ax.set_ylabel("loss (answer tokens)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    return path


def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def write_model_card(model_dir: Path, train_config: dict, losses: list[float], data_card: dict,
                     eval_lines: dict, closed_loop: str | None = None, notes: str = "") -> Path:
    """MODEL_CARD.md in `model_dir`, with loss_curve.png beside it."""
    model_dir = Path(model_dir)
    plot_losses(losses, model_dir / "loss_curve.png")
    cfg = json.loads((model_dir / "config.json").read_text())
    n_params = _count_params(cfg)
    per_type = "\n".join(f"| {k} | {v} |" for k, v in sorted(data_card.get("per_type", {}).items()))
    e = eval_lines
    acc = ", ".join(f"{k} {v:.2f}" for k, v in e.get("accuracy", {}).items())
    text = f"""# Align2Act embedded default model

A LLaMA-architecture causal LM (`LlamaForCausalLM`, {cfg.get('num_hidden_layers')} layers, hidden
{cfg.get('hidden_size')}, {cfg.get('num_attention_heads')} heads / {cfg.get('num_key_value_heads')} KV heads,
vocabulary {cfg.get('vocab_size')}: a byte-level BPE trained on the corpus, digits one token each;
~{n_params / 1e6:.1f} M parameters) trained from scratch by this project on its own data, on a 2-core CPU.
It reads the Align2Act prompt and writes the Align2ActChain and 16 poses (frame:
`{data_card.get('prompt_config', {}).get('frame_mode')}`; see `prompt_config.json`, which the planner uses
to prompt it exactly as it was trained).

## Data
{data_card.get('samples')} prompt/answer pairs from {data_card.get('scenarios_read')} generated `builtin-train`
scenarios (seeds disjoint from `builtin-test14`), {data_card.get('data_config', {}).get('frames_per_scenario')}
frames per scenario, labels computed by rules from the logged expert future with the shield's geometry.
Prompt config: `{json.dumps(data_card.get('prompt_config', {}))}`.

| scenario type | samples |
|---|---|
{per_type}

## Training
{len(losses)} optimizer steps, batch {train_config.get('batch_size')} x accumulation {train_config.get('grad_accum')},
AdamW lr {train_config.get('lr')} -> {train_config.get('min_lr')} cosine with {train_config.get('warmup_steps')}
warm-up steps, weight decay {train_config.get('weight_decay')}, grad clip {train_config.get('grad_clip')},
{train_config.get('dtype')}, seed {train_config.get('seed')}; loss on the answer tokens only.
Final loss (mean of the last 20 steps): {_fmt(float(np.mean(losses[-20:])) if losses else float('nan'), 3)}.

![loss curve](loss_curve.png)

## Held-out open-loop scores (`builtin-test14`, never seen in training)
{e.get('samples')} frames, greedy decoding with the grammar constraint.

| | ADE (m) | FDE (m) |
|---|---|---|
| this model | {_fmt(e.get('ade'))} | {_fmt(e.get('fde'))} |
| constant velocity | {_fmt(e.get('cv_ade'))} | {_fmt(e.get('cv_fde'))} |

Parse failures: {e.get('parse_failures')} of {e.get('samples')}. Hazards: precision
{_fmt(e.get('hazard_precision'))}, recall {_fmt(e.get('hazard_recall'))}. Chain fields equal to the label:
{acc}. Speed on this 2-core CPU: {_fmt(e.get('tokens_per_s'), 1)} tokens/s, {_fmt(e.get('ms_per_plan_p50'), 0)} ms per
plan (p50).
{closed_loop or ''}
{notes}
"""
    path = model_dir / "MODEL_CARD.md"
    write_atomic(path, text)
    return path


def _count_params(cfg: dict) -> int:
    """Parameter count of a LLaMA config (tied or untied embeddings)."""
    h, i, layers = cfg["hidden_size"], cfg["intermediate_size"], cfg["num_hidden_layers"]
    v = cfg["vocab_size"]
    heads, kv = cfg["num_attention_heads"], cfg.get("num_key_value_heads", cfg["num_attention_heads"])
    hd = cfg.get("head_dim", h // heads)
    attn = h * heads * hd * 2 + h * kv * hd * 2
    per_layer = attn + 3 * h * i + 2 * h
    emb = v * h * (1 if cfg.get("tie_word_embeddings", False) else 2)
    return layers * per_layer + emb + h
