"""A built wheel runs: build it, install it into a fresh virtual environment outside the checkout, and run
`align2act simulate` with `rules` and with `align2act` (the embedded LLM) from there.

The fresh environment gets the project's dependencies (torch, numpy, ...) through a .pth file naming the
test interpreter's site-packages; a .pth-named folder is not a site folder, so its own .pth files (the
editable install's finder among them) do not run: align2act, shield and mpc come from the wheel alone.
"""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _run(cmd, cwd, env, timeout=600):
    out = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{cmd}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out.stdout


@pytest.mark.slow
def test_built_wheel_runs_outside_the_checkout(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}
    env["PYTHONNOUSERSITE"] = "1"
    # Build from a copy of what a wheel is made of, so the checkout gets no build/ or egg-info folders.
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    for pkg in ("align2act", "shield", "mpc"):
        shutil.copytree(REPO / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", wheels, src],
         tmp_path, env)
    (wheel,) = wheels.glob("align2act-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ("align2act/configs/pipeline/no_llm.yaml", "align2act/configs/mpc/casadi.yaml",
                   "align2act/configs/train/embedded_cpu.yaml", "align2act/core/config.py",
                   "align2act/assets/models/embedded/model.safetensors", "shield/config.py", "mpc/config.py",
                   "align2act/nuplan/config/planner/align2act.yaml",  # the Hydra yamls (pkg://align2act.nuplan.config)
                   "align2act/nuplan/config/scenario_builder/align2act.yaml"):
        assert needed in names, needed

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], tmp_path, env)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel],
         tmp_path, env)
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path, env)
                .strip())
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "project_dependencies.pth").write_text("\n".join(sorted(deps)) + "\n")

    work = tmp_path / "work"  # outside the checkout: nothing of it on the path
    work.mkdir()
    where = json.loads(_run([python, "-c", "import json, align2act, shield, mpc, align2act.core.config as c; "
                             "print(json.dumps([m.__file__ for m in (align2act, shield, mpc, c)]))"], work, env))
    for path in where:
        assert Path(path).resolve().is_relative_to(site.resolve()), where
    # the named configs a command loads, from the installed package
    _run([python, "-c", "from align2act.pipeline import load_pipeline_config as f; import mpc; "
          "[f(n) for n in ('default', 'no_llm', 'llm_only', 'no_mpc')]; "
          "assert mpc.MPCConfig.from_yaml('casadi').backend == 'fatrop'"], work, env)

    script = venv / "bin" / "align2act"  # the console script the wheel declares
    assert script.is_file()
    out = _run([script, "simulate", "--scenario", "handbuilt/straight_lead_car", "--planner", "rules",
                "--out", work / "rules"], work, env)
    metrics = json.loads((work / "rules" / "metrics.json").read_text())
    assert metrics["planner"] == "rules" and metrics["planner_failures"] == 0, out
    assert metrics["metrics"]["cls"] > 0.9

    # The embedded LLM on a short cut of the same scenario (1 s: one LLM call on a CPU, not fifteen).
    from align2act.scenario_io import save_scenario
    from align2act.scenarios.registry import get_scenario

    short = work / "short.a2a.npz"
    save_scenario(dataclasses.replace(get_scenario("handbuilt/straight_lead_car"), num_iterations=10), short)
    out = _run([script, "simulate", "--scenario", short, "--planner", "align2act", "--out", work / "llm"], work, env)
    metrics = json.loads((work / "llm" / "metrics.json").read_text())
    assert metrics["planner"] == "align2act" and metrics["planner_failures"] == 0, out
    assert metrics["num_iterations"] == 10
