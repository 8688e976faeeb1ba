"""Simulator throughput: steps per second with the IDM planner, 30 reactive agents (DESIGN §7, issue 2).

Prints medians over repeats of a 150-iteration scenario (149 planner calls): steps/s, the share of the
step time spent outside the planner, and the simulator's own overhead per step; the baseline in the same
run is a trivial (constant-velocity) planner through the same loop. nuPlan's loop runs about 57 steps/s
with a trivial planner on this kind of CPU; the target is >= 5x that (>= 285 steps/s).

    .venv/bin/python benchmarks/bench_sim.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from align2act.map import Lane, MapData  # noqa: E402
from align2act.scenario import AgentTracks, LightTimeline, Scenario  # noqa: E402
from align2act.scene import Route, ego_state_array_from_poses  # noqa: E402
from align2act.sim import simulate  # noqa: E402
from align2act.sim.planners import ConstantVelocityPlanner, IDMPlanner  # noqa: E402

NUPLAN_TRIVIAL_STEPS_PER_S = 57.0
DT, START, ITERS = 0.1, 20, 150


def _lane(lane_id, y):
    x = np.linspace(-300.0, 1200.0, 301)
    c = np.column_stack([x, np.full_like(x, y)])
    return Lane(lane_id, c, c + [0, 1.75], c - [0, 1.75], speed_limit=15.0)


def scenario_with_agents(n_agents: int = 30) -> Scenario:
    """Three parallel lanes; the ego in the middle one; `n_agents` vehicles ahead and behind in all three."""
    t = START + ITERS + 90
    k = DT * np.arange(t)
    ego_x = 8.0 * k - 8.0 * START * DT
    ego = ego_state_array_from_poses(np.column_stack([ego_x, np.zeros(t), np.zeros(t)]), DT)
    rng = np.random.default_rng(0)
    states = np.zeros((t, n_agents, 5))
    lanes_y = (-3.5, 0.0, 3.5)
    for j in range(n_agents):
        y = lanes_y[j % 3]
        x0 = -60.0 + 14.0 * (j // 3) + (20.0 if y == 0.0 else 0.0)
        v = rng.uniform(5.0, 11.0)
        states[:, j] = np.column_stack([x0 + v * (k - START * DT), np.full(t, y), np.zeros(t), np.full(t, v),
                                        np.zeros(t)])
    tracks = AgentTracks(np.arange(1, n_agents + 1), ["vehicle"] * n_agents, np.tile([4.6, 1.9], (n_agents, 1)),
                         states, np.ones((t, n_agents), bool))
    map_ = MapData({1: _lane(1, -3.5), 2: _lane(2, 0.0), 3: _lane(3, 3.5)})
    route = Route((2,), map_.lanes[2].centerline)
    return Scenario("bench", "bench", map_, DT * np.arange(t), ego, tracks,
                    LightTimeline(np.zeros(0, np.int64), np.zeros((t, 0), np.int64)), route, START, ITERS)


def run(planner_factory, sc, mode, repeats):
    rates, outside, overhead_ms = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        h = simulate(sc, planner_factory(), mode=mode)
        wall = time.perf_counter() - t0
        steps = len(h.planner_runtimes_s)
        planner = float(h.planner_runtimes_s.sum())
        rates.append(steps / wall)
        outside.append((wall - planner) / wall)
        overhead_ms.append((wall - planner) / steps * 1e3)
        assert not h.failures, h.failures[:3]
    return np.median(rates), np.median(outside), np.median(overhead_ms), np.percentile(overhead_ms, 99)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--agents", type=int, default=30)
    args = ap.parse_args()
    sc = scenario_with_agents(args.agents)
    print(f"scenario: {ITERS} iterations, {args.agents} vehicles, repeats={args.repeats} (medians)")
    print(f"{'case':44s} {'steps/s':>8s} {'outside planner':>16s} {'sim overhead ms/step':>21s}")
    results = {}
    for label, factory, mode in [("baseline: trivial planner, non-reactive", ConstantVelocityPlanner, "nonreactive"),
                                 ("trivial planner, reactive (IDM agents)", ConstantVelocityPlanner, "reactive"),
                                 ("IDM planner, non-reactive", IDMPlanner, "nonreactive"),
                                 ("IDM planner, reactive (IDM agents)", IDMPlanner, "reactive")]:
        rate, share, ovh, ovh99 = run(factory, sc, mode, args.repeats)
        results[label] = rate
        print(f"{label:44s} {rate:8.0f} {100 * share:15.1f}% {ovh:14.2f} (p99 {ovh99:.2f})")
    target = 5 * NUPLAN_TRIVIAL_STEPS_PER_S
    key = "IDM planner, reactive (IDM agents)"
    print(f"nuPlan trivial-planner loop ~{NUPLAN_TRIVIAL_STEPS_PER_S:.0f} steps/s; target >= {target:.0f} steps/s; "
          f"{key}: {results[key]:.0f} steps/s = {results[key] / NUPLAN_TRIVIAL_STEPS_PER_S:.1f}x nuPlan "
          f"({'meets' if results[key] >= target else 'MISSES'} the target)")


if __name__ == "__main__":
    main()
