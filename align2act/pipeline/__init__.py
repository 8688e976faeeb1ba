"""The planner pipeline (proposal -> shield -> MPC) and the planners it registers with the simulator."""

from ..sim.planners import register_planner
from .rules_planner import RulesPlanner

register_planner("rules", RulesPlanner, overwrite=True)
