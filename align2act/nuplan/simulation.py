"""One of our scenarios through nuplan-devkit's own simulation loop (sequential, in this process): its step
time controller, its observations (log replay, or its IDM agents in reactive mode), its two-stage
controller (LQR tracker + kinematic bicycle, nuPlan's default tuning) and its history, with any nuPlan
planner (ours through the adapter, or nuPlan's own).
"""

from __future__ import annotations

import numpy as np
from nuplan.common.actor_state.vehicle_parameters import get_pacifica_parameters
from nuplan.planning.simulation.controller.motion_model.kinematic_bicycle import KinematicBicycleModel
from nuplan.planning.simulation.controller.tracker.lqr import LQRTracker
from nuplan.planning.simulation.controller.two_stage_controller import TwoStageController
from nuplan.planning.simulation.history.simulation_history import SimulationHistory
from nuplan.planning.simulation.observation.tracks_observation import TracksObservation
from nuplan.planning.simulation.planner.abstract_planner import AbstractPlanner
from nuplan.planning.simulation.simulation import Simulation
from nuplan.planning.simulation.simulation_setup import SimulationSetup
from nuplan.planning.simulation.simulation_time_controller.step_simulation_time_controller import (
    StepSimulationTimeController,
)

from ..importers.nuplan import ego_state_row
from ..scenario import Scenario
from .scenario import NuplanScenarioAdapter

MODES = ("nonreactive", "reactive")


def nuplan_lqr_tracker() -> LQRTracker:
    """nuPlan's LQR tracker with the tuning of its `lqr_tracker.yaml`."""
    return LQRTracker(q_longitudinal=[10.0], r_longitudinal=[1.0], q_lateral=[1.0, 10.0, 0.0], r_lateral=[1.0],
                      discretization_time=0.1, tracking_horizon=10, jerk_penalty=1e-4, curvature_rate_penalty=1e-2,
                      stopping_proportional_gain=0.5, stopping_velocity=0.2)


def nuplan_observations(adapter: NuplanScenarioAdapter, mode: str):
    if mode == "nonreactive":
        return TracksObservation(adapter)
    if mode == "reactive":  # nuPlan's IDM agents with the tuning of its `idm_agents_observation.yaml`
        from nuplan.planning.simulation.observation.idm_agents import IDMAgents

        return IDMAgents(target_velocity=10, min_gap_to_lead_agent=1.0, headway_time=1.5, accel_max=1.0,
                         decel_max=2.0, open_loop_detections_types=["PEDESTRIAN", "BARRIER", "CZONE_SIGN",
                                                                    "TRAFFIC_CONE", "GENERIC_OBJECT"],
                         scenario=adapter, minimum_path_length=20, planned_trajectory_samples=None,
                         planned_trajectory_sample_interval=None, radius=100)
    raise ValueError(f"mode: unknown mode {mode!r} (known: {', '.join(MODES)})")


def simulate_in_nuplan(scenario: Scenario | NuplanScenarioAdapter, planner: AbstractPlanner,
                       mode: str = "nonreactive") -> tuple[np.ndarray, SimulationHistory]:
    """Run `planner` through the scenario in nuPlan's simulation loop (as its SimulationRunner does).

    Returns the ego states `(N - 1, 11)` (EgoIndex, rear axle) of iterations 0 .. N-2 of a scenario of N
    iterations, and nuPlan's SimulationHistory (the input of nuPlan's metric engine, the same states). nuPlan
    calls the planner at iterations 0 .. N-2 but does not execute the last call's trajectory (its time
    controller has reached the end): it never simulates an ego state for iteration N-1. Our simulator does
    (it moves the ego after every call), so compare its first N-1 states with these."""
    adapter = scenario if isinstance(scenario, NuplanScenarioAdapter) else NuplanScenarioAdapter(scenario)
    controller = TwoStageController(adapter, nuplan_lqr_tracker(), KinematicBicycleModel(get_pacifica_parameters()))
    setup = SimulationSetup(time_controller=StepSimulationTimeController(adapter),
                            observations=nuplan_observations(adapter, mode), ego_controller=controller,
                            scenario=adapter)
    simulation = Simulation(setup, callback=None, simulation_history_buffer_duration=2.0)
    planner.initialize(simulation.initialize())
    while simulation.is_simulation_running():
        planner_input = simulation.get_planner_input()
        trajectory = planner.compute_trajectory(planner_input)
        simulation.propagate(trajectory)
    history = simulation.history
    egos = [sample.ego_state for sample in history.data]
    return np.array([ego_state_row(e) for e in egos]), history
