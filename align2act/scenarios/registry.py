"""Scenario ids and splits: `handbuilt/<name>`, `builtin/<type>/<seed>`, or a path to a `.a2a.npz` file.

Splits: `handbuilt` (4), `builtin-test14` (14 types x seeds 0..9 = 140, fixed), `builtin-train`
(seeds from TRAIN_SEED_BASE on, any number; never shares a seed with the test split), `builtin-longtail`
(the long-tail types x seeds 0..9, fixed) and `builtin-longtail-train` (their seeds from TRAIN_SEED_BASE on).
Generated scenarios are cached in memory (they are deterministic), so repeated lookups are free.
"""

from __future__ import annotations

import difflib
from functools import lru_cache
from pathlib import Path

from ..scenario import Scenario
from .generator import SCENARIO_TYPES, generate
from .handbuilt import HANDBUILT
from .kinds.longtail import LONGTAIL_TYPES

TEST14_SEEDS = range(10)
TRAIN_SEED_BASE = 100_000
SPLITS = ("handbuilt", "builtin-test14", "builtin-train", "builtin-longtail", "builtin-longtail-train")
DEFAULT_TRAIN_SIZE = 14 * 20


def list_scenarios(split: str | None = None, n: int | None = None) -> list[str]:
    """Scenario ids of a split (all fixed splits when None). `n`: how many of `builtin-train`
    (round-robin over the 14 types; default 280)."""
    if split is None:
        return list_scenarios("handbuilt") + list_scenarios("builtin-test14")
    if split == "handbuilt":
        return [f"handbuilt/{name}" for name in HANDBUILT]
    if split == "builtin-test14":
        return [f"builtin/{t}/{s}" for t in SCENARIO_TYPES for s in TEST14_SEEDS]
    if split == "builtin-train":
        count = DEFAULT_TRAIN_SIZE if n is None else int(n)
        if count < 0:
            raise ValueError(f"n: must be >= 0, got {count}")
        k = len(SCENARIO_TYPES)
        return [f"builtin/{SCENARIO_TYPES[i % k]}/{TRAIN_SEED_BASE + i // k}" for i in range(count)]
    if split == "builtin-longtail":
        return [f"builtin/{t}/{s}" for t in LONGTAIL_TYPES for s in TEST14_SEEDS]
    if split == "builtin-longtail-train":
        count = len(LONGTAIL_TYPES) * 20 if n is None else int(n)
        if count < 0:
            raise ValueError(f"n: must be >= 0, got {count}")
        k = len(LONGTAIL_TYPES)
        return [f"builtin/{LONGTAIL_TYPES[i % k]}/{TRAIN_SEED_BASE + i // k}" for i in range(count)]
    raise ValueError(f"split: unknown split {split!r} (known: {', '.join(SPLITS)})")


@lru_cache(maxsize=512)
def _cached(scenario_id: str) -> Scenario:
    parts = scenario_id.split("/")
    if parts[0] == "handbuilt" and len(parts) == 2 and parts[1] in HANDBUILT:
        return HANDBUILT[parts[1]]()
    if parts[0] == "builtin" and len(parts) == 3 and (parts[1] in SCENARIO_TYPES or parts[1] in LONGTAIL_TYPES):
        try:
            seed = int(parts[2])
        except ValueError:
            raise ValueError(f"scenario id {scenario_id!r}: seed {parts[2]!r} is not an integer") from None
        return generate(parts[1], seed)
    known = list_scenarios("handbuilt") + [f"builtin/{t}/<seed>" for t in SCENARIO_TYPES + LONGTAIL_TYPES]
    close = difflib.get_close_matches(scenario_id, known + list_scenarios("builtin-test14"), n=5, cutoff=0.4)
    hint = f"; did you mean: {', '.join(close)}" if close else f"; known: {', '.join(known)}"
    raise ValueError(f"scenario id: unknown scenario {scenario_id!r}{hint}")


def get_scenario(id_or_path: str | Path) -> Scenario:
    """The scenario with this id, or loaded from a `.a2a.npz` path (scenario_io.load_scenario)."""
    text = str(id_or_path)
    if text.endswith(".npz") or Path(text).is_file():
        from ..scenario_io import load_scenario
        return load_scenario(text)
    return _cached(text)
