import numpy as np
import pytest

from align2act.sim import simulate
from align2act.sim.agents import IDMAgents, IDMParameters
from align2act.sim.planners import ConstantVelocityPlanner
from align2act.types import AgentType, LightState
from tests.builders import START, constant_track, ego_log_from_speeds, make_scenario, red_light_scenario, straight_lane

FRONT = 5.176 - 1.127
REAR = 1.127


def _standing_ego_scenario(agents, num_iterations=120):
    t = START + num_iterations + 90
    ego = ego_log_from_speeds(0.0, np.zeros(t))
    return make_scenario([straight_lane(1, -200.0, 400.0)], ego, (1,), agents=agents,
                         num_iterations=num_iterations)


@pytest.mark.slow
def test_reactive_agent_does_not_drive_into_a_stopped_ego():
    t = START + 200 + 90
    # Logged: the follower drives straight through where the ego stands.
    follower = constant_track(-60.0 - 10.0 * START * 0.1, 10.0, t)
    sc = _standing_ego_scenario([{"states": follower}], num_iterations=200)
    h = simulate(sc, ConstantVelocityPlanner(), mode="reactive")
    front_of_follower = h.agent_states[:, 0, 0] + 4.6 / 2
    ego_rear = h.ego_states[:, 0] - REAR
    assert np.all(h.agent_valid[:, 0])
    assert (ego_rear - front_of_follower).min() > 0.5
    assert h.agent_states[-1, 0, 3] < 0.3  # it has (all but) stopped behind
    assert (ego_rear - front_of_follower)[-1] < 3.0
    # Non-reactive replay drives through.
    nr = simulate(sc, ConstantVelocityPlanner(), mode="nonreactive")
    assert (nr.ego_states[:, 0] - REAR - (nr.agent_states[:, 0, 0] + 2.3)).min() < 0


def test_reactive_agent_stops_at_its_red_light():
    sc0 = red_light_scenario()
    t = sc0.num_frames
    agent = constant_track(-40.0, 8.0, t, y=0.0)
    # The ego stands on the exit lane, behind the light: the stop line is the agent's leader.
    ego = ego_log_from_speeds(65.0, np.zeros(t))
    sc = make_scenario(list(sc0.map.lanes.values()), ego, (3,), agents=[{"states": agent}],
                       stop_lines=sc0.map.stop_lines, lights={2: np.full(t, int(LightState.RED))}, num_iterations=150)
    h = simulate(sc, ConstantVelocityPlanner(), mode="reactive")
    front = h.agent_states[:, 0, 0] + 2.3
    assert front.max() < 40.0 and front[-1] > 30.0
    assert h.agent_states[-1, 0, 3] < 0.5


def test_pedestrians_and_static_objects_replay_in_reactive_mode():
    t = START + 120 + 90
    ped = constant_track(20.0, 1.2, t, y=5.0, heading=np.pi / 2)
    cone = constant_track(30.0, 0.0, t, y=3.0)
    sc = _standing_ego_scenario([{"states": ped, "type": AgentType.PEDESTRIAN, "size": (0.6, 0.6)},
                                 {"states": cone, "type": AgentType.STATIC_OBJECT, "size": (0.5, 0.5)}])
    h = simulate(sc, ConstantVelocityPlanner(), mode="reactive")
    np.testing.assert_array_equal(h.agent_states, sc.agents.states[START:START + 120])


def test_thirty_reactive_agents_in_two_lanes_keep_apart():
    n_per_lane, t = 15, START + 100 + 90
    agents = []
    for lane_y in (0.0, 4.0):
        for k in range(n_per_lane):
            agents.append({"states": constant_track(20.0 + 12.0 * k, 8.0 + 0.2 * k, t, y=lane_y)})
    ego = ego_log_from_speeds(-30.0, np.zeros(t), y=-4.0)
    lanes = [straight_lane(1, -200.0, 800.0, y=0.0), straight_lane(2, -200.0, 800.0, y=4.0),
             straight_lane(3, -200.0, 800.0, y=-4.0)]
    sc = make_scenario(lanes, ego, (3,), agents=agents, num_iterations=100)
    idm = IDMAgents(sc)
    assert idm.idm_mask.sum() == 30
    h = simulate(sc, ConstantVelocityPlanner(), mode="reactive", idm=IDMParameters(range_radius=1e4))
    assert np.all(h.agent_valid)
    for lane in range(2):
        x = h.agent_states[:, lane * n_per_lane:(lane + 1) * n_per_lane, 0]
        gaps = np.diff(x, axis=1) - 4.6
        assert gaps.min() > 1.0  # nobody rear-ends the car ahead
        np.testing.assert_allclose(h.agent_states[:, lane * n_per_lane:(lane + 1) * n_per_lane, 1],
                                   4.0 * lane, atol=1e-9)  # on their own lane's centreline
    assert h.agent_states[-1, :, 3].max() <= 15.0 + 1e-9


def test_agents_beyond_the_radius_leave_for_good():
    t = START + 60 + 90
    far = constant_track(90.0, 10.0, t)  # leaves the 100 m radius around the standing ego
    sc = _standing_ego_scenario([{"states": far}], num_iterations=60)
    h = simulate(sc, ConstantVelocityPlanner(), mode="reactive")
    valid = h.agent_valid[:, 0]
    assert valid[0] and not valid[-1]
    k = int(np.argmin(valid))
    assert not valid[k:].any()  # never comes back
