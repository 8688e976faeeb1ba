"""The scorer's collision gate follows nuPlan's at-fault rule for a stopped agent: hitting it is the ego's fault
even when the agent's centre is behind the ego's (a long truck beside the ego that it turns into too early)."""

import numpy as np
import pytest

from shield import ShieldConfig, score_proposals
from shield.check import PreparedScene
from tests.builders import ego_spec, moving_agents, road_map

TRUCK = (10.0, 2.5)
TIMES = 0.2 * np.arange(1, 41)


def _candidates(v=2.0):
    """Straight on at y = 0, and the same veering 1.5 m right within 2 s (into the truck beside the ego)."""
    x = v * TIMES
    y_veer = -1.5 * np.clip(TIMES / 2.0, 0.0, 1.0)
    straight = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    veer = np.stack([x, y_veer, np.arctan(np.gradient(y_veer, x))], axis=1)
    return np.stack([straight, veer])


@pytest.mark.parametrize("truck_vx, veer_gate", [(0.0, 0.0), (2.0, 1.0)])
def test_a_stopped_truck_beside_the_ego_is_hit_at_fault_a_moving_one_from_behind_is_not(truck_vx, veer_gate):
    # truck centre 4.5 m behind the ego's box centre (x = 1.46), its front 2 m ahead of the rear axle, its
    # left edge 0.15 m right of the ego's side; a moving truck keeps pace with the ego
    agents = moving_agents([(-3.0, -2.55, 0.0, truck_vx, 0, TRUCK)])
    prep = PreparedScene(ego_spec(v=2.0), agents, None, road_map())
    scores = score_proposals(prep, TIMES, _candidates(), ShieldConfig())
    assert scores.gate[0] == 1.0                      # driving on beside it is no collision
    assert scores.gate[1] == veer_gate                # turning into it is (stopped) or a rear-end hit (moving)
