import numpy as np
import pytest

from align2act.map import Lane, MapData
from align2act.scene import Agents, ConstantVelocityPredictor, EgoState, Route, TrafficLights, predict
from align2act.types import AgentType


def _agents(**overrides):
    kw = dict(ids=[1, 2], types=["vehicle", AgentType.PEDESTRIAN], sizes=[[4.5, 2.0], [0.6, 0.6]],
              states=[[10, 0, 0, 5, 0], [5, 3, np.pi / 2, 0, 1.0]])
    kw.update(overrides)
    return Agents(**kw)


def test_agents_validate_and_predict_constant_velocity():
    a = predict(_agents(), ConstantVelocityPredictor(), horizon_s=2.0, dt=0.5)
    assert a.predictions.shape == (2, 4, 3)
    np.testing.assert_allclose(a.predictions[0, -1], [20.0, 0.0, 0.0])
    np.testing.assert_allclose(a.predictions[1, 1], [5.0, 4.0, np.pi / 2])


@pytest.mark.parametrize("field,value,message", [
    ("states", [[np.nan, 0, 0, 5, 0], [5, 3, 0, 0, 1]], "agents.states: non-finite value nan at index (0, 0)"),
    ("sizes", [[4.5, 2.0], [0.6, -1.0]], "agents.sizes: must be > 0, got -1.0 at index (1, 1)"),
    ("types", ["vehicle", "hovercraft"], "agents.types[1]: unknown agent type 'hovercraft'"),
])
def test_agents_reject_bad_input_with_field_and_value(field, value, message):
    with pytest.raises(ValueError) as err:
        _agents(**{field: value})
    assert message in str(err.value)


def test_history_out_of_order_rejected():
    with pytest.raises(ValueError, match="agents.history_times: must be strictly increasing"):
        _agents(history=np.zeros((2, 2, 5)), history_times=[0.0, -0.1])


def test_ego_state_nan_rejected():
    with pytest.raises(ValueError, match=r"ego.state: non-finite value nan at index \(2,\)"):
        EgoState(np.array([0, 0, np.nan] + [0] * 8, dtype=float))


def test_route_projection_signs():
    route = Route(lane_ids=(), centerline=np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]]))
    s, d = route.project(np.array([12.0, 1.5]))
    assert np.isclose(s, 12.0) and np.isclose(d, 1.5)
    s, d = route.project(np.array([5.0, -2.0]))
    assert np.isclose(s, 5.0) and np.isclose(d, -2.0)


def test_lane_and_map_references_checked():
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    lane = Lane(1, line, line + [0, 1.75], line - [0, 1.75], speed_limit=10.0, successors=(2,))
    with pytest.raises(ValueError, match="lane 1: refers to unknown lane id 2"):
        MapData(lanes={1: lane})
    with pytest.raises(ValueError, match="lane 3.speed_limit"):
        Lane(3, line, line, line, speed_limit=-5)


def test_traffic_light_state_checked():
    with pytest.raises(ValueError, match="unknown light state 9"):
        TrafficLights([1], [9])
