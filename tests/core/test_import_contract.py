"""The layering of the three packages, as CI checks it: the import-linter contracts in pyproject.toml pass,
and importing the packages (and the core alone) pulls in nothing heavy."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _lint_imports() -> str | None:
    beside = Path(sys.executable).parent / "lint-imports"
    return str(beside) if beside.is_file() else shutil.which("lint-imports")


def test_import_contracts_hold():
    pytest.importorskip("importlinter")
    exe = _lint_imports()
    if exe is None:
        pytest.skip("lint-imports not on PATH")
    run = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 broken" in run.stdout and "BROKEN" not in run.stdout
    # the five layering contracts were all checked (none silently dropped by a config typo)
    for name in ("align2act.core imports nothing else", "shield and mpc use nothing of align2act",
                 "shield and mpc are independent", "never import the LLM stack", "only the nuPlan importer"):
        assert name in run.stdout, (name, run.stdout)


def _modules_after(code: str) -> set[str]:
    run = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return set(run.stdout.split())


HEAVY = {"torch", "transformers", "peft", "nuplan"}


def test_importing_the_packages_does_not_import_torch():
    loaded = _modules_after("import align2act, shield, mpc\nimport align2act.cli, align2act.pipeline.planner")
    assert {"shield", "mpc", "align2act.cli"} <= loaded  # the imports did happen
    assert not HEAVY & {m.split(".")[0] for m in loaded}


def test_the_core_alone_imports_only_numpy():
    loaded = _modules_after("import align2act.core.frames, align2act.core.geometry, align2act.core.polyline, "
                            "align2act.core.types, align2act.core.vehicle")
    ours = {m for m in loaded if m.split(".")[0] in ("align2act", "shield", "mpc")}
    # core.jit: the polyline projection is a compiled loop, compiled (and numba imported) on its first call
    assert ours == {"align2act", "align2act.core", "align2act.core.frames", "align2act.core.geometry",
                    "align2act.core.jit", "align2act.core.polyline", "align2act.core.types",
                    "align2act.core.vehicle"}
    assert not {"scipy", "shapely", "torch", "numba"} & {m.split(".")[0] for m in loaded}
