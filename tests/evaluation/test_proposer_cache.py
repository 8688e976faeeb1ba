"""The pipeline planner loads its LLM proposer once per process per model setup (evaluate builds a planner per
job: without the cache every scenario would load the model again)."""

import align2act.llm.default as llm_default
import align2act.pipeline.planner as planner_mod
from align2act.pipeline.planner import Align2ActPlanner


def test_one_load_per_setup(monkeypatch):
    loads = []

    def fake_load(**kwargs):
        loads.append(kwargs)
        return object()

    monkeypatch.setattr(llm_default, "load_default_proposer", fake_load)
    monkeypatch.setattr(planner_mod, "_PROPOSERS", {})
    first, second = Align2ActPlanner("default"), Align2ActPlanner("default")
    assert first._get_proposer() is second._get_proposer() and len(loads) == 1
    other = Align2ActPlanner({"llm": {"generation": {"max_new_tokens": 64}}})
    assert other._get_proposer() is not first._get_proposer() and len(loads) == 2
    assert loads[1]["generation"].max_new_tokens == 64
    prompted = Align2ActPlanner({"llm": {"prompt": {"max_agents": 3}}})
    assert prompted._get_proposer() is not first._get_proposer() and len(loads) == 3
    Align2ActPlanner({"llm": {"prompt": {"max_agents": 3}}})._get_proposer()
    assert len(loads) == 3
