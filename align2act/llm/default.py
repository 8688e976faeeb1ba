"""The embedded default model: where it lives, the prompt it was trained with, and a ready proposer.

The model folder holds an HF LLaMA checkpoint (safetensors), its tokenizer, `prompt_config.json` (the
PromptConfig of its training data — a model must be prompted the way it was trained) and `MODEL_CARD.md`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any

from ..atomic import write_atomic
from ..core.config import ConfigError, from_mapping, overlay
from .config import GenerationConfig
from .prompt import PromptConfig

EMBEDDED_DIR = Path(__file__).resolve().parents[1] / "assets" / "models" / "embedded"
PROMPT_CONFIG_FILE = "prompt_config.json"


def embedded_model_dir() -> Path:
    if not (EMBEDDED_DIR / "config.json").is_file():
        raise ValueError(f"the embedded default model is missing at {EMBEDDED_DIR} (this build ships none); "
                         "train one (`align2act train --config embedded_cpu`) or name a model with llm.model")
    return EMBEDDED_DIR


def resolve_model(name: str | Path | None) -> Path:
    """`None` or "embedded" -> the embedded default; "smollm2" -> the converted SmolLM2; else a folder."""
    if name is None or str(name) == "embedded":
        return embedded_model_dir()
    if str(name) == "smollm2":
        from . import smollm2

        path = smollm2.converted_path()
        if not (path / "config.json").exists():
            raise ValueError(f"SmolLM2 is not converted yet ({path}); run `align2act llm convert-smollm2`")
        return path
    path = Path(name)
    if not path.is_dir():
        raise ValueError(f"llm.model: {str(name)!r} is not a model folder")
    return path


def load_prompt_config(model_dir: Path) -> PromptConfig:
    """The PromptConfig saved beside a model, or the defaults when it has none."""
    path = Path(model_dir) / PROMPT_CONFIG_FILE
    if not path.is_file():
        return PromptConfig()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot be read as JSON ({exc})", source=str(path)) from None
    return from_mapping(PromptConfig, data, source=str(path))


def save_prompt_config(model_dir: Path, config: PromptConfig) -> Path:
    path = Path(model_dir) / PROMPT_CONFIG_FILE
    write_atomic(path, json.dumps({f.name: getattr(config, f.name) for f in fields(PromptConfig)}, indent=2))
    return path


def load_default_proposer(model: str | Path | None = None, adapter: str | Path | None = None,
                          generation: GenerationConfig | None = None, prompt: Mapping[str, Any] | None = None,
                          dtype: str = "fp32"):
    """An LLMProposer over the named model (the embedded default when None), prompted as it was trained
    (its saved PromptConfig) with the keys of `prompt` changed."""
    from .model import Generator, load_model
    from .propose import LLMProposer

    path = resolve_model(model)
    prompt_config = load_prompt_config(path)
    if prompt:
        prompt_config = overlay(prompt_config, prompt, prefix="llm.prompt")
    net, tok = load_model(path, dtype, adapter=adapter)
    return LLMProposer(Generator(net, tok, generation or GenerationConfig()), prompt_config)
