"""The language-model stage: prompt, Align2ActChain grammar, labels, model loading, LoRA, data, training.

This package's `__init__` stays torch-free: `prompt`, `chain`, `labels` and `data` are pure numpy/text;
`model`, `constrained`, `lora`, `train` and `tokenizer` import torch/transformers when they are imported.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "Proposal": "chain", "ParseFailure": "chain", "Chain": "chain", "Hazard": "chain", "parse": "chain",
    "render": "chain", "FrameMode": "chain",
    "PromptConfig": "prompt", "Prompt": "prompt", "build_prompt": "prompt",
    "chain_labels": "labels", "sample_from_scenario": "labels",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
