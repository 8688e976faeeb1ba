"""Align2Act inside nuplan-devkit: our planners as nuPlan `AbstractPlanner`s, and our maps as nuPlan maps.

Needs nuplan-devkit, which is not on the package index: install it from a checkout of its repository (see
the README, "Use with nuPlan"). The nuPlan objects -> ours conversion is `align2act.importers.nuplan`
(shared with the scenario importer); this package adds what needs the devkit's classes.
"""

from __future__ import annotations

INSTALL_HINT = ("align2act.nuplan needs nuplan-devkit, which is not on PyPI: `git clone "
                "https://github.com/motional/nuplan-devkit && pip install -e nuplan-devkit` (pins: README, "
                "'Use with nuPlan'), then `pip install -e .[nuplan]`")

try:
    import nuplan  # noqa: F401
    from nuplan.planning.simulation.planner.abstract_planner import AbstractPlanner  # noqa: F401
except ImportError as exc:
    raise ImportError(f"{INSTALL_HINT} ({exc})") from None

from .planner import Align2ActPlanner, Align2ActPlannerReport, Align2ActRulesPlanner  # noqa: E402

__all__ = ["INSTALL_HINT", "Align2ActPlanner", "Align2ActPlannerReport", "Align2ActRulesPlanner"]
