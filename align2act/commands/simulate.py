"""`align2act simulate`: run one planner through one scenario and write its metrics (and a picture)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from ..atomic import write_atomic
from ._args import output_dir, positive_int

MODES = ("nonreactive", "reactive", "open_loop")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="closed-loop (or open-loop) simulation of one scenario with one planner",
        description="Simulate a scenario with nuPlan's semantics and write DIR/metrics.json "
                    "(and DIR/simulation.png with --render).")
    p.add_argument("--scenario", required=True, metavar="ID_OR_PATH",
                   help="a scenario id (see `align2act scenarios list`) or a path to a .a2a.npz file")
    p.add_argument("--planner", default="idm", metavar="NAME[:CONFIG]",
                   help="planner as in `evaluate --planners`: log_replay, constant_velocity, idm, rules, "
                        "align2act, align2act:no_llm (CONFIG: a named config or a YAML path), or one another "
                        "package registers")
    p.add_argument("--mode", choices=MODES, default="nonreactive")
    p.add_argument("--controller", choices=("two_stage", "perfect"), default="two_stage")
    p.add_argument("--out", required=True, type=output_dir, metavar="DIR")
    p.add_argument("--render", action="store_true", help="also write a PNG of the run")
    p.add_argument("--max-agents", type=positive_int, default=32)
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    add_step_time_limit(p)
    p.set_defaults(func=run)


def positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def add_step_time_limit(p) -> None:
    p.add_argument("--step-time-limit", type=positive_seconds, default=None, metavar="SECONDS",
                   help="a planner step that takes longer is recorded as a failure (the ego keeps its last plan) "
                        "and the run goes on; nuPlan's challenge allowed 1 s. Default: no limit, so that "
                        "scores do not depend on the machine's speed or load")


def load_scenario_arg(id_or_path: str):
    """A Scenario from the scenario registry, or from a `.a2a.npz` path when the registry is absent."""
    try:
        from ..scenarios.registry import get_scenario
    except ImportError:
        get_scenario = None
    if get_scenario is not None:
        return get_scenario(id_or_path)
    path = Path(id_or_path)
    if not path.exists():
        raise FileNotFoundError(f"--scenario: no such file {id_or_path!r} (and no scenario registry to look "
                                "up ids)")
    from ..scenario_io import load_scenario
    return load_scenario(path)


def runtime_stats(runtimes: np.ndarray) -> dict:
    """Summary of per-step planner runtimes (seconds)."""
    r = np.asarray(runtimes, dtype=np.float64)
    if r.size == 0:
        return {"count": 0}
    return {"count": int(r.size), "mean_s": float(r.mean()), "median_s": float(np.median(r)),
            "p95_s": float(np.percentile(r, 95)), "p99_s": float(np.percentile(r, 99)), "max_s": float(r.max()),
            "total_s": float(r.sum())}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def metrics_report(scenario, history, controller: str) -> dict:
    """Everything metrics.json holds: run facts, planner failures and runtimes, and the metric terms."""
    report = {
        "scenario": scenario.token, "scenario_type": scenario.scenario_type, "planner": history.planner_name,
        "mode": history.mode, "controller": "log_playback" if history.mode == "open_loop" else controller,
        "num_iterations": int(history.num_iterations), "planner_calls": int(len(history.planner_runtimes_s)),
        "planner_failures": len(history.failures),
        "failures": [{"iteration": f.iteration, "reason": f.reason, "kind": f.kind} for f in history.failures],
        "step_timeouts": sum(f.kind == "timeout" for f in history.failures),
        "planner_runtime": runtime_stats(history.planner_runtimes_s),
        "planner_stats": dict(history.planner_stats),
        "planner_runtimes_s": history.planner_runtimes_s.tolist(),
    }
    try:
        from ..metrics import evaluate
    except ImportError as exc:
        report["metrics"] = None
        report["metrics_error"] = f"align2act.metrics.evaluate unavailable: {exc}"
        return report
    result = evaluate(history, scenario)
    report["metrics"] = result.to_dict() if hasattr(result, "to_dict") else result
    return report


def run(args: argparse.Namespace) -> int:
    from ..evaluation.worker import make_planner, needs_expert
    from ..sim import simulate

    scenario = load_scenario_arg(args.scenario)
    reason = needs_expert(args.planner, args.mode, scenario)
    if reason:
        raise ValueError(f"--planner {args.planner} --mode {args.mode}: {reason}; this score is undefined here")
    planner = make_planner(args.planner, scenario)
    history = simulate(scenario, planner, mode=args.mode, controller=args.controller, max_agents=args.max_agents,
                       progress=args.progress, step_time_limit_s=args.step_time_limit)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    report = metrics_report(scenario, history, args.controller)
    if args.render:
        try:
            from ..render import render_simulation
        except ImportError as exc:
            report["render_error"] = f"align2act.render unavailable: {exc}"
        else:
            png = render_simulation(scenario, history, out / "simulation.png")
            report["render"] = str(png)
    path = out / "metrics.json"
    write_atomic(path, json.dumps(_jsonable(report), indent=2) + "\n")
    m = report.get("metrics") or {}
    score = next((f"{k}={m[k]:.3f}" for k in ("cls", "ols", "score") if isinstance(m.get(k), (int, float))), "")
    print(f"{scenario.token} [{history.mode}] planner={history.planner_name} failures={len(history.failures)} "
          f"{score} -> {path}")
    return 0
