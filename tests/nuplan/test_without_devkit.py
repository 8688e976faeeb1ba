"""Without nuplan-devkit: `align2act.nuplan` says how to install it; the rest of align2act never imports it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_import_without_devkit_names_the_fix():
    # `nuplan` set to None in sys.modules makes its import fail as if it were not installed
    res = run("import sys; sys.modules['nuplan'] = None\n"
              "try:\n    import align2act.nuplan\nexcept ImportError as e:\n    print('ERR', e)\n")
    assert res.returncode == 0, res.stderr
    assert "ERR" in res.stdout and "nuplan-devkit" in res.stdout and "pip install -e" in res.stdout


def test_importer_and_pipeline_import_without_devkit():
    res = run("import sys; sys.modules['nuplan'] = None\n"
              "import align2act.importers.nuplan, align2act.pipeline.planner, align2act.sim\n"
              "print('nuplan' in sys.modules and sys.modules['nuplan'] is not None)")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"


def test_the_nuplan_planner_spec_without_devkit_names_the_fix():
    res = run("import sys; sys.modules['nuplan'] = None\n"
              "from align2act.sim.planners import get_planner\n"
              "try:\n    get_planner('nuplan', config='idm_planner')\nexcept ValueError as e:\n    print('ERR', e)\n")
    assert res.returncode == 0, res.stderr
    assert "ERR" in res.stdout and "nuplan-devkit" in res.stdout
