"""Compiled scalar loops: `jit(fn)` is numba's `njit(cache=True)` of `fn`, compiled on its first call.

The planner's inner loops (the tracker's 80 steps per plan, the IDM rollout's 80 steps over all proposals) are
sequential recurrences over a handful of rows: numpy's per-call overhead costs more than their arithmetic, and
a vectorised form does not exist. numba compiles the plain Python loop as written, so the loop itself stays the
readable reference: `fn` is kept beside its compiled twin (`compiled.py_func`), and the tests check the two
against each other.

The compiled code is cached on disk (numba's cache beside the module, or its user-wide cache when that is not
writable), so only the first process on a machine pays the compilation (a few seconds). `NUMBA_DISABLE_JIT=1`
runs every loop as plain Python (numba's own switch), for debugging.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class _Lazy:
    """`fn` compiled on its first call: importing a module that defines a kernel costs nothing, and a process
    that never calls it never imports numba."""

    def __init__(self, fn: Callable[..., Any]):
        self.py_func = fn
        self._compiled: Callable[..., Any] | None = None
        self.__doc__, self.__name__ = fn.__doc__, fn.__name__

    def __call__(self, *args: Any) -> Any:
        if self._compiled is None:
            import numba  # deferred: ~0.3 s of import a process pays only if it runs a kernel

            self._compiled = numba.njit(cache=True, nogil=True)(self.py_func)
        return self._compiled(*args)


def jit(fn: Callable[..., Any]) -> _Lazy:
    """Decorator: compile `fn` with numba on first call (nopython, cached); `fn` stays at `.py_func`."""
    return _Lazy(fn)
