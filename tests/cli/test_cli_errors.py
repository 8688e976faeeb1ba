"""Every expected failure of the CLI is one line on stderr, `align2act: error: ...`, naming the file, the
field and the value, with exit status 2 and no traceback (each case with a hand-made input)."""

import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from align2act.cli import main
from align2act.scenario_io import save_scenario
from align2act.scenarios.registry import get_scenario
from tests.builders import archive_members as _members
from tests.builders import npy_bytes as _npy

REPO = Path(__file__).resolve().parents[2]
SCENARIO = "handbuilt/straight_lead_car"


def run(argv, capsys) -> tuple[int, str]:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    return rc, err


def assert_one_line(rc: int, err: str, *needles: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("align2act: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> Path:
    return save_scenario(get_scenario(SCENARIO), tmp_path_factory.mktemp("cli") / "s")




def _rewrite(valid: Path, out: Path, header_edit=None, **replace: bytes) -> Path:
    members = _members(valid)
    if header_edit is not None:
        header = json.loads(np.load(io.BytesIO(members["header.npy"])).tobytes())
        members["header.npy"] = _npy(np.frombuffer(json.dumps(header_edit(header)).encode(), dtype=np.uint8))
    members.update(replace)
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for n, d in members.items():
            z.writestr(n, d)
    return out


@pytest.mark.parametrize("edit, needles", [
    (lambda h: [h], ("header", "expected a JSON object, got list")),
    (lambda h: {**h, "start_index": 1e6}, ("header.start_index", "1000000.0")),
    (lambda h: {**h, "start_index": "20"}, ("header.start_index", "'20'")),
    (lambda h: {**h, "start_index": 20.5}, ("header.start_index", "20.5")),
    (lambda h: {**h, "vehicle": {**h["vehicle"], "width": -2.0}}, ("header.vehicle.width", "-2.0")),
    (lambda h: {**h, "vehicle": {**h["vehicle"], "wheelbase": 0}}, ("header.vehicle.wheelbase", "got 0")),
])
def test_bad_scenario_headers(valid, tmp_path, capsys, edit, needles):
    bad = _rewrite(valid, tmp_path / "bad.a2a.npz", edit)
    rc, err = run(["simulate", "--scenario", bad, "--out", tmp_path / "o"], capsys)
    assert_one_line(rc, err, str(bad), *needles)
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_member_declaring_a_huge_shape(valid, tmp_path, capsys):
    head = repr({"descr": "<f8", "fortran_order": False, "shape": (10 ** 9, 11)}).encode()
    head += b" " * (63 - (len(head) + 10) % 64) + b"\n"
    npy = b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head + b"\x00" * 88
    bad = _rewrite(valid, tmp_path / "huge.a2a.npz", **{"ego_states.npy": npy})
    rc, err = run(["scenarios", "render", bad, "--out", tmp_path / "x.png"], capsys)
    assert_one_line(rc, err, str(bad), "ego_states", "(1000000000, 11)")


def test_render_with_huge_coordinates(valid, tmp_path, capsys):
    members = _members(valid)
    pts = np.load(io.BytesIO(members["lane_center_points.npy"])) + 1.7e308
    bad = _rewrite(valid, tmp_path / "far.a2a.npz", **{"lane_center_points.npy": _npy(pts)})
    rc, err = run(["scenarios", "render", bad, "--out", tmp_path / "x.png"], capsys)
    assert_one_line(rc, err, str(bad), "lane_center_points", "coordinate beyond", "1.7e+308")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("argv_tail, needles", [
    (["evaluate", "--limit", "0"], ("--limit", "(got 0)")),
    (["evaluate", "--limit", "-1"], ("--limit", "(got -1)")),
    (["evaluate", "--limit", "2.5"], ("--limit", "'2.5'")),
    (["simulate", "--scenario", SCENARIO, "--max-agents", "-1"], ("--max-agents", "(got -1)")),
    (["simulate", "--scenario", SCENARIO, "--max-agents", "0"], ("--max-agents", "(got 0)")),
    (["data", "build", "--out", "x.jsonl", "--max-agents", "-1"], ("--max-agents", "(got -1)")),
    (["scenarios", "render", SCENARIO, "--out", "x.png", "--frame", "-3"], ("--frame", "(got -3)")),
])
def test_bad_numbers_are_refused_by_the_parser(tmp_path, capsys, argv_tail, needles):
    argv = list(argv_tail)
    if argv[0] in ("evaluate", "simulate"):
        argv += ["--out", str(tmp_path / "o")]
    rc, err = run(argv, capsys)
    assert_one_line(rc, err, *needles)


@pytest.mark.parametrize("command", [["simulate", "--scenario", SCENARIO], ["evaluate"], ["demo"]])
def test_out_naming_an_existing_file(tmp_path, capsys, command):
    f = tmp_path / "taken"
    f.write_text("keep me")
    rc, err = run([*command, "--out", f], capsys)
    assert_one_line(rc, err, "--out", str(f), "existing file")
    assert f.read_text() == "keep me"


def test_out_under_a_file(tmp_path, capsys):
    rc, err = run(["simulate", "--scenario", SCENARIO, "--out", "/dev/null/x"], capsys)
    assert_one_line(rc, err, "--out", "/dev/null/x", "'/dev/null' is a file")


def test_render_out_naming_a_folder(tmp_path, capsys):
    rc, err = run(["scenarios", "render", SCENARIO, "--out", tmp_path], capsys)
    assert_one_line(rc, err, "--out", str(tmp_path), "is a folder")


@pytest.fixture()
def model_copy(tmp_path) -> Path:
    from align2act.llm.default import EMBEDDED_DIR

    if not (EMBEDDED_DIR / "model.safetensors").is_file():
        pytest.skip("this build ships no embedded model")
    dst = tmp_path / "model"
    shutil.copytree(EMBEDDED_DIR, dst)
    return dst


def test_llm_generate_on_a_truncated_model(model_copy, capsys):
    w = model_copy / "model.safetensors"
    os.truncate(w, w.stat().st_size // 3)
    rc, err = run(["llm", "generate", "--scenario", SCENARIO, "--model", model_copy], capsys)
    assert_one_line(rc, err, str(w), "truncated")


def test_llm_generate_on_a_weightless_model(model_copy, capsys):
    (model_copy / "model.safetensors").unlink()
    rc, err = run(["llm", "generate", "--scenario", SCENARIO, "--model", model_copy], capsys)
    assert_one_line(rc, err, str(model_copy), "no model.safetensors weights")


def test_unknown_scenario_id(tmp_path, capsys):
    rc, err = run(["simulate", "--scenario", "handbuilt/no_such_thing", "--out", tmp_path / "o"], capsys)
    assert_one_line(rc, err, "handbuilt/no_such_thing")


def test_missing_scenario_file(tmp_path, capsys):
    rc, err = run(["simulate", "--scenario", tmp_path / "nope.a2a.npz", "--out", tmp_path / "o"], capsys)
    assert_one_line(rc, err, "nope.a2a.npz")


def test_one_line_through_the_real_entry_point(valid, tmp_path):
    """The same through `python -m align2act`: exit status 2, one line, no traceback."""
    bad = _rewrite(valid, tmp_path / "bad.a2a.npz", lambda h: [h])
    out = subprocess.run([sys.executable, "-m", "align2act", "simulate", "--scenario", str(bad), "--out",
                          str(tmp_path / "o")], cwd=REPO, capture_output=True, text=True, timeout=300, check=False)
    assert_one_line(out.returncode, out.stderr, str(bad), "header")


def test_an_unexpected_error_keeps_its_traceback(monkeypatch, tmp_path):
    """A bug (not bad input) is not dressed up as a one-line error."""
    import align2act.commands.simulate as sim

    def boom(_):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(sim, "load_scenario_arg", boom)
    with pytest.raises(ZeroDivisionError):
        main(["simulate", "--scenario", SCENARIO, "--out", str(tmp_path / "o")])
