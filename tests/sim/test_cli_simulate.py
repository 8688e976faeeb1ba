import argparse
import json

import pytest

from align2act.commands import simulate as cmd
from align2act.scenario_io import save_scenario
from tests.builders import straight_lead_scenario


def _parser():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    cmd.register(sub)
    return parser


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sc") / "lead.a2a.npz"
    save_scenario(straight_lead_scenario(lead_gap=40.0, num_iterations=60), path)
    return path


@pytest.mark.parametrize("planner,mode", [("idm", "nonreactive"), ("log_replay", "open_loop"),
                                          ("constant_velocity", "reactive")])
def test_simulate_writes_metrics_json(tmp_path, scenario_file, planner, mode):
    args = _parser().parse_args(["simulate", "--scenario", str(scenario_file), "--planner", planner,
                                 "--mode", mode, "--out", str(tmp_path / "out")])
    assert args.func(args) == 0
    report = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert report["planner"] == planner and report["mode"] == mode
    assert report["num_iterations"] == 60 and report["planner_calls"] == 59
    assert report["planner_failures"] == 0 and report["failures"] == []
    assert report["planner_runtime"]["count"] == 59 and report["planner_runtime"]["median_s"] > 0
    assert len(report["planner_runtimes_s"]) == 59
    assert "metrics" in report  # the scores, or None with metrics_error while metrics are absent
    if report["metrics"] is None:
        assert "metrics_error" in report


def test_simulate_rejects_unknown_planner(tmp_path, scenario_file):
    args = _parser().parse_args(["simulate", "--scenario", str(scenario_file), "--planner", "nope",
                                 "--out", str(tmp_path)])
    with pytest.raises(ValueError, match="unknown planner 'nope'"):
        args.func(args)


def test_mode_choices_are_enforced(tmp_path, scenario_file):
    with pytest.raises(SystemExit):
        _parser().parse_args(["simulate", "--scenario", str(scenario_file), "--mode", "closed", "--out", "x"])
