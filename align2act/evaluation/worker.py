"""One job, run where an executor puts it (this process, a pool worker, a Ray worker): the scenario is
loaded there, the planner built there, and a JSON-ready row comes back.

A fresh planner is built per job (cheap once its modules are imported); what is expensive to build, the
LLM proposer and its model, is cached per process by the pipeline planner (`_get_proposer`). A planner reused
across scenarios would carry solver state (the MPC's adapted step size, its warm start) from one job into the
next, and results would then depend on which worker ran which job before.

Only the standard library is imported at module level: importing this module (to unpickle a job) costs a
worker nothing it would not need.
"""

from __future__ import annotations

import hashlib
import os
import signal
import time

from .jobs import Job
from .store import FORMAT

_REGISTERED: set[str] = set()
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")  # the math libraries' thread counts
TRACE_SETTING = "keep_trace"  # in the settings a job runs with: also return a trace for the report (row["trace"])


def needs_expert(spec: str, mode: str, scenario) -> str | None:
    """Why `spec` in `mode` cannot be scored on `scenario` (log replay and OLS need a logged expert), else None."""
    from ..sim.planners import LogReplayPlanner

    reason = LogReplayPlanner.unavailable(scenario)
    if reason and (mode == "open_loop" or spec.partition(":")[0] == "log_replay"):
        return reason
    return None


def make_planner(spec: str, scenario=None):
    """The planner of a `NAME` or `NAME:CONFIG` spec (CONFIG: a named config of that planner, or a YAML path)."""
    from ..sim.planners import get_planner

    name, _, config = spec.partition(":")
    kwargs = {"scenario": scenario}
    if config:
        kwargs["config"] = config
    return get_planner(name, **kwargs)


def config_fingerprint(planner) -> str | None:
    """A short hash of the planner's resolved configuration (`planner.config`, e.g. a PipelineConfig), None
    for a planner without one. A stored result made with another configuration under the same spec (an
    edited YAML file) is run again on resume instead of being reused. Code changes are not seen: `--rerun`."""
    config = getattr(planner, "config", None)
    if config is None:
        return None
    return hashlib.sha1(repr(config).encode("utf-8")).hexdigest()[:12]


_CODE_VERSION: str | None = None
_NOT_PLANNING = ("commands", "reporting", "nuplan")  # align2act subpackages that never change a result


def code_version() -> str:
    """A short hash of the planning code's source (the .py files of align2act, shield and mpc, less the parts
    that cannot change a result: the CLI, the reports, the nuPlan adapter), computed once per process. Stored
    in each row: a run resumed after a code change shows as results of several versions."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        from pathlib import Path

        import mpc
        import shield

        digest = hashlib.sha1()
        for root in (Path(__file__).resolve().parents[1], Path(shield.__file__).parent, Path(mpc.__file__).parent):
            for f in sorted(root.rglob("*.py")):
                if root.name == "align2act" and f.relative_to(root).parts[0] in _NOT_PLANNING:
                    continue
                digest.update(f.relative_to(root.parent).as_posix().encode("utf-8"))
                digest.update(f.read_bytes())
        _CODE_VERSION = digest.hexdigest()[:12]
    return _CODE_VERSION


def planner_fingerprint(spec: str) -> str | None:
    """`config_fingerprint` of the planner a spec builds (without a scenario), None where it cannot be built
    so (the job itself then reports any error)."""
    try:
        return config_fingerprint(make_planner(spec))
    except Exception:  # noqa: BLE001 - a planner that needs its scenario to be built has no fingerprint here
        return None


def registry_entries() -> dict:
    """The planner registry as it stands in this process, for workers to register the same planners (a
    planner that a program registered before calling evaluate is known to a spawned worker only this way).
    Factories that cannot be pickled by reference (a lambda, a local class) are left out: they exist only here."""
    import pickle

    from ..sim import planners

    out = {}
    for name, factory in planners._REGISTRY.items():  # noqa: SLF001 - read only; the registry has no public view
        try:
            pickle.dumps(factory)
        except Exception:  # noqa: BLE001 - any pickling failure means "not transferable"
            continue
        out[name] = factory
    return out


def register_entries(entries: dict | None) -> None:
    if not entries:
        return
    from ..sim.planners import register_planner

    for name, factory in entries.items():
        if name not in _REGISTERED:
            register_planner(name, factory, overwrite=True)
            _REGISTERED.add(name)


def init_worker(entries: dict | None, ignore_sigint: bool) -> None:
    """Process start-up of a pool worker (its math libraries' threads come with the environment the executor
    spawns it with: THREAD_VARS). `ignore_sigint`: Ctrl-C is the parent's to handle (it stops the pool), a
    worker hit by the terminal's SIGINT mid-job would otherwise break the pool."""
    if ignore_sigint:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    register_entries(entries)


def run_job(job: Job, settings: dict, entries: dict | None = None) -> dict:
    """Simulate and score one job; the row that results.jsonl holds (a skipped row where the score is
    undefined: log replay or OLS on a scenario without a logged expert)."""
    register_entries(entries)
    from ..scenarios.registry import get_scenario
    from ..sim.simulator import simulate

    t0 = time.perf_counter()
    scenario = get_scenario(job.scenario)
    keep_trace = bool(settings.get(TRACE_SETTING))
    settings = {k: v for k, v in settings.items() if k != TRACE_SETTING}  # a trace does not change the result
    row = {"format": FORMAT, "planner": job.planner, "mode": job.mode, "scenario": job.scenario,
           "type": scenario.scenario_type, "settings": settings}
    reason = needs_expert(job.planner, job.mode, scenario)
    if reason:  # not a planner failure: the score is undefined here
        row["skipped"] = reason
        return row
    planner = make_planner(job.planner, scenario)
    row["planner_config"] = config_fingerprint(planner)
    row["code_version"] = code_version()
    history = simulate(scenario, planner, mode=job.mode,
                       step_time_limit_s=settings.get("step_time_limit_s"))
    return history_row(row, history, scenario, keep_trace, t0)


def history_row(row: dict, history, scenario, keep_trace: bool = False, t0: float | None = None) -> dict:
    """`row` (the job's identity) completed with the scores and stats of a finished simulation (`align2act
    demo` writes its report from the same row)."""
    from ..metrics import evaluate

    t0 = time.perf_counter() if t0 is None else t0
    m = evaluate(history, scenario).to_dict()
    kinds: dict[str, int] = {}
    for f in history.failures:
        kinds[f.kind] = kinds.get(f.kind, 0) + 1
    from ..commands.simulate import runtime_stats
    from ..reporting.jobstats import job_extras

    extras = job_extras(history, scenario, trace=keep_trace)  # red lights, shield levels, faithfulness (reporting)
    runtime = {**runtime_stats(history.planner_runtimes_s), "stage_samples_ms": extras.pop("stage_samples_ms")}

    row.update({
        "scenario_token": m["scenario_token"], "planner_name": m["planner_name"],
        "num_iterations": m["num_iterations"], "score_name": m["score_name"], "score": m["score"],
        "cls": m["cls"], "ols": m["ols"], "failures": len(history.failures),
        "step_timeouts": kinds.get("timeout", 0), "failure_kinds": kinds,
        # the first few reasons say what went wrong; all of them would repeat one line per step
        "failure_reasons": [f"{f.iteration}: {f.reason}" for f in history.failures[:5]],
        "terms": m["terms"], "values": m["values"], "planner_stats": dict(history.planner_stats),
        "planner_runtime": runtime, **extras,
        "wall_s": time.perf_counter() - t0, "pid": os.getpid(),
    })
    return _finite(row)


def _finite(x):
    """Strict JSON: numpy scalars to Python, NaN and inf to null."""
    import math

    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
