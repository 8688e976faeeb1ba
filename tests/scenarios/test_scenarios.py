"""The scenario library: roads, hand-built scenarios, the generator's 14 types, splits, io, render."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from align2act.scenario_io import save_scenario
from align2act.scenarios.checks import check_scenario
from align2act.scenarios.generator import SCENARIO_TYPES, generate
from align2act.scenarios.registry import get_scenario, list_scenarios
from align2act.scenarios.roads import MapBuilder
from align2act.types import AgentType, EgoIndex, LightState

SIM = slice(20, 170)


def _digest(scenario, tmp_path, name: str) -> str:
    """sha256 of the whole saved file (save_scenario writes byte-reproducible zips)."""
    return hashlib.sha256(save_scenario(scenario, tmp_path / name).read_bytes()).hexdigest()


def test_intersection_has_turn_connectors_stop_lines_and_crosswalks():
    b = MapBuilder()
    inter = b.add_intersection(lanes_in=2, lanes_out=2)
    m = b.build()
    turns = [m.lanes[c].turn for c in inter.connectors.values()]
    assert turns.count("left") == 4 and turns.count("right") == 4 and turns.count("straight") == 8
    assert len(m.stop_lines) == 4 and len(m.crosswalks) == 4
    for c in inter.connectors.values():  # connectors start where their predecessor ends
        lane = m.lanes[c]
        assert np.linalg.norm(m.lanes[lane.predecessors[0]].centerline[-1] - lane.centerline[0]) < 1e-6
    three = MapBuilder().add_intersection(arms=("S", "E", "W"))
    assert len(three.arms) == 3 and len(three.connectors) == 6


@pytest.mark.parametrize("name", ["straight_lead_car", "red_light_intersection", "pedestrian_crossing"])
def test_handbuilt_scenarios_are_clean(name):
    s = get_scenario(f"handbuilt/{name}")
    assert s.num_iterations == 150 and s.start_index == 20 and s.num_frames - 1 - s.end_index >= 80
    assert check_scenario(s).ok
    v = s.ego_states[:, EgoIndex.VELOCITY_X]
    if name == "straight_lead_car":
        lead_speed = np.hypot(s.agents.states[:, 0, 3], s.agents.states[:, 0, 4])
        assert lead_speed[SIM][0] > 8 and lead_speed[SIM][-1] < 0.05
        assert np.all(v[150:] < 0.01)  # at rest behind it well inside the 15 s, and stays there
    if name == "red_light_intersection":
        ego_light = s.traffic_lights.at(s.end_index).state_of(s.route.lane_ids[0])
        assert ego_light == LightState.RED and np.all(v[150:] < 0.01)
    if name == "pedestrian_crossing":
        _assert_full_stop_for_pedestrian(s)
        assert v[-1] > 3.0  # then goes on


def _assert_full_stop_for_pedestrian(s):
    """The ego is at rest, its front before the crosswalk, while a pedestrian is in the ego's lane; it
    never has its front on the crosswalk while a pedestrian is on it."""
    import shapely

    from align2act.frames import rear_axle_to_center
    cw = shapely.Polygon(s.map.crosswalks[0].polygon)
    v = s.ego_states[:, EgoIndex.VELOCITY_X]
    front = rear_axle_to_center(s.ego_states[:, :3], s.vehicle.front_length)[:, :2]
    peds = np.nonzero(s.agents.types == int(AgentType.PEDESTRIAN))[0]
    lane = shapely.Polygon(np.concatenate([s.map.lanes[s.route.lane_ids[0]].left_boundary,
                                           s.map.lanes[s.route.lane_ids[0]].right_boundary[::-1]]))
    in_lane = [k for k in range(20, 170) for i in peds
               if s.agents.valid[k, i] and lane.contains(shapely.Point(*s.agents.states[k, i, :2]))
               and cw.buffer(1.0).contains(shapely.Point(*s.agents.states[k, i, :2]))]
    assert in_lane, "no pedestrian crosses the ego's lane inside the simulated window"
    walking = np.hypot(s.agents.states[..., 3], s.agents.states[..., 4]) > 0.1  # not standing at the kerb
    on_cw = sorted({k for k in range(s.num_frames) for i in peds
                    if s.agents.valid[k, i] and walking[k, i]
                    and cw.contains(shapely.Point(*s.agents.states[k, i, :2]))})
    assert not any(cw.contains(shapely.Point(*front[k])) for k in on_cw)  # never on it with a pedestrian
    assert v[on_cw].min() < 0.01  # a full stop, not a roll-through
    stopped = np.array(on_cw)[v[on_cw] < 0.01]
    assert np.all(v[[k for k in on_cw if k >= stopped[0]]] < 0.01)  # once stopped, it waits: no creeping

@pytest.fixture(scope="module")
def samples():
    return {t: generate(t, 0) for t in SCENARIO_TYPES}


def test_every_type_generates_and_passes_its_checks(samples):
    for t, s in samples.items():
        assert s.scenario_type == t
        assert check_scenario(s).ok, t
        ego = s.ego_states
        assert np.all(np.isfinite(ego))
        # agents on lanes: heading consistent with motion
        for i in range(len(s.agents.ids)):
            st = s.agents.states[:, i]
            sp = np.hypot(st[:, 3], st[:, 4])
            moving = s.agents.valid[:, i] & (sp > 0.5)
            dh = np.angle(np.exp(1j * (np.arctan2(st[moving, 4], st[moving, 3]) - st[moving, 2])))
            assert np.all(np.abs(dh) < 1e-6), (t, i)


def _ego_speed(s):
    return s.ego_states[:, EgoIndex.VELOCITY_X]


def test_defining_situations(samples):
    s = samples["stopping_with_lead"]
    lead = [i for i in range(len(s.agents.ids))
            if np.linalg.norm(s.agents.states[20, i, :2] - s.ego_states[20, :2]) < 60]
    sp = np.hypot(s.agents.states[:, :, 3], s.agents.states[:, :, 4])
    assert any(sp[20, i] > 5 and sp[169, i] < 0.05 for i in lead)
    assert _ego_speed(s)[20] > 5 and np.all(_ego_speed(s)[160:170] < 0.01)  # at rest inside the 15 s
    s = samples["changing_lane"]
    a, b = s.route.lane_ids[:2]
    assert s.map.lanes[a].left_neighbor == b or s.map.lanes[a].right_neighbor == b
    line = s.map.lanes[a].centerline
    lat0 = np.linalg.norm(s.ego_states[0, :2] - line[np.argmin(np.linalg.norm(line - s.ego_states[0, :2], axis=1))])
    assert lat0 < 0.3 and b in s.map.lanes_containing(s.ego_states[169, :2])
    s = samples["high_lateral_acceleration"]
    alat = np.abs(_ego_speed(s) * s.ego_states[:, EgoIndex.ANGULAR_VELOCITY])
    assert alat[SIM].max() > 2.5
    assert _ego_speed(samples["high_magnitude_speed"])[SIM].mean() > 19
    assert _ego_speed(samples["low_magnitude_speed"])[SIM].max() < 4
    s = samples["behind_long_vehicle"]
    assert s.agents.sizes[:, 0].max() >= 9
    s = samples["stationary_in_traffic"]
    assert (_ego_speed(s)[SIM] < 0.01).mean() > 0.5
    ego_light = s.traffic_lights.at(s.start_index + 50).state_of(s.route.lane_ids[0])
    assert ego_light == LightState.RED
    s = samples["starting_left_turn"]
    assert s.map.lanes[s.route.lane_ids[1]].turn == "left"
    dh = np.angle(np.exp(1j * (s.ego_states[169, 2] - s.ego_states[20, 2])))
    assert dh > 1.35  # the left turn (about pi/2, across the wider junction) is all but completed in the window
    s = samples["starting_right_turn"]
    assert s.map.lanes[s.route.lane_ids[1]].turn == "right"
    assert np.angle(np.exp(1j * (s.ego_states[169, 2] - s.ego_states[20, 2]))) < -1.4
    s = samples["starting_straight_traffic_light_intersection_traversal"]
    lane0 = s.route.lane_ids[0]
    assert s.traffic_lights.at(20).state_of(lane0) == LightState.RED
    assert s.traffic_lights.at(169).state_of(lane0) == LightState.GREEN
    s = samples["waiting_for_pedestrian_to_cross"]
    _assert_full_stop_for_pedestrian(s)
    assert _ego_speed(s)[SIM][-1] > 2.0  # and goes on once the pedestrian has crossed
    s = samples["traversing_pickup_dropoff"]
    assert any(a.kind == "pickup_dropoff" for a in s.map.areas)
    s = samples["near_multiple_vehicles"]
    d = np.linalg.norm(s.agents.states[20, :, :2] - s.ego_states[20, :2], axis=1)
    assert np.sum((d < 30) & (s.agents.types == 0)) >= 6


def test_generation_is_deterministic_by_hash(tmp_path):
    a = generate("changing_lane", 3)
    b = generate("changing_lane", 3)
    assert _digest(a, tmp_path, "a") == _digest(b, tmp_path, "b")
    assert _digest(a, tmp_path, "a") != _digest(generate("changing_lane", 4), tmp_path, "c")
    c = generate("waiting_for_pedestrian_to_cross", 5)  # a full stop (split speed solves) and retries
    assert _digest(c, tmp_path, "d") == _digest(generate("waiting_for_pedestrian_to_cross", 5), tmp_path, "e")


# Types whose log replay still loses a little progress (< 1 %) with nuPlan's LQR tracker: it runs
# ~0.3-0.5 m wide of the expert in every 90-degree junction turn and on the high-lateral-acceleration
# curves, whatever the speed (measured with benchmarks/bench_scenarios.py), and the distance lost on the
# wider arc is never made up (the tracker corrects speed, not position). No exemption from the drivable
# area (or any multiplier) any more: the connectors leave the Pacifica's swept path clear of the kerbs.


@pytest.mark.slow
def test_log_replay_with_perfect_tracking_scores_the_scenario_itself(samples):
    # the ego is the logged expert: every metric term scores the scenario itself (collisions, TTC, drivable
    # area, direction, speed limit, comfort) and each must be 1 on every type; progress is nuPlan's: the ego
    # over the iterations the planner ran (one fewer than the expert's, engine.nuplan_span), so a moving
    # expert's last 0.1 s is missing from the ego's progress on a curved route (nuPlan's own loop gives its
    # log-future planner the same, docs/nuplan.md "Fidelity")
    from align2act.metrics import evaluate
    from align2act.sim import get_planner, simulate
    for t, s in samples.items():
        m = evaluate(simulate(s, get_planner("log_replay"), mode="nonreactive", controller="perfect"), s)
        assert all(v == 1.0 for k, v in m.terms.items() if k != "ego_progress_along_expert_route"), (t, m.terms)
        assert m.terms["ego_progress_along_expert_route"] > 0.985, (t, m.terms)


@pytest.mark.slow
def test_log_replay_scores_100_and_constant_velocity_lower(samples):
    from align2act.metrics import evaluate
    from align2act.sim import get_planner, simulate
    lr, cv = {}, {}
    for t, s in samples.items():
        lr[t] = evaluate(simulate(s, get_planner("log_replay"), mode="nonreactive"), s)
        cv[t] = evaluate(simulate(s, get_planner("constant_velocity"), mode="nonreactive"), s).cls
    for t, m in lr.items():
        # every term but progress is 1 through the tracker; progress misses the expert's last 0.1 s (see the
        # test above) and, in the curves, the tracker's lag
        assert m.cls > 0.995, (t, m.terms)
        assert all(v == 1.0 for k, v in m.terms.items() if k != "ego_progress_along_expert_route"), (t, m.terms)
        assert m.terms["ego_progress_along_expert_route"] > 0.98, (t, m.terms)
    assert np.mean(list(cv.values())) < 0.8 * np.mean([m.cls for m in lr.values()])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [6, 8])
def test_tracked_right_turn_stays_on_the_road(seed):
    # the two seeds whose right turns come closest to the kerb: the junction's corner radius must leave the
    # tracked expert's footprint on the road
    from align2act.metrics import evaluate
    from align2act.metrics.drivable import drivable_from_states
    from align2act.sim import get_planner, simulate
    s = get_scenario(f"builtin/starting_right_turn/{seed}")
    h = simulate(s, get_planner("log_replay"), mode="nonreactive")
    m = evaluate(h, s)
    assert m.terms["drivable_area_compliance"] == 1.0 and m.cls > 0.995, m.terms
    assert drivable_from_states(s.map, h.ego_states).max_outside_m < 0.25


def test_splits_are_fixed_and_disjoint():
    test = list_scenarios("builtin-test14")
    assert len(test) == 140 and len({i.split("/")[1] for i in test}) == 14
    train = list_scenarios("builtin-train", n=500)
    assert len(train) == 500 and not set(test) & set(train)
    assert list_scenarios("handbuilt") == ["handbuilt/straight_lead_car", "handbuilt/red_light_intersection",
                                           "handbuilt/pedestrian_crossing", "handbuilt/cyclist_crossing"]
    with pytest.raises(ValueError, match="did you mean"):
        get_scenario("builtin/stoping_with_lead/1")


def test_save_load_round_trip(tmp_path, samples):
    s = samples["starting_left_turn"]
    p = save_scenario(s, tmp_path / "x")
    t = get_scenario(p)
    assert t.token == s.token and np.array_equal(t.ego_states, s.ego_states)
    assert np.array_equal(t.agents.states, s.agents.states, equal_nan=True)
    assert np.array_equal(t.traffic_lights.states, s.traffic_lights.states)
    assert set(t.map.lanes) == set(s.map.lanes) and len(t.map.stop_lines) == len(s.map.stop_lines)


def test_render_writes_png(tmp_path, samples):
    from align2act.render import render_scenario
    out = render_scenario(samples["starting_left_turn"], None, tmp_path / "x.png")
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"


def test_cli_list(capsys):
    import argparse

    from align2act.commands import scenarios as cmd
    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    args = parser.parse_args(["scenarios", "list", "--split", "builtin-test14", "--json"])
    assert args.func(args) == 0
    import json
    assert len(json.loads(capsys.readouterr().out)) == 140
