"""`align2act simulate --planner` takes the NAME:CONFIG specs of `evaluate`."""

import json

import pytest

from align2act.cli import main
from align2act.scenario_io import save_scenario
from tests.builders import straight_lead_scenario


@pytest.mark.slow
def test_simulate_runs_a_pipeline_config_spec(tmp_path, capsys):
    path = save_scenario(straight_lead_scenario(lead_gap=300.0, num_iterations=12), tmp_path / "free")
    assert main(["simulate", "--scenario", str(path), "--planner", "align2act:no_llm", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "metrics.json").read_text())
    assert report["planner"] == "align2act" and report["planner_failures"] == 0
    assert report["planner_stats"]["steps"] == 11 and report["planner_stats"]["llm_calls"] == 0  # no_llm: no LLM


def test_simulate_names_an_unknown_config(tmp_path, capsys):
    path = save_scenario(straight_lead_scenario(lead_gap=300.0, num_iterations=12), tmp_path / "free")
    rc = main(["simulate", "--scenario", str(path), "--planner", "align2act:no_such_config", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "no_such_config" in err and "Traceback" not in err
