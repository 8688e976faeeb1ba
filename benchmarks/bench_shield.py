"""Shield check timing: median / p99 of the full rule check (32 agents; 16 and 80 poses), beside a
vectorised-shapely reference for the collision part measured in the same run; the correction ladder; the rule
proposals; and the `rules` planner per simulation step beside the simulator's `idm` planner. Usage:
    .venv/bin/python benchmarks/bench_shield.py [--reps 300]"""

from __future__ import annotations

import argparse
import time

import numpy as np
import shapely

from shield import (
    AgentPredictions,
    CandidateTrajectory,
    EgoSpec,
    LaneBoundary,
    LightState,
    Map,
    RouteCenterline,
    Shield,
    TrafficLights,
    plan_with_rules,
)
from shield.check import PreparedScene, check_trajectory
from shield.geometry import box_corners, rear_axle_to_center


def scene(seed=0):
    rng = np.random.default_rng(seed)
    h = 0.1 * np.arange(1, 81)
    n = 32
    boxes = np.zeros((n, h.size, 3))
    x0 = rng.uniform(-40, 90, n)
    x0 = np.where(np.abs(x0) < 15, x0 + np.sign(x0 + 1e-9) * 15, x0)   # nobody overlapping the ego at t = 0
    boxes[:, :, 0] = x0[:, None] + rng.uniform(0, 12, n)[:, None] * h
    boxes[:, :, 1] = rng.choice([-3.5, 0.0, 3.5], n)[:, None] + rng.normal(0, 0.3, n)[:, None]
    agents = AgentPredictions(np.arange(n), np.zeros(n, int), np.tile([4.6, 1.9], (n, 1)), boxes, h)
    cl = np.stack([np.linspace(-50, 250, 301), np.zeros(301)], 1)
    bnds = [LaneBoundary(cl + [0, 1.75]), LaneBoundary(cl - [0, 1.75]), LaneBoundary(cl + [0, 5.25], False),
            LaneBoundary(cl - [0, 5.25], False)]
    lights = TrafficLights(np.array([[[70, -1.75], [70, 1.75]]]), np.full((1, 80), LightState.GREEN), h,
                           np.array([True]))
    return agents, lights, Map(RouteCenterline(cl, np.full(301, 13.4)), bnds, shapely.box(-50, -5.25, 250, 5.25))


def shapely_reference(ego, agents, times, poses):
    """Collision distances with shapely's vectorised distance over all (agent, time) pairs."""
    from shield.motion import interp_predictions
    ac, _ = interp_predictions(agents.boxes, np.ones(agents.boxes.shape[:2], bool), agents.times, times)
    ec = box_corners(rear_axle_to_center(poses, ego.rear_axle_to_center), ego.length, ego.width)
    acor = box_corners(ac, agents.sizes[:, 0, None], agents.sizes[:, 1, None])
    ep = shapely.polygons(np.broadcast_to(ec, acor.shape))
    return shapely.distance(ep, shapely.polygons(acor)).min(axis=1)


def timeit(fn, reps):
    fn()
    ts = np.empty(reps)
    for i in range(reps):
        a = time.perf_counter()
        fn()
        ts[i] = time.perf_counter() - a
    return 1e3 * np.median(ts), 1e3 * np.percentile(ts, 99)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=300)
    ap.add_argument("--no-planner", action="store_true", help="skip the planner-step timing (needs align2act)")
    args = ap.parse_args()
    agents, lights, map_ = scene()
    ego = EgoSpec(np.zeros(3), 10.0, 0.0)
    sh = Shield()
    print(f"{'case':34s} {'median ms':>10s} {'p99 ms':>8s}")
    for n, dt, target in ((16, 0.5, 0.75), (80, 0.1, 2.5)):
        t = dt * np.arange(1, n + 1)
        p = np.stack([10 * t, 0 * t, 0 * t], 1)

        def full():
            check_trajectory(PreparedScene(ego, agents, lights, map_), t, p, "follow_lane", sh.cfg)

        def collision_only():
            prep = PreparedScene(ego, agents, None, None)
            from shield.rules import collision_rule
            c = rear_axle_to_center(p, ego.rear_axle_to_center)
            ac, av = prep.agents_at(t)
            collision_rule(t, c, ego.length, ego.width, prep.agent_ids, prep.agent_sizes, ac, av)

        m, q = timeit(full, args.reps)
        print(f"full check, 32 agents, {n:2d} poses    {m:10.3f} {q:8.3f}   (target <= {target} ms median)")
        m, q = timeit(collision_only, args.reps)
        print(f"  collision rule (numpy)          {m:10.3f} {q:8.3f}")
        m, q = timeit(lambda: shapely_reference(ego, agents, t, p), args.reps)
        print(f"  collision, vectorised shapely   {m:10.3f} {q:8.3f}   (reference, same run)")
        r = sh.check_and_correct(ego, CandidateTrajectory(t, p), agents, lights, map_)
        cand = CandidateTrajectory(t, p)
        m, q = timeit(lambda: sh.check_and_correct(ego, cand, agents, lights, map_), max(20, args.reps // 10))
        print(f"  check_and_correct, full ladder  {m:10.3f} {q:8.3f}   ({len(r.interventions)} tries, "
              f"level {r.level.name.lower()})")
        red = TrafficLights(lights.stop_lines, np.full((1, 80), LightState.RED), lights.times, lights.on_route)
        r = sh.check_and_correct(ego, CandidateTrajectory(t, p), None, red, map_)
        m, q = timeit(lambda: sh.check_and_correct(ego, cand, None, red, map_), max(20, args.reps // 10))
        print(f"  check_and_correct, red light    {m:10.3f} {q:8.3f}   ({len(r.interventions)} tries, "
              f"level {r.level.name.lower()})")
    m, q = timeit(lambda: plan_with_rules(ego, map_, agents, lights, sh.cfg), max(20, args.reps // 5))
    print(f"rules proposals (15 x 8 s), 32 ag. {m:10.3f} {q:8.3f}")
    if not args.no_planner:
        planner_step(args)


def planner_step(args):
    """The `rules` planner per simulation step on a hand-built scenario (adapter included), beside the
    simulator's `idm` baseline planner on the same scenes, same run."""
    try:
        import align2act.pipeline  # noqa: F401  (registers `rules`)
        from align2act.scenarios.registry import get_scenario
        from align2act.sim.planners import get_planner
    except Exception as exc:  # the scenario library is another package: skip, say why
        print(f"(planner step skipped: {type(exc).__name__}: {exc})")
        return
    for sid in ("handbuilt/straight_lead_car", "handbuilt/red_light_intersection", "handbuilt/pedestrian_crossing"):
        try:
            sc = get_scenario(sid)
        except Exception as exc:
            print(f"(planner step on {sid} skipped: {type(exc).__name__}: {exc})")
            continue
        scenes = [sc.scene_at(sc.start_index + k) for k in range(0, sc.num_iterations - 1, 10)]
        for name in ("rules", "idm"):
            pl = get_planner(name)
            ts = []
            for sn in scenes:
                pl.plan(sn)
                for _ in range(max(3, args.reps // 50)):
                    a = time.perf_counter()
                    pl.plan(sn)
                    ts.append(time.perf_counter() - a)
            ts = 1e3 * np.asarray(ts)
            print(f"planner {name:5s} step, {sid.split('/')[1]:22s} {np.median(ts):7.3f} {np.percentile(ts, 99):8.3f}"
                  + ("   (baseline, same run)" if name == "idm" else ""))


if __name__ == "__main__":
    main()
