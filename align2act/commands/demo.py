"""`align2act demo`: the main job on the embedded defaults — one closed-loop simulation, metrics, a PNG, and the
report page of the run (OUT/report/index.html: its tables, and the scenario's page with the animation and the
chain of every LLM call checked against the scene).

The default scenario is an unprotected left turn at a light with oncoming traffic: the LLM names (and misses)
hazards and states the light and stop line, the shield corrects its proposals (retimes them, replaces them
while oncoming cars cross), the MPC smooths what is executed."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..atomic import write_atomic
from ._args import output_dir

DEFAULT_SCENARIO = "builtin/starting_left_turn/4"
DEFAULT_PLANNER = "align2act"  # the full pipeline: embedded LLM -> shield -> MPC


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="run the main job on the embedded defaults (no downloads)",
                              formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="scenario id or .a2a.npz path")
    p.add_argument("--planner", default=DEFAULT_PLANNER, help="planner name (see `align2act simulate --help`)")
    p.add_argument("--config", default="default",
                   help="pipeline config for align2act: a name (default, no_llm, llm_only, no_mpc) or a YAML path")
    p.add_argument("--mode", default="nonreactive", choices=["nonreactive", "reactive", "open_loop"])
    p.add_argument("--out", type=output_dir, default=Path("out/demo"))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..metrics import evaluate
    from ..render import render_simulation
    from ..scenarios.registry import get_scenario
    from ..sim.planners import get_planner
    from ..sim.simulator import simulate

    scenario = get_scenario(args.scenario)
    planner = get_planner(args.planner, scenario=scenario, config=args.config)
    history = simulate(scenario, planner, mode=args.mode, progress=True)
    metrics = evaluate(history, scenario)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"scenario": args.scenario, "planner": args.planner, "mode": args.mode,
              "planner_failures": [vars(f) for f in history.failures], **metrics.to_dict()}
    write_atomic(args.out / "metrics.json", json.dumps(result, indent=2))
    png = render_simulation(scenario, history, args.out / "simulation.png")
    chains = [f"step {i}: source {p.info.get('source', '?')}\n{p.info.get('chain', '')}\n"
              f"{p.info.get('shield_step', '')}"
              for i, p in enumerate(history.plans)
              if p is not None and p.info.get("chain") and p.info.get("llm_call")]  # each LLM call once
    if chains:  # what the LLM said, and what the shield made of it, at each replanning step
        write_atomic(args.out / "chains.txt", "\n\n".join(chains) + "\n")
        print(chains[0])
    if hasattr(planner, "stats"):
        result["pipeline_stats"] = planner.stats
        write_atomic(args.out / "metrics.json", json.dumps(result, indent=2))
    index = _report(args, scenario, history)
    score = result.get("cls", result.get("ols"))
    print(f"{args.scenario} with {args.planner} ({args.mode}): score {score} -> {args.out / 'metrics.json'}, {png}, "
          f"{index}")
    return 0


def _report(args: argparse.Namespace, scenario, history) -> Path:
    """report.md and the HTML report of this one run, from the row `evaluate` would store for it."""
    from ..evaluation.jobs import Job
    from ..evaluation.store import FORMAT, ResultStore
    from ..evaluation.worker import history_row
    from ..reporting import tables
    from ..reporting.html import write_report
    from ..reporting.traces import write_trace

    spec = f"{args.planner}:{args.config}" if args.planner == "align2act" else args.planner
    job = Job(spec, args.scenario, args.mode)
    row = history_row({"format": FORMAT, "planner": spec, "mode": args.mode, "scenario": args.scenario,
                       "type": scenario.scenario_type, "settings": {"step_time_limit_s": None}}, history, scenario,
                      keep_trace=True)
    store = ResultStore(args.out)
    write_trace(store.path(job), row.pop("trace"))
    store.write(job, row)
    run = tables.Run([row], [spec], [args.mode], {})
    write_atomic(args.out / "report.md", tables.markdown(run, title=f"Demo: {args.scenario}"))
    return write_report(args.out, run)
