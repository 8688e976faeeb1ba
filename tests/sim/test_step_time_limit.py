"""A planner step over the time limit is a failure and the run goes on (issue 15 #4)."""

import signal
import threading
import time

import numpy as np
import pytest

from align2act.cli import build_parser
from align2act.sim import simulate
from align2act.sim.planners import ConstantVelocityPlanner
from tests.builders import straight_lead_scenario

LIMIT = 0.2


class SlowPlanner(ConstantVelocityPlanner):
    """Constant velocity, except at the chosen iterations, where it hangs in the chosen way."""

    name = "slow"

    def __init__(self, how, at=(3,), seconds=30.0):
        self.how, self.at, self.seconds = how, set(at), seconds
        self.entered = []

    def plan(self, scene):
        if scene.iteration in self.at:
            self.entered.append(scene.iteration)
            if self.how == "sleep":
                time.sleep(self.seconds)
            elif self.how == "busy":  # pure Python, never yields to a system call
                end, n = time.perf_counter() + self.seconds, 0
                while time.perf_counter() < end:
                    n += 1
            elif self.how == "guarded":  # a stage's own `except Exception` guard must not swallow the timeout
                try:
                    time.sleep(self.seconds)
                except Exception:  # noqa: BLE001 - what the shield and the MPC do
                    pass
            elif self.how == "swallow":  # catches everything, then returns late anyway
                try:
                    time.sleep(self.seconds)
                except BaseException:  # noqa: BLE001
                    pass
                time.sleep(0.1)
        return super().plan(scene)


@pytest.fixture(scope="module")
def scenario():
    return straight_lead_scenario(lead_gap=300.0, num_iterations=20)


def _timeouts(history):
    return [f for f in history.failures if f.kind == "timeout"]


@pytest.mark.parametrize("how", ["sleep", "busy", "guarded"])
def test_a_hanging_step_is_interrupted_recorded_and_the_run_goes_on(scenario, how):
    planner = SlowPlanner(how, at=(3, 7))
    t0 = time.perf_counter()
    h = simulate(scenario, planner, step_time_limit_s=LIMIT)
    assert time.perf_counter() - t0 < 20.0  # two 30 s hangs cut to 0.2 s each
    assert planner.entered == [3, 7]
    late = _timeouts(h)
    assert [f.iteration for f in late] == [3, 7] and len(h.failures) == 2
    assert "interrupted" in late[0].reason and "0.2 s limit" in late[0].reason
    assert h.plans[3] is None and h.plans[7] is None
    assert sum(p is not None for p in h.plans) == scenario.num_iterations - 3
    assert LIMIT <= h.planner_runtimes_s[3] < LIMIT + 2.0
    # the ego kept driving on its last plan: no standstill, no jump
    v = h.ego_states[:, 3]
    assert np.all(v > 8.0) and np.all(np.diff(h.ego_states[:, 0]) > 0.5)


def test_a_step_that_swallows_the_interrupt_is_still_recorded_and_its_late_plan_discarded(scenario):
    h = simulate(scenario, SlowPlanner("swallow", at=(2,)), step_time_limit_s=LIMIT)
    late = _timeouts(h)
    assert [f.iteration for f in late] == [2] and "returned late, plan discarded" in late[0].reason
    assert h.plans[2] is None and h.planner_runtimes_s[2] > LIMIT


def test_no_limit_by_default_and_fast_steps_are_untouched(scenario):
    h = simulate(scenario, SlowPlanner("sleep", at=(1,), seconds=0.3))
    assert not h.failures and all(p is not None for p in h.plans)
    h = simulate(scenario, ConstantVelocityPlanner(), step_time_limit_s=LIMIT)
    assert not h.failures


def test_off_the_main_thread_the_overrun_is_recorded_after_the_step(scenario):
    out = {}

    def run():
        out["h"] = simulate(scenario, SlowPlanner("sleep", at=(4,), seconds=0.5), step_time_limit_s=LIMIT)

    th = threading.Thread(target=run)
    th.start()
    th.join(60)
    h = out["h"]
    late = _timeouts(h)
    assert [f.iteration for f in late] == [4] and "returned late" in late[0].reason
    assert h.planner_runtimes_s[4] >= 0.5  # not interrupted: no signal outside the main thread


def test_the_previous_alarm_handler_and_an_armed_timer_are_left_alone(scenario):
    fired = []

    def outer(signum, frame):
        fired.append(signum)

    previous = signal.signal(signal.SIGALRM, outer)
    try:
        simulate(scenario, ConstantVelocityPlanner(), step_time_limit_s=LIMIT)
        assert signal.getsignal(signal.SIGALRM) is outer
        # someone else's timer is armed (a test runner's timeout): post hoc only, their timer keeps running
        signal.setitimer(signal.ITIMER_REAL, 100.0)
        h = simulate(scenario, SlowPlanner("sleep", at=(2,), seconds=0.4), step_time_limit_s=LIMIT)
        remaining = signal.getitimer(signal.ITIMER_REAL)[0]
        assert 90.0 < remaining <= 100.0 and signal.getsignal(signal.SIGALRM) is outer
        assert [f.iteration for f in _timeouts(h)] == [2] and h.planner_runtimes_s[2] >= 0.4
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    assert not fired


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), "1"])
def test_a_bad_limit_is_refused_by_name(scenario, bad):
    with pytest.raises(ValueError, match="step_time_limit_s"):
        simulate(scenario, ConstantVelocityPlanner(), step_time_limit_s=bad)


@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_the_cli_flag(command, capsys):
    base = [command, "--out", "x"] + (["--scenario", "s"] if command == "simulate" else [])
    assert build_parser().parse_args(base).step_time_limit is None
    assert build_parser().parse_args(base + ["--step-time-limit", "1"]).step_time_limit == 1.0
    for bad in ("0", "-2", "nan", "soon"):
        with pytest.raises(SystemExit) as exc:
            build_parser().parse_args(base + ["--step-time-limit", bad])
        assert exc.value.code == 2
        assert "--step-time-limit" in capsys.readouterr().err
