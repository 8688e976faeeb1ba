"""Align2Act safety shield: rules, corrections and rule-based proposals over numpy arrays (numpy + shapely)."""

from .check import CheckResult, PreparedScene, check_trajectory
from .config import ConfigError, ShieldConfig, config_from_dict, load_config
from .proposals import (
    ProposalSet,
    RulePlan,
    Scores,
    generate_rule_proposals,
    pass_offsets,
    plan_with_rules,
    plan_with_rules_multi,
    score_proposals,
)
from .shield import Shield
from .types import (
    AgentPredictions,
    AgentType,
    CandidateTrajectory,
    CollisionReport,
    EgoSpec,
    InterventionLevel,
    LaneBoundary,
    Level,
    LightState,
    Maneuver,
    Map,
    RouteCenterline,
    ShieldResult,
    Side,
    TrafficLights,
    Violation,
)
from .validate import (
    InvalidAgentsError,
    InvalidEgoError,
    InvalidLightsError,
    InvalidProposalError,
    ShieldInputError,
    validate_agents,
    validate_ego,
    validate_inputs,
    validate_lights,
    validate_proposal,
)

__all__ = [
    "AgentType", "AgentPredictions", "CheckResult", "CollisionReport", "ConfigError", "EgoSpec", "InterventionLevel",
    "InvalidAgentsError", "InvalidEgoError", "InvalidLightsError", "InvalidProposalError", "LaneBoundary", "Level",
    "LightState", "Maneuver", "Map", "PreparedScene", "CandidateTrajectory", "ProposalSet", "RouteCenterline",
    "RulePlan", "Scores",
    "Shield", "ShieldConfig", "ShieldInputError", "ShieldResult", "Side", "TrafficLights", "Violation",
    "check_trajectory", "config_from_dict", "generate_rule_proposals", "load_config", "plan_with_rules",
    "pass_offsets",
    "plan_with_rules_multi",
    "score_proposals", "validate_agents", "validate_ego", "validate_inputs", "validate_lights", "validate_proposal",
]
