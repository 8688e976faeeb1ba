"""report.md's tables from rows: the paper's layout, per type, ablation, counters, latency, faithfulness."""

from __future__ import annotations

import json

import numpy as np
import pytest

from align2act.reporting import faithfulness, tables


def _row(planner, mode, scenario, typ, score, **kw):
    row = {"planner": planner, "mode": mode, "scenario": scenario, "type": typ, "score": score, "failures": 0,
           "step_timeouts": 0, "terms": {"drivable_area_compliance": 1.0},
           "values": {"at_fault_collisions": {"vrus": 0, "vehicles": 0, "objects": 0}}, "planner_stats": {}}
    row.update(kw)
    return row


def _run():
    rows = []
    for p, base in (("rules", 0.9), ("align2act:no_llm", 0.8), ("align2act", 0.7)):
        for m, off in (("nonreactive", 0.0), ("reactive", -0.1)):
            rows.append(_row(p, m, "s/a", "left", base + off))
            rows.append(_row(p, m, "s/b", "right", base + off + 0.1))
    rows.append({"planner": "rules", "mode": "open_loop", "scenario": "s/a", "type": "left", "skipped": "no expert"})
    return tables.Run(rows, ["rules", "align2act:no_llm", "align2act"], ["nonreactive", "reactive", "open_loop"], {})


def test_table1_has_planner_rows_and_the_three_mode_columns():
    t = tables.table1(_run())
    assert t.columns == ["planner", "OLS", "CLS-NR", "CLS-R", "scenarios"]
    assert t.rows[0] == ["rules", "-", "95.00", "85.00", "2"]  # OLS: every scenario skipped
    assert t.rows[2][:4] == ["align2act", "-", "75.00", "65.00"]
    md = tables.markdown(_run())
    assert "| rules | - | 95.00 | 85.00 | 2 |" in md and "## CLS-R per scenario type (x100)" in md


def test_per_type_and_ablation_against_the_default():
    run = _run()
    assert [t.title for t in tables.per_type(run)] == ["CLS-NR per scenario type (x100)",
                                                       "CLS-R per scenario type (x100)"]  # OLS: nothing scored
    nr = tables.per_type(run)[0]
    assert nr.columns == ["scenario type", "rules", "align2act:no_llm", "align2act"]
    assert nr.rows == [["left", "90.0", "80.0", "70.0"], ["right", "100.0", "90.0", "80.0"]]
    ab = tables.ablation(run)
    assert [r[0] for r in ab.rows] == ["align2act:no_llm", "align2act"]  # the paper's order, default last
    assert ab.rows[0][2] == "85.00 (+10.00)" and ab.rows[1][2] == "75.00"


def test_counters_sum_over_scenarios_and_dash_where_not_counted():
    rows = [_row("align2act", "nonreactive", "s/a", "t", 0.5, red_light_violations=[{"iteration": 3}],
                 values={"at_fault_collisions": {"vrus": 1, "vehicles": 2, "objects": 0}},
                 terms={"drivable_area_compliance": 0.0}, failures=2,
                 planner_stats={"llm_calls": 15, "parse_failures": 1, "rule_fallbacks": 4, "shield_interventions": 9,
                                "emergency_stops": 0}),
            _row("align2act", "nonreactive", "s/b", "t", 1.0, red_light_violations=[],
                 planner_stats={"llm_calls": 15, "parse_failures": 0, "rule_fallbacks": 0, "shield_interventions": 1,
                                "emergency_stops": 2}),
            _row("idm", "nonreactive", "s/a", "t", 1.0)]
    t = tables.safety(tables.Run(rows, ["align2act", "idm"], ["nonreactive"], {}))
    by = {r[0]: dict(zip(t.columns, r)) for r in t.rows}
    a = by["align2act"]
    assert (a["at-fault collisions"], a["red-light violations"], a["drivable-area violations"]) == ("3", "1", "1")
    assert (a["planner failures"], a["LLM calls"], a["parse failures"], a["rule fallbacks"]) == ("2", "30", "1", "4")
    assert (a["shield interventions"], a["emergency stops"]) == ("10", "2")
    assert by["idm"]["LLM calls"] == "-" and by["idm"]["red-light violations"] == "-"


def test_latency_percentiles_pool_every_step_of_every_scenario():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(1, 10, 50).round(3), rng.uniform(100, 200, 30).round(3)
    rows = [_row("p", "nonreactive", "s/a", "t", 1.0, planner_runtime={"stage_samples_ms": {"mpc": a.tolist()}}),
            _row("p", "nonreactive", "s/b", "t", 1.0, planner_runtime={"stage_samples_ms": {"mpc": b.tolist(),
                                                                                            "llm": [900.0]}})]
    run = tables.Run(rows, ["p"], ["nonreactive"], {})
    t, _ = tables.latency(run)
    both = np.concatenate([a, b])
    cells = dict(zip(t.columns, t.rows[0]))
    assert cells["mpc"] == f"{np.percentile(both, 50):.1f} / {np.percentile(both, 95):.1f}"
    assert cells["llm"] == "900.0 / 900.0" and t.columns.index("llm") < t.columns.index("mpc")
    s = tables.latency_summary(run)["p|nonreactive"]["mpc"]
    assert s["count"] == 80 and s["p95"] == pytest.approx(np.percentile(both, 95))


def test_faithfulness_table_and_summary():
    acc = faithfulness.empty()
    acc.update(calls=4, verified_calls=4)
    acc["fields"]["light"] = {"checked": 4, "false": 1}
    acc["hazards"] = {"claimed": 2, "actual": 4, "true_positive": 1}
    rows = [_row("align2act", "nonreactive", "s/a", "t", 1.0, faithfulness=acc), _row("rules", "nonreactive", "s/a",
                                                                                       "t", 1.0)]
    run = tables.Run(rows, ["align2act", "rules"], ["nonreactive"], {})
    t = tables.faithfulness_table(run)
    assert len(t.rows) == 1  # rules makes no LLM call
    cells = dict(zip(t.columns, t.rows[0]))
    assert cells["light"] == "75.0% of 4" and cells["hazard precision"] == "50.0% (1/2)"
    assert cells["hazard recall"] == "25.0% (1/4)" and cells["stop line"] == "-"
    s = tables.faithfulness_summary(run)
    assert list(s) == ["align2act|nonreactive"] and s["align2act|nonreactive"]["rates"]["hazard_recall"] == 0.25


def test_load_run_reads_the_store_when_the_summary_is_not_written(tmp_path):
    runs = tmp_path / "runs" / "rules-x" / "nonreactive"
    runs.mkdir(parents=True)
    (runs / "a.json").write_text(json.dumps(_row("rules", "nonreactive", "s/a", "t", 0.5)))
    (runs / "a.trace.json").write_text(json.dumps({"frames": []}))
    (runs / "b.json").write_text("{truncated")  # a file being written: skipped, not an error
    run = tables.load_run(tmp_path)
    assert [r["scenario"] for r in run.rows] == ["s/a"] and run.planners == ["rules"] and run.modes == ["nonreactive"]
    with pytest.raises(ValueError, match="no results"):
        tables.load_run(tmp_path / "runs" / "rules-x")
    (tmp_path / "results.jsonl").write_text("{bad\n")
    with pytest.raises(ValueError, match="results.jsonl: line 1"):
        tables.load_run(tmp_path)
