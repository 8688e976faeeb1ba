"""Through the whole pipeline: a van parked beside the lane, a pedestrian stepping out from in front of it,
seen only once it is out of the van's shadow. The pipeline passes the van's front slowly and stops for the
pedestrian; the `rules` baseline keeps its speed (issue 16, type 4)."""

import numpy as np
import pytest

import align2act.pipeline  # noqa: F401  (registers the planners)
from align2act.metrics import evaluate
from align2act.types import AgentType
from tests.builders import DT, START, ego_log_from_speeds, make_scenario, rules_and_no_llm_runs, straight_lane

pytestmark = pytest.mark.slow

VAN_X, VAN_FRONT = 80.0, 83.0  # a 6 m van centred at x = 80


def occluded_pedestrian_scenario(num_iterations: int = 150):
    t = START + num_iterations + 90
    ego = ego_log_from_speeds(-11.0 * START * DT, np.full(t, 11.0))
    lanes = [straight_lane(1, -100.0, 600.0)]
    van = np.tile([VAN_X, -3.1, 0.0, 0.0, 0.0], (t, 1))
    # the pedestrian walks across from just in front of the van, starting 5.5 s into the simulation
    k = np.arange(t)
    walk = np.clip((k - START) * DT - 5.5, 0.0, None)
    ped = np.column_stack([np.full(t, VAN_FRONT + 1.0), -3.0 + 1.4 * walk, np.full(t, np.pi / 2),
                           np.zeros(t), np.where(walk > 0, 1.4, 0.0)])
    seen = ped[:, 1] > -1.9  # out of the van's shadow (its left side at y = -2.05)
    return make_scenario(lanes, ego, (1,), agents=[
        {"states": van, "type": AgentType.VEHICLE, "size": (6.0, 2.1)},
        {"states": ped, "type": AgentType.PEDESTRIAN, "size": (0.6, 0.6), "valid": seen}],
        num_iterations=num_iterations, token="occluded_pedestrian")


@pytest.fixture(scope="module")
def runs():
    return rules_and_no_llm_runs(occluded_pedestrian_scenario())


def speed_at_van_front(h):
    x = h.ego_states[:, 0] + 3.915  # front bumper
    return float(h.ego_states[np.argmin(np.abs(x - VAN_FRONT)), 3])


def test_the_pipeline_passes_the_van_slowly_and_does_not_hit_the_pedestrian(runs):
    sc, h = runs[0], runs[1]["no_llm"]
    assert speed_at_van_front(h) < 5.0
    m = evaluate(h, sc)
    assert m.terms["no_ego_at_fault_collisions"] == 1.0
    assert h.ego_states[-1, 0] + 3.915 > VAN_FRONT + 6.0  # and drives on past its path once it has crossed


def test_the_rules_baseline_keeps_its_speed(runs):
    assert speed_at_van_front(runs[1]["rules"]) > 8.0
