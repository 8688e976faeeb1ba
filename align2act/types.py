"""Enum indices shared by every stage; defined once in `align2act.core.types`, re-exported here."""

from __future__ import annotations

from .core.types import AGENT_STATE_DIM, EGO_STATE_DIM, AgentIndex, AgentType, BoundaryType, EgoIndex, LightState  # noqa: F401
