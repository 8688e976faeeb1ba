"""Real-log importers: the shared ScenarioNet / CommonRoad files and bad input."""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import shapely

from align2act.frames import box_corners, rear_axle_to_center
from align2act.importers import ScenarioImportError, UnsafePickleError, import_files, load_commonroad, load_scenarionet
from align2act.importers.safe_pickle import safe_loads
from align2act.scenario import Scenario
from align2act.scenario_io import load_scenario, save_scenario
from align2act.types import EgoIndex, LightState

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
# every shared ScenarioNet file: scenarionet/ (2 Waymo, 1 nuScenes) and scenarionet-extra/ (3 nuScenes)
SN_FILES = sorted((SHARED / "data" / "scenarionet").glob("*/*.pkl")) + sorted(
    (SHARED / "data" / "scenarionet-extra").glob("*/*.pkl"))
CR_FILES = sorted((SHARED / "data" / "commonroad").glob("*.xml"))
needs_data = pytest.mark.skipif(len(SN_FILES) < 3 or len(CR_FILES) < 2, reason="../shared data not present")


@pytest.fixture(scope="module")
def sn_scenarios() -> dict[str, Scenario]:
    return {p.name: load_scenarionet(p) for p in SN_FILES}


@pytest.fixture(scope="module")
def cr_scenarios() -> dict[str, Scenario]:
    return {p.name: s for p in CR_FILES for s in load_commonroad(p)}


def expert_inside_fraction(sc: Scenario, tolerance: float = 0.3) -> float:
    """Fraction of valid expert frames whose footprint lies within the drivable area (+ tolerance)."""
    poses = sc.ego_states[sc.ego_valid, :3]
    corners = box_corners(rear_axle_to_center(poses, sc.vehicle.rear_axle_to_center), sc.vehicle.length,
                          sc.vehicle.width)
    area = sc.map.drivable_geometry.buffer(tolerance)
    return float(np.mean([area.contains(shapely.Polygon(c)) for c in corners]))


# ---- shared files ---------------------------------------------------------------------------------

@needs_data
def test_all_shared_files_import(sn_scenarios, cr_scenarios):
    assert len(sn_scenarios) == len(SN_FILES) >= 3 and len(cr_scenarios) == 2
    for name, sc in {**sn_scenarios, **cr_scenarios}.items():
        assert sc.start_index >= 20 and sc.num_iterations >= 30, name
        assert sc.ego_valid[sc.start_index - 20: sc.start_index + 1].all(), name
        assert len(sc.agents.ids) > 5 and len(sc.map.lanes) >= 3, name
        assert sc.route.lane_ids and len(sc.route.centerline) >= 2, name
        json.dumps(sc.metadata)  # the header stores it as JSON


@needs_data
def test_scenarionet_frames_and_route(sn_scenarios):
    for name, sc in sn_scenarios.items():
        if "waymo" in sc.metadata["dataset"]:  # 9.1 s at 10 Hz: 2 s past, the rest simulated
            assert sc.num_frames == 91 and sc.num_iterations == 71
        else:
            assert sc.num_iterations == 150 and sc.metadata["future_frames_after_end"] > 0
        assert sc.metadata["route_source"] == "lanes", name  # the expert follows the matched lane chain
        s_start, lat_start = sc.route.project(sc.ego_states[sc.start_index, :2])
        s_end, _ = sc.route.project(sc.ego_states[sc.end_index, :2])
        assert abs(lat_start) < 1.5, name
        driven = np.sum(np.linalg.norm(np.diff(sc.expert_states()[:, :2], axis=0), axis=1))
        if driven < 1.0:  # a standing ego (nuScenes scene-0553): the route still starts where it stands
            assert abs(s_end - s_start) < 1.0, name
        else:
            assert s_end > s_start + 10.0, name


@needs_data
def test_expert_states_smooth_and_consistent(sn_scenarios):
    for name, sc in sn_scenarios.items():
        e = sc.ego_states[sc.ego_valid]
        step = np.linalg.norm(np.diff(e[:, :2], axis=0), axis=1) / sc.dt  # speed from positions
        speed = 0.5 * (e[1:, EgoIndex.VELOCITY_X] + e[:-1, EgoIndex.VELOCITY_X])
        assert np.median(np.abs(step - speed)) < 0.2, name
        assert np.max(np.abs(step - speed)) < 1.5, name
        assert np.max(np.abs(e[:, EgoIndex.VELOCITY_Y])) < 0.5, name  # rear axle: no side slip
        assert np.max(np.abs(e[:, EgoIndex.ACCELERATION_X])) < 4.0, name
        jerk = np.diff(e[:, EgoIndex.ACCELERATION_X]) / sc.dt
        assert np.max(np.abs(jerk)) < 8.0, name
        moving = step > 2.0  # heading agrees with the direction of motion
        motion = np.arctan2(np.diff(e[:, 1]), np.diff(e[:, 0]))
        dh = np.angle(np.exp(1j * (motion - e[:-1, 2])))
        assert not moving.any() or np.max(np.abs(dh[moving])) < 0.1, name  # scene-0553 never moves


@needs_data
def test_real_log_quirks_of_the_extra_nuscenes_files(sn_scenarios):
    """scene-0553: the ego never moves; scene-0103: its logged positions, differenced, reach > 8 m/s² (the
    log's last frames jump). The imported expert is standing / smooth all the same."""
    from align2act.importers.safe_pickle import safe_load

    by_id = {sc.metadata["scenario_id"]: sc for sc in sn_scenarios.values()}
    if "scene-0553" not in by_id or "scene-0103" not in by_id:
        pytest.skip("scenarionet-extra not present")
    standing = by_id["scene-0553"]
    assert np.max(np.abs(standing.ego_states[standing.ego_valid, EgoIndex.VELOCITY_X])) < 0.1
    assert standing.num_iterations == 150 and standing.metadata["route_source"] in ("lanes", "expert_path")
    raw = safe_load(next(p for p in SN_FILES if "scene-0103" in p.name))["tracks"]["ego"]["state"]["position"]
    acc = np.gradient(np.gradient(np.asarray(raw, float)[:, :2], 0.1, axis=0), 0.1, axis=0)
    assert np.max(np.linalg.norm(acc, axis=1)) > 8.0
    jumpy = by_id["scene-0103"]
    assert np.max(np.abs(jumpy.ego_states[jumpy.ego_valid, EgoIndex.ACCELERATION_X])) < 4.0
    for sc in by_id.values():  # nuScenes' 100 km/h everywhere is a placeholder: city defaults instead
        if sc.metadata["dataset"] == "nuscenes":
            info = sc.metadata["speed_limits"]
            assert info["placeholders_ignored"] > 0 and info["from_map"] == 0
            assert all(ln.speed_limit < 14.0 for ln in sc.map.lanes.values())


@needs_data
def test_expert_inside_drivable_area(sn_scenarios):
    fractions = {name: expert_inside_fraction(sc) for name, sc in sn_scenarios.items()}
    print("expert inside drivable area:", fractions)
    assert all(f >= 0.95 for f in fractions.values()), fractions


@needs_data
def test_waymo_lights_have_states_and_stop_lines(sn_scenarios):
    waymo = [sc for sc in sn_scenarios.values() if sc.metadata["dataset"] == "waymo"]
    assert len(waymo) == 2
    for sc in waymo:
        lights = sc.traffic_lights
        assert len(lights.lane_ids) > 0
        assert np.any(lights.states != LightState.UNKNOWN)
        stop_lanes = {lid for sl in sc.map.stop_lines for lid in sl.lane_ids}
        assert set(int(i) for i in lights.lane_ids) == stop_lanes
        for sl in sc.map.stop_lines:  # across the start of its lane, about a lane wide
            lane = sc.map.lanes[sl.lane_ids[0]]
            assert 1.5 < np.linalg.norm(sl.line[1] - sl.line[0]) < 6.5
            assert np.linalg.norm(sl.line.mean(axis=0) - lane.centerline[0]) < 2.0
    greens = [np.any(sc.traffic_lights.states == LightState.GREEN) for sc in waymo]
    assert any(greens)


@needs_data
def test_scenarionet_speed_limits_and_lane_graph(sn_scenarios):
    for name, sc in sn_scenarios.items():
        limits = np.array([ln.speed_limit for ln in sc.map.lanes.values()])
        assert np.mean(np.isfinite(limits)) > 0.5, name
        assert np.all(limits[np.isfinite(limits)] > 2.0), name
        assert sum(len(ln.successors) for ln in sc.map.lanes.values()) > len(sc.map.lanes) * 0.5, name
        for a, b in zip(sc.route.lane_ids, sc.route.lane_ids[1:]):
            assert b in sc.map.lanes[a].successors, name


@needs_data
def test_round_trip_through_npz(sn_scenarios, cr_scenarios, tmp_path):
    for sc in [*sn_scenarios.values(), *cr_scenarios.values()]:
        back = load_scenario(save_scenario(sc, tmp_path / "x"))
        np.testing.assert_array_equal(back.ego_states, sc.ego_states)
        np.testing.assert_array_equal(back.agents.states, sc.agents.states)
        np.testing.assert_array_equal(back.traffic_lights.states, sc.traffic_lights.states)
        assert back.metadata == sc.metadata and back.route.lane_ids == sc.route.lane_ids
        assert len(back.map.lanes) == len(sc.map.lanes) and len(back.map.stop_lines) == len(sc.map.stop_lines)


@pytest.mark.slow
@needs_data
def test_import_files_writes_npz(tmp_path):
    paths = import_files("scenarionet", SN_FILES[:1], tmp_path) + import_files("commonroad", CR_FILES, tmp_path)
    assert len(paths) == 3 and all(p.name.endswith(".a2a.npz") and p.exists() for p in paths)
    assert load_scenario(paths[-1]).metadata["source"] == "commonroad"


@needs_data
def test_commonroad_ego_history_goal_and_resampling(cr_scenarios):
    for sc in cr_scenarios.values():
        assert sc.metadata["expert"] is False
        assert not sc.ego_valid[sc.start_index + 1:].any() and sc.ego_valid[: sc.start_index + 1].sum() >= 21
        hist = sc.ego_states[sc.start_index - 20: sc.start_index + 1]
        step = np.linalg.norm(np.diff(hist[:, :2], axis=0), axis=1) / sc.dt  # constant speed backwards
        np.testing.assert_allclose(step, hist[-1, EgoIndex.VELOCITY_X], rtol=1e-6)
        goal = sc.metadata["goal"]
        assert goal["polygons"] and len(goal["centre"]) == 2 and sc.route.goal is not None
        assert shapely.Polygon(goal["polygons"][0]).buffer(0.5).contains(shapely.Point(goal["centre"]))
        ego = sc.ego_states[sc.start_index, :2]  # the ego starts on a route lane
        assert any(i in sc.route.lane_ids for i in sc.map.lanes_containing(ego))
    highd = cr_scenarios["DEU_LocationCLower6-1_60_T-300.xml"]
    assert highd.metadata["resampled"] and highd.metadata["source_dt"] == 0.2
    assert all(abs(ln.speed_limit - 36.11) < 1e-6 for ln in highd.map.lanes.values())
    # interpolated 5 Hz tracks: positions move smoothly every 0.1 s
    s, v = highd.agents.states, highd.agents.valid
    both = v[1:] & v[:-1]
    d = np.linalg.norm(s[1:, :, :2] - s[:-1, :, :2], axis=-1)[both]
    speed = np.hypot(s[1:, :, 3], s[1:, :, 4])[both]
    assert np.median(np.abs(d / 0.1 - speed)) < 1.0
    # the ego cannot run past the end of the 500 m map at 38 m/s
    assert highd.metadata["num_iterations_limited_by"] == "map"


# ---- bad input ------------------------------------------------------------------------------------

def synthetic_scenarionet(dt: float = 0.1, n: int = 60, nan_agent: bool = False) -> dict:
    """A minimal ScenarioNet dict: one straight lane, the ego and two agents."""
    t = dt * np.arange(n)
    5.0 * t
    def track(x0, kind="VEHICLE", speed=5.0):
        pos = np.column_stack([x0 + speed * t, np.zeros(n), np.zeros(n)])
        return {"type": kind, "state": {"position": pos, "heading": np.zeros(n),
                                        "velocity": np.column_stack([np.full(n, speed), np.zeros(n)]),
                                        "valid": np.ones(n, bool), "length": np.full(n, 4.5), "width": np.full(n, 2.0)}}
    tracks = {"1": track(0.0), "2": track(20.0), "3": track(-5.0, "PEDESTRIAN", 1.0)}
    if nan_agent:
        tracks["2"]["state"]["position"][7, 0] = np.nan
    lane_x = np.linspace(-50, 400, 200)
    lane = {"type": "LANE_SURFACE_STREET", "polyline": np.column_stack([lane_x, np.zeros_like(lane_x)]),
            "speed_limit_mph": "25.0", "entry_lanes": "[]", "exit_lanes": "[]", "left_boundaries": "[]",
            "right_boundaries": "[]", "left_neighbor": "[]", "right_neighbor": "[]"}
    return {"id": "synthetic", "version": "test", "length": n, "tracks": tracks,
            "map_features": {"100": lane}, "dynamic_map_states": {},
            "metadata": {"sdc_id": "1", "ts": t, "dataset": "waymo", "scenario_id": "synthetic"}}


def write(tmp_path: Path, data: dict, name: str = "scene.pkl") -> Path:
    path = tmp_path / name
    path.write_bytes(pickle.dumps(data, protocol=4))
    return path


def test_synthetic_imports_and_resamples_5hz(tmp_path):
    sc = load_scenarionet(write(tmp_path, synthetic_scenarionet()))
    assert sc.num_frames == 60 and sc.start_index == 20 and sc.num_iterations == 40
    assert abs(sc.map.lanes[100].speed_limit - 25 * 0.44704) < 1e-9
    sc5 = load_scenarionet(write(tmp_path, synthetic_scenarionet(dt=0.2, n=30), "slow.pkl"))
    assert sc5.metadata["resampled"] and sc5.num_frames == 59
    np.testing.assert_allclose(np.diff(sc5.ego_states[:, 0]), 0.5, atol=1e-6)  # 5 m/s at 0.1 s


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_hostile_pickle_is_refused_not_executed(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"tracks": _Evil(marker)}))
    with pytest.raises(UnsafePickleError) as err:
        load_scenarionet(path)
    assert str(path) in str(err.value) and "system" in str(err.value)
    assert not marker.exists()
    with pytest.raises(UnsafePickleError, match="builtins.eval"):
        safe_loads(b"cbuiltins\neval\n(S'1'\ntR.")


def test_safe_pickle_admits_numpy_and_containers():
    data = {"a": np.arange(5.0), "b": [1, 2.5, "x", None, (True,)], "c": np.float32(3.0), "d": {1, 2}}
    back = safe_loads(pickle.dumps(data))
    np.testing.assert_array_equal(back["a"], data["a"])
    assert back["b"] == data["b"] and back["c"] == 3.0 and back["d"] == {1, 2}


def test_truncated_pickle(tmp_path):
    path = tmp_path / "cut.pkl"
    path.write_bytes(pickle.dumps(synthetic_scenarionet())[:500])
    with pytest.raises(ScenarioImportError, match="cut.pkl.*truncated"):
        load_scenarionet(path)


@pytest.mark.parametrize("key", ["tracks", "map_features", "metadata"])
def test_missing_key(tmp_path, key):
    data = synthetic_scenarionet()
    del data[key]
    with pytest.raises(ScenarioImportError, match=f"scene.pkl: missing field '{key}'"):
        load_scenarionet(write(tmp_path, data))


def test_missing_sdc_and_bad_ego(tmp_path):
    data = synthetic_scenarionet()
    del data["metadata"]["sdc_id"]
    with pytest.raises(ScenarioImportError, match="metadata.sdc_id"):
        load_scenarionet(write(tmp_path, data))
    data = synthetic_scenarionet()
    data["tracks"]["1"]["state"]["heading"][3] = np.nan
    with pytest.raises(ScenarioImportError, match=r"track 1 \(the ego\).*state.heading"):
        load_scenarionet(write(tmp_path, data))


def test_nan_track_is_dropped_with_warning(tmp_path):
    with pytest.warns(UserWarning, match=r"track 2.*state.position.*step 7"):
        sc = load_scenarionet(write(tmp_path, synthetic_scenarionet(nan_agent=True)))
    assert sc.metadata["dropped_tracks"] == ["2"] and len(sc.agents.ids) == 1


def test_unknown_format_and_bad_files(tmp_path):
    with pytest.raises(ScenarioImportError, match="unknown format 'lanelet2'"):
        import_files("lanelet2", [tmp_path / "x"], tmp_path)
    bad = tmp_path / "bad.xml"
    bad.write_text("<commonRoad><lanelet id='1'>")
    with pytest.raises(ScenarioImportError, match="bad.xml.*CommonRoad"):
        load_commonroad(bad)
    with pytest.raises(ScenarioImportError, match="no such file"):
        load_scenarionet(tmp_path / "missing.pkl")
    text = tmp_path / "notpickle.pkl"
    text.write_text("hello")
    with pytest.raises(ScenarioImportError, match="notpickle.pkl"):
        load_scenarionet(text)


@pytest.mark.slow
@needs_data
def test_imported_scenes_simulate(sn_scenarios, cr_scenarios):
    """Log replay scores CLS-NR >= 0.9 on the ScenarioNet scenes; IDM runs on all of them, CommonRoad too."""
    sim = pytest.importorskip("align2act.sim.simulator")
    planners = pytest.importorskip("align2act.sim.planners")
    metrics = pytest.importorskip("align2act.metrics")
    for name, sc in sn_scenarios.items():
        history = sim.simulate(sc, planners.get_planner("log_replay"), mode="nonreactive")
        assert metrics.evaluate(history, sc).cls >= 0.9, name
    for name, sc in {**sn_scenarios, **cr_scenarios}.items():
        history = sim.simulate(sc, planners.get_planner("idm"), mode="nonreactive")
        assert len(history.failures) == 0, name
        assert np.all(np.isfinite(history.ego_states)), name
