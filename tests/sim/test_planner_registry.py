"""The planner registry: names map to factories or import paths; import errors surface as themselves."""

import sys

import pytest

from align2act.sim import planners
from align2act.sim.planners import get_planner, planner_names, register_planner


@pytest.fixture
def scratch_registry(monkeypatch):
    """Registrations made in a test do not outlive it."""
    monkeypatch.setattr(planners, "_REGISTRY", dict(planners._REGISTRY))


def test_the_pipeline_planners_are_registered_by_name():
    assert {"log_replay", "constant_velocity", "idm", "rules", "align2act"} <= set(planner_names())


def test_a_path_is_imported_on_first_use(scratch_registry):
    from align2act.pipeline.rules_planner import RulesPlanner

    assert isinstance(get_planner("rules"), RulesPlanner)


def test_an_import_error_in_a_registered_module_propagates_with_its_message(scratch_registry, tmp_path,
                                                                            monkeypatch):
    (tmp_path / "broken_planner_mod.py").write_text(
        "import a_module_that_is_not_installed_anywhere\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "broken_planner_mod", raising=False)
    register_planner("broken", "broken_planner_mod:Planner")
    with pytest.raises(ImportError, match="a_module_that_is_not_installed_anywhere") as info:
        get_planner("broken")
    assert "unknown planner" not in str(info.value)


def test_an_error_raised_while_importing_propagates_unchanged(scratch_registry, tmp_path, monkeypatch):
    (tmp_path / "raising_planner_mod.py").write_text("raise RuntimeError('pipeline config is broken')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "raising_planner_mod", raising=False)
    register_planner("raising", "raising_planner_mod:Planner")
    with pytest.raises(RuntimeError, match="pipeline config is broken"):
        get_planner("raising")


def test_a_missing_attribute_names_planner_module_and_attribute(scratch_registry):
    register_planner("no_attr", "align2act.sim.planners:NoSuchPlanner")
    with pytest.raises(ImportError, match="'no_attr'.*'align2act.sim.planners'.*'NoSuchPlanner'"):
        get_planner("no_attr")


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown planner 'nope'") as info:
        get_planner("nope")
    for name in ("log_replay", "idm", "rules", "align2act"):
        assert name in str(info.value)


@pytest.mark.parametrize("factory", ["no_colon", "a:b:c", ":attr", "mod:", 42])
def test_bad_factories_rejected_at_registration(scratch_registry, factory):
    with pytest.raises(ValueError, match="planner 'bad'"):
        register_planner("bad", factory)
