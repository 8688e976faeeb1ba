"""Per-step cost of the non-LLM Align2Act pipeline (adapter, rule proposal, shield, MPC) in closed loop.

DESIGN §10: the whole non-LLM pipeline well under 10 ms per step on this 2-core machine. Prints medians and
p99 per stage over every planner call, next to the IDM baseline planner measured in the same run.

    python benchmarks/bench_pipeline.py [--scenarios N]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from align2act.pipeline import Align2ActPlanner
from align2act.scenarios.registry import get_scenario, list_scenarios
from align2act.sim.planners import get_planner
from align2act.sim.simulator import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=14, help="how many builtin-test14 scenarios (one per type first)")
    args = ap.parse_args()
    ids = list_scenarios("handbuilt") + list_scenarios("builtin-test14")[::10][: args.scenarios]
    stages: dict[str, list[float]] = {"adapter": [], "proposal": [], "shield": [], "mpc": [], "total": []}
    idm_ms: list[float] = []
    t0 = time.perf_counter()
    for sid in ids:
        sc = get_scenario(sid)
        h = simulate(sc, Align2ActPlanner("no_llm"), mode="nonreactive")
        for plan in h.plans:
            if plan is None:
                continue
            for k, v in plan.info["stage_s"].items():
                stages[k].append(1e3 * v)
            stages["total"].append(1e3 * plan.info["runtime_s"])
        base = simulate(sc, get_planner("idm", scenario=sc), mode="nonreactive")
        idm_ms.extend(1e3 * base.planner_runtimes_s)
    print(f"{len(ids)} scenarios, {len(stages['total'])} planner calls, {time.perf_counter() - t0:.1f} s; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'stage':<10} {'median ms':>10} {'p90 ms':>8} {'p99 ms':>8}")
    for k, v in stages.items():
        a = np.array(v)
        print(f"{k:<10} {np.median(a):>10.2f} {np.percentile(a, 90):>8.2f} {np.percentile(a, 99):>8.2f}")
    a = np.array(idm_ms)
    print(f"{'idm (ref)':<10} {np.median(a):>10.2f} {np.percentile(a, 90):>8.2f} {np.percentile(a, 99):>8.2f}")
    print(f"pipeline / IDM median ratio: {np.median(stages['total']) / np.median(a):.1f}x "
          "(target: total well under 10 ms)")


if __name__ == "__main__":
    main()
