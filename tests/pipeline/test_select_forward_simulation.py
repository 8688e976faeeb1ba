"""The selection scores where the tracked ego would go, not the plan's own poses (PDM-Closed's forward
simulation): a plan that stays on the road, handed to a lagging tracker from a state it cannot follow it
from, leaves the road, and loses to one the tracker can follow."""

import numpy as np

from align2act.pipeline.select import Candidate, SelectionConfig, select_candidate
from align2act.scene import EgoState
from align2act.sim.batch_tracking import track_plans
from shield import EgoSpec, PreparedScene, ShieldConfig
from tests.builders import road_map

T = 0.1 * np.arange(81)
Y0, STEER, V = -3.0, -0.15, 10.0  # near the right edge of the road (y = -5.25), wheels turned right


def _setup():
    ego = EgoState.from_values(0.0, Y0, 0.0, speed=V, steering=STEER, yaw_rate=V * np.tan(STEER) / 3.089)
    prep = PreparedScene(EgoSpec(ego.pose.copy(), V, 0.0), None, None, road_map())
    straight = np.column_stack([V * T, np.full_like(T, Y0), np.zeros_like(T)])
    u = np.clip(V * T / 30.0, 0.0, 1.0)  # back to the lane centre over 30 m
    y = Y0 * (1.0 - (3 * u ** 2 - 2 * u ** 3))
    back = np.column_stack([V * T, y, np.arctan(np.gradient(y, V * T))])
    return ego, prep, [Candidate("llm", "llm", straight, None), Candidate("rules", "rules", back, None)]


def test_both_plans_stay_on_the_road_but_the_tracked_straight_one_does_not():
    ego, prep, cands = _setup()
    half_width = 0.5 * prep.ego.width
    assert all(c.poses[:, 1].min() - half_width > -5.25 for c in cands)
    sim = track_plans(ego.state, np.stack([c.poses for c in cands]), 80)
    assert sim[0, :, 1].min() - half_width < -5.25 - 0.3     # beyond nuPlan's 0.3 m tolerance
    assert sim[1, :, 1].min() - half_width > -5.25


def test_forward_simulation_changes_the_choice():
    ego, prep, cands = _setup()
    plain = select_candidate(prep, T, cands, ShieldConfig(), SelectionConfig(forward_simulation=False),
                             state=ego.state)
    simulated = select_candidate(prep, T, cands, ShieldConfig(), SelectionConfig(), state=ego.state)
    assert plain.name == "llm" and plain.totals[0] > 0.9      # on its own poses the LLM's plan looks fine
    assert simulated.totals[0] == 0.0 and simulated.totals[1] > 0.9
    assert simulated.name == "rules"


def test_without_a_state_the_plans_are_scored_as_they_are():
    ego, prep, cands = _setup()
    a = select_candidate(prep, T, cands, ShieldConfig(), SelectionConfig())
    b = select_candidate(prep, T, cands, ShieldConfig(), SelectionConfig(forward_simulation=False),
                         state=ego.state)
    np.testing.assert_array_equal(a.totals, b.totals)
