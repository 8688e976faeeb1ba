"""Per-object caches for values derived from objects that stay the same across planner steps.

Maps, routes, shapely geometries and config objects are not hashable by value (or are costly to hash), but the
planner passes the same objects at every step of a scenario. `IdentityCache` keys a value by the objects'
identity (plus any hashable extras) and holds the objects themselves, so an id cannot be reused by another
object while its entry lives. Bounded: the whole cache is cleared when it is full (a step uses a handful of
entries; a new scenario brings new objects).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Hashable
from typing import Any, TypeVar

T = TypeVar("T")


class IdentityCache:
    """`get(objs, make, extra)`: `make()` once per tuple of objects (by identity) and extra key parts."""

    def __init__(self, size: int = 32):
        self.size = int(size)
        self._entries: dict[tuple, tuple[tuple[Any, ...], Any]] = {}

    def get(self, objs: tuple[Any, ...], make: Callable[[], T], extra: tuple[Hashable, ...] = ()) -> T:
        # map over C callables, not generators: the planner asks these caches some fifty times a step
        key = (*map(id, objs), *extra)
        hit = self._entries.get(key)
        if hit is not None and all(map(operator.is_, hit[0], objs)):
            return hit[1]
        value = make()
        if len(self._entries) >= self.size:
            self._entries.clear()
        self._entries[key] = (objs, value)
        return value

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)
