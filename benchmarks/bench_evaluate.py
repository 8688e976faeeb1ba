"""Evaluation throughput: scenarios per minute with 1 and 2 workers (and Ray with 2 where installed), on the
non-LLM planners, in the same run (issue 14: 2 workers at >= 1.8x of 1 worker).

The same jobs (every planner on every scenario) run on each executor. Two rates per executor: `steady`
counts from the moment every worker is ready (each has run one warm-up job: its imports and scenario
caches done), which is what a long evaluation sees; `cold` includes starting the workers. Results are
checked to be identical across executors.

    .venv/bin/python benchmarks/bench_evaluate.py [--scenarios 8] [--planners constant_velocity idm rules]
    .venv/bin/python benchmarks/bench_evaluate.py --scenarios 6 --planners align2act:llm_only   # the LLM's
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from align2act.evaluation.executors import make_executor  # noqa: E402
from align2act.evaluation.jobs import Job, build_jobs  # noqa: E402
from align2act.scenarios.registry import list_scenarios  # noqa: E402

VOLATILE = ("wall_s", "planner_runtime", "pid")


def _measure(kind: str, workers: int, warmup: list[Job], jobs: list[Job], scenarios: int) -> tuple[dict, list]:
    settings = {"step_time_limit_s": None}
    t0 = time.perf_counter()
    with make_executor(kind, settings, workers) as ex:
        for _ in ex.results(warmup):
            pass
        t1 = time.perf_counter()
        rows = {job: row for job, row in ex.results(jobs)}
        t2 = time.perf_counter()
    steady, cold = t2 - t1, t2 - t0
    rates = {"steady_s": steady, "cold_s": cold, "steady_scn_per_min": 60.0 * scenarios / steady,
             "cold_scn_per_min": 60.0 * scenarios / cold}
    return rates, [{k: v for k, v in rows[j].items() if k not in VOLATILE} for j in jobs]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", type=int, default=8, help="builtin-test14 scenarios (every k-th, all types)")
    ap.add_argument("--planners", nargs="+", default=["constant_velocity", "idm", "rules"])
    ap.add_argument("--mode", default="nonreactive")
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()

    ids = list_scenarios("builtin-test14")
    step = len(ids) / args.scenarios
    chosen = [ids[int(i * step)] for i in range(args.scenarios)]
    jobs = build_jobs(args.planners, chosen, [args.mode])
    # two warm-up jobs per worker, on other scenarios (not timed): each worker has started and imported
    spare = [s for s in ids if s not in chosen]
    warmup = [Job(args.planners[-1], spare[i], args.mode) for i in range(4)]
    print(f"{len(jobs)} jobs: {len(chosen)} scenarios x {', '.join(args.planners)} [{args.mode}]; "
          f"load before: {os.getloadavg()[0]:.2f}, CPUs {os.cpu_count()}")

    runs = [("process", 1), ("process", 2)]
    if not args.no_ray:
        try:
            import ray  # noqa: F401
            runs.append(("ray", 2))
        except ImportError:
            print("ray not installed: its row is left out (pip install 'align2act[ray]')")
    results, reference = {}, None
    for kind, workers in runs:
        rates, rows = _measure(kind, workers, warmup[:2 * workers], jobs, len(chosen))
        results[kind, workers] = rates
        if reference is None:
            reference = rows
        same = rows == reference
        print(f"{kind:8s} workers={workers}: steady {rates['steady_scn_per_min']:6.2f} scenarios/min "
              f"({rates['steady_s']:.1f} s), cold {rates['cold_scn_per_min']:6.2f} scenarios/min "
              f"({rates['cold_s']:.1f} s incl. start-up); results identical to workers=1: {same}")
        if not same:
            return 1
    base = results["process", 1]
    for (kind, workers), r in results.items():
        if (kind, workers) != ("process", 1):
            steady = r["steady_scn_per_min"] / base["steady_scn_per_min"]
            cold = r["cold_scn_per_min"] / base["cold_scn_per_min"]
            print(f"ratio {kind} x{workers} / process x1: steady {steady:.2f}x, cold {cold:.2f}x "
                  "(target steady >= 1.8x)")
    print(f"load after: {os.getloadavg()[0]:.2f} (other work on the machine lowers every ratio)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
