"""`align2act evaluate`: several planners over a scenario split, nuPlan-style scores, a table and a plot.

A planner is given as NAME or NAME:CONFIG, e.g. `rules`, `idm`, `align2act:no_llm`, `align2act:default`
(CONFIG is a named pipeline config, align2act/configs/pipeline/NAME.yaml, or a YAML path).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..atomic import atomic_output, write_atomic
from ._args import output_dir, positive_int
from .simulate import add_step_time_limit

MODES = ("nonreactive", "reactive", "open_loop")


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="score planners over a scenario split (CLS-NR, CLS-R, OLS)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--split", default="builtin-test14", help="scenario split (see `align2act scenarios list`)")
    p.add_argument("--scenarios", nargs="*", default=None, metavar="ID", help="explicit scenario ids instead")
    p.add_argument("--limit", type=positive_int, default=None,
                   help="at most this many scenarios (every k-th, all types)")
    p.add_argument("--planners", nargs="+", default=["log_replay", "constant_velocity", "idm", "rules"])
    p.add_argument("--modes", nargs="+", choices=MODES, default=["nonreactive"])
    p.add_argument("--out", type=output_dir, required=True, metavar="DIR")
    add_step_time_limit(p)
    p.set_defaults(func=run)


def _select(ids: list[str], limit: int | None) -> list[str]:
    if limit is None or limit >= len(ids):
        return ids
    step = len(ids) / limit  # evenly spaced: every scenario type keeps its share
    return [ids[int(i * step)] for i in range(limit)]


def needs_expert(spec: str, mode: str, scenario) -> str | None:
    """Why `spec` in `mode` cannot be scored on `scenario` (log replay and OLS need a logged expert), else None."""
    from ..sim.planners import LogReplayPlanner

    reason = LogReplayPlanner.unavailable(scenario)
    if reason and (mode == "open_loop" or spec.partition(":")[0] == "log_replay"):
        return reason
    return None


def make_planner(spec: str, scenario):
    from ..sim.planners import get_planner

    name, _, config = spec.partition(":")
    kwargs = {"scenario": scenario}
    if config:
        kwargs["config"] = config
    return get_planner(name, **kwargs)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..metrics import aggregate, evaluate
    from ..scenarios.registry import get_scenario, list_scenarios
    from ..sim.simulator import simulate

    ids = args.scenarios or _select(list_scenarios(args.split), args.limit)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, summary, skipped = [], {}, {}
    for spec in args.planners:
        for mode in args.modes:
            results, stats, timeouts = [], {}, 0
            for sid in tqdm(ids, desc=f"{spec} [{mode}]", unit="scn"):
                sc = get_scenario(sid)
                reason = needs_expert(spec, mode, sc)
                if reason:  # not a planner failure: the score is undefined here
                    skipped.setdefault(f"{spec}|{mode}", []).append(sid)
                    rows.append({"planner": spec, "mode": mode, "scenario": sid, "type": sc.scenario_type,
                                 "skipped": reason})
                    continue
                history = simulate(sc, make_planner(spec, sc), mode=mode,
                                   step_time_limit_s=getattr(args, "step_time_limit", None))
                m = evaluate(history, sc)
                results.append(m)
                n_late = sum(f.kind == "timeout" for f in history.failures)
                timeouts += n_late
                rows.append({"planner": spec, "mode": mode, "scenario": sid, "type": sc.scenario_type,
                             "score": m.score, "failures": len(history.failures), "step_timeouts": n_late,
                             "terms": m.terms, "planner_stats": history.planner_stats})
                for k, v in history.planner_stats.items():
                    stats[k] = stats.get(k, 0) + v
            summary[f"{spec}|{mode}"] = {**aggregate(results), "planner_stats": stats, "step_timeouts": timeouts}
    for key, sids in skipped.items():  # said once per planner and mode, not per step
        spec, mode = key.split("|")
        what = "log replay" if mode != "open_loop" else f"{spec} open-loop (OLS)"
        print(f"note: {what} skipped on {len(sids)} scenario(s) without a logged expert: {', '.join(sids)}",
              file=sys.stderr)
    write_atomic(args.out / "results.json", json.dumps(_clean({"scenarios": ids, "summary": summary, "rows": rows,
                                                               "skipped": skipped}), indent=2))
    table = format_table(summary)
    write_atomic(args.out / "summary.md", table + "\n")
    print(table)
    _plot(summary, args.out / "scores.png")
    print(f"wrote {args.out / 'results.json'}, {args.out / 'summary.md'}, {args.out / 'scores.png'}")
    return 0


def _clean(x):
    """JSON-ready: numpy scalars to Python, NaN and inf to null (strict JSON has neither)."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item"):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _fallbacks(stats: dict | None) -> str:
    """The planner's internal fallbacks (planning.FALLBACK_COUNTERS) that happened, e.g. `emergency_stops 3`;
    `0` when none did, `-` for a planner that counts none."""
    from ..planning import FALLBACK_COUNTERS

    counted = {k: v for k, v in (stats or {}).items() if k in FALLBACK_COUNTERS}
    if not counted:
        return "-"
    return ", ".join(f"{k} {v}" for k, v in counted.items() if v) or "0"


def format_table(summary: dict) -> str:
    lines = ["| planner | mode | score | scenarios | planner failures | internal fallbacks |",
             "|---|---|---|---|---|---|"]
    for key, agg in summary.items():
        spec, mode = key.split("|")
        m = agg["modes"].get(mode)
        if m is None:  # every scenario skipped (no logged expert)
            lines.append(f"| {spec} | {mode} | n/a | 0 | 0 |")
            continue
        lines.append(f"| {spec} | {mode} | {m['score']:.2f} ({m['score_name']}) | {m['num_scenarios']} | "
                     f"{m['planner_failures']} | {_fallbacks(agg.get('planner_stats'))} |")
    return "\n".join(lines)


def _plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [k for k in summary if k.split("|")[1] in summary[k]["modes"]]
    scores = [summary[k]["modes"][k.split("|")[1]]["score"] for k in labels]
    fig, ax = plt.subplots(figsize=(max(4, 1.4 * len(labels)), 3.2))
    ax.bar(range(len(labels)), scores, color="#4c72b0")
    ax.set_xticks(range(len(labels)), [k.replace("|", "\n") for k in labels], fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_ylabel("score (x100)")
    for i, s in enumerate(scores):
        ax.text(i, s + 1, f"{s:.1f}", ha="center", fontsize=8)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
