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

import types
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
        return (self._compiled or self.dispatcher())(*args)

    def dispatcher(self) -> Callable[..., Any]:
        """The compiled function (numba's dispatcher), compiling it now if needed. Kernels it calls by global
        name are compiled first and handed to it in place of their lazy wrappers (numba can call only
        compiled functions from compiled code)."""
        if self._compiled is None:
            import numba  # deferred: ~0.5 s of import a process pays only if it runs a kernel

            fn = self.py_func
            deps = {name: dep.dispatcher() for name in fn.__code__.co_names
                    if isinstance(dep := fn.__globals__.get(name), _Lazy)}
            if deps:
                fn = types.FunctionType(fn.__code__, {**fn.__globals__, **deps}, fn.__name__, fn.__defaults__,
                                        fn.__closure__)
            self._compiled = numba.njit(cache=True, nogil=True)(fn)
        return self._compiled


def jit(fn: Callable[..., Any]) -> _Lazy:
    """Decorator: compile `fn` with numba on first call (nopython, cached); `fn` stays at `.py_func`."""
    return _Lazy(fn)
