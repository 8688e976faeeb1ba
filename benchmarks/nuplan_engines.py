"""The same planner under both engines: nuplan-devkit's simulation loop against ours, per scenario, in both modes.

For each planner spec, mode and scenario of a split, the scenario runs in nuPlan's own loop
(`align2act.nuplan.simulation.simulate_in_nuplan`: its Simulation, LQR tracker and bicycle, its observations,
in reactive mode its IDM agents) and in ours (`align2act.sim.simulator.simulate`), with the same planner:

- our planners (`rules`, `align2act:<config>`): nuPlan's side runs them through the planner adapter
  (`align2act.nuplan.Align2ActRulesPlanner` / `Align2ActPlanner`), ours directly;
- nuPlan's planners (`nuplan:<config>`, e.g. `nuplan:idm_planner`, `nuplan:log_future_planner`): nuPlan's side
  runs the planner itself, ours through `align2act.nuplan.foreign.NuplanPlanner`.

Per run: the ego difference over the N - 1 states nuPlan simulates (`nuplan_fidelity.state_diff`), our CLS on our
states and on nuPlan's (`nuplan_fidelity.score_as_nuplan`; our metric code equals nuPlan's on its own states,
docs/nuplan.md), and what failed on either side (a planner that raises: nuPlan's loop stops, ours records the
step and goes on). run_simulation adds nuPlan's metric engine and workers to this loop: `nuplan_fidelity.py`
compares its output files.

    PYTHONPATH=. python benchmarks/nuplan_engines.py --planners nuplan:idm_planner rules \\
        --modes nonreactive reactive --split builtin-test14 --workers 2 --out /work/fidelity/engines

Writes `rows.jsonl` and `summary.txt` to --out (rows already there are kept: a stopped run resumes).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from nuplan_fidelity import STATE_TOL_M, score_as_nuplan, state_diff  # noqa: E402

CLS_TOL = 1e-2


def nuplan_side_planner(spec: str, scenario):
    """The nuPlan AbstractPlanner that runs `spec` in nuPlan's loop."""
    name, _, config = spec.partition(":")
    if name == "rules":
        from align2act.nuplan import Align2ActRulesPlanner

        return Align2ActRulesPlanner(config or None)
    if name == "align2act":
        from align2act.nuplan import Align2ActPlanner

        return Align2ActPlanner(config or "default")
    if name == "nuplan":
        from align2act.nuplan.foreign import NuplanPlanner

        return NuplanPlanner(config or "idm_planner", scenario).planner
    raise ValueError(f"planner spec {spec!r}: expected rules, align2act:<config> or nuplan:<config>")


def run_one(job: tuple[str, str, str]) -> dict:
    spec, mode, sid = job
    from align2act.evaluation.worker import make_planner
    from align2act.metrics import evaluate
    from align2act.nuplan.simulation import simulate_in_nuplan
    from align2act.scenarios.registry import get_scenario
    from align2act.sim.simulator import simulate

    scenario = get_scenario(sid)
    row = {"planner": spec, "mode": mode, "scenario": sid, "type": scenario.scenario_type}
    t0 = time.perf_counter()
    history = simulate(scenario, make_planner(spec, scenario), mode=mode)
    row["ours_s"] = time.perf_counter() - t0
    row["failures_ours"] = len(history.failures)
    row["failure_ours"] = history.failures[0].reason if history.failures else None
    t0 = time.perf_counter()
    try:
        theirs, _ = simulate_in_nuplan(scenario, nuplan_side_planner(spec, scenario), mode)
        row["failure_nuplan"] = None
    except Exception as exc:  # noqa: BLE001 - nuPlan's loop stops at a planner that raises: recorded
        theirs, row["failure_nuplan"] = None, f"{type(exc).__name__}: {exc}"
    row["nuplan_s"] = time.perf_counter() - t0
    ours = evaluate(history, scenario)
    row["cls_ours"] = float(ours.cls)
    if theirs is not None:
        row.update(state_diff(history.ego_states, theirs))
        row["cls_on_nuplan_states"] = float(score_as_nuplan(history, theirs, scenario).cls)
    return row


def _key(row: dict) -> tuple[str, str, str]:
    return row["planner"], row["mode"], row["scenario"]


def outcome(row: dict) -> str:
    """ran (both loops ran it), refused (both stopped on the planner) or odd (one side only failed)."""
    nuplan_failed, ours_failed = row["failure_nuplan"] is not None, bool(row["failures_ours"])
    return "odd" if nuplan_failed != ours_failed else ("refused" if nuplan_failed else "ran")


def summarize(rows: list[dict]) -> str:
    lines = [f"{'planner':28s} {'mode':12s} {'n':>4s} {'both ran':>8s} {'both refused':>12s} {'one refused':>11s} "
             f"{'<= 1 cm':>7s} {'max xy m':>9s} {'median':>9s} {'CLS ours':>8s} {'on nuPlan':>9s} "
             f"{'max dCLS':>8s}"]
    for spec, mode in sorted({(r["planner"], r["mode"]) for r in rows}):
        groups: dict[str, list[dict]] = {"ran": [], "refused": [], "odd": []}
        for r in rows:
            if (r["planner"], r["mode"]) == (spec, mode):
                groups[outcome(r)].append(r)
        ran, refused, odd = groups["ran"], groups["refused"], groups["odd"]
        xy = np.array([r["max_xy_m"] for r in ran])
        cls_o = np.array([r["cls_ours"] for r in ran])
        cls_n = np.array([r["cls_on_nuplan_states"] for r in ran])
        stats = (f"{xy.max():9.2e} {np.median(xy):9.2e} {cls_o.mean():8.4f} {cls_n.mean():9.4f} "
                 f"{np.abs(cls_o - cls_n).max():8.2e}") if ran else f"{'-':>9s} {'-':>9s} {'-':>8s} {'-':>9s} {'-':>8s}"
        lines.append(f"{spec:28s} {mode:12s} {len(ran) + len(refused) + len(odd):4d} {len(ran):8d} {len(refused):12d} "
                     f"{len(odd):11d} {int((xy <= STATE_TOL_M).sum()):7d} {stats}")
        for why, n in Counter(r["failure_nuplan"] for r in refused).most_common():
            lines.append(f"    both refused ({n}): nuPlan's loop raised {why}")
        for r in ran:
            if r["max_xy_m"] > STATE_TOL_M or abs(r["cls_ours"] - r["cls_on_nuplan_states"]) > CLS_TOL:
                lines.append(f"    {r['scenario']}: max xy {r['max_xy_m']:.3e} m (first > 1 cm at "
                             f"{r['first_above_1cm']}), CLS {r['cls_ours']:.4f} / {r['cls_on_nuplan_states']:.4f}")
        for r in odd:
            lines.append(f"    {r['scenario']}: only one side failed (nuPlan: {r['failure_nuplan']}; ours: "
                         f"{r['failures_ours']} failed steps, {r['failure_ours']})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planners", nargs="+", required=True)
    ap.add_argument("--modes", nargs="+", default=["nonreactive"], choices=["nonreactive", "reactive"])
    ap.add_argument("--split", default="builtin-test14")
    ap.add_argument("--limit", type=int, default=None, help="every k-th scenario, at most this many")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    from tqdm import tqdm

    from align2act.scenarios.registry import list_scenarios

    ids = list_scenarios(args.split)
    if args.limit:
        ids = ids[::max(1, len(ids) // args.limit)][:args.limit]
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "rows.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    done = {_key(r) for r in rows}
    jobs = [(p, m, s) for p in args.planners for m in args.modes for s in ids if (p, m, s) not in done]
    with path.open("a") as fh:
        def keep(row):
            rows.append(row)
            fh.write(json.dumps(row) + "\n")
            fh.flush()

        if args.workers > 1:
            with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
                for row in tqdm(pool.imap_unordered(run_one, jobs), total=len(jobs), desc="engines"):
                    keep(row)
        else:
            for job in tqdm(jobs, desc="engines"):
                keep(run_one(job))
    wanted = {(p, m, s) for p in args.planners for m in args.modes for s in ids}
    text = summarize([r for r in rows if _key(r) in wanted])
    (args.out / "summary.txt").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
