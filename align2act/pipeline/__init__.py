"""The planner pipeline (proposal -> shield -> MPC) and the planners it registers with the simulator."""

from ..sim.planners import register_planner
from .config import PipelineConfig, load_pipeline_config
from .planner import Align2ActPlanner
from .rules_planner import RulesPlanner

register_planner("rules", RulesPlanner, overwrite=True)
register_planner("align2act", Align2ActPlanner, overwrite=True)

__all__ = ["Align2ActPlanner", "PipelineConfig", "RulesPlanner", "load_pipeline_config"]
