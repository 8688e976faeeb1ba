"""Closed-loop simulator with nuPlan's semantics (DESIGN §7).

`simulate(scenario, planner, mode=...)` -> `SimulationHistory`; controllers in `controller`, agents in
`agents`, baseline planners and the planner registry in `planners`.
"""

from .history import PlannerFailure, SimulationHistory
from .planners import (
                       ConstantVelocityPlanner,
                       IDMPlanner,
                       LogReplayPlanner,
                       get_planner,
                       planner_names,
                       register_planner,
)
from .simulator import MODES, braking_plan, simulate

__all__ = [
    "MODES", "ConstantVelocityPlanner", "IDMPlanner", "LogReplayPlanner", "PlannerFailure", "SimulationHistory",
    "braking_plan", "get_planner", "planner_names", "register_planner", "simulate",
]
