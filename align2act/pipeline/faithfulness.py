"""The chain of a held-out sample checked against its scene, as the planner checks every LLM call.

`llm evaluate` scores a model's chain against the labels; a label can itself be a choice (which hazard the
expert reacted to), while the scene states facts. `SceneChecker` rebuilds the sample's scene from its scenario
and frame and runs `verify_chain` with the shield's view of it (the same lane-change allowances the planner
gives), so the open-loop numbers say how often the model contradicts what the prompt's scene shows.
"""

from __future__ import annotations

from collections.abc import Mapping

import shield

from ..llm.chain import Proposal
from ..llm.labels import Sample
from ..llm.prompt import PromptConfig
from ..scenario import Scenario
from .config import load_pipeline_config
from .shield_adapter import scene_to_shield
from .verify import Verification, VerifyConfig, passing_lane_changes, verify_chain


class SceneChecker:
    """`checker(sample, proposal) -> Verification` for `llm.evaluate.evaluate(..., check=checker)`.

    `scenarios`: token -> Scenario of every sample's scenario; `prompt_config`: the model's prompt (its agent
    count and turn lookahead decide which scene the prompt showed); `rules_config`: the shield config whose
    rule proposals say which lanes can be passed (default: the default pipeline's)."""

    def __init__(self, scenarios: Mapping[str, Scenario], prompt_config: PromptConfig,
                 rules_config: shield.ShieldConfig | None = None, verify_config: VerifyConfig | None = None):
        self.scenarios = scenarios
        self.prompt_config = prompt_config
        self.rules_config = rules_config or load_pipeline_config("default").shield
        self.verify_config = verify_config or VerifyConfig()

    def __call__(self, sample: Sample, proposal: Proposal) -> Verification:
        scenario = self.scenarios.get(sample.scenario_token)
        if scenario is None:
            raise KeyError(f"sample of scenario {sample.scenario_token!r} (frame {sample.frame}): its scenario was "
                           f"not given to the SceneChecker")
        scene = scenario.scene_at(sample.frame, max_agents=self.prompt_config.max_agents)
        inputs = scene_to_shield(scene)
        prep = shield.PreparedScene(inputs.ego, inputs.agents, inputs.lights, inputs.map)
        return verify_chain(scene, proposal.chain, sample.prompt.agent_ids, proposal.poses, self.verify_config,
                            self.prompt_config, passing_lane_changes(prep, self.rules_config))
