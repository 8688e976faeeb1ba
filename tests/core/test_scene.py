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


def _turning(rate: float, speed: float = 8.0, with_history: bool = True) -> Agents:
    """One car driving a circle at `rate` rad/s (counter-clockwise), its last 2 s as history."""
    ht = np.round(np.arange(-2.0, 0.01, 0.1), 10)
    h = rate * ht
    r = speed / rate if rate else np.inf
    xy = np.column_stack([r * np.sin(h), r * (1 - np.cos(h))]) if rate else np.column_stack([speed * ht, 0 * ht])
    hist = np.column_stack([xy, h, speed * np.cos(h), speed * np.sin(h)])[None]
    kw = dict(history=hist, history_times=ht) if with_history else {}
    return Agents([7], ["vehicle"], [[4.5, 2.0]], hist[:, -1], **kw)


def test_turn_rate_predictor_follows_a_turn_in_progress_and_lets_it_fade():
    from align2act.scene import TurnRatePredictor
    p = TurnRatePredictor()
    a = _turning(0.3)
    np.testing.assert_allclose(p.yaw_rates(a), [0.3], rtol=1e-9)
    times = np.array([1.0, 8.0])
    poses, valid = p(a, times)
    assert valid.all()
    # heading: h0 + rate * tau * (1 - exp(-t / tau)), so at most rate * tau (0.6 rad) of turn
    np.testing.assert_allclose(poses[0, :, 2], 0.3 * 2.0 * (1 - np.exp(-times / 2.0)), atol=1e-12)
    assert poses[0, 1, 1] > 10.0  # far to the left of the straight line ...
    cv, _ = ConstantVelocityPredictor()(a, times)
    assert abs(cv[0, 1, 1]) < 1e-9  # ... where constant velocity keeps it
    # speed is kept: the path length over 1 s is the speed
    assert 7.9 < np.hypot(*poses[0, 0, :2]) <= 8.0 + 1e-9


def _creeping() -> Agents:
    """A car creeping sideways (0.3 m/s, velocity across its heading): constant velocity moves it along the
    velocity, not along the box heading."""
    return Agents([8], ["vehicle"], [[4.5, 2.0]], [[0.0, 0.0, 0.0, 0.0, 0.3]])


@pytest.mark.parametrize("agents", [_turning(0.0), _turning(0.05), _turning(0.3, with_history=False),
                                    _turning(0.3, speed=0.8), _creeping()],
                         ids=["straight", "in_deadband", "no_history", "too_slow", "creeping_sideways"])
def test_turn_rate_predictor_is_constant_velocity_without_a_clear_turn(agents):
    from align2act.scene import TurnRatePredictor
    times = 0.1 * np.arange(1, 81)
    ours, _ = TurnRatePredictor()(agents, times)
    cv, _ = ConstantVelocityPredictor()(agents, times)
    np.testing.assert_allclose(ours, cv, atol=1e-9)


def test_predict_defaults_to_the_turn_rate_predictor():
    from align2act.scene import TurnRatePredictor
    a = _turning(0.3)
    ours = predict(a)
    ref, _ = TurnRatePredictor()(a, ours.prediction_times)
    np.testing.assert_allclose(ours.predictions, ref)
