"""The `rules` planner: the shield's rule-based proposals scored by the shield's rules (PDM-Closed idea),
run with no LLM. It is the strong baseline and the fallback of the LLM pipeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import shield

from ..planning import Plan, Planner
from ..scene import Scene
from .shield_adapter import scene_to_shield


class RulesPlanner(Planner):
    name = "rules"

    def __init__(self, config: str | Path | dict | shield.ShieldConfig | None = None):
        """`config`: a ShieldConfig, a mapping over the defaults, a YAML path or a named shield config
        (`rules:NAME` on the command line); None: the defaults."""
        self.config = shield.load_config(config)

    def plan(self, scene: Scene) -> Plan:
        inputs = scene_to_shield(scene)
        best = shield.plan_with_rules(inputs.ego, inputs.map, inputs.agents, inputs.lights, self.config)
        times = np.concatenate([[0.0], best.times])
        poses = np.concatenate([scene.ego.pose[None], best.poses])
        speeds = np.concatenate([[scene.ego.speed], best.speeds])
        return Plan(times, poses, speeds, info={"score": best.score, "lateral_offset": best.lateral_offset,
                                                "speed_fraction": best.speed_fraction})
