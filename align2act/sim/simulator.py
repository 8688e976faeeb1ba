"""The closed-loop simulation loop (nuPlan semantics, DESIGN §7).

A scenario of N iterations is simulated at 0.1 s: the planner is called at iterations 0 .. N-2 (N-1 calls)
with 2 s of history, the ego is moved by the controller from each plan, the agents by the log (non-reactive,
open loop) or IDM (reactive). In `open_loop` mode the ego replays the expert and the plans are only scored.

A planner that raises, returns something that is not an executable Plan (NaN, < 8 s, too few poses), or runs
past the step time limit (`step_time_limit_s`, off by default) does not end the run: the step is a
`PlannerFailure`, and the ego follows the last valid plan re-timed from now, or, with none (or when it has run
out), brakes comfortably along its heading. (nuPlan itself ends the whole simulation when a planner raises: a
failed RunnerReport, no metrics; its devkit records step runtimes but enforces no limit, its challenge allowed
1 s per step.)
"""

from __future__ import annotations

import copy
import math
import signal
import threading
import time

import numpy as np

from ..planning import PLAN_DT, PLAN_HORIZON_S, Plan, PlanError, Planner, PlannerInitialization
from ..scenario import Scenario
from ..scene import Predictor
from ..types import EGO_STATE_DIM, EgoIndex
from .agents import IDMParameters, make_agents
from .controller import EgoController, LogPlaybackController, make_controller
from .history import PlannerFailure, SimulationHistory
from .warmup import warm_up_kernels

MODES = ("nonreactive", "reactive", "open_loop")
FALLBACK_DECEL = 2.5  # m/s^2: comfortable braking when no valid plan is left
MIN_RETIMED_HORIZON_S = 2.0  # a re-timed plan shorter than this is replaced by braking


def braking_plan(state: np.ndarray, decel: float = FALLBACK_DECEL, horizon_s: float = PLAN_HORIZON_S,
                 dt: float = PLAN_DT) -> Plan:
    """Straight along the heading, braking at `decel` to a stop (8 s at 0.1 s)."""
    t = dt * np.arange(int(round(horizon_s / dt)) + 1)
    v0 = max(float(state[EgoIndex.VELOCITY_X]), 0.0)
    t_stop = v0 / decel
    tc = np.minimum(t, t_stop)
    dist = v0 * tc - 0.5 * decel * tc**2
    h = float(state[EgoIndex.HEADING])
    poses = np.column_stack([state[EgoIndex.X] + dist * math.cos(h), state[EgoIndex.Y] + dist * math.sin(h),
                             np.full(len(t), h)])
    return Plan(t, poses, speeds=np.maximum(v0 - decel * t, 0.0), info={"fallback": "brake"})


def retime_plan(plan: Plan, elapsed_s: float) -> Plan | None:
    """The part of `plan` from `elapsed_s` on, with times starting at 0; None if too little is left."""
    remaining = plan.horizon_s - elapsed_s
    if remaining < MIN_RETIMED_HORIZON_S - 1e-9:
        return None
    n = int(math.floor(remaining / PLAN_DT + 1e-6)) + 1
    t = PLAN_DT * np.arange(n)
    poses = plan.interpolate(t + elapsed_s)
    speeds = None if plan.speeds is None else np.interp(t + elapsed_s, plan.times, plan.speeds)
    return Plan(t, poses, speeds=speeds, info={**plan.info, "retimed_by_s": elapsed_s})


class StepTimeout(BaseException):
    """Raised inside a planner step that runs past the step time limit. A BaseException, like
    KeyboardInterrupt, so that a stage's own `except Exception` guard (the shield's, the MPC's) cannot turn
    it into a fallback result and let the step run on."""


class _StepTimer:
    """The per-step time limit.

    Where it can (Unix, the main thread, no interval timer already armed, e.g. by a test runner's timeout), a
    one-shot SIGALRM timer raises StepTimeout inside the step at the deadline: that stops a step that sleeps,
    waits on I/O or loops in Python. A step inside one long C call (a solver, a big numpy or torch operation)
    is interrupted only when that call returns to Python. Elsewhere the overrun is recorded once the step
    returns (post hoc): a step that never returns still hangs the run there. Either way the late plan is
    discarded, as it would have come too late in real time.

    Not a worker thread with a join timeout: a Python thread cannot be stopped, so a late step would run on
    beside the next ones, calling the same planner (whose state is not thread-safe), and under the GIL a busy
    loop would slow every later step. Not a subprocess: the planner's state (warm starts, the last proposal)
    lives in this process. An interrupted planner is called again at the next step as it is: a planner whose
    state a timeout can leave half-updated must tolerate that (the Align2Act stages do: each rebuilds its
    inputs every step).
    """

    def __init__(self, limit_s: float | None):
        if limit_s is not None and not (isinstance(limit_s, (int, float)) and math.isfinite(limit_s)
                                        and limit_s > 0):
            raise ValueError(f"step_time_limit_s: must be a positive number of seconds or None, got {limit_s!r}")
        self.limit_s = None if limit_s is None else float(limit_s)
        self.interrupts = (self.limit_s is not None and hasattr(signal, "setitimer")
                           and threading.current_thread() is threading.main_thread()
                           and signal.getitimer(signal.ITIMER_REAL)[0] == 0.0)
        self._armed = False
        self._previous = None

    def __enter__(self) -> _StepTimer:
        if self.interrupts:
            self._previous = signal.signal(signal.SIGALRM, self._fire)
        return self

    def __exit__(self, *exc) -> None:
        if self.interrupts:
            self.stop()
            signal.signal(signal.SIGALRM, self._previous if self._previous is not None else signal.SIG_DFL)

    def _fire(self, signum, frame) -> None:
        if self._armed:  # a signal that arrives after the step ended is ignored
            self._armed = False
            raise StepTimeout

    def start(self) -> None:
        if self.interrupts:
            self._armed = True
            signal.setitimer(signal.ITIMER_REAL, self.limit_s)

    def stop(self) -> None:
        self._armed = False
        if self.interrupts:
            signal.setitimer(signal.ITIMER_REAL, 0.0)

    def over(self, elapsed_s: float) -> bool:
        return self.limit_s is not None and elapsed_s > self.limit_s


def _check_plan(plan) -> Plan:
    if not isinstance(plan, Plan):
        raise PlanError(f"planner returned {type(plan).__name__}, not a Plan")
    return plan.validate(PLAN_HORIZON_S)


def _counters(planner) -> dict[str, int]:
    stats = getattr(planner, "stats", None)
    if not isinstance(stats, dict):
        return {}
    return {str(k): int(v) for k, v in stats.items() if isinstance(v, (int, np.integer)) and not isinstance(v, bool)}


def simulate(scenario: Scenario, planner: Planner, mode: str = "nonreactive",
             controller: str | EgoController = "two_stage", max_agents: int = 32,
             predictor: Predictor | None = None, progress: bool = False,
             idm: IDMParameters | None = None, step_time_limit_s: float | None = None) -> SimulationHistory:
    """Run `planner` through `scenario` and return the recorded `SimulationHistory`.

    mode: nonreactive (agents replay the log) | reactive (IDM agents) | open_loop (the ego replays the log);
    controller: two_stage (nuPlan's LQR + kinematic bicycle) | perfect | an `EgoController`;
    max_agents: how many agents (nearest first) the planner sees; predictor: their prediction model;
    step_time_limit_s: a planner step that takes longer is a failure (kind "timeout", see _StepTimer for how
    it is stopped); None: no limit, so that results do not depend on the machine's speed or load.
    """
    if mode not in MODES:
        raise ValueError(f"mode: unknown mode {mode!r} (known: {', '.join(MODES)})")
    if not isinstance(planner, Planner):
        raise ValueError(f"planner: expected an align2act.planning.Planner, got {type(planner).__name__}")
    timer = _StepTimer(step_time_limit_s)
    if step_time_limit_s is not None:  # compiled loops ready before the first timed step (sim/warmup.py)
        warm_up_kernels()
    with timer:
        return _run(scenario, planner, mode, controller, max_agents, predictor, progress, idm, timer)


def _run(scenario: Scenario, planner: Planner, mode: str, controller, max_agents: int, predictor, progress: bool,
         idm, timer: _StepTimer) -> SimulationHistory:
    dt = scenario.dt
    k0 = scenario.start_index
    n_iter = scenario.num_iterations
    hist_frames = scenario.history_frames

    if mode == "open_loop":
        ctrl: EgoController = LogPlaybackController(scenario.ego_states)
    elif isinstance(controller, EgoController):
        ctrl = controller
    else:
        ctrl = make_controller(controller, scenario.vehicle)

    agents = make_agents(scenario, mode, idm)
    # The scene builder reads agents' history from the scenario: in reactive mode give it a shallow copy
    # whose track arrays are overwritten with the simulated frames as they happen.
    view = scenario
    if agents.reactive:
        view = copy.copy(scenario)
        view.agents = copy.copy(scenario.agents)
        view.agents.states = scenario.agents.states.copy()
        view.agents.valid = scenario.agents.valid.copy()
        agents.initial(view.agents.states[k0], view.agents.valid[k0])
    sim_states = view.agents.states
    sim_valid = view.agents.valid

    ego = np.zeros((n_iter, EGO_STATE_DIM))
    ego[0] = scenario.ego_states[k0]
    past = scenario.ego_states[max(0, k0 - hist_frames):k0]
    past = past[scenario.ego_valid[max(0, k0 - hist_frames):k0]] if len(past) else past

    plans: list[Plan | None] = []
    failures: list[PlannerFailure] = []
    runtimes = np.zeros(max(n_iter - 1, 0))

    stats0 = _counters(planner)  # a planner may be reused: record what this run adds
    oracle = getattr(planner, "bind_scenario", None)
    if callable(oracle):
        oracle(scenario)
    try:
        planner.initialize(PlannerInitialization(scenario.map, scenario.route, scenario.token,
                                                 scenario.scenario_type, scenario.vehicle))
    except Exception as exc:  # noqa: BLE001 - recorded, the run goes on
        failures.append(PlannerFailure(0, f"initialize raised {type(exc).__name__}: {exc}", kind="initialize"))

    last_plan: Plan | None = None
    last_plan_iter = 0
    steps = range(n_iter - 1)
    if progress:
        from tqdm import tqdm
        steps = tqdm(steps, desc=f"{scenario.token} [{mode}]", leave=False)
    for i in steps:
        frame = k0 + i
        state = ego[i]
        if mode == "open_loop":
            scene = view.scene_at(frame, predictor=predictor, max_agents=max_agents)
        else:
            lo = i + 1 - (hist_frames + 1)
            hist = ego[max(0, lo): i + 1]
            if lo < 0 and len(past):
                hist = np.concatenate([past[max(0, len(past) + lo):], hist])
            scene = view.scene_at(frame, ego_state=state, ego_history=hist, predictor=predictor,
                                  max_agents=max_agents)

        plan: Plan | None = None
        t0 = time.perf_counter()
        try:
            try:
                timer.start()
                plan = planner.plan(scene)
            finally:
                timer.stop()
            runtimes[i] = time.perf_counter() - t0
            if timer.over(runtimes[i]):  # returned late (a C call outlived the deadline, or no timer here)
                raise StepTimeout
            plan = _check_plan(plan)
        except StepTimeout:
            runtimes[i] = time.perf_counter() - t0
            how = "interrupted" if plan is None else "returned late, plan discarded"
            failures.append(PlannerFailure(i, f"timeout: step ran {runtimes[i]:.3f} s, over the "
                                              f"{timer.limit_s:g} s limit ({how})", kind="timeout"))
            plan = None
        except Exception as exc:  # noqa: BLE001 - a planner failure is recorded, never fatal
            if runtimes[i] == 0.0:
                runtimes[i] = time.perf_counter() - t0
            failures.append(PlannerFailure(i, f"{type(exc).__name__}: {exc}",
                                           kind="invalid_plan" if isinstance(exc, PlanError) else "raised"))
            plan = None
        plans.append(plan)

        if plan is not None:
            executed = plan
            last_plan, last_plan_iter = plan, i
        else:
            executed = None
            if last_plan is not None:
                executed = retime_plan(last_plan, (i - last_plan_iter) * dt)
            if executed is None:
                executed = braking_plan(state)

        ego[i + 1] = ctrl.step(state, executed, frame, dt)
        if agents.reactive:  # replayed agents are the log itself: nothing to write
            agents.step(frame, state, sim_states[frame], sim_valid[frame], sim_states[frame + 1],
                        sim_valid[frame + 1])

    sl = slice(k0, k0 + n_iter)
    return SimulationHistory(
        scenario_token=scenario.token, scenario_type=scenario.scenario_type,
        planner_name=getattr(planner, "name", type(planner).__name__), mode=mode,
        times=dt * np.arange(n_iter), ego_states=ego,
        agent_ids=scenario.agents.ids.copy(), agent_types=scenario.agents.types.copy(),
        agent_sizes=scenario.agents.sizes.copy(),
        agent_states=np.array(sim_states[sl]), agent_valid=np.array(sim_valid[sl]),
        light_lane_ids=scenario.traffic_lights.lane_ids.copy(),
        light_states=scenario.traffic_lights.states[sl].copy(),
        plans=plans, planner_runtimes_s=runtimes, failures=failures,
        planner_stats={k: v - stats0.get(k, 0) for k, v in _counters(planner).items()})
