"""evaluate(history, scenario): every metric of one simulated scenario, and its CLS or OLS."""

from __future__ import annotations

import dataclasses

import numpy as np

from .collisions import find_collisions
from .comfort import comfort_from_states, ego_mean_speed
from .direction import direction_from_states
from .drivable import drivable_from_states
from .expert_l2 import ego_expert_l2_metrics
from .lanes import ego_lane_context
from .open_loop import open_loop_metrics
from .progress import ego_progress_along_expert_route
from .scores import ScenarioMetrics, cls_score, ols_score
from .speed_limit import speed_limit_from_states
from .ttc import time_to_collision

OPEN_LOOP = "open_loop"


def _check(history, scenario) -> None:
    s = len(history.times)
    if s < 2:
        raise ValueError(f"history.times: needs at least 2 steps to score, got {s}")
    if history.ego_states.shape != (s, 11):
        raise ValueError(f"history.ego_states: expected shape ({s}, 11), got {history.ego_states.shape}")
    n = len(history.agent_ids)
    if history.agent_states.shape != (s, n, 5) or history.agent_valid.shape != (s, n):
        raise ValueError(f"history.agent_states / agent_valid: expected ({s}, {n}, 5) / ({s}, {n}), got "
                         f"{history.agent_states.shape} / {history.agent_valid.shape}")
    if not np.all(np.isfinite(history.ego_states)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(history.ego_states))[0])
        raise ValueError(f"history.ego_states: non-finite value at index {bad}")
    if scenario.start_index + s > scenario.num_frames:
        raise ValueError(f"history: {s} steps from frame {scenario.start_index} exceed the scenario's "
                         f"{scenario.num_frames} frames")
    if history.scenario_token and scenario.token and history.scenario_token != scenario.token:
        raise ValueError(f"history.scenario_token: {history.scenario_token!r} is not scenario {scenario.token!r}")


def evaluate(history, scenario) -> ScenarioMetrics:
    """All metrics of `history` (a SimulationHistory) on its `scenario`: OLS for mode "open_loop", else CLS."""
    _check(history, scenario)
    if history.mode == OPEN_LOOP:
        return _open_loop(history, scenario)
    return _closed_loop(history, scenario)


def _base(history, terms, values, **scores) -> ScenarioMetrics:
    return ScenarioMetrics(history.scenario_token, history.scenario_type, history.planner_name, history.mode,
                           len(history.times), terms, values, planner_failures=len(history.failures), **scores)


def _open_loop(history, scenario) -> ScenarioMetrics:
    r = open_loop_metrics(history, scenario)
    terms = {"planner_miss_rate_within_bound": r.scores["miss_rate"],
             "planner_expert_ADE_within_bound": r.scores["ade"], "planner_expert_FDE_within_bound": r.scores["fde"],
             "planner_expert_AHE_within_bound": r.scores["ahe"], "planner_expert_FHE_within_bound": r.scores["fhe"]}
    values = {"errors_per_horizon": r.errors, "miss_rate_per_horizon": r.miss_rates,
              "sampled_iterations": r.sampled_iterations}
    return _base(history, terms, values, ols=ols_score(terms))


def nuplan_span(history):
    """The part of a closed-loop history that nuPlan's metric engine scores: the ego and agents at the
    iterations where the planner ran (0 .. S-2). nuPlan calls its planner at every iteration but the last and
    never executes the last call's trajectory, so its history has no state S-1; ours moves the ego after every
    call (docs/nuplan.md, "Fidelity"). Histories of fewer than 3 states are kept whole."""
    s = len(history.times)
    if s < 3:
        return history
    n = s - 1
    return dataclasses.replace(history, times=history.times[:n], ego_states=history.ego_states[:n],
                               agent_states=history.agent_states[:n], agent_valid=history.agent_valid[:n],
                               light_states=history.light_states[:n])


def _closed_loop(history, scenario) -> ScenarioMetrics:
    full = history
    history = nuplan_span(history)
    vehicle, map_data = scenario.vehicle, scenario.map
    times, ego = history.times, history.ego_states
    context = ego_lane_context(map_data, ego, vehicle)
    agents = (history.agent_ids, history.agent_types, history.agent_sizes, history.agent_states, history.agent_valid)
    collisions = find_collisions(times, ego, *agents, context.in_lane, vehicle)
    ttc = time_to_collision(times, ego, *agents, context.in_lane, context.in_intersection, collisions, vehicle)
    drivable = drivable_from_states(map_data, ego, vehicle, context.driven_lane)
    direction = direction_from_states(map_data, times, ego, context.driven_lane, vehicle)
    # nuPlan measures the expert's progress over all the scenario's iterations, the ego's over its states
    progress = ego_progress_along_expert_route(history, scenario, expert_frames=len(full.times))
    speed = speed_limit_from_states(map_data, times, ego, context.driven_lane)
    comfort = comfort_from_states(ego, times, vehicle)
    l2 = ego_expert_l2_metrics(history, scenario)  # reported, not scored (nuPlan gives them no score)
    terms = {
        "no_ego_at_fault_collisions": collisions.score,
        "drivable_area_compliance": drivable.score,
        "ego_is_making_progress": progress.making_progress,
        "driving_direction_compliance": direction.score,
        "ego_progress_along_expert_route": progress.score,
        "time_to_collision_within_bound": ttc.score,
        "speed_limit_compliance": speed.score,
        "ego_is_comfortable": comfort.score,
    }
    values = {
        "collisions": [e.to_dict() for e in collisions.events],
        "at_fault_collisions": collisions.at_fault_counts,
        "min_time_to_collision_s": ttc.min_ttc,
        "max_corner_outside_drivable_m": drivable.max_outside_m,
        "first_drivable_violation_iteration": drivable.first_violation,
        "max_backward_progress_1s_m": direction.max_backward_m,
        "ego_progress_m": progress.ego_progress_m,
        "expert_progress_m": progress.expert_progress_m,
        "max_overspeed_m_s": speed.max_overspeed,
        "comfort_within_bounds": comfort.within,
        "comfort_max_abs": {k: max(abs(v["max"]), abs(v["min"])) for k, v in comfort.statistics.items()},
        "ego_mean_speed_m_s": ego_mean_speed(ego),
        "steps_between_lanes": int(np.sum(~context.in_lane)),
        **{name: None if r is None else r.to_dict() for name, r in l2.items()},
    }
    return _base(history, terms, values, cls=cls_score(terms))
