"""The batched rule proposals give the values the per-step implementation gave before the IDM moved to
align2act.core.idm (recorded from commit 0f370ff): speeds at 2, 4, 6, 8 s of the centre-lane candidates and
the progress of each speed fraction at 8 s, on four scenes (free road, a stopped car, a slower leader, a red
light); and the `idm` planner and the reactive IDM agents in closed loop."""

import numpy as np
import pytest

from shield import EgoSpec, ShieldConfig, plan_with_rules
from shield.check import PreparedScene
from shield.proposals import generate_rule_proposals
from tests.builders import one_agent, red_light, road_map

# scene -> (speeds (5 fractions x [2, 4, 6, 8 s]) on the centre lane, route arc length at 8 s per fraction)
RECORDED = {
    "free": (
        [[5.780000000, 1.851035779, 2.552368475, 2.599897291],
         [5.978750850, 5.202441141, 5.200005013, 5.200000010],
         [7.808571573, 7.800217636, 7.800005505, 7.800000139],
         [9.168758346, 9.983783503, 10.271859868, 10.361837118],
         [9.581162558, 11.318799892, 12.272680456, 12.707659804]],
        [30.865424481, 46.222400999, 62.559246555, 77.178964142, 86.921261171]),
    "stopped_car": (
        [[5.780000000, 0.691750041, 1.060455697, 2.200974480],
         [5.780000000, 3.510446103, 2.090144632, 0.458504583],
         [6.384325833, 3.948672919, 1.255778949, 0.187902736],
         [6.838153597, 3.810693841, 1.047728273, 0.145118063],
         [7.034745212, 3.688841602, 0.955755086, 0.128040192]],
        [25.167473653, 31.273607777, 31.540843182, 31.579809448, 31.595056949]),
    "slow_lead": (
        [[2.768057427, 0.804172282, 2.521227982, 2.588859360],
         [3.260000000, 2.160000000, 4.351400680, 4.946214175],
         [3.884000000, 3.624000000, 5.625676325, 6.249091835],
         [5.427903136, 5.747933158, 5.775619777, 5.423851725],
         [6.786669209, 5.666937741, 5.154343825, 4.992893056]],
        [23.585308876, 33.179739258, 41.067309623, 48.221142032, 49.210409508]),
    "red_light": (
        [[6.780000000, 1.890941781, 2.272311414, 2.540895122],
         [6.780000000, 4.577396399, 4.650467695, 4.019492735],
         [7.581859192, 6.710405592, 5.310453911, 2.644758267],
         [8.786513459, 7.529093059, 4.754836691, 1.600278459],
         [9.333336778, 7.815105689, 4.336077919, 1.260953485]],
        [33.103297881, 45.210542155, 51.466454672, 53.165449965, 53.613345955]),
}


def _scene(name):
    return {"free": (EgoSpec(np.zeros(3), 8.0, 0.0), None, None),
            "stopped_car": (EgoSpec(np.zeros(3), 8.0, 0.0), one_agent(40.0), None),
            "slow_lead": (EgoSpec(np.zeros(3), 10.0, 0.5), one_agent(25.0, vx=5.0), None),
            "red_light": (EgoSpec(np.zeros(3), 9.0, 0.0), None, red_light(60.0))}[name]


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_batched_proposals_match_recorded_values(name):
    ego, agents, lights = _scene(name)
    cand = generate_rule_proposals(PreparedScene(ego, agents, lights, road_map()), ShieldConfig())
    speeds, progress = RECORDED[name]
    centre = cand.lateral_offsets == 0.0
    np.testing.assert_allclose(cand.speeds[centre][:, 19::20], speeds, atol=1e-8)
    for off in (-1.0, 0.0, 1.0):          # nothing beside the path here: every offset drives the same profile
        np.testing.assert_allclose(cand.route_s[cand.lateral_offsets == off][:, -1], progress, atol=1e-8)
    best = plan_with_rules(ego, road_map(), agents, lights, ShieldConfig())
    assert (best.lateral_offset, best.speed_fraction) == (0.0, 1.0)


def test_obstacles_shape_the_profiles():
    """The recorded values are not one free-road profile: the car and the light stop the candidates short."""
    free = RECORDED["free"][1]
    for name in ("stopped_car", "slow_lead", "red_light"):
        assert RECORDED[name][1][-1] < free[-1] - 20.0
