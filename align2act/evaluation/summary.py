"""From finished rows to the run's summary: nuPlan's aggregates per planner and mode, the planner's own
counters summed, and the table that `evaluate` prints and writes to summary.md."""

from __future__ import annotations

import math

# planner_stats counters the table reads (align2act/pipeline/planner.py keeps them; other planners none)
LLM_COUNTERS = ("llm_calls", "parse_failures", "llm_selected", "llm_selected_as_proposed", "chain_claims",
                "chain_claims_false", "shield_interventions", "steps")


def scenario_metrics(row: dict):
    """The ScenarioMetrics a scored row was written from (the inverse of its to_dict)."""
    from ..metrics import ScenarioMetrics

    def num(v):
        return math.nan if v is None else v  # JSON null is what a non-finite value was written as

    return ScenarioMetrics(row["scenario_token"], row["type"], row["planner_name"], row["mode"],
                           row["num_iterations"], {k: num(v) for k, v in row["terms"].items()}, row["values"],
                           cls=row["cls"], ols=row["ols"], planner_failures=row["failures"])


def summarize(rows: list[dict], planners: list[str], modes: list[str]) -> tuple[dict, dict]:
    """(summary, skipped): summary["SPEC|MODE"] = aggregate() of its scored rows with planner_stats (summed
    over scenarios), step_timeouts and the LLM shares; skipped["SPEC|MODE"] = scenario ids without a score."""
    from ..metrics import aggregate

    summary, skipped = {}, {}
    for spec in planners:
        for mode in modes:
            mine = [r for r in rows if r["planner"] == spec and r["mode"] == mode]
            scored = [r for r in mine if "skipped" not in r]
            if len(scored) < len(mine):
                skipped[f"{spec}|{mode}"] = [r["scenario"] for r in mine if "skipped" in r]
            stats: dict[str, int] = {}
            for r in scored:
                for k, v in r["planner_stats"].items():
                    stats[k] = stats.get(k, 0) + v
            summary[f"{spec}|{mode}"] = {**aggregate([scenario_metrics(r) for r in scored]), "planner_stats": stats,
                                         "step_timeouts": sum(r["step_timeouts"] for r in scored),
                                         **llm_shares(stats)}
    return summary, skipped


def llm_shares(stats: dict) -> dict:
    """The share of steps whose executed plan is the LLM's candidate (and executed as the LLM proposed it,
    not replaced in the shield), for a planner that counts them."""
    steps = stats.get("steps", 0)
    if "llm_selected" not in stats or not steps:
        return {}
    return {"llm_executed_share": stats["llm_selected"] / steps,
            "llm_executed_as_proposed_share": stats.get("llm_selected_as_proposed", 0) / steps}


def _fallbacks(stats: dict | None) -> str:
    """The planner's internal fallbacks (planning.FALLBACK_COUNTERS) that happened, e.g. `emergency_stops 3`;
    `0` when none did, `-` for a planner that counts none."""
    from ..planning import FALLBACK_COUNTERS

    counted = {k: v for k, v in (stats or {}).items() if k in FALLBACK_COUNTERS}
    if not counted:
        return "-"
    return ", ".join(f"{k} {v}" for k, v in counted.items() if v) or "0"


COLUMNS = ("planner", "mode", "score", "scenarios", "planner failures", "internal fallbacks", "LLM calls",
           "parse failures", "LLM plan executed", "as proposed", "chain claims false / checked",
           "shield interventions")


def _count(stats: dict, name: str) -> str:
    return str(stats[name]) if name in stats else "-"


def _share(agg: dict, name: str) -> str:
    return f"{100.0 * agg[name]:.1f}%" if name in agg else "-"


def table_rows(summary: dict) -> list[dict]:
    """One dict per planner and mode, keyed by COLUMNS (the values as printed); `-` where a planner does not
    count that quantity."""
    out = []
    for key, agg in summary.items():
        spec, mode = key.split("|")
        m = agg["modes"].get(mode)
        stats = agg.get("planner_stats") or {}

        claims = (f"{stats['chain_claims_false']} / {stats['chain_claims']}"
                  if "chain_claims" in stats and "chain_claims_false" in stats else "-")
        out.append({
            "planner": spec, "mode": mode,
            "score": "n/a" if m is None else f"{m['score']:.2f} ({m['score_name']})",
            "scenarios": str(0 if m is None else m["num_scenarios"]),
            "planner failures": str(0 if m is None else m["planner_failures"]),
            "internal fallbacks": _fallbacks(stats), "LLM calls": _count(stats, "llm_calls"),
            "parse failures": _count(stats, "parse_failures"), "LLM plan executed": _share(agg, "llm_executed_share"),
            "as proposed": _share(agg, "llm_executed_as_proposed_share"), "chain claims false / checked": claims,
            "shield interventions": _count(stats, "shield_interventions"),
        })
    return out


def format_table(summary: dict) -> str:
    """The markdown table (every scenario skipped: score n/a, 0 scenarios)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in table_rows(summary):
        lines.append("| " + " | ".join(row[c] for c in COLUMNS) + " |")
    return "\n".join(lines)
