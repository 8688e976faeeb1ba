"""MPC smoother benchmark (issue 5): OSQP vs IPOPT vs fatrop at N = 16 and N = 80, side by side.

Each of the >= 60 fixed references (cruise, turn, lane change, stop, aggressive; mpc.scenarios) is solved as
a short receding-horizon sequence (the planner calls every 0.1 s): the first call is cold, the next
`--steps - 1` are warm-started from the previous solution with the reference shifted by 0.1 s and the state
advanced along the plan. Reported: median / p90 / p99 solve time (cold and warm), iterations, RMSE of the
plan to the reference poses, max hard-bound violation at the knots and on a 0.01 s rollout of the returned
inputs, plans with soft violations > 0.05, fallbacks and comfort failures (feasible families only).
Times: wall clock (`solve_time_s`, what a caller waits, preemption included) and the calling thread's CPU
time (`cpu_*`, what the code costs; it separates a slow solve from a loaded machine). The load average is
printed with each table, since the dev machine's 2 cores are shared.

Baselines in the same run: the reference preparation alone, and with `--baseline` the OSQP smoother as
first committed (commit BASELINE_COMMIT, read from git into a temporary package, column `osqp@base`).

    .venv/bin/python benchmarks/bench_mpc.py            # ~1 min on the 2-core dev machine
    .venv/bin/python benchmarks/bench_mpc.py --backends osqp --baseline --steps 10
"""
from __future__ import annotations

import argparse
import atexit
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mpc  # noqa: E402
from mpc import InitialState, MPCConfig, Reference, comfort_check, rollout  # noqa: E402
from mpc.reference import prepare  # noqa: E402
from mpc.scenarios import benchmark_set  # noqa: E402

HARD = ("a_min", "a_max", "jerk", "delta", "delta_rate", "v_min")
BASELINE_COMMIT = "148e09e"  # the mpc package as first committed (issue 5)
ROOT = Path(__file__).resolve().parents[1]


def load_baseline(commit: str = BASELINE_COMMIT):
    """The `mpc` package at `commit`, imported as `mpc_baseline` from a temporary copy (read-only git use)."""
    names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", f"{commit}:mpc"], check=True,
                           capture_output=True, text=True).stdout.split()
    tmp = Path(tempfile.mkdtemp(prefix="mpc_baseline_"))
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    pkg = tmp / "mpc_baseline"
    pkg.mkdir()
    for n in names:
        if n.endswith(".py"):
            src = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:mpc/{n}"], check=True,
                                 capture_output=True, text=True).stdout
            (pkg / n).write_text(src)
    sys.path.insert(0, str(tmp))
    return importlib.import_module("mpc_baseline")


def fine_violation(res, init: InitialState, cfg) -> float:
    """Max hard-bound excess on a 0.01 s rollout of the returned inputs from the given initial state."""
    sub = max(1, int(round(cfg.dt / 0.01)))
    f = rollout(init, res.inputs, cfg.dt, cfg.vehicle, substeps=sub)
    if not np.all(np.isfinite(f)):
        return float("inf")
    ex = [cfg.v_min - f[:, 3].min(), cfg.a_min - f[:, 4].min(), f[:, 4].max() - cfg.a_max,
          np.abs(f[:, 5]).max() - cfg.delta_max, np.abs(res.inputs[:, 0]).max() - cfg.jerk_max,
          np.abs(res.inputs[:, 1]).max() - cfg.delta_rate_max]
    return max(0.0, float(max(ex)))


def sanitized(init: InitialState, cfg) -> InitialState:
    """The initial state the smoother actually starts from (it clips an out-of-bounds one)."""
    from mpc.reference import sanitize_initial
    return InitialState(*sanitize_initial(init, cfg, []).tolist())


def shifted(ref: Reference, dt: float) -> Reference:
    t = ref.times - dt
    keep = t > 1e-6
    return Reference(t[keep], ref.poses[keep], None if ref.speeds is None else ref.speeds[keep], ref.stop_s)


def advance(res, dt_call: float) -> InitialState:
    return InitialState(*[float(np.interp(dt_call, res.times, res.states[:, i])) for i in range(6)])


def rmse(res, ref: Reference) -> float:
    t = np.asarray(ref.times, float); p = np.asarray(ref.poses, float)
    ok = np.all(np.isfinite(p), axis=1) & (t <= res.times[-1])
    if not np.any(ok):
        return float("nan")
    x = np.interp(t[ok], res.times, res.states[:, 0]); y = np.interp(t[ok], res.times, res.states[:, 1])
    return float(np.sqrt(np.mean((x - p[ok, 0]) ** 2 + (y - p[ok, 1]) ** 2)))


def run(backend: str, n: int, cases, steps: int, call_dt: float = 0.1, pkg=mpc, **overrides) -> dict:
    cfg = MPCConfig(dt=8.0 / n, backend=backend, call_period_s=call_dt, **overrides)
    sm = pkg.make_smoother(pkg.MPCConfig(dt=8.0 / n, backend=backend, call_period_s=call_dt, **overrides))
    cold_t, warm_t, cold_it, warm_it, err, err_feas = [], [], [], [], [], []
    cold_c, warm_c = [], []
    hard, fine, fine_n, soft_n, fb, uncomfortable, sqp2 = 0.0, 0.0, 0, 0, 0, 0, 0
    for name, ref, init in cases:
        sm.reset()
        st, r = init, ref
        for k in range(steps):
            c0 = time.thread_time()
            res = sm.solve(pkg.Reference(r.times, r.poses, r.speeds, r.stop_s), pkg.InitialState(**vars(st)))
            (cold_c if k == 0 else warm_c).append(time.thread_time() - c0)
            (cold_t if k == 0 else warm_t).append(res.solve_time_s)
            (cold_it if k == 0 else warm_it).append(res.iterations)
            if not res.fallback:  # a fallback is the reference resampled, flagged, with no bound promise
                fv = fine_violation(res, sanitized(st, cfg), cfg)
                fine = max(fine, fv)
                fine_n += fv > 1e-6
            sqp2 += res.sqp_passes > 1
            if k == 0:
                e = rmse(res, r)
                err.append(e)
                feasible = not name.startswith("aggressive")
                if feasible:
                    err_feas.append(e)
                    uncomfortable += not comfort_check(res.times, res.states, cfg.vehicle)["comfortable"]
            hard = max(hard, max(res.violations.get(h, 0.0) for h in HARD))
            soft_n += any(v > 0.05 for kk, v in res.violations.items() if kk not in HARD)
            fb += res.fallback
            st, r = advance(res, call_dt), shifted(r, call_dt)
    q = lambda a, p: 1e3 * float(np.percentile(a, p)) if len(a) else float("nan")
    return {"cold_med": q(cold_t, 50), "cold_p90": q(cold_t, 90), "cold_p99": q(cold_t, 99),
            "warm_med": q(warm_t, 50), "warm_p90": q(warm_t, 90), "warm_p99": q(warm_t, 99),
            "cpu_cold_med": q(cold_c, 50), "cpu_cold_p99": q(cold_c, 99),
            "cpu_warm_med": q(warm_c, 50), "cpu_warm_p99": q(warm_c, 99),
            "it_cold": float(np.median(cold_it)), "it_warm": float(np.median(warm_it)) if warm_it else float("nan"),
            "rmse_feas": float(np.nanmedian(err_feas)), "rmse_all_p90": float(np.nanpercentile(err, 90)),
            "hard_viol": hard, "fine_viol": fine, "fine_viol_n": fine_n, "soft_plans": soft_n, "fallbacks": fb,
            "uncomfortable": uncomfortable,
            "sqp2": sqp2, "solves": len(cold_t) + len(warm_t)}


def baseline(n: int, cases, reps: int = 3) -> float:
    cfg = MPCConfig(dt=8.0 / n)
    ts = []
    for _ in range(reps):
        for _, ref, init in cases:
            t0 = time.perf_counter(); prepare(ref, init, cfg); ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", default="osqp,ipopt,fatrop")
    ap.add_argument("--steps", type=int, default=4, help="calls per reference (1 cold + steps-1 warm)")
    ap.add_argument("--n", default="16,80")
    ap.add_argument("--baseline", action="store_true",
                    help=f"also run the OSQP smoother of commit {BASELINE_COMMIT} (column osqp@base)")
    args = ap.parse_args(argv)
    cases = benchmark_set()
    base = load_baseline() if args.baseline else None
    print(f"{len(cases)} references; {args.steps} receding calls each (1 cold + {args.steps - 1} warm, 0.1 s apart)")
    rows = ["cold_med", "cold_p90", "cold_p99", "warm_med", "warm_p90", "warm_p99", "cpu_cold_med", "cpu_cold_p99",
            "cpu_warm_med", "cpu_warm_p99", "it_cold", "it_warm", "rmse_feas", "rmse_all_p90", "hard_viol",
            "fine_viol", "fine_viol_n", "soft_plans", "sqp2", "fallbacks", "uncomfortable", "solves"]
    for n in [int(x) for x in args.n.split(",")]:
        cols = {}
        load0 = os.getloadavg()[0]
        for be in args.backends.split(","):
            t0 = time.perf_counter()
            cols[be] = run(be, n, cases, args.steps)
            cols[be]["wall_s"] = time.perf_counter() - t0
            if be == "osqp" and base is not None:
                t0 = time.perf_counter()
                cols["osqp@base"] = run(be, n, cases, args.steps, pkg=base)
                cols["osqp@base"]["wall_s"] = time.perf_counter() - t0
        print(f"\nN = {n} (dt = {8.0 / n:g} s); load average {load0:.2f} -> {os.getloadavg()[0]:.2f} (2 cores); "
              f"baseline: reference preparation alone {baseline(n, cases):.3f} ms median")
        print(f"{'metric':>16} " + " ".join(f"{b:>12}" for b in cols))
        for r in rows + ["wall_s"]:
            print(f"{r:>16} " + " ".join(f"{cols[b][r]:>12.3f}" if isinstance(cols[b][r], float)
                                         else f"{cols[b][r]:>12}" for b in cols))
    print("\ntimes in ms (wall unless cpu_*: thread CPU time); rmse in m (plan vs reference poses at the reference "
          "times); hard_viol = max over all solves of any hard-bound excess at the knots (exact between knots for "
          "v); fine_viol = the same on the 0.01 s rollout of the returned inputs of every non-fallback plan "
          "(fine_viol_n: solves with an excess > 1e-6); soft_plans = solves with a soft excess > 0.05; "
          "targets (OSQP): <= 1.5 ms median / "
          "<= 5 ms p99 at N = 16, <= 4 ms median at N = 80 (warm).")


if __name__ == "__main__":
    main()
