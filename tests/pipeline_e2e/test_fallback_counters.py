"""The last-resort paths are counted (issue 15 #5): a stage's own exception guard keeps the run going, and the
count says it ran, per step (Plan.info["fallbacks"]), per run (SimulationHistory.planner_stats) and in the
evaluation's results.json / summary.md."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np

import mpc.osqp_smoother
import shield.check
from align2act.cli import main
from align2act.pipeline import Align2ActPlanner
from align2act.planning import FALLBACK_COUNTERS
from align2act.scenarios.registry import get_scenario
from align2act.sim.simulator import simulate

SCENARIO = "handbuilt/straight_lead_car"


def _per_step(history) -> Counter:
    return Counter(k for p in history.plans if p is not None for k in p.info["fallbacks"])


def test_a_normal_closed_loop_run_takes_no_exception_path():
    sc = get_scenario(SCENARIO)
    planner = Align2ActPlanner("no_llm")
    history = simulate(sc, planner, mode="nonreactive")
    assert not history.failures
    assert set(FALLBACK_COUNTERS) <= set(history.planner_stats)
    assert history.planner_stats["mpc_exceptions"] == 0 and history.planner_stats["shield_exceptions"] == 0
    assert history.planner_stats["mpc_fallbacks"] == 0  # the MPC solves every step of this plain scenario
    # the per-step lists add up to the run's counts
    assert all(history.planner_stats[k] == n for k, n in _per_step(history).items())
    # a reused planner: the second run records only what it adds
    again = simulate(sc, planner, mode="nonreactive")
    assert again.planner_stats["llm_calls"] == 0 and again.planner_stats == history.planner_stats


def test_a_rule_that_raises_is_counted_and_the_run_completes(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("collision rule broken on purpose")

    monkeypatch.setattr(shield.check, "collision_rule", broken)
    sc = get_scenario(SCENARIO)
    planner = Align2ActPlanner("no_llm")
    history = simulate(sc, planner, mode="nonreactive")
    steps = sc.num_iterations - 1
    assert not history.failures and sum(p is not None for p in history.plans) == steps
    # every step: the shield's guard caught the error and returned its last-resort stop
    assert history.planner_stats["shield_exceptions"] == steps
    assert history.planner_stats["emergency_stops"] == steps
    assert _per_step(history)["shield_exceptions"] == steps
    plan = history.plans[0]
    assert plan.info["shield_level"] == "emergency" and "collision rule broken" in plan.info["shield_errors"][0]
    assert all(np.isfinite(p.poses).all() for p in history.plans)


def test_an_mpc_that_raises_is_counted_and_the_run_completes(monkeypatch):
    def broken(self, g, t0):
        raise FloatingPointError("solver broken on purpose")

    monkeypatch.setattr(mpc.osqp_smoother.OsqpSmoother, "_solve", broken)
    sc = get_scenario(SCENARIO)
    history = simulate(sc, Align2ActPlanner("no_llm"), mode="nonreactive")
    steps = sc.num_iterations - 1
    assert not history.failures
    assert history.planner_stats["mpc_exceptions"] == steps and history.planner_stats["mpc_fallbacks"] == steps
    assert history.planner_stats["shield_exceptions"] == 0
    assert "solver broken on purpose" in history.plans[0].info["mpc_error"]


def test_evaluate_reports_the_fallback_totals(tmp_path, monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("broken on purpose")

    rc = main(["evaluate", "--scenarios", SCENARIO, "--planners", "align2act:no_llm", "log_replay",
               "--out", str(tmp_path / "ok")])
    assert rc == 0
    res = json.loads((tmp_path / "ok" / "results.json").read_text())
    stats = res["summary"]["align2act:no_llm|nonreactive"]["planner_stats"]
    assert stats["shield_exceptions"] == 0 and stats["mpc_exceptions"] == 0
    assert res["summary"]["log_replay|nonreactive"]["planner_stats"] == {}
    row = next(r for r in res["rows"] if r["planner"] == "align2act:no_llm")
    assert row["planner_stats"] == stats
    table = (tmp_path / "ok" / "summary.md").read_text()
    assert "internal fallbacks" in table and "| log_replay | nonreactive | 100.00 (cls) | 1 | 0 | - |" in table

    monkeypatch.setattr(shield.check, "collision_rule", broken)
    assert main(["evaluate", "--scenarios", SCENARIO, "--planners", "align2act:no_llm",
                 "--out", str(tmp_path / "broken")]) == 0
    res = json.loads((tmp_path / "broken" / "results.json").read_text())
    assert res["summary"]["align2act:no_llm|nonreactive"]["planner_stats"]["shield_exceptions"] == 149
    assert "shield_exceptions 149" in (tmp_path / "broken" / "summary.md").read_text()
