import zipfile

import numpy as np
import pytest

from align2act.map import Lane, MapArea, MapData, StopLine
from align2act.scenario import AgentTracks, LightTimeline, Scenario
from align2act.scenario_io import ScenarioFormatError, load_scenario, save_scenario
from align2act.scene import Route
from align2act.types import EgoIndex, LightState


def tiny_scenario(num_frames: int = 60) -> Scenario:
    line = np.column_stack([np.linspace(0, 200, 21), np.zeros(21)])
    lane = Lane(7, line, line + [0, 1.75], line - [0, 1.75], speed_limit=15.0)
    world = MapData(lanes={7: lane}, stop_lines=[StopLine(1, [[100, -1.75], [100, 1.75]], (7,))],
                    areas=[MapArea(3, "crosswalk", [[102, -2], [106, -2], [106, 2], [102, 2]])])
    t = 0.1 * np.arange(num_frames)
    ego = np.zeros((num_frames, 11))
    ego[:, EgoIndex.X] = 10 + 8.0 * t
    ego[:, EgoIndex.VELOCITY_X] = 8.0
    agents = np.zeros((num_frames, 1, 5))
    agents[:, 0, 0] = 40 + 8.0 * t
    agents[:, 0, 3] = 8.0
    valid = np.ones((num_frames, 1), bool)
    valid[:5] = False
    agents[:5] = np.nan  # invalid frames may hold anything
    lights = np.full((num_frames, 1), LightState.GREEN)
    lights[30:] = LightState.RED
    return Scenario("tok", "following_lane_with_lead", world, t, ego,
                    AgentTracks([42], ["vehicle"], [[4.6, 1.9]], agents, valid), LightTimeline([7], lights),
                    Route((7,), line, "keep lane"), start_index=20, num_iterations=30, metadata={"source": "test"})


def test_round_trip_is_equal(tmp_path):
    sc = tiny_scenario()
    path = save_scenario(sc, tmp_path / "s")
    assert path.name == "s.a2a.npz"
    back = load_scenario(path)
    np.testing.assert_array_equal(back.ego_states, sc.ego_states)
    np.testing.assert_array_equal(back.agents.states, sc.agents.states)
    np.testing.assert_array_equal(back.agents.valid, sc.agents.valid)
    np.testing.assert_array_equal(back.traffic_lights.states, sc.traffic_lights.states)
    assert back.map.lanes[7].speed_limit == 15.0 and back.map.stop_lines[0].lane_ids == (7,)
    assert back.map.crosswalks[0].id == 3 and back.metadata == {"source": "test"}
    assert (back.token, back.scenario_type, back.start_index, back.num_iterations) == ("tok", sc.scenario_type, 20, 30)


def test_same_scenario_same_bytes(tmp_path, monkeypatch):
    import time

    a = save_scenario(tiny_scenario(), tmp_path / "a").read_bytes()
    real = time.time
    monkeypatch.setattr(time, "time", lambda: real() + 3600.0)  # a save an hour later
    monkeypatch.setattr(time, "localtime", lambda *a: __import__("time").gmtime(real() + 3600.0))
    b = save_scenario(tiny_scenario(), tmp_path / "b").read_bytes()
    assert a == b


def test_scene_at_builds_history_and_nearest_agents():
    sc = tiny_scenario()
    scene = sc.scene_at(24)
    assert scene.ego_history.shape == (21, 11) and scene.history_times[0] == pytest.approx(-2.0)
    assert len(scene.agents) == 1 and scene.agents.predictions.shape == (1, 80, 3)
    assert not scene.agents.history_valid[0, 0]  # the track starts at frame 5: frame 4 is the oldest and invalid
    assert scene.traffic_lights.state_of(7) == LightState.GREEN
    assert scene.speed_limit == 15.0 and scene.iteration == 4


def test_bad_files_name_file_and_field(tmp_path):
    with pytest.raises(ScenarioFormatError, match="no such file"):
        load_scenario(tmp_path / "missing.a2a.npz")
    junk = tmp_path / "junk.a2a.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ScenarioFormatError, match="junk.a2a.npz: not a readable"):
        load_scenario(junk)
    good = save_scenario(tiny_scenario(), tmp_path / "good")
    with zipfile.ZipFile(good) as z:
        members = {n: z.read(n) for n in z.namelist()}
    broken = tmp_path / "broken.a2a.npz"
    with zipfile.ZipFile(broken, "w") as z:
        for n, data in members.items():
            if n != "ego_states.npy":
                z.writestr(n, data)
    with pytest.raises(ScenarioFormatError, match="broken.a2a.npz: missing field 'ego_states'"):
        load_scenario(broken)


def test_nan_in_valid_agent_frame_rejected():
    sc = tiny_scenario()
    states = sc.agents.states.copy()
    states[10, 0, 1] = np.nan
    with pytest.raises(ValueError, match=r"agents.states: non-finite value at valid index \(10, 0\)"):
        AgentTracks([42], ["vehicle"], [[4.6, 1.9]], states, sc.agents.valid)
