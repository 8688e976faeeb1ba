"""The planner pipeline (proposal -> shield -> MPC); `align2act.sim.planners` registers its planners by name."""

from .config import PipelineConfig, load_pipeline_config
from .planner import Align2ActPlanner
from .rules_planner import RulesPlanner

__all__ = ["Align2ActPlanner", "PipelineConfig", "RulesPlanner", "load_pipeline_config"]
