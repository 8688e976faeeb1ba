"""`align2act demo` writes its run's report beside the metrics, on a scenario where every stage has work."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from align2act.cli import main
from align2act.commands.demo import DEFAULT_SCENARIO
from align2act.scenarios.registry import get_scenario


def test_the_default_demo_scenario_is_a_left_turn_at_a_light_with_oncoming_traffic():
    sc = get_scenario(DEFAULT_SCENARIO)
    assert sc.map.stop_lines and sc.traffic_lights.lane_ids.size  # a signalised junction
    assert any(sc.map.lanes[i].turn == "left" for i in sc.route.lane_ids)
    ego_h = sc.ego_states[sc.start_index, 2]
    frame = sc.start_index
    heading = sc.agents.states[frame, :, 2]
    opposite = np.abs(np.angle(np.exp(1j * (heading - ego_h)))) > 2.5
    assert np.any(opposite & sc.agents.valid[frame])  # oncoming vehicles


@pytest.mark.slow
def test_demo_writes_report_md_and_the_scenario_page(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--scenario", "handbuilt/red_light_intersection", "--planner", "rules", "--out",
                 str(out)]) == 0
    assert "report/index.html" in capsys.readouterr().out
    assert (out / "metrics.json").is_file() and (out / "simulation.png").is_file()
    md = (out / "report.md").read_text()
    assert md.startswith("# Demo: handbuilt/red_light_intersection") and "| rules | - |" in md
    (row_path,) = [p for p in (out / "runs").rglob("*.json") if not p.name.endswith(".trace.json")]
    row = json.loads(row_path.read_text())
    assert row["red_light_violations"] == [] and row["score"] == json.loads((out / "metrics.json").read_text())["cls"]
    page = next((out / "report" / "scenarios").glob("*.html")).read_text()
    (gif,) = re.findall(r'src="\.\./(media/[^"]+\.gif)"', page)
    assert (out / "report" / gif).stat().st_size > 10_000
