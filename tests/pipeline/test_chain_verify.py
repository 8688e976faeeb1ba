"""The chain's claims against the scene: false lights, phantom hazards, unsupported caution."""

from __future__ import annotations

import dataclasses

import numpy as np

from align2act.llm.chain import Chain, Hazard
from align2act.llm.prompt import build_prompt
from align2act.pipeline.verify import nominal_poses, verify_chain
from align2act.scenarios.registry import get_scenario


def _scene(sid: str, frame_offset: int = 0):
    sc = get_scenario(sid)
    scene = sc.scene_at(sc.start_index + frame_offset)
    return scene, build_prompt(scene).agent_ids


def _straight(scene, speed):
    return nominal_poses(scene, speed)


def test_true_red_light_supports_stopping_and_a_false_one_does_not():
    scene, ids = _scene("handbuilt/red_light_intersection")
    stop = Chain("stop", "stop", (), "red", 45.3, "below", "keep", "stop_at_line")
    v = verify_chain(scene, stop, ids, _straight(scene, 0.0))
    assert not v.mismatches and v.reasons == ("light",) and not v.unsupported

    # The same stop in a scene whose light is green: the claim is false and caution has no reason.
    green = dataclasses.replace(scene, traffic_lights=dataclasses.replace(
        scene.traffic_lights, states=np.zeros_like(scene.traffic_lights.states)))
    v = verify_chain(green, stop, ids, _straight(green, 0.0))
    fields = {c.field: c for c in v.mismatches}
    assert fields["light"].claimed == "red" and fields["light"].actual == "green"
    assert v.unsupported and "light red (scene: green)" in v.chain_line()


def test_wrong_stop_line_distance_is_a_mismatch():
    scene, ids = _scene("handbuilt/red_light_intersection")
    v = verify_chain(scene, Chain(light="red", stop_line=15.7, action="stop_at_line", maneuver="stop",
                                  speed_intent="stop"), ids, _straight(scene, 0.0))
    (bad,) = v.mismatches
    assert bad.field == "stop_line" and bad.claimed == "15.7 m" and bad.actual.startswith("45.3")
    assert not v.unsupported  # the light itself is red: stopping is still supported


def test_phantom_hazard_is_flagged_and_a_real_lead_is_verified():
    scene, ids = _scene("handbuilt/straight_lead_car", 70)  # the lead car is braking 29 m ahead
    assert len(ids) == 1
    # a0 is the lead car: on the nominal path (constant speed) the ego closes in on it.
    lead = verify_chain(scene, Chain(hazards=(Hazard(0, "front", 2.0, 3.0, "hazard"),), action="follow"), ids,
                        _straight(scene, scene.ego.speed))
    assert all(c.ok for c in lead.checks if c.field == "hazard")
    assert "hazard" in lead.reasons
    # a5 does not exist: a phantom.
    ghost = verify_chain(scene, Chain(hazards=(Hazard(5, "front", 1.0, 1.0, "critical"),), action="yield"), ids,
                         _straight(scene, scene.ego.speed))
    assert [c.claimed for c in ghost.mismatches if c.field == "hazard"] == ["a5 critical"]


def test_caution_without_any_reason_is_unsupported():
    scene, ids = _scene("builtin/starting_left_turn/3")
    # Green light, turn left ahead: a chain that says red + follow_lane + slow_down is wrong three ways.
    chain = Chain("follow_lane", "decelerate", (), "red", 15.7, "below", "keep", "slow_down")
    v = verify_chain(scene, chain, ids, _straight(scene, 1.0))
    got = {c.field for c in v.mismatches}
    assert {"light", "stop_line", "maneuver"} <= got
    assert v.route_maneuver == "turn_left"
    assert v.reasons == () and v.unsupported  # the oncoming cars do not cross the nominal path in 8 s
    assert "light red (scene: green)" in v.chain_line()


def test_speed_state_is_checked_against_the_limit():
    scene, ids = _scene("handbuilt/straight_lead_car")
    v = verify_chain(scene, Chain(speed_state="above", action="slow_down", speed_intent="decelerate"), ids,
                     _straight(scene, scene.ego.speed))
    (bad,) = [c for c in v.mismatches if c.field == "speed_state"]
    assert bad.actual == "below" and "speed" not in v.reasons


def test_nominal_path_follows_the_route_at_the_given_speed():
    scene, _ = _scene("builtin/starting_left_turn/3")
    p = nominal_poses(scene, 4.0)
    step = np.linalg.norm(np.diff(np.vstack([[0.0, 0.0], p[:, :2]]), axis=0), axis=1)
    assert np.allclose(step[1:], 2.0, atol=0.05)  # 4 m/s x 0.5 s along the polyline (chord ~ arc)
    assert abs(p[0, 1]) < 1.5  # starts near the ego: it is on its route


def test_a_lane_change_that_passes_a_blocked_lane_is_not_against_the_route():
    scene, ids = _scene("handbuilt/red_light_intersection")
    change = Chain(maneuver="change_lane_left", action="proceed")
    plain = verify_chain(scene, change, ids, _straight(scene, 5.0))
    assert "maneuver" in {c.field for c in plain.mismatches}  # the route says follow_lane
    blocked = verify_chain(scene, change, ids, _straight(scene, 5.0), lane_changes=("change_lane_left",))
    check = next(c for c in blocked.checks if c.field == "maneuver")
    assert check.ok and "lane blocked" in check.actual
    # the other side is still against the route
    right = verify_chain(scene, dataclasses.replace(change, maneuver="change_lane_right"), ids,
                         _straight(scene, 5.0), lane_changes=("change_lane_left",))
    assert not next(c for c in right.checks if c.field == "maneuver").ok


def test_a_pass_or_nudge_is_true_only_where_the_lane_is_blocked_on_that_side():
    scene, ids = _scene("handbuilt/red_light_intersection")
    passing = Chain(maneuver="pass_left", action="pass_left")
    free = verify_chain(scene, passing, ids, _straight(scene, 5.0))
    check = next(c for c in free.checks if c.field == "maneuver")
    assert not check.ok and "not blocked" in check.actual
    blocked = verify_chain(scene, passing, ids, _straight(scene, 5.0), lane_changes=("pass_left", "nudge_left"))
    assert next(c for c in blocked.checks if c.field == "maneuver").ok
    right = verify_chain(scene, dataclasses.replace(passing, maneuver="nudge_right"), ids, _straight(scene, 5.0),
                         lane_changes=("pass_left", "nudge_left"))
    assert not next(c for c in right.checks if c.field == "maneuver").ok


def test_waiting_for_a_gap_rests_on_the_blockage():
    scene, ids = _scene("handbuilt/red_light_intersection", -10)  # far from the light: no light reason
    wait = Chain(maneuver="follow_lane", speed_intent="decelerate", action="wait_for_gap")
    plain = verify_chain(scene, wait, ids, _straight(scene, 2.0))
    blocked = verify_chain(scene, wait, ids, _straight(scene, 2.0), lane_changes=("pass_left",))
    assert "blockage" not in plain.reasons and "blockage" in blocked.reasons
    assert plain.cautious and blocked.cautious and not blocked.unsupported
