"""Compile (or load from numba's cache) the planners' compiled loops before any timed planner step.

A step time limit measures the planner, not numba: the first call of a kernel in a process compiles it (seconds
on a fresh machine) or loads it from the cache (about 0.1-0.8 s with numba's import), and either would be
charged to the first step that happens to run it (`align2act.core.jit`)."""

from __future__ import annotations

_done = False


def warm_up_kernels() -> None:
    """Once per process: one step of the non-LLM pipeline on a hand-built scene (a lead car, a route), which
    runs the kernels the rule planner and the pipeline use with the argument types they use, and the lane-line
    crossings on a two-point path."""
    global _done
    if _done:
        return
    import numpy as np

    from shield.geometry import path_crossings

    from ..pipeline import Align2ActPlanner
    from ..scenarios.registry import get_scenario

    scenario = get_scenario("handbuilt/straight_lead_car")
    Align2ActPlanner("no_llm").plan(scenario.scene_at(0))
    # lane lines are crossed only where a path meets one: not in this scene
    path_crossings(np.zeros((2, 2)), np.zeros((1, 2, 2)))
    _done = True
