"""The job list, the file names of results and the store that makes a run resumable (no simulation)."""

import json

import pytest

from align2act.evaluation import Job, ResultStore, build_jobs, safe_name
from align2act.evaluation.store import FORMAT
from align2act.evaluation.summary import format_table, llm_shares


def test_jobs_are_scenario_major_and_unique():
    jobs = build_jobs(["rules", "idm", "rules"], ["s1", "s2"], ["nonreactive", "reactive"])
    assert len(jobs) == 8 and len(set(jobs)) == 8
    assert [j.scenario for j in jobs[:4]] == ["s1"] * 4
    assert jobs[0] == Job("rules", "s1", "nonreactive") and jobs[1] == Job("rules", "s1", "reactive")


@pytest.mark.parametrize("text", ["builtin/starting_left_turn/3", "align2act:/tmp/my cfg.yaml",
                                  "/very/long/" + "x" * 300 + "/scene.a2a.npz", "..", "a:b"])
def test_safe_names_are_plain_file_names(text):
    name = safe_name(text)
    assert "/" not in name and " " not in name and ":" not in name and not name.startswith(".")
    assert len(name) <= 90 and name == safe_name(text)


def test_ids_that_read_alike_get_different_files():
    assert safe_name("a/b") != safe_name("a_b") != safe_name("a:b")
    assert safe_name("/x/scene.a2a.npz").startswith("x_scene.a2a.npz-")


def _row(job, settings, **kw):
    return {"format": FORMAT, "planner": job.planner, "mode": job.mode, "scenario": job.scenario,
            "settings": settings, **kw}


def test_store_roundtrip_and_what_counts_as_done(tmp_path):
    store, job, settings = ResultStore(tmp_path), Job("align2act:no_llm", "builtin/x/1", "reactive"), {"t": None}
    assert store.load(job, settings) is None
    path = store.write(job, _row(job, settings, score=0.5))
    assert path.parent.parent.parent == tmp_path / "runs" and path.suffix == ".json"
    assert store.load(job, settings)["score"] == 0.5
    assert store.load(job, {"t": 1.0}) is None  # made with another step time limit: run again
    assert store.load(Job("align2act:no_llm", "builtin/x/2", "reactive"), settings) is None
    path.write_text(json.dumps(_row(Job("idm", "builtin/x/1", "reactive"), settings)))  # another job's row
    assert store.load(job, settings) is None
    path.write_text('{"format": 1, "planner": "align')  # not JSON: run again
    assert store.load(job, settings) is None


def test_a_failed_write_keeps_the_old_result(tmp_path, monkeypatch):
    import align2act.atomic as atomic

    store, job, settings = ResultStore(tmp_path), Job("idm", "s", "nonreactive"), {}
    path = store.write(job, _row(job, settings, score=1.0))
    before = path.read_bytes()
    real_open = open

    class HalfFile:
        """Writes half of what it is given, then the disk is full."""

        def __init__(self, f):
            self.f = f

        def write(self, data):
            self.f.write(data[: len(data) // 2])
            raise OSError(28, "No space left on device")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr(atomic, "open", lambda *a, **k: HalfFile(real_open(*a, **k)), raising=False)
    with pytest.raises(OSError, match="No space"):
        store.write(job, _row(job, settings, score=0.0, values={"big": list(range(1000))}))
    monkeypatch.undo()
    assert path.read_bytes() == before and store.load(job, settings)["score"] == 1.0
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no half-written temporary left behind


def test_llm_columns_of_the_table():
    stats = {"steps": 200, "llm_calls": 20, "parse_failures": 1, "llm_selected": 150, "llm_selected_as_proposed": 50,
             "chain_claims": 80, "chain_claims_false": 7, "shield_interventions": 12, "rule_fallbacks": 1}
    shares = llm_shares(stats)
    assert shares == {"llm_executed_share": 0.75, "llm_executed_as_proposed_share": 0.25}
    agg = {"num_scenarios": 2, "modes": {"nonreactive": {"score": 97.5, "score_name": "cls", "num_scenarios": 2,
                                                         "planner_failures": 0}}}
    table = format_table({"align2act|nonreactive": {**agg, "planner_stats": stats, **shares},
                          "idm|nonreactive": {**agg, "planner_stats": {}},
                          "log_replay|open_loop": {"num_scenarios": 0, "modes": {}, "planner_stats": {}}})
    lines = table.splitlines()
    assert "LLM plan executed" in lines[0] and "chain claims false / checked" in lines[0]
    assert ("| align2act | nonreactive | 97.50 (cls) | 2 | 0 | parse_failures 1, rule_fallbacks 1 | 20 | 1 | "
            "75.0% | 25.0% | 7 / 80 | 12 |") in table
    assert "| idm | nonreactive | 97.50 (cls) | 2 | 0 | - | - | - | - | - | - | - |" in table
    assert "| log_replay | open_loop | n/a | 0 | 0 | - |" in table
    assert all(line.count("|") == lines[0].count("|") for line in lines)
