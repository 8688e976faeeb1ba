"""Ego vehicle parameters; defined once in `align2act.core.vehicle`, re-exported here."""

from __future__ import annotations

from .core.vehicle import PACIFICA, VehicleParameters  # noqa: F401
