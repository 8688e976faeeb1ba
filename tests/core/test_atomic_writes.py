"""Output files are replaced atomically: a write that fails leaves the previous file whole."""

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

import align2act
from align2act.atomic import atomic_output, write_atomic
from align2act.scenario_io import load_scenario, save_scenario
from align2act.scenarios.registry import get_scenario

SCENARIO = "handbuilt/straight_lead_car"


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_write_atomic_replaces_and_leaves_no_temp(tmp_path):
    target = tmp_path / "results.json"
    write_atomic(target, json.dumps({"score": 1}))
    write_atomic(target, json.dumps({"score": 2}))
    assert json.loads(target.read_text()) == {"score": 2}
    assert _leftovers(tmp_path) == []


def test_failure_inside_the_block_keeps_the_old_file(tmp_path):
    target = tmp_path / "results.json"
    write_atomic(target, '{"score": 0.93}')
    with pytest.raises(RuntimeError, match="half-way"), atomic_output(target) as tmp:
        tmp.write_text('{"score": 0.')  # truncated, as an interrupted dump would leave it
        raise RuntimeError("failed half-way")
    assert target.read_text() == '{"score": 0.93}'
    assert _leftovers(tmp_path) == []


def test_failing_rename_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "summary.md"
    write_atomic(target, "old table\n")

    def full_disk(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OSError, match="No space"):
        write_atomic(target, "new table\n")
    assert target.read_text() == "old table\n"
    assert _leftovers(tmp_path) == []


def test_scenario_save_that_fails_midway_keeps_the_old_file(tmp_path, monkeypatch):
    old = get_scenario(SCENARIO)
    path = save_scenario(old, tmp_path / "s")
    before = path.read_bytes()
    calls = []
    real = np.lib.format.write_array

    def dies_on_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError(5, "Input/output error")
        return real(*args, **kwargs)

    monkeypatch.setattr(np.lib.format, "write_array", dies_on_third)
    with pytest.raises(OSError, match="Input/output"):
        save_scenario(get_scenario("builtin/starting_left_turn/0"), path)
    assert path.read_bytes() == before
    assert load_scenario(path).token == old.token
    assert _leftovers(tmp_path) == []


def test_savefig_through_the_helper_keeps_the_png_suffix(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    with atomic_output(tmp_path / "plot.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path
        fig.savefig(tmp)
    plt.close(fig)
    assert (tmp_path / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# Direct writes that would bypass the helper. save_pretrained writes a folder of files (the model's own
# format) and is not covered.
_DIRECT = re.compile(r"\.write_text\(|\.write_bytes\(|\.savefig\(|np\.savez\w*\(|ZipFile\([^)]*['\"]w['\"]|"
                     r"json\.dump\(|open\([^)]*['\"][wax]b?['\"]|"
                     r"save_file\([^)]*['\"]\w+\.safetensors|anim\.save\(")


def test_every_writer_in_the_package_goes_through_the_helper():
    root = Path(align2act.__file__).parent
    offenders = []
    for py in sorted(root.rglob("*.py")):
        if py.name == "atomic.py":
            continue
        for i, line in enumerate(py.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if _DIRECT.search(code) and "tmp" not in code:
                offenders.append(f"{py.relative_to(root)}:{i}: {line.strip()}")
    assert offenders == []
