"""The route's maneuver is a typed value beside the scene: the planner announces it to the shield as the
enum, the prompt renders it to words, and no wording can change what the planner announces."""

import numpy as np
import pytest

import shield
from align2act.llm import prompt
from align2act.llm.prompt import PromptConfig, route_context
from align2act.pipeline.planner import Align2ActPlanner
from align2act.route_maneuver import TURN_LOOKAHEAD_M
from shield import Maneuver
from tests.builders import HALF_W, route_scene, straight_lane, turn_lane


def two_lane(route_ids, ego_y=0.0):
    """Lane 1 (y = 0) and its left neighbour lane 2 (y = 3.5), both along +x."""
    lanes = [straight_lane(1, -100.0, 400.0, left_neighbor=2), straight_lane(2, -100.0, 400.0, y=2 * HALF_W,
                                                                             right_neighbor=1)]
    return route_scene(lanes, route_ids, y=ego_y)


def turning(turn, ahead=30.0, angle=np.pi / 2):
    return route_scene([straight_lane(1, -100.0, ahead), turn_lane(2, (ahead, 0.0), 12.0, angle, turn)], (1, 2))


SCENES = {
    "follow_lane": (lambda: route_scene([straight_lane(1, -100.0, 400.0)], (1,)), Maneuver.FOLLOW_LANE,
                    "keep lane"),
    "beside_route_left": (lambda: two_lane((2,)), Maneuver.CHANGE_LANE_LEFT, "change to the left lane"),
    "beside_route_right": (lambda: two_lane((1,), ego_y=2 * HALF_W), Maneuver.CHANGE_LANE_RIGHT,
                           "change to the right lane"),
    "turn_left": (lambda: turning("left"), Maneuver.TURN_LEFT, "turn left at the intersection in 30 m"),
    "turn_right": (lambda: turning("right"), Maneuver.TURN_RIGHT, "turn right at the intersection in 30 m"),
    "u_turn": (lambda: turning("u_turn", angle=np.pi), Maneuver.TURN_LEFT, "make a u-turn at the intersection in 30 m"),
    "turn_now": (lambda: turning("left", ahead=0.5), Maneuver.TURN_LEFT, "turn left now"),
}


@pytest.fixture(scope="module")
def planner():
    return Align2ActPlanner("no_llm")


def announced(planner, scene, monkeypatch) -> Maneuver:
    """Plan the scene and return the maneuver the planner handed the shield with its proposal."""
    seen = []
    check = shield.Shield.check_and_correct

    def spy(self, ego, proposal, *args, **kwargs):
        seen.append(proposal.maneuver)
        return check(self, ego, proposal, *args, **kwargs)

    monkeypatch.setattr(shield.Shield, "check_and_correct", spy)
    planner.plan(scene)
    assert len(seen) == 1
    return seen[0]


@pytest.mark.parametrize("name", sorted(SCENES))
def test_each_route_maneuver_is_what_the_planner_announces(name, planner, monkeypatch):
    build, maneuver, words = SCENES[name]
    scene = build()
    assert scene.route_maneuver.maneuver is maneuver
    assert route_context(scene).mission == words
    got = announced(planner, scene, monkeypatch)
    assert isinstance(got, Maneuver) and got is maneuver


def test_the_route_maneuver_is_computed_once_per_scene():
    scene = SCENES["turn_left"][0]()
    assert scene.route_maneuver is scene.route_maneuver
    assert scene.route_maneuver.next_turn.distance_m == pytest.approx(30.0, abs=0.5)


@pytest.mark.parametrize("name", ["follow_lane", "beside_route_left", "turn_right", "u_turn"])
def test_the_prompt_wording_cannot_change_the_planner_maneuver(name, planner, monkeypatch):
    build, maneuver, words = SCENES[name]
    # every mission now reads like a left lane change, and the prompt's route reading is gone altogether
    monkeypatch.setattr(prompt, "mission_text", lambda *a, **k: "change to the left lane")
    assert route_context(build()).mission == "change to the left lane"

    def no_prompt(*args, **kwargs):
        raise AssertionError("the planner read the prompt")

    monkeypatch.setattr(prompt, "route_context", no_prompt)
    assert announced(planner, build(), monkeypatch) is maneuver


def test_a_far_turn_is_kept_for_the_prompt_but_not_announced():
    far = TURN_LOOKAHEAD_M + 100.0
    scene = turning("left", ahead=far)
    assert scene.route_maneuver.maneuver is Maneuver.FOLLOW_LANE
    assert scene.route_maneuver.next_turn.maneuver is Maneuver.TURN_LEFT
    assert route_context(scene).mission == "keep lane"
    wide = route_context(scene, PromptConfig(turn_lookahead_m=far + 50.0)).mission
    assert wide == f"turn left at the intersection in {int(round(far))} m"


def test_a_passed_turn_is_no_longer_the_next_one():
    r, a = 12.0, 0.3
    end = (-40.0 + r * np.sin(a), r * (1 - np.cos(a)))
    lanes = [straight_lane(1, -100.0, -40.0), turn_lane(2, (-40.0, 0.0), r, a),
             straight_lane(3, end[0], 400.0, y=end[1])]
    behind = route_scene(lanes, (1, 2, 3), y=end[1])  # the ego at x = 0, past the connector
    assert behind.route_maneuver.next_turn is None
    assert behind.route_maneuver.maneuver is Maneuver.FOLLOW_LANE
    before = route_scene(lanes, (1, 2, 3), x=-60.0)
    assert before.route_maneuver.maneuver is Maneuver.TURN_LEFT
    assert before.route_maneuver.next_turn.distance_m == pytest.approx(20.0, abs=0.5)
