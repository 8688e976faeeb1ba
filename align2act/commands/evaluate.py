"""`align2act evaluate`: several planners over a scenario split, nuPlan-style scores, a table and a plot.

A planner is given as NAME or NAME:CONFIG, e.g. `rules`, `idm`, `align2act:no_llm`, `align2act:default`
(CONFIG is a named pipeline config, align2act/configs/pipeline/NAME.yaml, or a YAML path).

Every (planner, scenario, mode) is one job. Jobs run on --workers processes (each builds its planners and
loads its model itself), or on Ray with --executor ray. Each result is written to OUT/runs/ as it finishes:
a run that is stopped (Ctrl-C) keeps them, and the same command again skips them and runs the rest.
OUT/results.json, results.jsonl, summary.json, summary.md and scores.png are built from those files.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shlex
import signal
import sys
import time
from pathlib import Path

from ..atomic import atomic_output, write_atomic
from ..evaluation.executors import EXECUTORS, cpu_count, make_executor
from ..evaluation.jobs import build_jobs
from ..evaluation.store import ResultStore
from ..evaluation.summary import format_table, summarize, table_rows
from ..evaluation.worker import TRACE_SETTING, make_planner, needs_expert, planner_fingerprint
from ..reporting.traces import trace_path, write_trace
from ._args import output_dir, positive_int
from .simulate import add_step_time_limit

MODES = ("nonreactive", "reactive", "open_loop")
INTERRUPTED = 130  # the shell's code for a command stopped by SIGINT

__all__ = ["format_table", "make_planner", "needs_expert", "register", "run"]


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="score planners over a scenario split (CLS-NR, CLS-R, OLS)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--split", default="builtin-test14", help="scenario split (see `align2act scenarios list`)")
    p.add_argument("--scenarios", nargs="*", default=None, metavar="ID_OR_PATH",
                   help="explicit scenarios instead of --split: ids, .a2a.npz files, or folders of them "
                        "(`align2act scenarios import` writes such folders)")
    p.add_argument("--limit", type=positive_int, default=None,
                   help="at most this many scenarios (every k-th, all types)")
    p.add_argument("--planners", nargs="+", default=["log_replay", "constant_velocity", "idm", "rules"])
    p.add_argument("--modes", nargs="+", choices=MODES, default=["nonreactive"])
    p.add_argument("--out", type=output_dir, required=True, metavar="DIR")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="parallel worker processes (default: the CPU count; 1: in this process, one job after "
                        "the other). With --executor ray: the CPUs of the local Ray instance")
    p.add_argument("--executor", choices=EXECUTORS, default="process",
                   help="process: a pool of local processes; ray: Ray tasks (pip install 'align2act[ray]')")
    p.add_argument("--ray-address", default=None, metavar="ADDRESS",
                   help="with --executor ray: the cluster to join (default: start a local Ray instance)")
    p.add_argument("--rerun", action="store_true", help="run every job again, ignoring results in DIR/runs")
    p.add_argument("--render", action="store_true",
                   help="also keep a compact trace of every job (DIR/runs/.../*.trace.json) and write the HTML "
                        "report DIR/report/index.html with one animated page per scenario (about 8 s of drawing "
                        "per job; `align2act report DIR --animate PLANNER` redraws it for some planners only)")
    add_step_time_limit(p)
    p.set_defaults(func=run)


def _select(ids: list[str], limit: int | None) -> list[str]:
    if limit is None or limit >= len(ids):
        return ids
    step = len(ids) / limit  # evenly spaced: every scenario type keeps its share
    return [ids[int(i * step)] for i in range(limit)]


def scenario_ids(args: argparse.Namespace) -> list[str]:
    """The scenarios to evaluate: a split, or explicit ids and `.a2a.npz` paths, a folder standing for every
    scenario file under it (sorted). Nothing is loaded here: the workers load what they run."""
    if not args.scenarios:
        from ..scenarios.registry import list_scenarios

        return _select(list_scenarios(args.split), args.limit)
    from ..scenario_io import SUFFIX

    ids: list[str] = []
    for item in args.scenarios:
        path = Path(item)
        if path.is_dir():
            found = sorted(str(p) for p in path.rglob(f"*{SUFFIX}") if p.is_file())
            if not found:
                raise ValueError(f"--scenarios: folder {item!r} holds no {SUFFIX} files")
            ids += found
        elif item.endswith(".npz") and not path.is_file():  # said now, not by a worker after an hour
            raise FileNotFoundError(2, "No such file or directory (--scenarios)", item)
        else:
            ids.append(item)
    return _select(list(dict.fromkeys(ids)), args.limit)


def _check_planners(specs: list[str]) -> None:
    """Unknown planner names are refused before any work starts (a config error surfaces from the first job)."""
    from ..sim.planners import planner_names

    known = planner_names()
    bad = [s for s in specs if s.partition(":")[0] not in known]
    if bad:
        raise ValueError(f"--planners: unknown planner {bad[0]!r} (known: {', '.join(known)})")


def resume_command(args: argparse.Namespace) -> str:
    """The command that continues this run (the same jobs and settings, the same --out)."""
    argv = ["align2act", "evaluate"]
    if args.scenarios:
        argv += ["--scenarios", *args.scenarios]
    else:
        argv += ["--split", args.split]
    if args.limit is not None:
        argv += ["--limit", str(args.limit)]
    argv += ["--planners", *args.planners, "--modes", *args.modes, "--out", str(args.out)]
    if getattr(args, "step_time_limit", None) is not None:
        argv += ["--step-time-limit", f"{args.step_time_limit:g}"]
    if args.executor != "process":
        argv += ["--executor", args.executor]
    if args.ray_address:
        argv += ["--ray-address", args.ray_address]
    if getattr(args, "render", False):
        argv += ["--render"]
    if args.workers is not None:
        argv += ["--workers", str(args.workers)]
    return shlex.join(argv)


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM (`kill`, a batch system's stop) ends the run as Ctrl-C does: finished results kept, the pool's
    workers stopped with it (left alone they would run on, orphaned, and keep writing into the store)."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: nothing to install
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    _check_planners(args.planners)
    ids = scenario_ids(args)
    settings = {"step_time_limit_s": getattr(args, "step_time_limit", None)}
    jobs = build_jobs(args.planners, ids, args.modes)
    store = ResultStore(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    prints = {} if args.rerun else {p: planner_fingerprint(p) for p in dict.fromkeys(args.planners)}
    done = {} if args.rerun else {job: row for job in jobs
                                  if (row := store.load(job, settings, prints[job.planner])) is not None}
    render = getattr(args, "render", False)
    if render:  # a result stored without its trace is run again, for its animation
        done = {job: row for job, row in done.items() if "skipped" in row or trace_path(store.path(job)).is_file()}
    todo = [job for job in jobs if job not in done]
    if done:
        print(f"resuming: {len(done)} of {len(jobs)} results already in {store.root}, skipped; "
              f"{len(todo)} to run", file=sys.stderr)
    requested = args.workers or cpu_count()
    workers = requested if args.executor == "ray" else max(1, min(requested, len(todo)))
    t0 = time.perf_counter()
    n_new = 0
    try:
        run_settings = {**settings, TRACE_SETTING: True} if render else settings
        with _terminate_as_interrupt(), make_executor(args.executor, run_settings, workers, args.ray_address) as ex, \
                tqdm(total=len(todo), desc=f"evaluate ({workers} worker{'s' * (workers > 1)})", unit="job",
                     smoothing=0.05, disable=not todo) as bar:
            for job, row in ex.results(todo):
                trace = row.pop("trace", None)
                if trace is not None:
                    write_trace(store.path(job), trace)
                store.write(job, row)
                done[job] = row
                n_new += 1
                bar.update(1)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {len(done)} of {len(jobs)} results kept in {store.root} ({n_new} new in this run); "
              f"resume with:\n  {resume_command(args)}", file=sys.stderr)
        return INTERRUPTED
    except Exception:
        print(f"stopped: {len(done)} of {len(jobs)} results kept in {store.root}", file=sys.stderr)
        raise
    wall = time.perf_counter() - t0
    try:
        write_outputs(args, ids, jobs, done, {"workers": workers, "executor": args.executor, "wall_s": wall,
                                              "jobs": len(jobs), "jobs_run": n_new,
                                              "jobs_resumed": len(jobs) - n_new})
    except KeyboardInterrupt:
        print(f"\ninterrupted while writing the summary: all {len(jobs)} results are kept in {store.root}; "
              f"the same command builds it again:\n  {resume_command(args)}", file=sys.stderr)
        return INTERRUPTED
    return 0


def write_outputs(args, ids: list[str], jobs, done: dict, run_info: dict) -> None:
    """results.json, results.jsonl, summary.json, summary.md and scores.png, from the finished rows, in the
    order of the command line (planner, mode, scenario), whatever order the jobs finished in."""
    order = {(p, m): i for i, (p, m) in enumerate((p, m) for p in args.planners for m in args.modes)}
    pos = {s: i for i, s in enumerate(ids)}
    rows = sorted((done[j] for j in jobs), key=lambda r: (order[r["planner"], r["mode"]], pos[r["scenario"]]))
    summary, skipped = summarize(rows, args.planners, args.modes)
    for key, sids in skipped.items():  # said once per planner and mode, not per step
        spec, mode = key.split("|")
        what = "log replay" if mode != "open_loop" else f"{spec} open-loop (OLS)"
        print(f"note: {what} skipped on {len(sids)} scenario(s) without a logged expert: {', '.join(sids)}",
              file=sys.stderr)
    versions: dict[str, int] = {}
    for r in rows:
        if "skipped" not in r:
            versions[r.get("code_version") or "unknown"] = versions.get(r.get("code_version") or "unknown", 0) + 1
    run_info = {**run_info, "code_versions": versions}
    if len(versions) > 1:  # a run resumed after the code changed: its rows are not one experiment
        print(f"note: the results come from {len(versions)} versions of the code ("
              f"{', '.join(f'{v}: {n} rows' for v, n in versions.items())}); --rerun runs every job with this one",
              file=sys.stderr)
    compact = [_compact(r) for r in rows]
    out: Path = args.out
    from ..reporting import tables

    report_run = tables.Run(rows, list(args.planners), list(args.modes), {"run": run_info, "skipped": skipped})
    write_atomic(out / "results.json", json.dumps(_clean({"scenarios": ids, "summary": summary, "rows": compact,
                                                          "skipped": skipped}), indent=2))
    write_atomic(out / "results.jsonl", "".join(json.dumps(_clean(_public(r))) + "\n" for r in rows))
    write_atomic(out / "summary.json", json.dumps(_clean({
        "scenarios": len(ids), "planners": args.planners, "modes": args.modes, "run": run_info,
        "settings": {"step_time_limit_s": getattr(args, "step_time_limit", None)}, "summary": summary,
        "table": table_rows(summary), "skipped": skipped, "faithfulness": tables.faithfulness_summary(report_run),
        "latency_ms": tables.latency_summary(report_run)}), indent=2) + "\n")
    table = format_table(summary)
    write_atomic(out / "summary.md", table + "\n")
    write_atomic(out / "report.md", tables.markdown(report_run))
    print(table)
    _plot(summary, out / "scores.png")
    html = ""
    if getattr(args, "render", False):
        from ..reporting.html import write_report

        html = f", {write_report(out, report_run)}"
    print(f"{run_info['jobs_run']} job(s) run, {run_info['jobs_resumed']} resumed, in {run_info['wall_s']:.1f} s "
          f"({run_info['workers']} worker(s), {run_info['executor']})")
    print(f"wrote {out / 'results.json'}, {out / 'results.jsonl'}, {out / 'summary.json'}, {out / 'summary.md'}, "
          f"{out / 'scores.png'}, {out / 'report.md'}{html}")


_COMPACT = ("planner", "mode", "scenario", "type", "skipped", "score", "failures", "step_timeouts", "terms",
            "planner_stats")


def _compact(row: dict) -> dict:
    """A results.json row: the score and its terms (results.jsonl has the raw values as well)."""
    return {k: row[k] for k in _COMPACT if k in row}


def _public(row: dict) -> dict:
    """A results.jsonl row: everything but the store's bookkeeping."""
    return {k: v for k, v in row.items() if k not in ("format", "pid")}


def _clean(x):
    """JSON-ready: numpy scalars to Python, NaN and inf to null (strict JSON has neither)."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item"):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [k for k in summary if k.split("|")[1] in summary[k]["modes"]]
    scores = [summary[k]["modes"][k.split("|")[1]]["score"] for k in labels]
    fig, ax = plt.subplots(figsize=(max(4, 1.4 * len(labels)), 3.2))
    ax.bar(range(len(labels)), scores, color="#4c72b0")
    ax.set_xticks(range(len(labels)), [k.replace("|", "\n") for k in labels], fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_ylabel("score (x100)")
    for i, s in enumerate(scores):
        ax.text(i, s + 1, f"{s:.1f}", ha="center", fontsize=8)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
