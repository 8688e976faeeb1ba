"""The scenario library: roads, hand-built scenarios, the generator's 14 types, splits, io, render."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from align2act.map import polyline_headings
from align2act.scenario_io import load_scenario, save_scenario
from align2act.scenarios.checks import check_scenario
from align2act.scenarios.generator import SCENARIO_TYPES, generate
from align2act.scenarios.paths import Path
from align2act.scenarios.registry import get_scenario, list_scenarios
from align2act.scenarios.roads import MapBuilder
from align2act.types import AgentType, EgoIndex, LightState

SIM = slice(20, 170)


def _digest(scenario) -> str:
    """Hash of everything save_scenario writes (zip members' bytes; the zip's own timestamps excluded)."""
    import io, zipfile  # noqa: E401
    buf = io.BytesIO()
    save_scenario(scenario, "/dev/null") if False else None
    from align2act import scenario_io
    import tempfile, os  # noqa: E401
    with tempfile.TemporaryDirectory() as tmp:
        p = scenario_io.save_scenario(scenario, os.path.join(tmp, "s"))
        with zipfile.ZipFile(p) as z:
            h = hashlib.sha256()
            for name in sorted(z.namelist()):
                h.update(name.encode() + z.read(name))
    return h.hexdigest()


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
        assert lead_speed[SIM][0] > 8 and lead_speed[SIM][-1] < 0.05 and v[SIM][-1] < 3.0 and v[-1] < 0.3
    if name == "red_light_intersection":
        ego_light = s.traffic_lights.at(s.end_index).state_of(s.route.lane_ids[0])
        assert ego_light == LightState.RED and v[SIM][-1] < 0.5 and v[-1] < 0.1
    if name == "pedestrian_crossing":
        assert v[SIM].min() < 0.4 * v[0] and v[-1] > 3.0  # yields to the pedestrian, then goes on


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
    lead = [i for i in range(len(s.agents.ids)) if np.linalg.norm(s.agents.states[20, i, :2] - s.ego_states[20, :2]) < 60]
    sp = np.hypot(s.agents.states[:, :, 3], s.agents.states[:, :, 4])
    assert any(sp[20, i] > 5 and sp[169, i] < 0.05 for i in lead)
    assert _ego_speed(s)[169] < 2.5 and _ego_speed(s)[-1] < 0.3
    s = samples["changing_lane"]
    a, b = s.route.lane_ids[:2]
    assert s.map.lanes[a].left_neighbor == b or s.map.lanes[a].right_neighbor == b
    lat0 = np.linalg.norm(s.ego_states[0, :2] - s.map.lanes[a].centerline[np.argmin(np.linalg.norm(s.map.lanes[a].centerline - s.ego_states[0, :2], axis=1))])
    assert lat0 < 0.3 and b in s.map.lanes_containing(s.ego_states[169, :2])
    s = samples["high_lateral_acceleration"]
    alat = np.abs(_ego_speed(s) * s.ego_states[:, EgoIndex.ANGULAR_VELOCITY])
    assert alat[SIM].max() > 2.5
    assert _ego_speed(samples["high_magnitude_speed"])[SIM].mean() > 19
    assert _ego_speed(samples["low_magnitude_speed"])[SIM].max() < 4
    s = samples["behind_long_vehicle"]
    assert s.agents.sizes[:, 0].max() >= 9
    s = samples["stationary_in_traffic"]
    assert (_ego_speed(s)[SIM] < 0.1).mean() > 0.5
    s = samples["starting_left_turn"]
    assert s.map.lanes[s.route.lane_ids[1]].turn == "left" and _ego_speed(s)[20] < 0.5
    assert s.ego_states[169, 2] - s.ego_states[20, 2] > 0.3  # the left turn starts inside the window
    s = samples["starting_right_turn"]
    assert s.map.lanes[s.route.lane_ids[1]].turn == "right"
    s = samples["waiting_for_pedestrian_to_cross"]
    import shapely
    cw = shapely.Polygon(s.map.crosswalks[0].polygon)
    peds = np.nonzero(s.agents.types == int(AgentType.PEDESTRIAN))[0]
    on_cw = [k for k in range(20, 170) for i in peds if cw.contains(shapely.Point(*s.agents.states[k, i, :2]))]
    assert on_cw and _ego_speed(s)[SIM].min() < 0.6 * _ego_speed(s)[0]  # yields (not always a full stop yet)
    s = samples["traversing_pickup_dropoff"]
    assert any(a.kind == "pickup_dropoff" for a in s.map.areas)
    s = samples["near_multiple_vehicles"]
    d = np.linalg.norm(s.agents.states[20, :, :2] - s.ego_states[20, :2], axis=1)
    assert np.sum((d < 30) & (s.agents.types == 0)) >= 6


def test_generation_is_deterministic_by_hash():
    a = generate("changing_lane", 3)
    b = generate("changing_lane", 3)
    assert _digest(a) == _digest(b)
    assert _digest(a) != _digest(generate("changing_lane", 4))


def test_splits_are_fixed_and_disjoint():
    test = list_scenarios("builtin-test14")
    assert len(test) == 140 and len({i.split("/")[1] for i in test}) == 14
    train = list_scenarios("builtin-train", n=500)
    assert len(train) == 500 and not set(test) & set(train)
    assert list_scenarios("handbuilt") == ["handbuilt/straight_lead_car", "handbuilt/red_light_intersection",
                                           "handbuilt/pedestrian_crossing"]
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
