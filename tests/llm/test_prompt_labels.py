"""Prompt content (ego frame, units, k nearest) and chain labels (rules, shield geometry)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from align2act.frames import box_corners, rear_axle_to_center
from align2act.llm.hazards import footprint_distances
from align2act.llm.labels import expert_future, sample_from_scenario
from align2act.llm.prompt import PromptConfig, build_prompt, instruction_text, route_context
from align2act.vehicle import PACIFICA
from tests.builders import synthetic_scenario


def test_instruction_states_the_frame_and_is_fixed(scenarios):
    text = instruction_text()
    for phrase in ("origin at the ego rear axle", "x forward", "y left", "counter-clockwise",
                   "metres, seconds, radians"):
        assert phrase in text
    # the footprint quadrilateral: front bumper 4.049 m ahead, rear bumper 1.127 m behind, half width 1.15 m
    assert "40 11, -11 11, -11 -11, 40 -11" in text
    prompts = [build_prompt(sc.scene_at(f)) for sc in scenarios for f in (20, 60)]
    assert len({p.instruction for p in prompts}) == 1  # cacheable prefix
    assert len({p.input for p in prompts}) == len(prompts)


def test_prompt_is_in_the_ego_frame():
    sc = synthetic_scenario("stop_red")
    scene = sc.scene_at(60)
    p = build_prompt(scene)
    lines = p.input.splitlines()
    assert lines[0] == "Mission: keep lane"
    # agent a0 is the lead car: ahead (x > 0), on the ego's line (y ~ 0), listed in dm
    a0 = next(ln for ln in lines if ln.startswith("a0 ")).split()
    assert a0[1] == "vehicle"
    lead = scene.agents.states[0]
    assert int(a0[2]) == round((lead[0] - scene.ego_pose[0]) * 10) and int(a0[3]) == 0
    assert "Light: red stop_line" in p.input and "Speed limit: 134" in p.input
    hist = next(ln for ln in lines if ln.startswith("History:"))
    xs = [int(item.split()[0]) for item in hist[len("History: "):].split(", ")]
    assert len(xs) == 4 and all(a < b < 0 for a, b in zip(xs, xs[1:]))  # behind the ego, oldest first
    assert p.route_centerline.shape[1] == 3 and abs(p.route_centerline[:, 1]).max() < 1e-9


def test_k_nearest_agents_and_user_instruction():
    sc = synthetic_scenario("cruise")
    scene = sc.scene_at(40)
    p = build_prompt(scene, PromptConfig(max_agents=1), user_instruction="yield to pedestrians")
    assert len(p.agent_ids) == 1 and "a1 " not in p.input
    assert p.input.splitlines()[0] == "Mission: keep lane; yield to pedestrians"
    with pytest.raises(ValueError, match="max_agents"):
        PromptConfig(max_agents=40)


def test_mission_for_lane_change_and_turn():
    sc = synthetic_scenario("lane_change")
    assert route_context(sc.scene_at(20)).mission == "change to the left lane"


def test_footprint_distance_matches_shapely():
    rng = np.random.default_rng(1)
    ego = np.column_stack([rng.uniform(0, 20, 16), rng.uniform(-3, 3, 16), rng.uniform(-1, 1, 16)])
    agents = np.stack([np.column_stack([rng.uniform(-5, 30, 16), rng.uniform(-8, 8, 16), rng.uniform(-3, 3, 16)])
                       for _ in range(5)])
    sizes = rng.uniform(0.5, 6, (5, 2))
    d = footprint_distances(ego, PACIFICA, agents, sizes)
    ec = box_corners(rear_axle_to_center(ego, PACIFICA.rear_axle_to_center), PACIFICA.length, PACIFICA.width)
    for n in range(5):
        ac = box_corners(agents[n], sizes[n, 0], sizes[n, 1])
        for t in range(16):
            ref = shapely.Polygon(ec[t]).distance(shapely.Polygon(ac[t]))
            assert abs(d[n, t] - ref) < 1e-9


def test_labels_stop_at_red_light_and_lane_change():
    sc = synthetic_scenario("stop_red")
    late = sample_from_scenario(sc, 100)
    assert late.chain.maneuver == "stop" and late.chain.action == "stop_at_line" and late.chain.light == "red"
    early = sample_from_scenario(sc, 55)
    assert early.chain.speed_intent == "decelerate"
    lc = sample_from_scenario(synthetic_scenario("lane_change"), 20)
    assert lc.chain.maneuver == "change_lane_left" and lc.chain.lane == "cross_left"
    cruise = sample_from_scenario(synthetic_scenario("cruise"), 100)
    assert cruise.chain.maneuver == "follow_lane" and cruise.chain.action == "proceed"
    assert cruise.chain.speed_state == "below"


def test_hazards_follow_the_geometry():
    sc = synthetic_scenario("cruise")
    s = sample_from_scenario(sc, 60)
    scene = sc.scene_at(60)
    # the car in the left lane runs 1.4 m from the ego's side: critical; the parked object ~2.35 m: hazard
    levels = {s.prompt.agent_ids[h.index]: (h.level, h.side) for h in s.chain.hazards}
    assert levels[103] == ("hazard", "right")
    for h in s.chain.hazards:
        assert 0 <= h.distance < 3.0 and 0.5 <= h.time <= 8.0
        assert (h.level == "critical") == (0 < h.distance < 1.5)
    assert expert_future(sc, sc.num_frames - 10) is None
    assert scene.agents.predictions is not None


def test_default_llm_stage_config():
    from align2act.pipeline.config import PipelineConfig

    cfg = PipelineConfig().llm
    assert cfg.prompt == {} and cfg.generation.temperature == 0.0 and cfg.generation.top_p == 0.75


def test_short_instruction_keeps_the_frame_facts():
    from align2act.llm.prompt import instruction_text

    short = instruction_text(PromptConfig(instruction_style="short"))
    full = instruction_text(PromptConfig())
    assert len(short) < len(full) / 2
    for phrase in ("rear axle", "x forward", "y left", "counter-clockwise", "40 11, -11 11, -11 -11, 40 -11"):
        assert phrase in short
    with pytest.raises(ValueError, match="instruction_style"):
        PromptConfig(instruction_style="long")


def test_route_delta_instruction_states_the_frame():
    full = instruction_text(PromptConfig(frame_mode="route_delta"))
    for phrase in ("'Trajectory route_delta:'", "'step lateral' (dm)", "during that 0.5 s step", "positive to the left",
                   "route centerline"):
        assert phrase in full
    short = instruction_text(PromptConfig(frame_mode="route_delta", instruction_style="short"))
    for phrase in ("Trajectory route_delta", "step lateral", "0.5 s", "dm", "left +"):
        assert phrase in short
    assert instruction_text(PromptConfig(frame_mode="route")) != full
    with pytest.raises(ValueError, match="frame_mode"):
        PromptConfig(frame_mode="delta")


def _chain(sid: str, frame: int):
    from align2act.scenarios.registry import get_scenario

    s = sample_from_scenario(get_scenario(sid), frame, PromptConfig(frame_mode="route_delta"))
    assert s is not None, (sid, frame)
    return s.chain


@pytest.mark.slow
def test_pass_nudge_and_wait_labels_come_from_the_expert_round_a_blocker():
    """The long-tail vocabulary, labelled from what the logged expert does where the lane is blocked
    (shield.blockage): out round the blocker is a pass (a nudge when under 1 m), the way back is not, and
    slowing to a crawl behind it is waiting for a gap."""
    # a truck double-parked on a two-way road ("clear" variant): the expert swings out over the centre line...
    out = _chain("builtin/double_parked_truck_oncoming/100003", 20)
    assert (out.maneuver, out.action, out.lane) == ("pass_left", "pass_left", "cross_left")
    assert _chain("builtin/double_parked_truck_oncoming/100003", 120).maneuver == "follow_lane"  # ...and back
    # a stalled car, a free lane beside it: out is a pass, the way back a lane change (the lane is free again)
    assert _chain("builtin/stalled_vehicle_blocking_lane/100002", 20).maneuver == "pass_left"
    assert _chain("builtin/stalled_vehicle_blocking_lane/100002", 60).maneuver == "change_lane_right"
    # the "wait for a gap" variant: the expert crawls behind the stalled car before it pulls out
    wait = _chain("builtin/stalled_vehicle_blocking_lane/100001", 20)
    assert wait.action == "wait_for_gap" and wait.maneuver == "follow_lane"
    # a lane change with nothing blocking stays a lane change
    from align2act.llm.data import candidate_frames
    from align2act.scenarios.registry import get_scenario

    sc = get_scenario("builtin/changing_lane/0")
    kinds = {sample_from_scenario(sc, f, PromptConfig()).chain.maneuver for f in candidate_frames(sc, 4)}
    assert not kinds & {"pass_left", "pass_right", "nudge_left", "nudge_right"}
