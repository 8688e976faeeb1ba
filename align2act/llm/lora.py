"""LoRA as in the paper, with peft: rank 16 on the attention and MLP projections, RMSNorm weights trained
(through `modules_to_save`, which `save_pretrained` keeps — plain `requires_grad` is lost), biases via
`bias="all"` (LLaMA has none unless loaded with `attention_bias=True, mlp_bias=True`). Adapters are
safetensors."""

from __future__ import annotations

from pathlib import Path

from .config import ATTENTION, MLP, LoraSettings

NORMS = ("input_layernorm", "post_attention_layernorm", "norm")


def apply_lora(model, settings: LoraSettings = LoraSettings()):
    """Wrap `model` in a peft LoRA model; only adapters, norms (and biases) are trainable."""
    from peft import LoraConfig, get_peft_model

    cfg = LoraConfig(r=settings.rank, lora_alpha=settings.alpha, lora_dropout=settings.dropout,
                     target_modules=list(settings.target_modules), bias=settings.bias,
                     modules_to_save=list(NORMS) if settings.train_norms else None, task_type="CAUSAL_LM")
    return get_peft_model(model, cfg)


def count_parameters(model) -> tuple[int, int]:
    """(trainable, total) parameters."""
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    total = sum(p.numel() for p in model.parameters())
    return trainable, total


def report_trainable(model, printer=print) -> int:
    trainable, total = count_parameters(model)
    printer(f"trainable parameters: {trainable:,} of {total:,} ({100.0 * trainable / max(total, 1):.3f} %)")
    return trainable


def lora_parameter_count(config, settings: LoraSettings = LoraSettings()) -> int:
    """Trainable parameters of `apply_lora` on a LLaMA-shaped config, by formula (no weights allocated).

    Per layer: r * (in + out) per targeted projection; 2 * hidden for the two RMSNorms; plus the final
    norm; plus every bias the config has (`attention_bias`, `mlp_bias`) when `bias != "none"`."""
    h = config.hidden_size
    inter = config.intermediate_size
    heads = config.num_attention_heads
    kv = getattr(config, "num_key_value_heads", None) or heads
    hd = getattr(config, "head_dim", None) or h // heads
    shapes = {"q_proj": (h, heads * hd), "k_proj": (h, kv * hd), "v_proj": (h, kv * hd), "o_proj": (heads * hd, h),
              "gate_proj": (h, inter), "up_proj": (h, inter), "down_proj": (inter, h)}
    per_layer = sum(settings.rank * (i + o) for name, (i, o) in shapes.items() if name in settings.target_modules)
    if settings.train_norms:
        per_layer += 2 * h
    if settings.bias != "none":
        if getattr(config, "attention_bias", False):
            per_layer += sum(shapes[n][1] for n in ATTENTION)
        if getattr(config, "mlp_bias", False):
            per_layer += sum(shapes[n][1] for n in MLP)
    return config.num_hidden_layers * per_layer + (h if settings.train_norms else 0)


def llama2_7b_config(biases: bool = False):
    """LLaMA-2-7B's shape (for the parameter count; nothing is downloaded)."""
    from transformers import LlamaConfig

    return LlamaConfig(vocab_size=32000, hidden_size=4096, intermediate_size=11008, num_hidden_layers=32,
                       num_attention_heads=32, num_key_value_heads=32, attention_bias=biases, mlp_bias=biases)


def save_adapter(model, path: str | Path) -> Path:
    """Save the peft adapter (LoRA weights, norms, biases) as safetensors."""
    path = Path(path)
    model.save_pretrained(path, safe_serialization=True)
    if not (path / "adapter_model.safetensors").exists():
        raise RuntimeError(f"adapter at {path}: no adapter_model.safetensors was written")
    return path


def load_adapter(model, path: str | Path, trainable: bool = False):
    from peft import PeftModel

    from .model import check_safetensors

    path = Path(path).expanduser()
    if not path.is_dir():
        raise ValueError(f"adapter path: {str(path)!r} is not a folder")
    weights = path / "adapter_model.safetensors"
    if not weights.exists():
        pickled = (" (adapter_model.bin is refused: pickled weights can run code)"
                   if (path / "adapter_model.bin").exists() else "")
        raise ValueError(f"adapter path: {str(path)!r} has no adapter_model.safetensors{pickled}")
    if not (path / "adapter_config.json").is_file():
        raise ValueError(f"adapter path: {str(path)!r} has no adapter_config.json")
    check_safetensors(weights)  # peft reads safetensors whenever the file is there, never the pickle
    try:
        return PeftModel.from_pretrained(model, path, is_trainable=trainable)
    except (OSError, RuntimeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: cannot load the adapter ({type(exc).__name__}: {str(exc).strip()[:300]})") from None
