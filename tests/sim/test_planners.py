import numpy as np
import pytest

from align2act.frames import box_corners, rear_axle_to_center
from align2act.planning import Planner
from align2act.sim import get_planner, planner_names, register_planner, simulate
from align2act.sim.planners import ConstantVelocityPlanner, IDMPlanner
from align2act.types import EgoIndex
from tests.builders import red_light_scenario, straight_lead_scenario

FRONT = 5.176 - 1.127  # rear axle to front bumper


def _min_gap_to_lead(h):
    """Bumper-to-bumper distance to the (single) lead agent on the straight road, per step."""
    lead_rear = h.agent_states[:, 0, 0] - h.agent_sizes[0, 0] / 2
    return lead_rear - (h.ego_states[:, 0] + FRONT)


@pytest.mark.parametrize("controller", ["two_stage", "perfect"])
def test_idm_stops_behind_a_stopped_lead(controller):
    sc = straight_lead_scenario(ego_speed=10.0, lead_gap=35.0, lead_speed=0.0)
    h = simulate(sc, IDMPlanner(), mode="nonreactive", controller=controller)
    gap = _min_gap_to_lead(h)
    assert gap.min() > 0.0  # never touches it
    assert gap[-1] < 3.0  # but closes up
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] < 0.1
    assert not h.failures


def test_idm_follows_a_moving_lead_without_collision():
    sc = straight_lead_scenario(ego_speed=12.0, lead_gap=20.0, lead_speed=6.0)
    h = simulate(sc, IDMPlanner(), mode="nonreactive")
    gap = _min_gap_to_lead(h)
    assert gap.min() > 1.0
    assert abs(h.ego_states[-1, EgoIndex.VELOCITY_X] - 6.0) < 1.0


def test_constant_velocity_drives_into_the_stopped_lead():
    sc = straight_lead_scenario(ego_speed=10.0, lead_gap=35.0, lead_speed=0.0)
    h = simulate(sc, ConstantVelocityPlanner(), mode="nonreactive")
    assert _min_gap_to_lead(h).min() < 0.0


def test_idm_stops_before_a_red_light():
    sc = red_light_scenario(ego_speed=10.0, stop_x=40.0)
    h = simulate(sc, IDMPlanner(), mode="nonreactive")
    front = h.ego_states[:, 0] + FRONT
    assert front.max() < 40.0  # the stop line
    assert front[-1] > 35.0
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] < 0.1


def test_idm_uses_the_lane_speed_limit():
    sc = straight_lead_scenario(ego_speed=5.0, lead_gap=500.0)
    h = simulate(sc, IDMPlanner(), mode="nonreactive")
    assert h.plans[0].info["target_speed"] == 15.0
    assert h.ego_states[:, EgoIndex.VELOCITY_X].max() <= 15.0 + 0.2
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] > 10.0


def test_registry():
    assert {"log_replay", "constant_velocity", "idm"} <= set(planner_names())
    assert isinstance(get_planner("idm", scenario=None, unused=1), IDMPlanner)  # extra kwargs dropped
    sc = straight_lead_scenario()
    assert get_planner("log_replay", scenario=sc).scenario is sc

    class Mine(ConstantVelocityPlanner):
        name = "mine"

    register_planner("test_mine", lambda **kw: Mine())
    assert isinstance(get_planner("test_mine", scenario=sc), Planner)
    with pytest.raises(ValueError, match="already registered"):
        register_planner("test_mine", lambda: Mine())
    with pytest.raises(ValueError, match="unknown planner 'nope'"):
        get_planner("nope")


def test_idm_yields_to_a_crossing_pedestrian():
    from align2act.types import AgentType
    from tests.builders import START, constant_track, ego_log_from_speeds, make_scenario, straight_lane
    t = START + 100 + 90
    ego = ego_log_from_speeds(-8.0 * START * 0.1, np.full(t, 8.0))
    # Enters the lane (|y| < 1.75) at about t = 3 s, where the ego would be without braking.
    ped = constant_track(30.0, 1.2, t, y=-5.5 - 1.2 * START * 0.1, heading=np.pi / 2)
    sc = make_scenario([straight_lane(1, -100.0, 400.0)], ego, (1,),
                       agents=[{"states": ped, "type": AgentType.PEDESTRIAN, "size": (0.6, 0.6)}])
    h = simulate(sc, IDMPlanner(), mode="nonreactive")
    ego_c = rear_axle_to_center(h.ego_states[:, :3], 1.461)
    e = box_corners(ego_c, 5.176, 2.297)
    p = h.agent_states[:, 0]
    # Axis-aligned boxes here (ego heading 0): overlap test on x and y intervals.
    overlap = ((e[:, :, 0].min(1) < p[:, 0] + 0.3) & (e[:, :, 0].max(1) > p[:, 0] - 0.3)
               & (e[:, :, 1].min(1) < p[:, 1] + 0.3) & (e[:, :, 1].max(1) > p[:, 1] - 0.3))
    assert not overlap.any()
    assert h.ego_states[-1, 0] > 30.0 and h.ego_states[-1, 3] > 1.0  # and goes on once it has crossed
