"""Per-step cost of the non-LLM Align2Act pipeline (adapter, rule proposal, shield, MPC, selection) in closed
loop, beside the same measurement of a baseline commit in the same run.

Target (issue 10): rule proposals + shield + MPC (N = 16) at most 3 ms median per step on builtin-test14;
issue 11: the whole non-LLM step (with the selection) at most 5 ms. Compare the `+ select` rows across trees:
where the step's two rule plans are rolled out is an implementation detail (since the shared rollout, both
are in `proposal`; before, the second was in `select`).
The baseline (`--baseline-ref`, default d58e371) is checked out into a temporary
`git worktree` and measured by this same script in a subprocess whose imports resolve to that tree; the
current tree is measured the same way. Rounds alternate baseline / current so that a change in the machine's
load hits both; `--interleave` alternates them scenario by scenario instead (two persistent workers, the order
swapped at each scenario), which a drift of the machine's speed over the minutes a split takes cannot bias.
Wall time per stage (the planner's own `stage_s`) and the CPU time of each planner call (less sensitive to
other processes on a shared machine) are printed, with medians, p90 and their ratios.

    python benchmarks/bench_pipeline.py [--scenarios N | --split builtin-test14] [--rounds R]
                                        [--baseline-ref REF | --no-baseline] [--interleave]
    python benchmarks/bench_pipeline.py --config default   # with the LLM: the amortised step

With `--config` naming a pipeline with the LLM (default: `no_llm`), the rows also give the amortised step:
the planner's whole time per step (LLM calls included, one every `replan_every` steps) averaged over each
scenario. Target (issue 12): at most 50 ms with the LLM replanning every second.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("adapter", "proposal", "shield", "mpc", "select")
DEFAULT_BASELINE = "d58e371"  # the pipeline before the per-step sharing of rollouts, scores and scene


def _ids(n_scenarios: int, split: str | None) -> list[str]:
    from align2act.scenarios.registry import list_scenarios

    if split:
        return list_scenarios(split)
    return list_scenarios("handbuilt") + list_scenarios("builtin-test14")[::10][:n_scenarios]


def _run_scenario(sid: str, config: str) -> dict[str, list[float]]:
    """One closed-loop run of `sid` by the tree this process imports: per planner call, ms for every stage, the
    sum proposal + shield + mpc, the step with the selection and the call's CPU time; the amortised step."""
    from align2act.pipeline import Align2ActPlanner
    from align2act.scenarios.registry import get_scenario
    from align2act.sim.simulator import simulate

    out: dict[str, list[float]] = {k: [] for k in STAGES + ("psm", "step", "cpu", "amortised")}
    planner = Align2ActPlanner(config)
    inner = planner.plan
    cpu: list[float] = []

    def timed(scene, inner=inner, cpu=cpu):
        t = time.thread_time()
        plan = inner(scene)
        cpu.append(time.thread_time() - t)
        return plan

    planner.plan = timed
    h = simulate(get_scenario(sid), planner, mode="nonreactive")
    plans = [p for p in h.plans if p is not None]
    for plan in plans:
        st = plan.info["stage_s"]
        for k in STAGES:
            out[k].append(1e3 * st.get(k, 0.0))   # no select stage when the selection is off
        out["psm"].append(1e3 * (st["proposal"] + st["shield"] + st["mpc"]))
        out["step"].append(out["psm"][-1] + 1e3 * st.get("select", 0.0))
    out["cpu"].extend(1e3 * c for c in cpu)
    out["amortised"].append(1e3 * float(np.mean([p.info["runtime_s"] for p in plans])))
    return out


def _tree() -> str:
    import align2act

    return str(Path(align2act.__file__).resolve().parents[1])


def _worker(n_scenarios: int, config: str = "no_llm", split: str | None = None) -> None:
    """Measure the tree this process imports over every scenario; print one JSON line of _run_scenario's
    lists joined, with the tree and the scenario count."""
    ids = _ids(n_scenarios, split)
    out: dict[str, list[float]] = {k: [] for k in STAGES + ("psm", "step", "cpu", "amortised")}
    for sid in ids:
        for k, v in _run_scenario(sid, config).items():
            out[k].extend(v)
    print(json.dumps({"tree": _tree(), "scenarios": len(ids), **out}))


def _serve(config: str) -> None:
    """Interleaved mode's worker: print the tree, then for each scenario id read from stdin one JSON line of
    _run_scenario's lists (the parent alternates the trees scenario by scenario)."""
    print(json.dumps({"tree": _tree()}), flush=True)
    for line in sys.stdin:
        print(json.dumps(_run_scenario(line.strip(), config)), flush=True)


def _interleaved(trees: dict[str, Path], ids: list[str], rounds: int, config: str) -> dict:
    """Every scenario run by each tree back to back (the order alternating), so that a change in the
    machine's speed hits both trees alike (a whole split per tree spans minutes, over which this machine's
    speed has been seen to drift by a fifth)."""
    procs = {}
    for name, tree in trees.items():
        env = dict(os.environ, PYTHONPATH=str(tree))
        procs[name] = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--serve", "--config", config],
                                       cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        got = json.loads(procs[name].stdout.readline())["tree"]
        if Path(got) != tree.resolve():
            raise SystemExit(f"measurement in {tree} imported align2act from {got}: check PYTHONPATH")
    res: dict[str, dict] = {k: {"_scenarios": len(ids)} for k in trees}
    try:
        names = list(trees)
        for r in range(rounds):
            for i, sid in enumerate(ids):
                for name in (names if (i + r) % 2 == 0 else names[::-1]):
                    p = procs[name]
                    p.stdin.write(sid + "\n")
                    p.stdin.flush()
                    line = p.stdout.readline()
                    if not line:
                        raise SystemExit(f"the {name} worker died at {sid} (exit {p.wait()})")
                    for k, v in json.loads(line).items():
                        res[name].setdefault(k, []).extend(v)
    finally:
        for p in procs.values():
            p.stdin.close()
            p.wait()
    return res


def _measure(tree: Path, n_scenarios: int, config: str, split: str | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", "--scenarios", str(n_scenarios),
                        "--config", config] + (["--split", split] if split else []),
                       cwd=tree, env=env, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise SystemExit(f"measurement in {tree} failed (exit {r.returncode}):\n{r.stderr[-3000:]}")
    res = json.loads(r.stdout.strip().splitlines()[-1])
    if Path(res["tree"]) != tree.resolve():
        raise SystemExit(f"measurement in {tree} imported align2act from {res['tree']}: check PYTHONPATH")
    return res


def _row(name: str, a: list[float]) -> str:
    x = np.asarray(a)
    return f"{name:<24} {np.median(x):>9.2f} {np.percentile(x, 90):>8.2f} {np.percentile(x, 99):>8.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=14,
                    help="the four handbuilt scenarios and this many of builtin-test14 (every tenth: one per type)")
    ap.add_argument("--split", help="every scenario of this split instead (e.g. builtin-test14: all 140, the "
                                    "split issue 10's target names); --scenarios is then unused")
    ap.add_argument("--rounds", type=int, default=1, help="alternating baseline/current rounds")
    ap.add_argument("--baseline-ref", default=DEFAULT_BASELINE, help="git ref measured beside the current tree")
    ap.add_argument("--no-baseline", action="store_true", help="measure the current tree only")
    ap.add_argument("--config", default="no_llm", help="pipeline config (configs/pipeline/NAME.yaml)")
    ap.add_argument("--interleave", action="store_true",
                    help="alternate the trees scenario by scenario (two persistent workers) instead of split by split")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args.scenarios, args.config, args.split)
        return
    if args.serve:
        _serve(args.config)
        return
    t0 = time.perf_counter()
    load0 = os.getloadavg()
    trees = {"current": ROOT}
    tmp = None
    if not args.no_baseline:
        tmp = Path(tempfile.mkdtemp(prefix="a2a-bench-base-")) / "tree"
        r = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tmp), args.baseline_ref],
                           capture_output=True, text=True, check=False)
        if r.returncode != 0:
            raise SystemExit(f"--baseline-ref {args.baseline_ref!r}: git worktree add failed: {r.stderr.strip()}")
        trees = {f"baseline {args.baseline_ref}": tmp, "current": ROOT}
    try:
        res: dict[str, dict[str, list[float]]] = {k: {} for k in trees}
        if args.interleave:
            res = _interleaved(trees, _ids(args.scenarios, args.split), args.rounds, args.config)
        else:
            for _ in range(args.rounds):
                for name, tree in trees.items():
                    m = _measure(tree, args.scenarios, args.config, args.split)
                    for k, v in m.items():
                        if isinstance(v, list):
                            res[name].setdefault(k, []).extend(v)
                    res[name]["_scenarios"] = m["scenarios"]
    finally:
        if tmp is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tmp)],
                           capture_output=True, check=False)
    load1 = os.getloadavg()
    for name, r in res.items():
        where = args.split or "handbuilt + every tenth of builtin-test14"
        how = ", the trees alternating scenario by scenario" if args.interleave else ""
        print(f"\n{name}: {r['_scenarios']} scenarios ({where}) x {args.rounds} round(s){how}, "
              f"{len(r['psm'])} planner calls")
        print(f"{'stage (wall ms)':<24} {'median':>9} {'p90':>8} {'p99':>8}")
        for k in STAGES:
            print(_row(k, r[k]))
        print(_row("proposal+shield+mpc", r["psm"]))
        if "step" in r:
            print(_row("+ select (non-LLM step)", r["step"]))
        print(_row("cpu ms per call", r["cpu"]))
        if r.get("amortised"):
            print(_row("amortised step (per sc.)", r["amortised"]))
    print(f"\n{time.perf_counter() - t0:.0f} s; load average (1/5/15 min) before {load0[0]:.2f}/{load0[1]:.2f}/"
          f"{load0[2]:.2f}, after {load1[0]:.2f}/{load1[1]:.2f}/{load1[2]:.2f} on {os.cpu_count()} cpus")
    cur = np.median(res["current"]["psm"])
    if len(res) == 2:
        base = res[next(iter(res))]
        names = {"psm": "proposal+shield+mpc", "step": "+ select", "cpu": "cpu per call", "amortised": "amortised"}
        for k in STAGES + ("psm", "step", "cpu", "amortised"):
            if k not in base or k not in res["current"] or not len(base[k]):
                continue  # a baseline without this stage
            b, c = np.median(base[k]), np.median(res["current"][k])
            ratio = f"{c / b:.2f}" if b > 0 else "n/a"
            print(f"{names.get(k, k):<20} median baseline {b:7.2f} ms, current {c:7.2f} ms: "
                  f"current / baseline = {ratio}")
    print(f"target: proposal+shield+mpc median <= 3 ms per step; current {cur:.2f} ms "
          f"({'met' if cur <= 3.0 else 'not met'} on this machine)")
    if args.config != "no_llm":
        am = np.median(res["current"]["amortised"])
        print(f"target: amortised step (config {args.config}) <= 50 ms; current median over scenarios {am:.1f} ms "
              f"({'met' if am <= 50.0 else 'not met'} on this machine)")


if __name__ == "__main__":
    main()
