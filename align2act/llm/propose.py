"""Scene -> prompt -> model -> text -> Proposal | ParseFailure: the LLM stage of the planner."""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..scene import Scene
from .chain import ParseFailure, Proposal, parse
from .model import GenerationConfig, GenerationResult, Generator
from .prompt import Prompt, PromptConfig, build_prompt


@dataclass
class ProposalResult:
    proposal: Proposal | ParseFailure
    prompt: Prompt
    generation: GenerationResult
    prompt_s: float = 0.0  # building the prompt (the model's time is generation.seconds)
    parse_s: float = 0.0  # parsing the answer

    @property
    def ok(self) -> bool:
        return isinstance(self.proposal, Proposal)

    def hazard_agent_ids(self) -> list[int | None]:
        """Scene agent ids of the hazards the model named (`aK` -> prompt.agent_ids[K]; None if K is unknown)."""
        if not self.ok:
            return []
        ids = self.prompt.agent_ids
        return [int(ids[h.index]) if 0 <= h.index < len(ids) else None for h in self.proposal.hazards]


class LLMProposer:
    """Wraps a Generator with the prompt config; `propose(scene)` never raises on model output."""

    def __init__(self, generator: Generator, prompt_config: PromptConfig = PromptConfig()):
        self.generator, self.prompt_config = generator, prompt_config
        generator.frame_mode, generator.chain = prompt_config.frame_mode, prompt_config.chain

    def propose(self, scene: Scene, user_instruction: str | None = None,
                config: GenerationConfig | None = None) -> ProposalResult:
        t0 = time.perf_counter()
        prompt = build_prompt(scene, self.prompt_config, user_instruction)
        t1 = time.perf_counter()
        gen = self.generator.generate(prompt.instruction, prompt.input, config)
        t2 = time.perf_counter()
        proposal = parse(gen.text, self.prompt_config.frame_mode, prompt.route_centerline,
                         chain=self.prompt_config.chain)
        return ProposalResult(proposal, prompt, gen, t1 - t0, time.perf_counter() - t2)
