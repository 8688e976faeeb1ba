"""Configuration of the Align2Act pipeline: which stages run (ablations) and how."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

from .select import SelectionConfig

REPO_CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@dataclass
class LLMStageConfig:
    enabled: bool = True
    model: str | None = None  # HF folder; None = the embedded default
    adapter: str | None = None  # peft LoRA folder (safetensors)
    replan_every: int = 10  # simulation steps between LLM calls; shield and MPC run at every step
    temperature: float = 0.0
    top_p: float = 0.75
    constrained: bool = True
    max_new_tokens: int = 400


@dataclass
class PipelineConfig:
    llm: LLMStageConfig = field(default_factory=LLMStageConfig)
    shield: bool = True
    shield_config: str | None = None  # path to a configs/shield/*.yaml (None = defaults)
    mpc: bool = True
    mpc_config: str | None = None  # path to a configs/mpc/*.yaml (None = defaults)
    # With the MPC on, the rule proposals take the ego's lateral error out within this curvature (1/m), unless
    # the shield config sets its own `proposals.error_blend_curvature` (> 0). 0: as the shield config says.
    mpc_error_blend_curvature: float = 0.1
    # the executed plan is chosen among the LLM's and the rule proposals' candidates (needs the shield)
    selection: SelectionConfig = field(default_factory=SelectionConfig)

    @classmethod
    def from_dict(cls, data: dict, where: str = "pipeline config") -> PipelineConfig:
        data = dict(data or {})
        _reject_unknown(data, cls, where)
        llm = data.pop("llm", {}) or {}
        if not isinstance(llm, dict):
            raise ValueError(f"{where}: field 'llm' must be a mapping, got {llm!r}")
        _reject_unknown(llm, LLMStageConfig, f"{where}: llm")
        sel = data.pop("selection", {}) or {}
        if not isinstance(sel, dict):
            raise ValueError(f"{where}: field 'selection' must be a mapping, got {sel!r}")
        _reject_unknown(sel, SelectionConfig, f"{where}: selection")
        return cls(llm=LLMStageConfig(**llm), selection=SelectionConfig(**sel), **data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> PipelineConfig:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"pipeline config: no such file {str(path)!r}")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML ({exc})") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping at the top level")
        return cls.from_dict(data, str(path))


def _reject_unknown(data: dict, cls, where: str) -> None:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{where}: unknown field {unknown[0]!r} (known: {', '.join(sorted(known))})")


def load_pipeline_config(config: str | Path | dict | PipelineConfig | None) -> PipelineConfig:
    """A PipelineConfig from a path, a dict, a name under configs/pipeline/, or None (defaults)."""
    if config is None:
        return PipelineConfig()
    if isinstance(config, PipelineConfig):
        return config
    if isinstance(config, dict):
        return PipelineConfig.from_dict(config)
    path = Path(config)
    if not path.exists() and (REPO_CONFIGS / "pipeline" / f"{config}.yaml").is_file():
        path = REPO_CONFIGS / "pipeline" / f"{config}.yaml"
    return PipelineConfig.from_yaml(path)
