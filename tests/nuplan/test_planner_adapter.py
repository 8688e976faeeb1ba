"""The nuPlan planner adapter on nuplan-devkit's own objects (skipped where nuplan-devkit is absent).

A built-in scenario is served to nuPlan through our AbstractScenario / AbstractMap adapters; the
PlannerInput is built the way nuPlan's simulation builds it (its SimulationHistoryBuffer from the
scenario's past, its DetectionsTracks, its TrafficLightStatusData)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import shapely

pytest.importorskip("nuplan")

from nuplan.common.actor_state.ego_state import EgoState  # noqa: E402
from nuplan.planning.simulation.history.simulation_history_buffer import SimulationHistoryBuffer  # noqa: E402
from nuplan.planning.simulation.observation.observation_type import DetectionsTracks  # noqa: E402
from nuplan.planning.simulation.planner.abstract_planner import PlannerInitialization, PlannerInput  # noqa: E402
from nuplan.planning.simulation.simulation_time_controller.simulation_iteration import (  # noqa: E402
    SimulationIteration,
)
from nuplan.planning.simulation.trajectory.interpolated_trajectory import InterpolatedTrajectory  # noqa: E402

from align2act.importers.nuplan import map_from_nuplan  # noqa: E402
from align2act.nuplan import Align2ActPlanner, Align2ActPlannerReport, Align2ActRulesPlanner  # noqa: E402
from align2act.nuplan.scenario import NuplanScenarioAdapter  # noqa: E402
from align2act.pipeline.rules_planner import RulesPlanner  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402

LIGHTS = "builtin/starting_straight_traffic_light_intersection_traversal/0"
LEFT_TURN = "builtin/starting_left_turn/0"


@pytest.fixture(scope="module")
def light_scenario():
    return NuplanScenarioAdapter(get_scenario(LIGHTS))


def initialization(sc: NuplanScenarioAdapter) -> PlannerInitialization:
    return PlannerInitialization(route_roadblock_ids=sc.get_route_roadblock_ids(), mission_goal=sc.get_mission_goal(),
                                 map_api=sc.map_api)


def planner_input(sc: NuplanScenarioAdapter, iteration: int = 0) -> PlannerInput:
    """As nuPlan's simulation builds it at `iteration` of a log replay: 2 s of past at 0.1 s + the current."""
    buffer = SimulationHistoryBuffer.initialize_from_scenario(21, sc, DetectionsTracks)
    for i in range(iteration + 1):  # nuPlan's simulation appends the current state to the scenario's past
        buffer.append(sc.get_ego_state_at_iteration(i), sc.get_tracked_objects_at_iteration(i))
    return PlannerInput(SimulationIteration(sc.get_time_point(iteration), iteration), buffer,
                        list(sc.get_traffic_light_status_at_iteration(iteration)))


def check_trajectory(traj, sc: NuplanScenarioAdapter, iteration: int) -> None:
    assert isinstance(traj, InterpolatedTrajectory)
    now = sc.get_time_point(iteration)
    assert traj.start_time == now
    assert (traj.end_time - traj.start_time).time_s == pytest.approx(8.0)
    states = traj.get_sampled_trajectory()
    assert len(states) == 81 and all(isinstance(s, EgoState) for s in states)
    dts = np.diff([s.time_point.time_s for s in states])
    assert np.allclose(dts, 0.1)
    current = sc.get_ego_state_at_iteration(iteration)
    assert states[0].rear_axle.distance_to(current.rear_axle) == 0.0
    xy = np.array([[s.rear_axle.x, s.rear_axle.y] for s in states])
    assert np.all(np.isfinite(xy))


def test_rules_planner_trajectory_and_same_plan_as_ours(light_scenario):
    sc = light_scenario
    planner = Align2ActRulesPlanner()
    assert planner.observation_type() is DetectionsTracks and not planner.requires_scenario
    planner.initialize(initialization(sc))
    traj = planner.compute_trajectory(planner_input(sc, 0))
    check_trajectory(traj, sc, 0)
    # the same step in our own simulator's scene: the adapter must hand the planner the same world
    ours = RulesPlanner().plan(sc.scenario.scene_at(sc.scenario.start_index))
    states = traj.get_sampled_trajectory()
    xy = np.array([[s.rear_axle.x, s.rear_axle.y] for s in states])
    err = np.linalg.norm(xy - ours.poses[:, :2], axis=1)
    assert err.max() < 0.05, f"nuPlan-side plan differs from ours by up to {err.max():.3f} m"
    speeds = np.array([s.dynamic_car_state.rear_axle_velocity_2d.x for s in states])
    assert np.allclose(speeds[1:], ours.speeds[1:], atol=0.05)


def test_align2act_no_llm_plans_and_reports_stages(light_scenario):
    sc = light_scenario
    planner = Align2ActPlanner(config="no_llm")
    planner.initialize(initialization(sc))
    for i in (0, 1, 2):
        check_trajectory(planner.compute_trajectory(planner_input(sc, i)), sc, i)
    report = planner.generate_planner_report()
    assert isinstance(report, Align2ActPlannerReport)
    for field in ("compute_trajectory_runtimes", "adapter_runtimes", "llm_runtimes", "shield_runtimes",
                  "mpc_runtimes", "select_runtimes"):
        values = getattr(report, field)
        assert len(values) == 3 and all(v >= 0 for v in values), field
    assert sum(report.mpc_runtimes) > 0 and sum(report.shield_runtimes) > 0
    assert np.all(np.array(report.adapter_runtimes) < np.array(report.compute_trajectory_runtimes))
    stats = report.compute_summary_statistics()
    assert "mpc_runtimes_mean" in stats
    assert planner.planner_stats["planner_exceptions"] == 0 and planner.planner_stats["steps"] == 3
    assert planner.generate_planner_report().adapter_runtimes == []  # cleared


def test_shield_and_backend_switches_reach_the_pipeline():
    p = Align2ActPlanner(config="no_llm", shield=False, mpc_backend="ipopt", replan_every=5)
    cfg = p.pipeline_config()
    assert not cfg.shield.enabled and cfg.mpc.backend == "ipopt" and cfg.llm.replan_every == 5
    assert not cfg.llm.enabled
    with pytest.raises(Exception, match="backend"):
        Align2ActPlanner(config="no_llm", mpc_backend="nope")
    with pytest.raises(ValueError, match="map_radius"):
        Align2ActRulesPlanner(map_radius=-1)


def test_planners_are_picklable_before_and_after_initialize(light_scenario):
    sc = light_scenario
    for planner in (Align2ActRulesPlanner(), Align2ActPlanner(config="no_llm", replan_every=3)):
        copy = pickle.loads(pickle.dumps(planner))
        assert type(copy) is type(planner) and copy._args == planner._args
        planner.initialize(initialization(sc))
        planner.compute_trajectory(planner_input(sc, 0))
        copy = pickle.loads(pickle.dumps(planner))  # an initialized planner ships its arguments only
        copy.initialize(initialization(sc))
        check_trajectory(copy.compute_trajectory(planner_input(sc, 0)), sc, 0)


def test_lights_and_route_reach_the_scene(light_scenario):
    sc = light_scenario
    planner = Align2ActRulesPlanner()
    planner.initialize(initialization(sc))
    scene = planner._builder.build(planner_input(sc, 0))
    ours = sc.scenario.scene_at(sc.scenario.start_index)
    connectors = [int(i) for i in ours.traffic_lights.lane_ids if ours.map.lanes[int(i)].is_intersection]
    assert connectors and sorted(scene.traffic_lights.lane_ids.tolist()) == sorted(connectors)
    for lane in connectors:
        assert scene.traffic_lights.state_of(int(lane)) == ours.traffic_lights.state_of(int(lane))
    # the same lines; nuPlan names the connectors they stop, ours the approach lanes (and their connectors)
    def segments(stop_lines):  # endpoints in either order
        return sorted(sum(sorted(np.round(sl.line, 3).tolist()), []) for sl in stop_lines)

    assert len(scene.map.stop_lines) == len(ours.map.stop_lines) > 0
    assert np.allclose(segments(scene.map.stop_lines), segments(ours.map.stop_lines), atol=1e-3)
    for sl in scene.map.stop_lines:
        assert all(scene.map.lanes[i].is_intersection for i in sl.lane_ids)
    assert set(ours.route.lane_ids[:3]) <= set(scene.route.lane_ids)
    assert scene.speed_limit == pytest.approx(ours.speed_limit)
    assert sorted(scene.agents.ids.tolist()) == sorted(range(1, len(ours.agents) + 1))
    assert np.allclose(np.sort(scene.agents.states[:, 0]), np.sort(ours.agents.states[:, 0]))
    assert scene.ego_history.shape == ours.ego_history.shape
    assert np.allclose(scene.ego_history, ours.ego_history)


def test_map_round_trip_through_nuplan_api():
    scenario = get_scenario(LEFT_TURN)
    sc = NuplanScenarioAdapter(scenario)
    center = scenario.ego_states[scenario.start_index, :2]
    nmap = map_from_nuplan(sc.map_api, center[None], 500.0)
    ours, back = scenario.map.lanes, nmap.map.lanes
    assert set(back) == set(ours)
    for i, lane in ours.items():
        b = back[i]
        assert np.allclose(b.centerline, lane.centerline, atol=1e-6)
        assert set(b.successors) == set(lane.successors) and set(b.predecessors) == set(lane.predecessors)
        assert (b.left_neighbor, b.right_neighbor) == (lane.left_neighbor, lane.right_neighbor)
        assert b.is_intersection == lane.is_intersection
        assert np.isnan(lane.speed_limit) and np.isnan(b.speed_limit) or b.speed_limit == lane.speed_limit
        assert np.abs(b.left_boundary - lane.left_boundary).max() < 0.05
    # the route's roadblocks lead over the route's lanes
    route_rbs = sc.get_route_roadblock_ids()
    assert route_rbs and all(nmap.roadblock_of[i] in route_rbs for i in scenario.route.lane_ids)


def test_map_round_trip_keeps_the_drivable_area():
    # the drivable area beyond the lanes (shoulders) comes back through nuPlan's DRIVABLE_AREA layer
    scenario = get_scenario("builtin/high_lateral_acceleration/0")
    sc = NuplanScenarioAdapter(scenario)
    center = scenario.ego_states[scenario.start_index, :2]
    back = map_from_nuplan(sc.map_api, center[None], 500.0).map.drivable_geometry
    ours = scenario.map.drivable_geometry
    lanes_only = ours.area - back.difference(ours).area
    assert ours.area > 1.1 * shapely.union_all([ln.polygon for ln in scenario.map.lanes.values()]).area
    assert ours.symmetric_difference(back).area < 1e-3 * ours.area, (ours.area, back.area, lanes_only)


def test_bad_steps_brake_and_are_counted(light_scenario, caplog):
    sc = light_scenario
    planner = Align2ActRulesPlanner()
    with pytest.raises(RuntimeError, match="before initialize"):
        planner.compute_planner_trajectory(planner_input(sc, 0))
    planner.initialize(PlannerInitialization(route_roadblock_ids=[], mission_goal=None, map_api=sc.map_api))
    traj = planner.compute_trajectory(planner_input(sc, 0))  # no route: the ego's lane, counted
    check_trajectory(traj, sc, 0)
    assert planner.planner_stats["route_fallbacks"] == 1

    class BrokenMap:
        map_name = "broken"

        def get_proximal_map_objects(self, *args):
            raise OSError("map file unreadable")

    planner.initialize(PlannerInitialization(route_roadblock_ids=["x"], mission_goal=None, map_api=BrokenMap()))
    traj = planner.compute_trajectory(planner_input(sc, 0))
    check_trajectory(traj, sc, 0)
    assert planner.planner_stats["planner_exceptions"] == 1
    assert "map file unreadable" in caplog.text
    speeds = [s.dynamic_car_state.rear_axle_velocity_2d.x for s in traj.get_sampled_trajectory()]
    assert speeds[-1] < speeds[0] or speeds[0] == 0.0


def test_hydra_yamls_instantiate_our_planners():
    from importlib.resources import files

    import yaml
    from hydra.utils import instantiate

    folder = files("align2act.nuplan.config") / "planner"
    made = {}
    for name in ("align2act", "align2act_no_llm", "align2act_rules"):
        node = yaml.safe_load((folder / f"{name}.yaml").read_text())[name]
        made[name] = instantiate(node)
    assert isinstance(made["align2act"], Align2ActPlanner) and made["align2act"]._args["config"] == "default"
    assert made["align2act_no_llm"].pipeline_config().llm.enabled is False
    assert isinstance(made["align2act_rules"], Align2ActRulesPlanner)
