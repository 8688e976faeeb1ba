"""Issue 15, real logs: batch import, malformed elements, start overlaps, CommonRoad lights, speed limits,
log replay / progress / render without a logged expert. Every input here is hand-made."""

from __future__ import annotations

import copy
import json
import pickle
import warnings
from pathlib import Path

import numpy as np
import pytest

from align2act.importers import (
    ScenarioImportError,
    import_batch,
    load_commonroad,
    load_scenarionet,
)
from align2act.importers.commonroad_lights import cycle_states
from align2act.importers.speed_limits import DEFAULT_LIMITS
from align2act.scenario import Scenario
from align2act.scenario_io import load_scenario, save_scenario
from align2act.types import LightState
from tests.importers.commonroad_xml import (
    CYCLE,
    junction_xml,
)
from tests.importers.test_importers import synthetic_scenarionet, write

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def cr_file(tmp_path: Path, name: str = "junction.xml", **kwargs) -> Path:
    path = tmp_path / name
    path.write_text(junction_xml(**kwargs))
    return path


def load_quiet(loader, path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = loader(path)
    return out, [str(w.message) for w in caught]


# ---- item 11: batch import ------------------------------------------------------------------------

def test_batch_import_goes_on_past_bad_files(tmp_path):
    good = write(tmp_path, synthetic_scenarionet(), "good.pkl")
    cut = tmp_path / "cut.pkl"
    cut.write_bytes(pickle.dumps(synthetic_scenarionet())[:300])
    text = tmp_path / "text.pkl"
    text.write_text("not a pickle")
    no_ego = synthetic_scenarionet()
    no_ego["metadata"]["sdc_id"] = "99"
    no_ego_path = write(tmp_path, no_ego, "noego.pkl")
    good2 = write(tmp_path, synthetic_scenarionet(), "good2.pkl")
    out = tmp_path / "out"
    report = import_batch("scenarionet", [cut, good, text, tmp_path / "missing.pkl", no_ego_path, good2], out)
    assert report.ok == [good, good2] and report.summary == "2 ok, 4 failed"
    assert [p.name for p, _ in report.failed] == ["cut.pkl", "text.pkl", "missing.pkl", "noego.pkl"]
    for path, reason in report.failed:
        assert str(path) in reason and "\n" not in reason
    assert "sdc_id" in report.failed[3][1] and "'99'" in report.failed[3][1]
    assert len(report.written) == 2 and all(p.exists() for p in report.written)


def test_batch_import_cli_reports_each_failure_and_exits_nonzero(tmp_path, capsys):
    from align2act.cli import main

    good = write(tmp_path, synthetic_scenarionet(), "good.pkl")
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(b"\x80\x04junk")
    rc = main(["scenarios", "import", "--source", "scenarionet", str(bad), str(good), "--out", str(tmp_path / "o")])
    err = capsys.readouterr()
    assert rc == 2
    lines = [ln for ln in err.err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "bad.pkl" in lines[0]
    assert "1 ok, 1 failed" in err.err and "Traceback" not in err.err
    assert err.out.strip().endswith(".a2a.npz")
    rc = main(["scenarios", "import", "--source", "scenarionet", str(good), "--out", str(tmp_path / "o2")])
    assert rc == 0 and "1 ok, 0 failed" in capsys.readouterr().err


def test_batch_import_reports_an_unexpected_error_and_goes_on(tmp_path, monkeypatch):
    from align2act import importers

    real = importers.load_source
    good = write(tmp_path, synthetic_scenarionet(), "good.pkl")
    buggy = write(tmp_path, synthetic_scenarionet(), "buggy.pkl")

    def load(source, path):
        if path.name == "buggy.pkl":
            raise ZeroDivisionError("a bug")
        return real(source, path)

    monkeypatch.setattr(importers, "load_source", load)
    seen = []
    report = import_batch("scenarionet", [buggy, good], tmp_path / "o", on_unexpected=lambda p, tb: seen.append(tb))
    assert report.summary == "1 ok, 1 failed" and "internal error (ZeroDivisionError" in report.failed[0][1]
    assert "Traceback" in seen[0]


# ---- item 7 (ScenarioNet): one bad element is dropped, not the file -------------------------------

BAD_TRACK_FIELDS = [("state", "position", "abc"), ("state", "heading", np.zeros(3)), ("state", "velocity", {}),
                    ("state", "length", "long"), ("state", "valid", ["x"] * 60), ("state", None, [1, 2, 3]),
                    (None, None, "not a track")]


@pytest.mark.parametrize("where,key,value", BAD_TRACK_FIELDS)
def test_one_malformed_track_is_dropped_with_a_warning(tmp_path, where, key, value):
    data = synthetic_scenarionet()
    if where is None:
        data["tracks"]["2"] = value
    elif key is None:
        data["tracks"]["2"]["state"] = value
    else:
        data["tracks"]["2"]["state"][key] = value
    sc, msgs = load_quiet(load_scenarionet, write(tmp_path, data))
    assert sc.metadata["dropped_tracks"] == ["2"] and len(sc.agents.ids) == 1
    assert any("dropped track" in m and "track 2" in m and "scene.pkl" in m for m in msgs), msgs


def light_feature(n: int = 60) -> dict:
    return {"lane": "100", "stop_point": np.array([30.0, 0.0, 0.0]), "state": {"object_state": ["LANE_STATE_STOP"] * n}}


def test_malformed_lane_area_and_light_are_dropped_and_listed(tmp_path):
    data = synthetic_scenarionet()
    lane2 = copy.deepcopy(data["map_features"]["100"])
    lane2["polyline"] = np.column_stack([np.linspace(-50, 400, 50), np.full(50, 3.5)])
    lane2["exit_lanes"] = 7.0  # not a list
    data["map_features"]["101"] = lane2
    data["map_features"]["200"] = {"type": "CROSSWALK", "polygon": "[1,"}
    data["dynamic_map_states"] = {"7": light_feature(), "8": {"lane": "100", "state": "RED"}}
    sc, msgs = load_quiet(load_scenarionet, write(tmp_path, data))
    assert sorted(sc.metadata["dropped_map_features"]) == ["101", "200"]
    assert 101 not in sc.map.lanes and not sc.map.areas
    assert sc.metadata["dropped_lights"] == [] and list(sc.traffic_lights.lane_ids) == [100]  # 8: a duplicate lane
    assert any("lane 101" in m and "exit_lanes" in m for m in msgs), msgs
    data["dynamic_map_states"] = {"8": {"lane": "100", "state": "RED"}}
    sc, msgs = load_quiet(load_scenarionet, write(tmp_path, data))
    assert sc.metadata["dropped_lights"] == ["8"] and not len(sc.traffic_lights.lane_ids)
    assert any("dynamic_map_states[8]" in m and "object_state" in m for m in msgs), msgs


MUTATIONS = [None, "abc", 1e308, -1, [], {}, np.zeros((3, 7)), np.full((60, 3), np.nan), np.array(["x"] * 60), True,
             "[1,", np.zeros(0)]


def _paths(d: dict, prefix=()):
    for k, v in d.items():
        yield (*prefix, k)
        if isinstance(v, dict):
            yield from _paths(v, (*prefix, k))


def test_every_field_mutation_gives_a_clear_error_or_a_scenario(tmp_path):
    """Each field of a hand-made file, replaced by each of a dozen wrong values: ScenarioImportError naming the
    file, or a Scenario (the bad element dropped). Nothing else escapes."""
    base = synthetic_scenarionet()
    base["dynamic_map_states"] = {"7": light_feature()}
    base["map_features"]["200"] = {"type": "CROSSWALK", "polygon": np.array([[10, -3], [12, -3], [12, 3], [10, 3.0]])}
    outcomes = {"error": 0, "scenario": 0}
    for path in list(_paths(base)):
        for value in MUTATIONS:
            data = copy.deepcopy(base)
            node = data
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
            f = write(tmp_path, data, "m.pkl")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    sc = load_scenarionet(f)
                except ScenarioImportError as exc:
                    assert "m.pkl" in str(exc) and "\n" not in str(exc), (path, value, exc)
                    outcomes["error"] += 1
                else:
                    assert isinstance(sc, Scenario)
                    outcomes["scenario"] += 1
    assert outcomes["error"] > 50 and outcomes["scenario"] > 50, outcomes


# ---- item 12: the ego starts inside an agent ------------------------------------------------------

def test_commonroad_start_overlap_is_dropped_and_recorded(tmp_path):
    (sc,), msgs = load_quiet(load_commonroad, cr_file(tmp_path, overlap_obstacle=True))
    assert sc.metadata["start_overlaps_dropped"] == [
        {"agent": 102, "type": "vehicle", "overlap_m2": pytest.approx(7.022, abs=0.05)}]
    assert 102 not in sc.agents.ids and 102 not in sc.metadata["agent_source_ids"]
    assert sorted(sc.agents.ids) == [100, 101]
    assert any("starts inside vehicle 102" in m for m in msgs)
    (clean,), _ = load_quiet(load_commonroad, cr_file(tmp_path, "clean.xml"))
    assert clean.metadata["start_overlaps_dropped"] == [] and sorted(clean.agents.ids) == [100, 101]


def test_commonroad_start_overlap_no_longer_collides_at_iteration_0(tmp_path):
    from align2act.metrics import evaluate
    from align2act.sim.planners import get_planner
    from align2act.sim.simulator import simulate

    (sc,), _ = load_quiet(load_commonroad, cr_file(tmp_path, overlap_obstacle=True))
    history = simulate(sc, get_planner("constant_velocity"), mode="nonreactive")
    events = evaluate(history, sc).values["collisions"]  # constant velocity does reach the slower lead later
    assert all(e["iteration"] > 10 and e["agent_id"] != 102 for e in events), events


def test_scenarionet_start_overlap_is_dropped(tmp_path):
    data = synthetic_scenarionet()
    # track 2 at the ego's box centre (the ego track is logged at the box centre for Waymo)
    data["tracks"]["2"]["state"]["position"][:, 0] = data["tracks"]["1"]["state"]["position"][:, 0] + 1.0
    sc, msgs = load_quiet(load_scenarionet, write(tmp_path, data))
    assert [d["agent"] for d in sc.metadata["start_overlaps_dropped"]] == ["2"]
    assert sc.metadata["agent_source_ids"] == ["3"] and len(sc.agents.ids) == 1
    assert any("the ego starts inside vehicle 2" in m for m in msgs)


# ---- item 13: CommonRoad traffic lights -----------------------------------------------------------

def test_commonroad_lights_cycles_lanes_and_stop_lines(tmp_path):
    (sc,), msgs = load_quiet(load_commonroad, cr_file(tmp_path))
    lights = sc.metadata["traffic_lights"]
    assert [(d["id"], d["lanes"], d["direction"], d["stop_line"]) for d in lights["imported"]] == [
        (50, [1], "all", "stop line"), (51, [5], "left", "lanelet end")]
    assert (lights["imported"][0]["cycle"] == [list(c) for c in CYCLE]
            and lights["imported"][0]["time_offset_steps"] == 5)
    assert lights["not_imported"] == [{"id": 52, "reason": "no lanelet references it"},
                                      {"id": 53, "reason": "inactive"}]
    assert sum("traffic light 52 not imported" in m or "traffic light 53 not imported" in m for m in msgs) == 2
    assert list(sc.traffic_lights.lane_ids) == [1, 5]
    # frame g is source step g - 20 (2 s of padded history at 0.1 s); light 50's cycle starts at step 5
    expect = {-20: "green", 0: "yellow", 5: "red", 34: "red", 35: "redYellow", 40: "green", 79: "green",
              80: "yellow", 90: "red"}
    colour = {"red": LightState.RED, "redYellow": LightState.RED, "green": LightState.GREEN,
              "yellow": LightState.YELLOW}
    for step, c in expect.items():
        assert sc.traffic_lights.states[step + 20, 0] == colour[c], (step, c)
    stops = {s.id: s for s in sc.map.stop_lines}
    np.testing.assert_allclose(stops[1].line, [[-1.0, 1.75], [-1.0, -1.75]])
    np.testing.assert_allclose(stops[5].line, [[0.0, 5.25], [0.0, 1.75]])  # lanelet 4's end, before its left turn
    assert stops[1].lane_ids == (1,) and stops[5].lane_ids == (5,)
    back = load_scenario(save_scenario(sc, tmp_path / "j"))
    np.testing.assert_array_equal(back.traffic_lights.states, sc.traffic_lights.states)
    assert back.metadata["traffic_lights"] == lights


def test_cycle_states_match_commonroad_io():
    from commonroad.scenario.traffic_light import (
        TrafficLightCycle,
        TrafficLightCycleElement,
        TrafficLightState,
    )

    cycle = TrafficLightCycle([TrafficLightCycleElement(TrafficLightState(c), d) for c, d in CYCLE], time_offset=7)
    order = {c: i for i, (c, _) in enumerate(CYCLE)}
    steps = np.arange(-100, 300)
    ours = cycle_states(np.array([d for _, d in CYCLE]), np.arange(len(CYCLE)), 7, steps)
    theirs = [order[cycle.get_state_at_time_step(int(k)).value] for k in steps]
    np.testing.assert_array_equal(ours, theirs)


def test_red_light_stops_the_idm_ego_at_the_stop_line(tmp_path):
    from align2act.sim.planners import get_planner
    from align2act.sim.simulator import simulate

    (sc,), _ = load_quiet(load_commonroad, cr_file(tmp_path, cycle_50=(("red", 50),)))
    assert np.all(sc.traffic_lights.states[:, 0] == LightState.RED)
    history = simulate(sc, get_planner("idm"), mode="nonreactive")
    assert not history.failures
    assert np.max(history.ego_states[:, 0] + sc.vehicle.front_length) < -0.5  # the front stays behind the line
    assert np.max(history.ego_states[:, 0]) > -30.0  # it did drive up to it


def test_commonroad_bad_light_cycle_is_listed(tmp_path):
    (sc,), msgs = load_quiet(load_commonroad, cr_file(tmp_path, cycle_50=(("red", 0),)))
    assert {"id": 50, "reason": "cycle duration 0 is not a positive number of time steps"} in \
        sc.metadata["traffic_lights"]["not_imported"]
    assert list(sc.traffic_lights.lane_ids) == [5] and any("traffic light 50 not imported" in m for m in msgs)


# ---- item 14: speed limits ------------------------------------------------------------------------

def nuscenes_like(n: int = 60) -> dict:
    data = synthetic_scenarionet(n=n)
    data["metadata"].update(dataset="nuscenes", map="boston-seaport")
    lane = data["map_features"]["100"]
    del lane["speed_limit_mph"]
    lane["speed_limit_kmh"] = 100
    return data


def test_nuscenes_placeholder_limit_is_replaced_by_the_city_default(tmp_path):
    sc, msgs = load_quiet(load_scenarionet, write(tmp_path, nuscenes_like()))
    assert sc.map.lanes[100].speed_limit == pytest.approx(11.18)  # Boston: 25 mph
    info = sc.metadata["speed_limits"]
    assert info["placeholders_ignored"] == 1 and info["defaulted"] == {"urban": 1} and info["from_map"] == 0
    assert any("100 km/h" in m and "placeholder" in m for m in msgs)
    data = nuscenes_like()
    data["metadata"]["map"] = "singapore-onenorth"
    sc, _ = load_quiet(load_scenarionet, write(tmp_path, data))
    assert sc.map.lanes[100].speed_limit == pytest.approx(13.89)  # Singapore: 50 km/h


def test_real_limits_are_kept_and_a_freeway_without_one_gets_the_motorway_default(tmp_path):
    sc, _ = load_quiet(load_scenarionet, write(tmp_path, synthetic_scenarionet()))
    assert sc.map.lanes[100].speed_limit == pytest.approx(25 * 0.44704)
    assert sc.metadata["speed_limits"]["from_map"] == 1 and sc.metadata["speed_limits"]["defaulted"] == {}
    data = synthetic_scenarionet()
    data["map_features"]["100"].update(type="LANE_FREEWAY", speed_limit_mph=0)
    sc, _ = load_quiet(load_scenarionet, write(tmp_path, data))
    assert sc.map.lanes[100].speed_limit == pytest.approx(DEFAULT_LIMITS["motorway"])
    assert sc.metadata["speed_limits"]["defaulted"] == {"motorway": 1}


def test_commonroad_limits_sign_inherited_and_road_class(tmp_path):
    (sc,), _ = load_quiet(load_commonroad, cr_file(tmp_path, speed_limit=20.0))
    assert {i: ln.speed_limit for i, ln in sc.map.lanes.items()} == {1: 20.0, 4: 20.0, 2: 20.0, 6: 20.0, 5: 20.0}
    info = sc.metadata["speed_limits"]
    assert info["from_map"] == 2 and info["inherited_from_connected_lanes"] == 3 and info["defaulted"] == {}
    (sc,), msgs = load_quiet(load_commonroad, cr_file(tmp_path, "m.xml", tags="interstate", lanelet_types=()))
    assert all(ln.speed_limit == pytest.approx(29.06) for ln in sc.map.lanes.values())
    assert (sc.metadata["speed_limits"]["defaulted"] == {"motorway": 5}
            and sc.map.default_speed_limit == pytest.approx(29.06))
    assert any("motorway limit 29.06" in m for m in msgs)


@pytest.mark.skipif(not (SHARED / "commonroad" / "USA_US101-3_3_T-1.xml").exists(), reason="shared data absent")
def test_us101_motorway_is_not_given_the_urban_default():
    (sc,), _ = load_quiet(load_commonroad, SHARED / "commonroad" / "USA_US101-3_3_T-1.xml")
    assert all(ln.speed_limit == pytest.approx(29.06) for ln in sc.map.lanes.values())
    assert sc.metadata["speed_limits"]["road_classes"] == {"motorway": len(sc.map.lanes)}


# ---- item 15: log replay without a logged expert --------------------------------------------------

def test_evaluate_skips_log_replay_and_ols_without_an_expert_said_once(tmp_path, capsys):
    from align2act.cli import main

    (sc,), _ = load_quiet(load_commonroad, cr_file(tmp_path))
    path = str(save_scenario(sc, tmp_path / "junction"))
    good = str(save_scenario(load_quiet(load_scenarionet, write(tmp_path, synthetic_scenarionet()))[0],
                             tmp_path / "sn"))
    out = tmp_path / "eval"
    rc = main(["evaluate", "--scenarios", path, good, "--planners", "log_replay", "idm",
               "--modes", "nonreactive", "open_loop", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    assert res["skipped"] == {"log_replay|nonreactive": [path], "log_replay|open_loop": [path], "idm|open_loop": [path]}
    assert res["summary"]["log_replay|nonreactive"]["num_scenarios"] == 1  # the ScenarioNet one only
    assert res["summary"]["idm|nonreactive"]["num_scenarios"] == 2
    scored = [r for r in res["rows"] if "skipped" not in r]
    assert all(r["failures"] == 0 for r in scored)
    assert err.count("log replay skipped on 1 scenario") == 1 and err.count("idm open-loop (OLS) skipped") == 1


def test_simulate_log_replay_without_an_expert_is_one_line_error(tmp_path, capsys):
    from align2act.cli import main
    from align2act.sim.planners import LogReplayPlanner

    (sc,), _ = load_quiet(load_commonroad, cr_file(tmp_path))
    assert "no logged expert" in LogReplayPlanner.unavailable(sc)
    path = str(save_scenario(sc, tmp_path / "junction"))
    rc = main(["simulate", "--scenario", path, "--planner", "log_replay", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "no logged expert" in err


# ---- item 16: progress to the goal region's entry -------------------------------------------------

def _straight_route_states(x_end: float, n: int = 80):
    from align2act.types import EGO_STATE_DIM

    states = np.zeros((n, EGO_STATE_DIM))
    states[:, 0] = np.linspace(0.0, x_end, n)
    states[:, 3] = 5.0
    return states


def test_progress_without_expert_counts_to_the_goal_entry_not_its_centroid():
    from align2act.map import Lane, MapData
    from align2act.metrics.progress import goal_entry_s, progress_from_states
    from align2act.scene import Route

    x = np.linspace(-20, 300, 321)
    cl = np.column_stack([x, np.zeros_like(x)])
    lane = Lane(1, cl, cl + [0, 1.75], cl - [0, 1.75])
    m = MapData(lanes={1: lane})
    route = Route(lane_ids=(1,), centerline=cl, goal=np.array([150.0, 0.0, 0.0]))
    goal = [[[60, -2], [240, -2], [240, 2], [60, 2]]]  # entry at x = 60, centroid at x = 150
    assert goal_entry_s(route, goal) == pytest.approx(80.0, abs=0.3)  # 20 m of route before x = 0
    ego = _straight_route_states(60.0)  # the centre reaches x = 61.5: inside the region
    none = np.zeros((0, 11))
    with_region = progress_from_states(m, route, ego, none, goal_polygons=goal)
    assert with_region.score == 1.0 and with_region.expert_progress_m == pytest.approx(60.0 - 1.461, abs=0.5)
    centroid_only = progress_from_states(m, route, ego, none)
    assert centroid_only.score < 0.45  # what it was before: 60 of ~150 m
    beside = [[[100, 6], [110, 6], [110, 9], [100, 9]]]  # never entered: the nearest route point counts
    assert goal_entry_s(route, beside) == pytest.approx(120.0, abs=0.3)


# ---- item 17: render ------------------------------------------------------------------------------

def _legend_labels(monkeypatch, render_call) -> list[str]:
    from align2act import render

    seen = []
    real = render._save

    def save(fig, ax, path, dpi):
        seen.append(ax.get_legend_handles_labels()[1])
        return real(fig, ax, path, dpi)

    monkeypatch.setattr(render, "_save", save)
    render_call(render)
    return seen[0]


def test_render_draws_the_goal_and_no_logged_ego_without_one(tmp_path, monkeypatch):
    (sc,), _ = load_quiet(load_commonroad, cr_file(tmp_path))
    labels = _legend_labels(monkeypatch, lambda r: r.render_scenario(sc, path=tmp_path / "cr.png"))
    assert "goal region" in labels and "logged ego" not in labels
    assert (tmp_path / "cr.png").stat().st_size > 1000
    sn, _ = load_quiet(load_scenarionet, write(tmp_path, synthetic_scenarionet()))
    labels = _legend_labels(monkeypatch, lambda r: r.render_scenario(sn, path=tmp_path / "sn.png"))
    assert "logged ego" in labels and "goal region" not in labels


def test_render_simulation_without_expert(tmp_path, monkeypatch):
    from align2act.sim.planners import get_planner
    from align2act.sim.simulator import simulate

    (sc,), _ = load_quiet(load_commonroad, cr_file(tmp_path))
    history = simulate(sc, get_planner("idm"), mode="nonreactive")
    labels = _legend_labels(monkeypatch, lambda r: r.render_simulation(sc, history, tmp_path / "sim.png"))
    assert labels[:1] == ["goal region"] and "logged ego" not in labels and "driven ego" in labels
