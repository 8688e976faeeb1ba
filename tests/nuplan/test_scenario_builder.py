"""The scenario builder that serves our splits to nuPlan's run_simulation (skipped without nuplan-devkit)."""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("nuplan")

from nuplan.planning.scenario_builder.scenario_filter import ScenarioFilter  # noqa: E402
from nuplan.planning.utils.multithreading.worker_sequential import Sequential  # noqa: E402

from align2act.nuplan.scenario import NuplanScenarioAdapter  # noqa: E402
from align2act.nuplan.scenario_builder import Align2ActScenarioBuilder  # noqa: E402


def make_filter(**kw) -> ScenarioFilter:
    fields = {f.name: None for f in dataclasses.fields(ScenarioFilter)}
    fields.update(expand_scenarios=False, remove_invalid_goals=False, shuffle=False)
    fields.update(kw)
    return ScenarioFilter(**fields)


def test_types_per_type_and_limit():
    builder = Align2ActScenarioBuilder("builtin-test14")
    got = builder.get_scenarios(make_filter(scenario_types=["stopping_with_lead", "starting_left_turn"],
                                            num_scenarios_per_type=1), Sequential())
    assert sorted(s.scenario_type for s in got) == ["starting_left_turn", "stopping_with_lead"]
    assert all(isinstance(s, NuplanScenarioAdapter) for s in got)
    assert all(s.get_number_of_iterations() == s.scenario.num_iterations > 100 for s in got)
    got = builder.get_scenarios(make_filter(scenario_types=["stopping_with_lead"], limit_total_scenarios=2),
                                Sequential())
    assert [s.token for s in got] == ["builtin-stopping_with_lead-0", "builtin-stopping_with_lead-1"]


def test_bad_builder_and_filter_input():
    with pytest.raises(ValueError, match="unknown split 'nope'"):
        Align2ActScenarioBuilder("nope")
    with pytest.raises(ValueError, match="give a split or paths"):
        Align2ActScenarioBuilder(None)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        Align2ActScenarioBuilder(None, ["/no/such/folder"]).get_scenarios(make_filter(), Sequential())
    with pytest.raises(ValueError, match="map_names"):
        Align2ActScenarioBuilder().get_scenarios(make_filter(map_names=["us-nv-las-vegas-strip"]), Sequential())
