"""The tables of report.md (and of the HTML report), from an evaluation's rows.

- Table 1 of the paper: one row per planner, its OLS, CLS-NR and CLS-R scores (x100; `-` for a mode not run).
- The score per scenario type, one table per mode (types as rows, planners as columns).
- The ablation rows: the align2act configs that were run (llm_only, no_mpc, no_llm, default), their scores and
  the difference to the default.
- Per planner and mode: at-fault collisions, red-light and drivable-area violations, planner failures, LLM
  calls, parse failures, rule fallbacks, shield interventions; the shield's level per step; latency p50 / p95
  per stage; reasoning faithfulness.

Every function takes the rows (results.jsonl's, or the store's files) and returns plain data: `markdown`
writes them as GitHub tables, align2act/reporting/html.py as HTML.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import faithfulness
from .jobstats import STAGES

MODE_COLUMNS = (("open_loop", "OLS"), ("nonreactive", "CLS-NR"), ("reactive", "CLS-R"))
ABLATIONS = ("llm_only", "no_mpc", "no_llm", "default")  # the paper's order: each row adds a stage back
LEVELS = ("none", "retime", "pull_back", "replace", "emergency")  # shield.InterventionLevel, mildest first


@dataclass
class Table:
    title: str
    columns: list[str]
    rows: list[list[str]]
    note: str = ""


@dataclass
class Run:
    """An evaluation's results: rows in command-line order, the planners and modes in that order, run facts."""

    rows: list[dict]
    planners: list[str]
    modes: list[str]
    info: dict


def load_run(out: str | Path) -> Run:
    """An evaluation folder: results.jsonl and summary.json when `evaluate` finished, else the stored job
    files under runs/ (an interrupted or still running evaluation), in the order they sort."""
    out = Path(out)
    if not out.is_dir():
        raise FileNotFoundError(2, "No such evaluation folder", str(out))
    info: dict = {}
    summary = out / "summary.json"
    if summary.is_file():
        try:
            info = json.loads(summary.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ValueError(f"{summary}: not valid JSON ({exc})") from None
    jsonl = out / "results.jsonl"
    rows: list[dict] = []
    if jsonl.is_file():
        for n, line in enumerate(jsonl.read_text(encoding="utf-8").splitlines(), 1):
            if line.strip():
                try:
                    rows.append(json.loads(line))
                except ValueError as exc:
                    raise ValueError(f"{jsonl}: line {n} is not valid JSON ({exc})") from None
    else:
        for path in sorted((out / "runs").rglob("*.json")):
            if path.name.endswith(".trace.json"):
                continue
            try:
                row = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue  # a file being written by a running evaluation: the next report has it
            if isinstance(row, dict) and {"planner", "mode", "scenario"} <= row.keys():
                rows.append(row)
    if not rows:
        raise ValueError(f"{out}: no results (neither results.jsonl nor job files under runs/)")
    planners = info.get("planners") or list(dict.fromkeys(r["planner"] for r in rows))
    modes = info.get("modes") or [m for m, _ in MODE_COLUMNS if any(r["mode"] == m for r in rows)]
    return Run(rows, list(planners), list(modes), info)


def _scored(run: Run, planner: str, mode: str) -> list[dict]:
    return [r for r in run.rows if r["planner"] == planner and r["mode"] == mode and "skipped" not in r]


def _mean_score(rows: list[dict]) -> float | None:
    vals = [r["score"] for r in rows if r.get("score") is not None]
    return 100.0 * float(np.mean(vals)) if vals else None


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.1f}%"


def score(run: Run, planner: str, mode: str) -> float | None:
    """The mean score x100 of `planner` in `mode` over its scored scenarios (None: not run or all skipped)."""
    return _mean_score(_scored(run, planner, mode))


def table1(run: Run) -> Table:
    rows = []
    for p in run.planners:
        cells = [p]
        for mode, _ in MODE_COLUMNS:
            cells.append(_fmt(score(run, p, mode)) if mode in run.modes else "-")
        n = max((len(_scored(run, p, m)) for m in run.modes), default=0)
        cells.append(str(n))
        rows.append(cells)
    return Table("Table 1: scores (x100)", ["planner", *(c for _, c in MODE_COLUMNS), "scenarios"], rows,
                 "OLS: open-loop score; CLS-NR / CLS-R: closed-loop score with non-reactive / reactive agents "
                 "(nuPlan's definitions); `-`: mode not run.")


def per_type(run: Run) -> list[Table]:
    out = []
    for mode, label in MODE_COLUMNS:
        if mode not in run.modes:
            continue
        types = sorted({r["type"] for r in run.rows if r["mode"] == mode and "type" in r and "skipped" not in r})
        if not types:  # nothing scored in this mode (e.g. OLS without logged experts)
            continue
        rows = []
        for t in types:
            cells = [t]
            for p in run.planners:
                cells.append(_fmt(_mean_score([r for r in _scored(run, p, mode) if r["type"] == t]), 1))
            rows.append(cells)
        out.append(Table(f"{label} per scenario type (x100)", ["scenario type", *run.planners], rows))
    return out


def _config(spec: str) -> str | None:
    """The align2act config a spec runs (`align2act` alone runs the default), else None."""
    name, _, config = spec.partition(":")
    if name != "align2act":
        return None
    return config or "default"


def ablation(run: Run) -> Table | None:
    """The align2act configs that were run, in the paper's order, with the difference to the default."""
    specs = {c: s for s in run.planners if (c := _config(s)) is not None}
    if not specs:
        return None
    order = [c for c in ABLATIONS if c in specs] + [c for c in specs if c not in ABLATIONS]
    base = specs.get("default")
    rows = []
    for c in order:
        cells = [specs[c]]
        for mode, _ in MODE_COLUMNS:
            if mode not in run.modes:
                cells.append("-")
                continue
            s = score(run, specs[c], mode)
            b = score(run, base, mode) if base else None
            delta = "" if s is None or b is None or specs[c] == base else f" ({s - b:+.2f})"
            cells.append(_fmt(s) + delta)
        rows.append(cells)
    return Table("Ablation: the pipeline's stages (x100; in brackets: the difference to the default)",
                 ["config", *(c for _, c in MODE_COLUMNS)], rows,
                 "llm_only: the LLM's plan, no shield, no MPC; no_mpc: LLM + shield; no_llm: rule proposals + "
                 "shield + MPC; default: LLM + shield + MPC (+ candidate selection).")


def _sum_stat(rows: list[dict], key: str) -> int | None:
    vals = [r["planner_stats"][key] for r in rows if key in (r.get("planner_stats") or {})]
    return int(sum(vals)) if vals else None


def _at_fault(row: dict) -> int:
    v = (row.get("values") or {}).get("at_fault_collisions") or {}
    return int(sum(v.values())) if isinstance(v, dict) else 0


def _count(x: int | None) -> str:
    return "-" if x is None else str(x)


def safety(run: Run) -> Table:
    cols = ["planner", "mode", "scenarios", "at-fault collisions", "red-light violations",
            "drivable-area violations", "planner failures", "step timeouts", "LLM calls", "parse failures",
            "rule fallbacks", "shield interventions", "emergency stops"]
    rows = []
    for p in run.planners:
        for m in run.modes:
            sc = _scored(run, p, m)
            red = [len(r["red_light_violations"]) for r in sc if "red_light_violations" in r]
            drivable = sum(1 for r in sc if (r.get("terms") or {}).get("drivable_area_compliance") == 0.0)
            rows.append([p, m, str(len(sc)), str(sum(_at_fault(r) for r in sc)),
                         str(sum(red)) if red else "-", str(drivable),
                         str(sum(r.get("failures", 0) for r in sc)), str(sum(r.get("step_timeouts", 0) for r in sc)),
                         *(_count(_sum_stat(sc, k)) for k in ("llm_calls", "parse_failures", "rule_fallbacks",
                                                              "shield_interventions", "emergency_stops"))])
    return Table("Safety and the pipeline's counters", cols, rows,
                 "at-fault collisions: count over all scenarios (nuPlan's at-fault rule); red-light: crossings of "
                 "a stop line on red; drivable-area: scenarios with a corner outside the drivable area; `-`: not "
                 "counted by this planner (or not stored by this evaluation).")


def shield_levels(run: Run) -> tuple[Table | None, dict]:
    """The share of steps per shield level, per planner and mode (planners with a shield only)."""
    data: dict[str, dict[str, int]] = {}
    for p in run.planners:
        for m in run.modes:
            acc: dict[str, int] = {}
            for r in _scored(run, p, m):
                for k, v in (r.get("shield_levels") or {}).items():
                    acc[k] = acc.get(k, 0) + v
            if acc:
                data[f"{p}|{m}"] = acc
    if not data:
        return None, data
    levels = [lv for lv in LEVELS if any(lv in d for d in data.values())]
    levels += sorted({lv for d in data.values() for lv in d} - set(levels))
    rows = []
    for key, acc in data.items():
        total = sum(acc.values())
        rows.append([*key.split("|"), *(_pct(acc.get(lv, 0) / total) for lv in levels)])
    return Table("Shield level per step (share of steps)", ["planner", "mode", *levels], rows,
                 "the last level the shield applied to the executed candidate's proposal: none (accepted as "
                 "proposed), then ever stronger corrections up to an emergency stop."), {k: (levels, v) for k, v
                                                                                         in data.items()}


def latency_samples(run: Run, planner: str, mode: str) -> dict[str, np.ndarray]:
    samples: dict[str, list[float]] = {}
    for r in _scored(run, planner, mode):
        for k, v in ((r.get("planner_runtime") or {}).get("stage_samples_ms") or {}).items():
            samples.setdefault(k, []).extend(x for x in v if x is not None)
    return {k: np.asarray(v, dtype=np.float64) for k, v in samples.items() if v}


def latency(run: Run) -> tuple[Table | None, dict]:
    """p50 / p95 per stage (ms) over every step of every scenario, per planner and mode."""
    data = {f"{p}|{m}": s for p in run.planners for m in run.modes if (s := latency_samples(run, p, m))}
    if not data:
        return None, data
    stages = [s for s in STAGES if any(s in d for d in data.values())]
    stages += sorted({s for d in data.values() for s in d} - set(stages))
    rows = []
    for key, s in data.items():
        cells = key.split("|")
        for st in stages:
            v = s.get(st)
            cells.append("-" if v is None else f"{np.percentile(v, 50):.1f} / {np.percentile(v, 95):.1f}")
        rows.append(cells)
    return Table("Latency per stage, p50 / p95 (ms)", ["planner", "mode", *stages], rows,
                 "prompt / llm / parse: at the steps that call the LLM; proposal: the whole proposal stage (the "
                 "LLM call, or re-anchoring its last plan, or the rule proposal); step: the planner call as the "
                 "simulator timed it. Timings of this machine under its load at the time."), data


def faithfulness_counts(run: Run, planner: str, mode: str) -> dict | None:
    items = [r.get("faithfulness") for r in _scored(run, planner, mode)]
    if not any(items):
        return None
    return faithfulness.merge(items)


def faithfulness_table(run: Run) -> Table | None:
    cols = ["planner", "mode", "LLM calls", "parsed", "light", "stop line", "speed state", "maneuver vs route",
            "hazard precision", "hazard recall", "action vs own trajectory", "action vs executed plan",
            "unsupported caution"]
    rows = []
    for p in run.planners:
        for m in run.modes:
            acc = faithfulness_counts(run, p, m)
            if acc is None:
                continue
            r = faithfulness.rates(acc)
            f, h = acc["fields"], acc["hazards"]

            def share(name: str, c: dict, r: dict = r) -> str:
                return "-" if not c["checked"] else f"{_pct(r[name])} of {c['checked']}"

            rows.append([p, m, str(acc["calls"]), str(acc["verified_calls"]),
                         share("light_correct", f["light"]), share("stop_line_correct", f["stop_line"]),
                         share("speed_state_correct", f["speed_state"]), share("maneuver_correct", f["maneuver"]),
                         f"{_pct(r['hazard_precision'])} ({h['true_positive']}/{h['claimed']})",
                         f"{_pct(r['hazard_recall'])} ({h['true_positive']}/{h['actual']})",
                         share("action_correct", f["action"]),
                         share("action_executed_correct", acc["action_executed"]),
                         _pct(r["unsupported_caution_share"])])
    if not rows:
        return None
    return Table("Reasoning faithfulness (per LLM call, the chain's claims against the scene)", cols, rows,
                 "light / stop line / speed state / maneuver: share of the claims that hold on the scene (stop line "
                 "within 2 m); hazards: the agents the chain names against those the shield's footprint check finds "
                 "on the nominal or the model's own path; action: stop -> the trajectory ends standing, proceed / "
                 "start / turn / lane change -> it moves (follow, yield, slow_down not checked), against the "
                 "model's own trajectory and against the plan executed at that step; unsupported caution: calls "
                 "whose caution rests on no verified reason.")


def faithfulness_summary(run: Run) -> dict:
    """summary.json's `faithfulness`: per `SPEC|MODE`, the summed counts and their rates."""
    out = {}
    for p in run.planners:
        for m in run.modes:
            acc = faithfulness_counts(run, p, m)
            if acc is not None:
                out[f"{p}|{m}"] = {"counts": acc, "rates": faithfulness.rates(acc)}
    return out


def latency_summary(run: Run) -> dict:
    """summary.json's `latency_ms`: per `SPEC|MODE` and stage, p50 / p95 / count."""
    return {key: {st: {"p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)), "count": int(v.size)}
                  for st, v in s.items()} for key, s in latency(run)[1].items()}


def all_tables(run: Run) -> list[Table]:
    tables = [table1(run), *per_type(run)]
    for t in (ablation(run), safety(run), shield_levels(run)[0], latency(run)[0], faithfulness_table(run)):
        if t is not None:
            tables.append(t)
    return tables


def markdown_table(t: Table) -> str:
    def esc(s: str) -> str:
        return str(s).replace("|", "\\|")

    lines = [f"## {t.title}", "", "| " + " | ".join(esc(c) for c in t.columns) + " |",
             "|" + "---|" * len(t.columns)]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in t.rows]
    if t.note:
        lines += ["", t.note]
    return "\n".join(lines)


def markdown(run: Run, title: str = "Evaluation report") -> str:
    head = [f"# {title}", ""]
    r = run.info.get("run") or {}
    facts = [f"{len({row['scenario'] for row in run.rows})} scenario(s)", f"planners: {', '.join(run.planners)}",
             f"modes: {', '.join(run.modes)}"]
    if r:
        facts.append(f"{r.get('jobs', '?')} job(s), {r.get('workers', '?')} worker(s) ({r.get('executor', '?')}), "
                     f"wall {r.get('wall_s', 0.0):.0f} s")
    head += ["; ".join(facts), ""]
    skipped = [(k, v) for k, v in (run.info.get("skipped") or {}).items()]
    body = "\n\n".join(markdown_table(t) for t in all_tables(run))
    tail = ""
    if skipped:
        tail = "\n\nNot scored (no logged expert): " + "; ".join(f"{k}: {len(v)} scenario(s)" for k, v in skipped)
    return "\n".join(head) + body + tail + "\n"
