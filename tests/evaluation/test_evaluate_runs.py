"""`align2act evaluate` at scale: resumable, interruptible, the same results on 1 or N workers and on Ray."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import align2act.atomic as atomic
from align2act.cli import main

REPO = Path(__file__).resolve().parents[2]
VOLATILE = ("wall_s", "planner_runtime", "failure_reasons")  # timings (a timeout's reason quotes one): the rest
# of a row must not depend on where it ran


def _evaluate(scenarios, out, *extra, planners=("constant_velocity",)):
    return main(["evaluate", "--scenarios", str(scenarios), "--planners", *planners, "--out", str(out), *extra])


def _rows(out):
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]


def _stable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def _stored(out):
    """The stored results (not an atomic write's temp file: `.NAME.PID-HEX.tmp.json`, nor a --render trace)."""
    return {p: p.read_bytes() for p in sorted((out / "runs").rglob("*.json"))
            if not p.name.startswith(".") and not p.name.endswith(".trace.json")}


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="reads a process's start-up environment")
def test_pool_workers_start_with_the_thread_limits(monkeypatch):
    # a spawned worker imports the CLI (and numpy, whose OpenBLAS reads its thread count once) before any
    # initializer runs: two workers each using every core ran the LLM 4x slower
    from align2act.evaluation.executors import ProcessExecutor, cpu_count
    from align2act.evaluation.worker import THREAD_VARS

    for var in THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    with ProcessExecutor({}, workers=2) as ex:
        pids = {ex._pool.submit(os.getpid).result() for _ in range(4)}  # noqa: SLF001 - a probe, not a job
        start_env = {pid: Path(f"/proc/{pid}/environ").read_bytes().split(b"\0") for pid in pids}
    threads = max(1, cpu_count() // 2)
    for env in start_env.values():
        assert all(f"{var}={threads}".encode() in env for var in THREAD_VARS)
    assert not any(var in os.environ for var in THREAD_VARS)  # the parent's environment is restored


def test_interrupted_then_resumed(short_scenarios, tmp_path, capsys):
    marker = tmp_path / "interrupt"
    marker.touch()
    spec = f"interrupting:{marker}"
    out = tmp_path / "run"
    # jobs, scenario-major: a_free x 2 planners, b_lead x 2, c_red x constant_velocity, then c_red x interrupting
    rc = _evaluate(short_scenarios, out, "--workers", "1", planners=("constant_velocity", spec))
    err = capsys.readouterr().err
    assert rc == 130
    assert "interrupted: 5 of 6 results kept" in err and "resume with:" in err
    resume = err.split("resume with:")[1].strip().splitlines()[0]
    assert resume.startswith("align2act evaluate --scenarios") and "--out" in resume and "--workers 1" in resume
    assert not (out / "results.json").exists()  # the summary is built only from a complete set
    kept = _stored(out)
    assert len(kept) == 5 and all(json.loads(b)["format"] == 1 for b in kept.values())

    marker.unlink()
    assert _evaluate(short_scenarios, out, "--workers", "1", planners=("constant_velocity", spec)) == 0
    captured = capsys.readouterr()
    assert "resuming: 5 of 6 results already in" in captured.err and "1 to run" in captured.err
    assert "1 job(s) run, 5 resumed" in captured.out
    after = _stored(out)
    assert len(after) == 6 and all(after[p] == b for p, b in kept.items())  # finished results untouched
    res = json.loads((out / "results.json").read_text())
    assert [r["scenario"].rsplit("/", 1)[1] for r in res["rows"]][:3] == ["a_free.a2a.npz", "b_lead.a2a.npz",
                                                                         "c_red.a2a.npz"]
    assert res["summary"][f"{spec}|nonreactive"]["num_scenarios"] == 3

    # the same command once more: nothing to run, the outputs rebuilt the same from the stored results
    rows = _rows(out)
    assert _evaluate(short_scenarios, out, "--workers", "1", planners=("constant_velocity", spec)) == 0
    assert "resuming: 6 of 6" in capsys.readouterr().err and _rows(out) == rows


def test_a_failed_write_of_the_outputs_keeps_the_previous_ones(short_scenarios, tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    assert _evaluate(short_scenarios, out, "--workers", "1") == 0
    before = {name: (out / name).read_bytes() for name in ("results.json", "results.jsonl", "summary.md")}
    stored = _stored(out)
    real = atomic.write_atomic

    def failing(path, data, encoding="utf-8"):
        if Path(path).name == "results.jsonl":  # the disk fills up half-way through this one
            with atomic.atomic_output(path) as tmp, open(tmp, "xb") as f:
                f.write(data.encode()[: len(data) // 2])
                raise OSError(28, "No space left on device", str(path))
        return real(path, data, encoding)

    monkeypatch.setattr("align2act.commands.evaluate.write_atomic", failing)
    monkeypatch.setattr("align2act.evaluation.store.write_atomic", failing)
    assert _evaluate(short_scenarios, out, "--workers", "1", "--rerun") == 2
    assert "No space left on device" in capsys.readouterr().err
    assert (out / "results.jsonl").read_bytes() == before["results.jsonl"]
    assert (out / "summary.md").read_bytes() == before["summary.md"]
    rewritten = _stored(out)  # --rerun wrote each result again (atomically) before the outputs failed
    assert rewritten.keys() == stored.keys() and all(json.loads(b)["format"] == 1 for b in rewritten.values())
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left behind


@pytest.mark.slow
def test_two_workers_give_the_same_results_as_one_with_step_timeouts(short_scenarios, tmp_path, capsys):
    planners = ("constant_velocity", "idm", "rules", "sleepy")
    args = ("--modes", "nonreactive", "reactive", "--step-time-limit", "1")
    assert _evaluate(short_scenarios, tmp_path / "w1", "--workers", "1", *args, planners=planners) == 0
    assert _evaluate(short_scenarios, tmp_path / "w2", "--workers", "2", *args, planners=planners) == 0
    one, two = _rows(tmp_path / "w1"), _rows(tmp_path / "w2")
    assert len(one) == 3 * 4 * 2 and _stable(one) == _stable(two)  # every term, raw value and counter
    sleepy = [r for r in two if r["planner"] == "sleepy"]
    # the sleeping step is cut at the limit inside the worker, recorded, and the run goes on
    assert all(r["step_timeouts"] == 1 and r["failure_kinds"] == {"timeout": 1} for r in sleepy)
    assert all(r["planner_runtime"]["max_s"] < 2.5 for r in sleepy)
    assert all(r["step_timeouts"] == 0 for r in two if r["planner"] != "sleepy")
    s1 = json.loads((tmp_path / "w1" / "results.json").read_text())["summary"]
    s2 = json.loads((tmp_path / "w2" / "results.json").read_text())["summary"]
    assert s1 == s2 and s2["sleepy|reactive"]["step_timeouts"] == 3
    summary = json.loads((tmp_path / "w2" / "summary.json").read_text())
    assert summary["run"]["workers"] == 2 and len(summary["table"]) == 8


@pytest.mark.slow
def test_ctrl_c_inside_a_worker_stops_the_pool_and_the_run_resumes(short_scenarios, tmp_path, capsys):
    marker = tmp_path / "interrupt"
    marker.touch()
    spec = f"interrupting:{marker}"
    out = tmp_path / "run"
    t0 = time.perf_counter()
    rc = _evaluate(short_scenarios, out, "--workers", "2", planners=("constant_velocity", spec))
    assert rc == 130 and "resume with:" in capsys.readouterr().err
    assert time.perf_counter() - t0 < 120
    kept = _stored(out)
    assert 1 <= len(kept) <= 5
    marker.unlink()
    assert _evaluate(short_scenarios, out, "--workers", "2", planners=("constant_velocity", spec)) == 0
    assert f"resuming: {len(kept)} of 6" in capsys.readouterr().err
    assert len(_rows(out)) == 6 and all(_stored(out)[p] == b for p, b in kept.items())


def test_a_result_made_with_another_planner_configuration_is_run_again(short_scenarios, tmp_path, capsys):
    cfg = tmp_path / "planner.yaml"
    cfg.write_text("gap: 1\n")
    out, spec = tmp_path / "run", f"configured:{cfg}"
    assert _evaluate(short_scenarios, out, "--workers", "1", planners=(spec,)) == 0
    first = _rows(out)
    assert len({r["planner_config"] for r in first}) == 1 and first[0]["planner_config"]
    capsys.readouterr()
    assert _evaluate(short_scenarios, out, "--workers", "1", planners=(spec,)) == 0
    assert "resuming: 3 of 3 results already in" in capsys.readouterr().err  # same configuration: reused
    cfg.write_text("gap: 2\n")  # the same spec, another configuration
    assert _evaluate(short_scenarios, out, "--workers", "1", planners=(spec,)) == 0
    err = capsys.readouterr().err
    assert "resuming" not in err
    again = _rows(out)
    assert {r["planner_config"] for r in again} != {r["planner_config"] for r in first}


def test_rows_of_another_code_version_are_reported(short_scenarios, tmp_path, capsys):
    out = tmp_path / "run"
    assert _evaluate(short_scenarios, out, "--workers", "1") == 0
    rows = _rows(out)
    assert len({r["code_version"] for r in rows}) == 1 and len(rows[0]["code_version"]) == 12
    assert "versions of the code" not in capsys.readouterr().err
    # one stored result as an older checkout would have left it
    stored = sorted(p for p in (out / "runs").rglob("*.json") if not p.name.startswith("."))[0]
    row = json.loads(stored.read_text())
    row["code_version"] = "0123456789ab"
    stored.write_text(json.dumps(row) + "\n")
    assert _evaluate(short_scenarios, out, "--workers", "1") == 0
    err = capsys.readouterr().err
    assert "resuming: 3 of 3" in err and "the results come from 2 versions of the code" in err
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(summary["run"]["code_versions"].values()) == [1, 2]


def test_the_fingerprint_follows_the_pipeline_configuration(tmp_path):
    from align2act.evaluation.worker import planner_fingerprint
    from align2act.pipeline.select import SelectionConfig

    variant = tmp_path / "variant.yaml"
    variant.write_text("selection:\n  llm_margin: 0.5\n")
    same = tmp_path / "same.yaml"
    same.write_text(f"selection:\n  llm_margin: {SelectionConfig().llm_margin}\n")  # the default, written out
    fp = planner_fingerprint("align2act:default")
    assert fp == planner_fingerprint("align2act") == planner_fingerprint(f"align2act:{same}")
    assert planner_fingerprint(f"align2act:{variant}") != fp != planner_fingerprint("align2act:no_llm")
    assert planner_fingerprint("constant_velocity") is None


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_the_command_keeps_what_finished_and_stops_the_workers(short_scenarios, tmp_path, sig):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "align2act", "evaluate", "--scenarios", str(short_scenarios), "--planners", "idm",
           "rules", "--modes", "nonreactive", "reactive", "open_loop", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    deadline = time.monotonic() + 300
    # a finished result, not an atomic write's temp file (under load the signal could land between the two)
    while not _stored(out) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    workers = _children(proc.pid)
    proc.send_signal(sig)
    t0 = time.monotonic()
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert time.monotonic() - t0 < 60  # running jobs are stopped, not waited for
    assert "resume with:" in stderr and "Traceback" not in stderr
    if Path("/proc").exists():
        assert workers, "the pool's worker processes were not found"
        time.sleep(1.0)
        assert not [w for w in workers if _alive(w)]  # no orphaned worker runs on
    kept = _stored(out)
    assert 1 <= len(kept) < 18 and all(json.loads(b)["settings"] == {"step_time_limit_s": None} for b in kept.values())
    assert not (out / "results.json").exists()


@pytest.mark.slow
def test_ray_executor_gives_the_same_results(short_scenarios, tmp_path, capsys):
    pytest.importorskip("ray")
    planners = ("constant_velocity", "idm", "sleepy")
    args = ("--step-time-limit", "1")
    assert _evaluate(short_scenarios, tmp_path / "w1", "--workers", "1", *args, planners=planners) == 0
    assert _evaluate(short_scenarios, tmp_path / "ray", "--executor", "ray", "--workers", "2", *args,
                     planners=planners) == 0
    one, ray = _rows(tmp_path / "w1"), _rows(tmp_path / "ray")
    assert len(one) == 9 and _stable(one) == _stable(ray)
    assert all(r["step_timeouts"] == 1 for r in ray if r["planner"] == "sleepy")
    assert json.loads((tmp_path / "ray" / "summary.json").read_text())["run"]["executor"] == "ray"


@pytest.mark.parametrize("argv, needles", [
    (["--scenarios", "/no/such/scene.a2a.npz"], ("/no/such/scene.a2a.npz", "No such file")),
    (["--planners", "no_such_planner"], ("--planners", "no_such_planner", "known:")),
])
def test_bad_input_is_refused_before_any_job_runs(tmp_path, capsys, argv, needles):
    argv = ["evaluate", "--out", str(tmp_path / "o"), "--workers", "2", *argv]
    if "--scenarios" not in argv:
        argv += ["--scenarios", "handbuilt/straight_lead_car"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in needles) and "Traceback" not in err
    assert not (tmp_path / "o" / "runs").exists()


def test_an_empty_scenario_folder_is_named(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert _evaluate(tmp_path / "empty", tmp_path / "o") == 2
    assert "holds no .a2a.npz files" in capsys.readouterr().err


def test_a_bad_planner_config_names_the_job_and_keeps_what_finished(short_scenarios, tmp_path, capsys):
    out = tmp_path / "o"
    rc = _evaluate(short_scenarios, out, "--workers", "1", planners=("constant_velocity", "rules:no_such_config"))
    err = capsys.readouterr().err
    assert rc == 2 and "job rules:no_such_config|nonreactive|" in err and "no_such_config" in err
    assert "stopped: 1 of 6 results kept" in err and len(_stored(out)) == 1
