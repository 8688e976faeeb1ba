"""Built-in scenario library: generation speed and the closed-loop scores of the baselines (issue 3).

Prints
- generation speed: scenarios/s per type (median over seeds, fresh generation, no cache) and the median
  over the 14 types (target >= 20/s); baseline in the same run: building one scenario's map alone;
- CLS-NR (non-reactive) over `builtin-test14` (140) and the hand-built ones for the log-replay planner
  (target 100) and the constant-velocity planner (must be clearly lower), with the scenarios under 100 and
  the metric terms that cost them. Log replay runs twice: with perfect tracking (the ego is the logged
  expert: this scores the scenario itself, so every metric term must be 1) and through nuPlan's two-stage
  controller (LQR + kinematic bicycle), where the tracker's own lag costs a little progress on turns.

    .venv/bin/python benchmarks/bench_scenarios.py [--seeds 3] [--split builtin-test14] [--workers 2] [--no-cls]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from align2act.scenarios.generator import SCENARIO_TYPES, generate  # noqa: E402

# (label, planner, controller)
PLANNERS = (("log_replay (perfect tracking)", "log_replay", "perfect"), ("log_replay", "log_replay", "two_stage"),
            ("constant_velocity", "constant_velocity", "two_stage"))


def generation_speed(seeds: int) -> dict[str, float]:
    """Scenarios per second per type: median over `seeds` fresh generations (seeds 1000.. : not cached)."""
    out = {}
    for t in SCENARIO_TYPES:
        times = []
        for seed in range(1000, 1000 + seeds):
            t0 = time.perf_counter()
            generate(t, seed)
            times.append(time.perf_counter() - t0)
        out[t] = 1.0 / statistics.median(times)
    return out


def map_only_speed(reps: int = 20) -> float:
    from align2act.scenarios.roads import MapBuilder
    t0 = time.perf_counter()
    for _ in range(reps):
        MapBuilder().add_intersection(lanes_in=2, lanes_out=2)
    return reps / (time.perf_counter() - t0)


def score(sid: str) -> tuple[str, dict]:
    from align2act.metrics import evaluate
    from align2act.scenarios.registry import get_scenario
    from align2act.sim import get_planner, simulate
    s = get_scenario(sid)
    res = {}
    for label, name, controller in PLANNERS:
        m = evaluate(simulate(s, get_planner(name), mode="nonreactive", controller=controller), s)
        res[label] = (100.0 * m.cls, {k: round(float(v), 4) for k, v in m.terms.items() if v < 1.0})
    return sid, res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--split", default="builtin-test14")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-cls", action="store_true")
    args = ap.parse_args()

    speed = generation_speed(args.seeds)
    print("generation speed (scenarios/s, median over seeds):")
    for t, v in speed.items():
        print(f"  {t:58s} {v:6.1f}")
    med = statistics.median(speed.values())
    print(f"  median over types: {med:.1f}/s (min {min(speed.values()):.1f}/s); target >= 20/s"
          f"  [baseline: a 4-way map alone {map_only_speed():.0f}/s]")
    if args.no_cls:
        return 0

    from align2act.scenarios.registry import list_scenarios
    ids = list_scenarios(args.split) + list_scenarios("handbuilt")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        results = dict(ex.map(score, ids))
    print(f"\nCLS-NR over {args.split} ({len(ids) - 3}) + handbuilt (3), {time.perf_counter() - t0:.0f} s:")
    for name, _, _ in PLANNERS:
        split = [results[i][name][0] for i in ids if not i.startswith("handbuilt/")]
        hand = [results[i][name][0] for i in ids if i.startswith("handbuilt/")]
        below = sum(v < 100.0 - 1e-9 for v in split)
        print(f"  {name:30s} {args.split}: {statistics.fmean(split):7.3f}  (min {min(split):6.2f}, "
              f"{below} under 100)   handbuilt: {statistics.fmean(hand):7.3f}")
    for label in ("log_replay (perfect tracking)", "log_replay"):
        print(f"\n{label} under 100:")
        for sid in ids:
            cls, bad = results[sid][label]
            if cls < 100.0 - 1e-9:
                print(f"  {sid:70s} {cls:7.3f}  {bad}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
