"""align2act.core.cache.IdentityCache: values per object identity (not equality), extras in the key, bounded."""

import numpy as np

from align2act.core.cache import IdentityCache


def test_one_value_per_object_identity_and_extras():
    cache = IdentityCache(8)
    calls = []

    def make(tag):
        calls.append(tag)
        return object()

    a, b = np.zeros(3), np.zeros(3)          # equal, not the same object
    va = cache.get((a,), lambda: make("a"))
    assert cache.get((a,), lambda: make("a again")) is va
    assert cache.get((b,), lambda: make("b")) is not va
    assert cache.get((a,), lambda: make("a 0.3"), (0.3,)) is not va
    assert cache.get((a, b), lambda: make("pair")) is not cache.get((b, a), lambda: make("pair reversed"))
    assert calls == ["a", "b", "a 0.3", "pair", "pair reversed"]


def test_an_entry_holds_its_objects_and_the_cache_is_cleared_when_full():
    cache = IdentityCache(3)
    objs = [[i] for i in range(3)]
    for i, o in enumerate(objs):
        cache.get((o,), lambda i=i: i)
    assert len(cache) == 3
    assert cache.get((objs[0],), lambda: -1) == 0     # held: no id reuse while cached
    cache.get(([9],), lambda: 9)                        # the fourth entry clears the others first
    assert len(cache) == 1
    assert cache.get((objs[0],), lambda: -1) == -1
