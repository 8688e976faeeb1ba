"""Our scenarios for nuPlan's `run_simulation`: an `AbstractScenarioBuilder` over our splits and folders.

`split`: one of our splits (`builtin-test14`, `builtin-train`, `handbuilt`) or None; `paths`: imported scenario
files or folders (what `align2act scenarios import` writes). nuPlan's ScenarioFilter is applied with our
meaning of its fields: `scenario_types` (our scenario types, nuPlan's names), `scenario_tokens` (our scenario
ids or tokens; nuPlan's filter builder admits only 16-character tokens, so from Hydra select by type),
`num_scenarios_per_type`, `limit_total_scenarios` (an int: a count; a float below 1: a fraction);
`log_names` / `map_names` and the ego-speed / displacement filters do not apply to our scenarios and must be null.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from nuplan.common.maps.abstract_map_factory import AbstractMapFactory
from nuplan.planning.scenario_builder.abstract_scenario_builder import AbstractScenarioBuilder, RepartitionStrategy

from .scenario import NuplanScenarioAdapter

UNSUPPORTED = ("log_names", "map_names", "timestamp_threshold_s", "ego_displacement_minimum_m",
               "ego_start_speed_threshold", "ego_stop_speed_threshold")


class _NoMapFactory(AbstractMapFactory):
    """Our scenarios carry their maps; there are no named maps to build."""

    def build_map_from_name(self, map_name: str):
        raise NotImplementedError(f"map {map_name!r}: our scenarios carry their own maps (no named maps)")


class Align2ActScenarioBuilder(AbstractScenarioBuilder):
    def __init__(self, split: str | None = "builtin-test14", paths: list[str] | None = None,
                 vehicle_parameters: Any = None):
        """`vehicle_parameters`: nuPlan's configs read them from the builder (its Pacifica); our scenarios carry
        their own vehicle (the same Pacifica for every built-in one)."""
        from ..scenarios.registry import SPLITS

        if split is not None and split not in SPLITS:
            raise ValueError(f"scenario_builder.split: unknown split {split!r} (known: {', '.join(SPLITS)})")
        if split is None and not paths:
            raise ValueError("scenario_builder: give a split or paths of imported scenarios")
        self.split, self.paths = split, [str(p) for p in (paths or [])]
        self.vehicle_parameters = vehicle_parameters

    def __reduce__(self):
        return Align2ActScenarioBuilder, (self.split, self.paths)

    @classmethod
    def get_scenario_type(cls):
        return NuplanScenarioAdapter

    def get_map_factory(self) -> AbstractMapFactory:
        return _NoMapFactory()

    @property
    def repartition_strategy(self) -> RepartitionStrategy:
        return RepartitionStrategy.INLINE

    def _ids(self) -> list[str]:
        from ..scenarios.registry import list_scenarios

        ids = list_scenarios(self.split) if self.split else []
        for p in self.paths:
            path = Path(p)
            if not path.exists():
                raise FileNotFoundError(f"scenario_builder.paths: {p} does not exist")
            ids += [str(f) for f in sorted(path.rglob("*")) if f.is_file()] if path.is_dir() else [str(path)]
        return ids

    def get_scenarios(self, scenario_filter: Any, worker: Any) -> list[NuplanScenarioAdapter]:
        from ..scenarios.registry import get_scenario

        for name in UNSUPPORTED:
            if getattr(scenario_filter, name, None):
                raise ValueError(f"scenario_filter.{name}: does not apply to align2act scenarios (set it to null)")
        types = set(scenario_filter.scenario_types or [])
        tokens = set(scenario_filter.scenario_tokens or [])
        per_type = scenario_filter.num_scenarios_per_type
        out: list[NuplanScenarioAdapter] = []
        count: dict[str, int] = {}
        for sid in self._ids():
            # builtin ids name their type (builtin/<type>/<seed>): skip without generating what is filtered out
            guess = sid.split("/")[1] if sid.startswith("builtin/") and sid.count("/") == 2 else None
            if types and guess is not None and guess not in types:
                continue
            if per_type is not None and guess is not None and count.get(guess, 0) >= per_type:
                continue
            scenario = get_scenario(sid)
            if types and scenario.scenario_type not in types:
                continue
            if tokens and sid not in tokens and scenario.token not in tokens:
                continue
            if per_type is not None and count.get(scenario.scenario_type, 0) >= per_type:
                continue
            count[scenario.scenario_type] = count.get(scenario.scenario_type, 0) + 1
            out.append(NuplanScenarioAdapter(scenario))
        limit = scenario_filter.limit_total_scenarios
        if limit is not None:
            if isinstance(limit, float) and not limit.is_integer() or isinstance(limit, float) and limit < 1:
                out = out[: max(1, math.floor(limit * len(out)))] if out else out
            else:
                out = out[: int(limit)]
        return out
