"""The `idm` planner and the reactive IDM agents give the values they gave before the IDM moved to
align2act.core.idm (recorded from commit 0f370ff): ego and agent positions every 3 s in closed loop. The
reactive values were recorded again when the agents took nuPlan's IDM agents' exact semantics (the free
road ends where nuPlan's route does, the gap is measured from the projected footprint; a few mm)."""

import numpy as np

from align2act.sim import simulate
from align2act.sim.planners import IDMPlanner
from tests.builders import straight_lead_scenario


def test_idm_planner_follows_a_lead_as_recorded():
    h = simulate(straight_lead_scenario(ego_speed=12.0, lead_gap=20.0, lead_speed=6.0), IDMPlanner(),
                 mode="nonreactive")
    np.testing.assert_allclose(h.ego_states[::30, 0],
                               [-0.000000000, 26.194228724, 41.625538007, 57.696830843, 75.154499143], atol=1e-6)


def test_reactive_idm_agent_as_recorded():
    h = simulate(straight_lead_scenario(ego_speed=10.0, lead_gap=30.0, lead_speed=8.0), IDMPlanner(), mode="reactive")
    np.testing.assert_allclose(h.ego_states[::30, 0],
                               [0.000000000, 30.025582982, 61.686925016, 96.261970067, 133.572891964], atol=1e-6)
    np.testing.assert_allclose(h.agent_states[::30, 0, 0],
                               [30.000000000, 57.788614472, 92.302517782, 131.467302853, 173.321885771], atol=1e-6)
