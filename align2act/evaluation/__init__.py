"""Evaluation at scale: the job list, the executors that run it (in-process, a process pool, Ray), the store of
finished results that makes a run resumable, and the summary built from those results.

`align2act evaluate` (align2act/commands/evaluate.py) is the command line over this package. Importing it is
cheap (no numpy): a spawned worker imports it before its thread settings are made.
"""

from .jobs import Job, build_jobs, safe_name
from .store import ResultStore

__all__ = ["Job", "ResultStore", "build_jobs", "safe_name"]
