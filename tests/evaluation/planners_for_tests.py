"""Planners that misbehave on purpose, registered by the evaluation tests. They live in an importable module
(not a test file) so that spawned workers receive them from the parent's registry by reference."""

from __future__ import annotations

import time
from pathlib import Path

from align2act.sim.planners import ConstantVelocityPlanner, register_planner


class InterruptingPlanner(ConstantVelocityPlanner):
    """Constant velocity; on scenario `red_light` it raises KeyboardInterrupt (Ctrl-C inside a job) while the
    file named by its config exists."""

    name = "interrupting"

    def __init__(self, config: str = ""):
        self.marker = Path(config)

    def plan(self, scene):
        if scene.iteration == 2 and self.token == "red_light" and self.marker.exists():
            raise KeyboardInterrupt
        return super().plan(scene)

    def initialize(self, initialization) -> None:
        super().initialize(initialization)
        self.token = initialization.scenario_token


class SleepyPlanner(ConstantVelocityPlanner):
    """Constant velocity, except that step 2 sleeps 3 s (past any step time limit the tests set)."""

    name = "sleepy"

    def plan(self, scene):
        if scene.iteration == 2:
            time.sleep(3.0)
        return super().plan(scene)


class ConfiguredPlanner(ConstantVelocityPlanner):
    """Constant velocity with a configuration read from the YAML file its spec names (it changes nothing of
    the driving: only the fingerprint of what was run)."""

    name = "configured"

    def __init__(self, config: str = ""):
        import yaml

        self.config = yaml.safe_load(Path(config).read_text())


def register() -> None:
    register_planner("interrupting", InterruptingPlanner, overwrite=True)
    register_planner("sleepy", SleepyPlanner, overwrite=True)
    register_planner("configured", ConfiguredPlanner, overwrite=True)
