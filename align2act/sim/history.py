"""What a simulation records: the input of every metric."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..planning import Plan


@dataclass
class PlannerFailure:
    """A step where the planner raised, returned a non-executable plan, or ran out of time."""

    iteration: int
    reason: str
    kind: str = "raised"  # raised | invalid_plan | timeout | initialize


@dataclass
class SimulationHistory:
    """One simulated scenario, sampled at every iteration (0.1 s).

    times: (S,) s since the first simulated step; ego_states: (S, 11) EgoIndex (rear axle);
    agent_ids (N,), agent_types (N,), agent_sizes (N, 2) for every track in the scenario;
    agent_states: (S, N, 5) AgentIndex and agent_valid: (S, N) as simulated (replayed or reactive);
    light_lane_ids (L,), light_states (S, L);
    plans: the Plan returned at iterations 0..S-2 (None where the planner failed);
    planner_runtimes_s: (S-1,); failures: the planner failures; mode: nonreactive | reactive | open_loop;
    planner_stats: what the planner's integer `stats` counters (its internal fallbacks among them, see
    planning.FALLBACK_COUNTERS) gained during this run; empty for a planner that keeps none.
    """

    scenario_token: str
    scenario_type: str
    planner_name: str
    mode: str
    times: np.ndarray
    ego_states: np.ndarray
    agent_ids: np.ndarray
    agent_types: np.ndarray
    agent_sizes: np.ndarray
    agent_states: np.ndarray
    agent_valid: np.ndarray
    light_lane_ids: np.ndarray
    light_states: np.ndarray
    plans: list[Plan | None] = field(default_factory=list)
    planner_runtimes_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    failures: list[PlannerFailure] = field(default_factory=list)
    planner_stats: dict[str, int] = field(default_factory=dict)

    @property
    def num_iterations(self) -> int:
        return len(self.times)
