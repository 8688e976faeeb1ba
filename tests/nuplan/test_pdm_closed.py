"""What tuplan_garage's PDM planners read of a map beyond nuPlan's `AbstractMap`, on our map adapter (skipped
where nuplan-devkit is absent; the tests that run tuplan_garage's own code skip where it is not installed).

Its roadblock breadth-first search (route correction: a route with gaps, an ego that starts off it) looks
roadblocks up with NuPlanMap's private `_get_roadblock` / `_get_roadblock_connector`."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

pytest.importorskip("nuplan")

from nuplan.common.maps.maps_datatypes import SemanticMapLayer  # noqa: E402
from nuplan.planning.simulation.history.simulation_history_buffer import SimulationHistoryBuffer  # noqa: E402
from nuplan.planning.simulation.observation.observation_type import DetectionsTracks  # noqa: E402
from nuplan.planning.simulation.planner.abstract_planner import PlannerInitialization, PlannerInput  # noqa: E402
from nuplan.planning.simulation.simulation_time_controller.simulation_iteration import (  # noqa: E402
    SimulationIteration,
)

from align2act.nuplan.scenario import NuplanScenarioAdapter  # noqa: E402
from align2act.scenarios.registry import get_scenario  # noqa: E402

LEFT_TURN = "builtin/starting_left_turn/0"


@pytest.fixture(scope="module")
def left_turn():
    return NuplanScenarioAdapter(get_scenario(LEFT_TURN))


def route_blocks(sc: NuplanScenarioAdapter) -> dict:
    m = sc.map_api
    blocks = [m.get_map_object(i, SemanticMapLayer.ROADBLOCK)
              or m.get_map_object(i, SemanticMapLayer.ROADBLOCK_CONNECTOR) for i in sc.get_route_roadblock_ids()]
    return {b.id: b for b in blocks}


def planner_input(sc: NuplanScenarioAdapter, iteration: int) -> PlannerInput:
    """As nuPlan's simulation builds it at `iteration` of a log replay (test_planner_adapter.py)."""
    buffer = SimulationHistoryBuffer.initialize_from_scenario(21, sc, DetectionsTracks)
    for i in range(iteration + 1):
        buffer.append(sc.get_ego_state_at_iteration(i), sc.get_tracked_objects_at_iteration(i))
    return PlannerInput(SimulationIteration(sc.get_time_point(iteration), iteration), buffer,
                        list(sc.get_traffic_light_status_at_iteration(iteration)))


def test_private_roadblock_lookups_as_nuplan_map_has_them(left_turn):
    m = left_turn.map_api
    ids = left_turn.get_route_roadblock_ids()
    assert any(i.startswith("rbc") for i in ids) and any(not i.startswith("rbc") for i in ids)
    for i in ids:
        if i.startswith("rbc"):
            assert m._get_roadblock_connector(i) is m.get_map_object(i, SemanticMapLayer.ROADBLOCK_CONNECTOR)
            assert m._get_roadblock(i) is None
        else:
            assert m._get_roadblock(i) is m.get_map_object(i, SemanticMapLayer.ROADBLOCK)
            assert m._get_roadblock_connector(i) is None
    assert m._get_roadblock("no-such-roadblock") is None and m._get_roadblock_connector("rbc-none") is None


def test_pdm_route_correction_fills_a_gap_by_breadth_first_search(left_turn):
    route_utils = pytest.importorskip("tuplan_garage.planning.simulation.planner.pdm_planner.utils.route_utils")
    blocks = route_blocks(left_turn)
    ids = list(blocks)
    assert len(ids) >= 3
    gap = {k: v for k, v in blocks.items() if k != ids[1]}  # the middle roadblock left out: the search finds it
    corrected = route_utils.route_roadblock_correction(left_turn.initial_ego_state, left_turn.map_api, gap)
    assert corrected == ids


def test_pdm_closed_plans_on_our_scenario(left_turn):
    pytest.importorskip("tuplan_garage")
    from importlib.resources import files

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    yaml = files("tuplan_garage.planning.script.config.simulation") / "planner" / "pdm_closed_planner.yaml"
    planner = instantiate(OmegaConf.load(str(yaml))["pdm_closed_planner"])
    planner.initialize(PlannerInitialization(route_roadblock_ids=left_turn.get_route_roadblock_ids(),
                                             mission_goal=left_turn.get_mission_goal(), map_api=left_turn.map_api))
    for it in range(3):
        states = planner.compute_trajectory(planner_input(left_turn, it)).get_sampled_trajectory()
        assert len(states) == 81
        xy = np.array([[s.rear_axle.x, s.rear_axle.y] for s in states])
        assert np.all(np.isfinite(xy))
        assert np.linalg.norm(xy[-1] - xy[0]) > 1.0  # it drives
        route = shapely.union_all([b.polygon for b in route_blocks(left_turn).values()])
        assert all(route.buffer(0.5).contains(shapely.Point(p)) for p in xy)  # along the route's roadblocks
