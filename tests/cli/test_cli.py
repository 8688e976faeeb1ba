import json
import subprocess
import sys

import pytest

from align2act.cli import build_parser, main


def test_help_lists_the_subcommands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    for name in ("demo", "simulate", "scenarios", "evaluate", "data", "train", "llm"):
        assert name in out


def test_importing_the_package_does_not_import_torch():
    code = "import sys, align2act, align2act.cli, align2act.pipeline, align2act.llm; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_bad_scenario_id_is_one_clear_line(capsys):
    assert main(["simulate", "--scenario", "handbuilt/no_such_thing", "--out", "unused"]) == 2
    err = capsys.readouterr().err
    assert "handbuilt/no_such_thing" in err and "Traceback" not in err


@pytest.mark.slow
def test_evaluate_writes_scores_table_and_plot(tmp_path, capsys):
    rc = main(["evaluate", "--scenarios", "handbuilt/straight_lead_car", "--planners", "log_replay",
               "constant_velocity", "--out", str(tmp_path)])
    assert rc == 0
    res = json.loads((tmp_path / "results.json").read_text())
    scores = {k: v["score"] for k, v in res["summary"].items()}
    assert scores["log_replay|nonreactive"] == 100.0
    assert scores["constant_velocity|nonreactive"] == 0.0  # drives into the stopping lead car
    assert (tmp_path / "scores.png").stat().st_size > 1000
    assert "| log_replay | nonreactive | 100.00 (cls)" in (tmp_path / "summary.md").read_text()
    assert build_parser().parse_args(["evaluate", "--out", "x"]).split == "builtin-test14"
