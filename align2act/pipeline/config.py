"""Configuration of the Align2Act pipeline: which stages run (ablations) and how, one nested dataclass.

`PipelineConfig` composes the stage configs: `llm` (model, prompt, decoding), `shield` (a ShieldConfig) and
`mpc` (an MPCConfig), each with its `enabled` switch. A YAML file holds only what differs from the defaults,
e.g. `configs/pipeline/no_llm.yaml` is `llm: {enabled: false}`; `shield:` and `mpc:` may also name a file
(a path, or a named config such as `mpc: casadi`). Loaded by the project's one config loader
(`align2act.core.config`): types and ranges checked, unknown keys rejected, file, key and value named.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mpc
import shield

from ..core.config import from_mapping, load, setting, validate
from ..llm.config import DTYPE_NAMES, GenerationConfig
from ..llm.prompt import PromptConfig
from .select import SelectionConfig


@dataclass
class LLMStageConfig:
    enabled: bool = True
    model: str | None = None  # HF folder, "embedded" or "smollm2"; None = the embedded default
    adapter: str | None = None  # peft LoRA folder (safetensors) on top of `model`
    dtype: str = setting("fp32", choices=DTYPE_NAMES)  # bf16 measured 8x slower on a CPU without AVX-512
    replan_every: int = setting(10, ge=1)  # simulation steps between LLM calls; shield and MPC run every step
    # Keys changed from the prompt the model was trained with (the PromptConfig saved beside it): a model must
    # be prompted the way it was trained, so only what is given here differs.
    prompt: dict[str, Any] = setting(default_factory=dict, overlay_of=PromptConfig)
    generation: GenerationConfig = field(default_factory=GenerationConfig)

    def __post_init__(self) -> None:
        validate(self)


@dataclass
class ShieldStageConfig(shield.ShieldConfig):
    """The shield's config, and whether the shield runs at all."""

    enabled: bool = True


@dataclass
class MPCStageConfig(mpc.MPCConfig):
    """The MPC's config, and whether it runs (off: the shield's trajectory is resampled, not smoothed)."""

    enabled: bool = True
    # N = 16 knots at 0.5 s, the plan's own grid (DESIGN §10 budgets the MPC at N = 16): one bicycle step per
    # 0.5 s is accurate to micrometres, and the planner rolls the held inputs out at 0.1 s for the tracker
    dt: float = setting(0.5, gt=0)


@dataclass
class PipelineConfig:
    __config_dir__ = "pipeline"  # named configs: align2act/configs/pipeline/<name>.yaml

    llm: LLMStageConfig = field(default_factory=LLMStageConfig)
    shield: ShieldStageConfig = field(default_factory=ShieldStageConfig)
    mpc: MPCStageConfig = field(default_factory=MPCStageConfig)
    # With the MPC on, the rule proposals take the ego's lateral error out within this curvature (1/m), unless
    # the shield config sets its own `proposals.error_blend_curvature` (> 0). 0: as the shield config says.
    mpc_error_blend_curvature: float = setting(0.1, ge=0)
    # The rule proposals pass a lane blocked by something that will not move, in a parallel lane of the same
    # direction (shield.ProposalConfig.pass_blocked; the `rules` plan the selection compares with does not)
    pass_blocked: bool = True
    # ... and pass the front of a long vehicle standing beside the path slowly: someone may step out from
    # behind it (shield.ProposalConfig.occluder_caution; the selection's scorer gates plans that do not)
    occluder_caution: bool = True
    # the executed plan is chosen among the LLM's and the rule proposals' candidates (needs the shield)
    selection: SelectionConfig = field(default_factory=SelectionConfig)

    def __post_init__(self) -> None:
        validate(self)

    @classmethod
    def from_dict(cls, data: dict, where: str | None = None) -> PipelineConfig:
        return from_mapping(cls, data, source=where)

    @classmethod
    def from_yaml(cls, path: str | Path) -> PipelineConfig:
        return load(cls, Path(path))


def load_pipeline_config(config: str | Path | dict | PipelineConfig | None) -> PipelineConfig:
    """A PipelineConfig from a path, a dict, a name under align2act/configs/pipeline/, or None (defaults)."""
    return load(PipelineConfig, config)
