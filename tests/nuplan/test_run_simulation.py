"""nuPlan's own `run_simulation` entry point (Hydra) with our planner, scenario builder and filter, on one
built-in scenario with the sequential worker and with Ray: nuPlan's metric files and aggregator parquet are written.
Skipped without nuplan-devkit; slow (nuPlan's start-up, metrics and summary take a minute or more)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("nuplan")
pytest.importorskip("pytorch_lightning")  # run_simulation imports it (and tensorboard)

SEARCHPATH = ("hydra.searchpath=[pkg://align2act.nuplan.config, pkg://nuplan.planning.script.config.common, "
              "pkg://nuplan.planning.script.experiments]")


@pytest.mark.slow
@pytest.mark.parametrize("worker", [["worker=sequential"], ["worker=ray_distributed", "worker.threads_per_node=2"]],
                         ids=["sequential", "ray"])
def test_run_simulation_writes_metrics_and_aggregate(tmp_path, worker):
    import pandas as pd

    if worker[0] == "worker=ray_distributed":
        pytest.importorskip("ray")

    out = tmp_path / "closed_loop_nonreactive_agents" / "run"  # the aggregator finds the challenge by path
    env = {**os.environ, "NUPLAN_SIMULATION_ALLOW_ANY_BUILDER": "1", "NUPLAN_DATA_ROOT": str(tmp_path),
           "NUPLAN_MAPS_ROOT": str(tmp_path), "NUPLAN_EXP_ROOT": str(tmp_path)}
    cmd = [sys.executable, "-W", "ignore", "-m", "nuplan.planning.script.run_simulation",
           "+simulation=closed_loop_nonreactive_agents", "planner=align2act_rules", "scenario_builder=align2act",
           "scenario_filter=align2act_all", "scenario_filter.scenario_types=[stopping_with_lead]",
           "scenario_filter.num_scenarios_per_type=1",
           *worker, "run_metric=true", f"output_dir={out}", SEARCHPATH,
           "main_callback=[time_callback,metric_file_callback,metric_aggregator_callback]"]
    res = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=1500)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "Number of successful simulations: 1" in res.stdout + res.stderr
    assert len(list((out / "metrics").glob("*.parquet"))) >= 10
    aggregate = list((out / "aggregator_metric").glob("*.parquet"))
    assert aggregate, "no aggregator parquet"
    df = pd.read_parquet(aggregate[0])
    final = df[df["scenario"] == "final_score"]
    assert len(final) == 1 and 0.0 <= float(final["score"].iloc[0]) <= 1.0
