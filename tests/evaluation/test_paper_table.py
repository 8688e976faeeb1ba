"""The paper's table in one command (docs/results.md holds the full run): the same command with `--limit 1`,
the eight planners in the three modes, in CI."""

import json
import re

import pytest

from align2act.cli import main

PLANNERS = ("log_replay", "constant_velocity", "idm", "rules", "align2act:llm_only", "align2act:no_mpc",
            "align2act:no_llm", "align2act:default")

pytestmark = pytest.mark.slow


def test_the_full_table_command_with_a_limit(tmp_path, capsys):
    out = tmp_path / "table"
    rc = main(["evaluate", "--split", "builtin-test14", "--limit", "1", "--planners", *PLANNERS,
               "--modes", "open_loop", "nonreactive", "reactive", "--workers", "2", "--out", str(out)])
    assert rc == 0
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(rows) == len(PLANNERS) * 3 and not any(r["failures"] for r in rows)
    assert {(r["planner"], r["mode"]) for r in rows} == {(p, m) for p in PLANNERS
                                                          for m in ("open_loop", "nonreactive", "reactive")}
    report = (out / "report.md").read_text()
    table = report[report.index("## Table 1: scores (x100)"):].split("\n## ", 1)[0]
    for planner in PLANNERS:       # a row per planner with a number in each of OLS, CLS-NR, CLS-R
        line = next(x for x in table.splitlines() if x.startswith(f"| {planner} |"))
        assert len(re.findall(r"\| \d+\.\d\d ", line)) == 3, line
    printed = capsys.readouterr().out
    assert "24 job(s) run" in printed and "| align2act:default | reactive |" in printed
