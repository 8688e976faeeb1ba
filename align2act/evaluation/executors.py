"""Where jobs run: this process (`serial`), a pool of spawned processes (`process`), or Ray (`ray`).

Each executor is a context manager whose `results(jobs)` yields `(job, row)` as jobs finish (in any order);
leaving the `with` block early (Ctrl-C, an error, a failed write) stops the work still running and keeps
nothing half-done: rows are written by the caller, one finished job at a time. An exception raised by a job
(KeyboardInterrupt included) is raised again here, in the caller.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

from .jobs import Job
from .worker import THREAD_VARS, init_worker, registry_entries, run_job

EXECUTORS = ("process", "ray")


def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))  # the cores this process may use, not the machine's
    except AttributeError:
        return os.cpu_count() or 1


class JobError(ValueError):
    """A job failed on bad input (a planner config, a scenario file): the message names the job."""


def _job_failed(job: Job, exc: BaseException) -> BaseException:
    """Bad input is a one-line error naming the job; anything else (a bug, Ctrl-C) is raised as it is."""
    if isinstance(exc, (ValueError, OSError)) and not isinstance(exc, JobError):
        from ..cli import error_line

        return JobError(f"job {job.key}: {error_line(exc)}")
    return exc


class SerialExecutor:
    """Jobs one after the other in this process (`--workers 1`)."""

    workers = 1

    def __init__(self, settings: dict):
        self.settings = settings

    def __enter__(self) -> SerialExecutor:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def results(self, jobs: list[Job]) -> Iterator[tuple[Job, dict]]:
        for job in jobs:
            try:
                row = run_job(job, self.settings)
            except Exception as exc:  # noqa: BLE001 - re-raised, with the job named
                raise _job_failed(job, exc) from exc
            yield job, row


class ProcessExecutor:
    """A pool of `workers` spawned processes (not forked: torch and a forked interpreter do not mix)."""

    def __init__(self, settings: dict, workers: int):
        self.settings, self.workers = settings, workers
        self._pool = None

    def __enter__(self) -> ProcessExecutor:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        threads = max(1, cpu_count() // self.workers)
        # A spawned worker imports the parent's main module (the CLI, and numpy with it) before its
        # initializer runs, so the thread limits must be in the environment it starts with: OpenBLAS reads
        # them once, at import. Kept while the pool may spawn workers, restored after.
        self._saved_env = {var: os.environ.get(var) for var in THREAD_VARS}
        os.environ.update({var: str(threads) for var in THREAD_VARS})
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=init_worker, initargs=(registry_entries(), True))
        return self

    def results(self, jobs: list[Job]) -> Iterator[tuple[Job, dict]]:
        from concurrent.futures import as_completed

        futures = {self._pool.submit(run_job, job, self.settings): job for job in jobs}
        for future in as_completed(futures):
            job = futures[future]
            try:
                row = future.result()
            except Exception as exc:  # noqa: BLE001 - re-raised, with the job named
                raise _job_failed(job, exc) from exc
            yield job, row

    def __exit__(self, exc_type, exc, tb) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        try:
            self._stop(pool, exc_type is None)
        finally:
            for var, value in self._saved_env.items():
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value

    @staticmethod
    def _stop(pool, finished: bool) -> None:
        if finished:
            pool.shutdown(wait=True)
            return
        # Stopped early: what is queued is dropped and what is running is ended now (its result would be
        # discarded anyway), instead of waiting for jobs that may take a minute each.
        processes = list(getattr(pool, "_processes", {}).values())  # noqa: SLF001 - no public way to stop workers
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            with contextlib.suppress(Exception):
                p.terminate()
        for p in processes:
            with contextlib.suppress(Exception):
                p.join(timeout=10)


def _ray_job(job: Job, settings: dict, entries: dict) -> dict:
    return run_job(job, settings, entries)


class RayExecutor:
    """The same jobs as Ray tasks: on a local Ray instance started here with `workers` CPUs, or on the
    cluster at `address` (its nodes need align2act installed; `workers` is then the cluster's)."""

    def __init__(self, settings: dict, workers: int, address: str | None = None):
        self.settings, self.workers, self.address = settings, workers, address
        self._started = False
        self._pending: list = []

    def __enter__(self) -> RayExecutor:
        try:
            import ray
        except ImportError:
            raise ValueError("--executor ray: ray is not installed (pip install 'align2act[ray]')") from None
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, log_to_driver=False)
            else:
                # workers import align2act as this process does (a source checkout need not be installed)
                path = os.pathsep.join(os.path.abspath(p or os.curdir) for p in sys.path)
                ray.init(num_cpus=self.workers, include_dashboard=False, log_to_driver=False,
                         runtime_env={"env_vars": {"PYTHONPATH": path}})
            self._started = True
        return self

    def results(self, jobs: list[Job]) -> Iterator[tuple[Job, dict]]:
        import ray

        task = ray.remote(num_cpus=1, max_retries=0)(_ray_job)
        settings, entries = ray.put(self.settings), ray.put(registry_entries())
        refs = {task.remote(job, settings, entries): job for job in jobs}
        self._pending = list(refs)
        while self._pending:
            done, self._pending = ray.wait(self._pending, num_returns=1)
            for ref in done:
                try:
                    row = ray.get(ref)
                except ray.exceptions.TaskCancelledError:
                    raise KeyboardInterrupt from None
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, BaseException):  # the job's own exception, as the other executors raise it
                        raise _job_failed(refs[ref], cause) from exc
                    raise
                yield refs[ref], row

    def __exit__(self, exc_type, exc, tb) -> None:
        import ray

        if exc_type is not None:
            for ref in self._pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
        self._pending = []
        if self._started:
            ray.shutdown()
            self._started = False


def make_executor(kind: str, settings: dict, workers: int, ray_address: str | None = None):
    """`process` with one worker runs in this process (no pool to start, the same code path for a job)."""
    if kind == "ray":
        return RayExecutor(settings, workers, ray_address)
    if kind != "process":
        raise ValueError(f"executor: unknown executor {kind!r} (known: {', '.join(EXECUTORS)})")
    return SerialExecutor(settings) if workers <= 1 else ProcessExecutor(settings, workers)
