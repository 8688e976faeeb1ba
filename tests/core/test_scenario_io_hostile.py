"""Hand-made hostile and broken `.a2a.npz` files: each gives one clear error naming the file, the field and
the value, and none makes the loader allocate more than the file's declared, bounded contents."""

import io
import json
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from align2act.scenario_io import ScenarioFormatError, load_scenario, save_scenario
from align2act.scenarios.registry import get_scenario
from align2act.vehicle import PACIFICA
from tests.builders import archive_members as _members
from tests.builders import npy_bytes as _npy

REPO = Path(__file__).resolve().parents[2]
SCENARIO = "handbuilt/straight_lead_car"


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> Path:
    return save_scenario(get_scenario(SCENARIO), tmp_path_factory.mktemp("valid") / "s")




def _write(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _with_header(valid: Path, tmp_path: Path, edit) -> Path:
    members = _members(valid)
    header = json.loads(np.load(io.BytesIO(members["header.npy"])).tobytes())
    header = edit(header)
    members["header.npy"] = _npy(np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
    return _write(tmp_path / "edited.a2a.npz", members)


def _set(key, value, sub=None):
    def edit(h):
        (h[sub] if sub else h)[key] = value
        return h
    return edit


# ------------------------------------------------------------------------------------ vehicle parameters


@pytest.mark.parametrize("field, value, message", [
    ("width", -2.0, r"header\.vehicle\.width: must be > 0 \(got -2\.0\)"),
    ("wheelbase", 0, r"header\.vehicle\.wheelbase: must be > 0 \(got 0\.0\)"),
    ("length", float("inf"), r"header\.vehicle\.length: must be finite"),
    ("height", "tall", r"header\.vehicle\.height'?: expected a number \(got 'tall'\)"),
    ("rear_axle_to_rear_bumper", -0.5, r"header\.vehicle\.rear_axle_to_rear_bumper: must be >= 0 \(got -0\.5\)"),
    ("rear_axle_to_rear_bumper", 6.0, r"rear_axle_to_rear_bumper: must be shorter than the length"),
    ("wheelbase", 9.0, r"header\.vehicle\.wheelbase: the front axle must lie inside the body"),
    ("max_speed", 30.0, r"header\.vehicle\.max_speed'?: unknown vehicle parameter"),
])
def test_vehicle_parameters_are_validated_on_load(valid, tmp_path, field, value, message):
    path = _with_header(valid, tmp_path, _set(field, value, "vehicle"))
    with pytest.raises(ScenarioFormatError, match=message) as err:
        load_scenario(path)
    assert str(path) in str(err.value)


def test_vehicle_json_infinity_is_refused(valid, tmp_path):
    # json.dumps writes float("inf") as Infinity, which json.loads reads back
    path = _with_header(valid, tmp_path, _set("width", float("-inf"), "vehicle"))
    with pytest.raises(ScenarioFormatError, match="header.vehicle.width: must be finite"):
        load_scenario(path)


@pytest.mark.parametrize("changes, message", [
    ({"width": -2.0}, r"VehicleParameters\.width: must be > 0 \(got -2\.0\)"),
    ({"wheelbase": 0.0}, r"VehicleParameters\.wheelbase: must be > 0 \(got 0\.0\)"),
    ({"length": float("nan")}, r"VehicleParameters\.length: must be finite"),
    ({"width": True}, r"VehicleParameters\.width: must be a number \(got True\)"),
])
def test_vehicle_parameters_are_validated_in_the_constructor(changes, message):
    # the vehicle checks itself when built (core.vehicle); the Scenario constructor checks again for any
    # other vehicle dataclass it is handed
    sc = get_scenario(SCENARIO)
    with pytest.raises(ValueError, match=message):
        replace(sc, vehicle=replace(PACIFICA, **changes))


def test_the_pacifica_passes():
    sc = get_scenario(SCENARIO)
    assert replace(sc, vehicle=PACIFICA).vehicle == PACIFICA


# ------------------------------------------------------------------------------------------- the header


@pytest.mark.parametrize("edit, message", [
    (lambda h: [h], r"field 'header': expected a JSON object, got list"),
    (lambda h: "text", r"field 'header': expected a JSON object, got str"),
    (_set("start_index", 1e6), r"header\.start_index'?: expected an integer \(got 1000000\.0\)"),
    (_set("start_index", "20"), r"header\.start_index'?: expected an integer \(got '20'\)"),
    (_set("start_index", 20.5), r"header\.start_index'?: expected an integer \(got 20\.5\)"),
    (_set("start_index", 10 ** 6), r"scenario\.start_index: 1000000 outside 0\.\.\d+"),
    (_set("start_index", -1), r"scenario\.start_index: -1 outside"),
    (_set("num_iterations", True), r"header\.num_iterations'?: expected an integer \(got True\)"),
    (_set("dt", 0), r"scenario\.dt: must be a finite number > 0 \(got 0\)"),
    (_set("lanes", {"a": 1}), r"field 'header\.lanes': expected a list"),
    (lambda h: {**h, "lanes": [7] + h["lanes"][1:]}, r"field 'header\.lanes\[0\]': expected a JSON object \(got 7\)"),
    (lambda h: {**h, "lanes": [{**h["lanes"][0], "id": "x"}] + h["lanes"][1:]},
     r"field 'header\.lanes\[0\]\.id': expected an integer \(got 'x'\)"),
    (lambda h: {**h, "lanes": h["lanes"] + h["lanes"][:1]}, r"member 'lane_center_offsets': declared shape"),
    (_set("route", ["x"]), r"field 'header\.route': expected a JSON object"),
    (_set("metadata", [1]), r"field 'header\.metadata': expected a JSON object"),
])
def test_bad_headers_give_one_clear_error(valid, tmp_path, edit, message):
    path = _with_header(valid, tmp_path, edit)
    with pytest.raises(ScenarioFormatError, match=message):
        load_scenario(path)


def test_deeply_nested_header_is_refused(valid, tmp_path):
    members = _members(valid)
    members["header.npy"] = _npy(np.frombuffer(b"[" * 100_000 + b"]" * 100_000, dtype=np.uint8))
    with pytest.raises(ScenarioFormatError, match="field 'header'"):
        load_scenario(_write(tmp_path / "deep.a2a.npz", members))


# ------------------------------------------------------------------------------------------ the members


def _huge_shape_header(shape: tuple, dtype: str = "<f8") -> bytes:
    """A .npy header that declares `shape` followed by only a few bytes of data."""
    head = {"descr": dtype, "fortran_order": False, "shape": shape}
    text = repr(head).encode("latin1")
    text += b" " * (63 - (len(text) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text + b"\x00" * 64


@pytest.mark.parametrize("member, shape, message", [
    ("ego_states.npy", (10 ** 9, 11), r"member 'ego_states': declared shape \(1000000000, 11\) does not fit"),
    ("timestamps.npy", (10 ** 9,), r"member 'timestamps': declared shape \(1000000000,\) does not fit"),
    ("agent_states.npy", (2 ** 40, 1, 5), r"member 'agent_states': declared shape"),
    ("lane_center_points.npy", (10 ** 12, 2), r"member 'lane_center_points': declared shape"),
    ("drivable_offsets.npy", (10 ** 12,), r"member 'drivable_offsets': declared shape"),
])
def test_a_member_declaring_a_huge_shape_is_refused_before_reading(valid, tmp_path, member, shape, message):
    members = _members(valid)
    members[member] = _huge_shape_header(shape, "<i8" if "offsets" in member else "<f8")
    with pytest.raises(ScenarioFormatError, match=message):
        load_scenario(_write(tmp_path / "huge.a2a.npz", members))


def test_member_data_shorter_than_declared_is_refused(valid, tmp_path):
    members = _members(valid)
    ts = np.load(io.BytesIO(members["timestamps.npy"]))
    members["timestamps.npy"] = _npy(ts)[:-8]
    with pytest.raises(ScenarioFormatError,
                       match=r"member 'timestamps': declares \d+ bytes of data but the archive holds"):
        load_scenario(_write(tmp_path / "short.a2a.npz", members))


@pytest.mark.parametrize("member, value, message", [
    ("ego_states.npy", np.zeros((3, 11), dtype=object), r"not a \.npy array|unexpected dtype"),
    ("agent_ids.npy", np.array(["a"]), r"member 'agent_ids': unexpected dtype"),
    ("ego_valid.npy", np.zeros(5, np.float64), r"member 'ego_valid': unexpected dtype"),
    ("lane_center_offsets.npy", None, r"member 'lane_center_offsets': must run from 0 up to"),
])
def test_member_dtypes_and_offsets_are_checked(valid, tmp_path, member, value, message):
    members = _members(valid)
    if value is None:  # offsets that point past the points array
        offsets = np.load(io.BytesIO(members[member]))
        offsets[-1] += 1000
        value = offsets
    buf = io.BytesIO()
    np.lib.format.write_array(buf, value, allow_pickle=True)
    members[member] = buf.getvalue()
    with pytest.raises(ScenarioFormatError, match=message):
        load_scenario(_write(tmp_path / "typed.a2a.npz", members))


@pytest.mark.parametrize("name", ["extra.npy", "../evil.npy", "header.txt", "dir/ego_states.npy"])
def test_unknown_members_are_refused(valid, tmp_path, name):
    members = _members(valid)
    members[name] = b"\x00" * 16
    with pytest.raises(ScenarioFormatError, match=r"unknown archive member"):
        load_scenario(_write(tmp_path / "extra.a2a.npz", members))


def test_duplicate_member_is_refused(valid, tmp_path):
    members = _members(valid)
    path = tmp_path / "dup.a2a.npz"
    with zipfile.ZipFile(path, "w") as z:
        for n, d in members.items():
            z.writestr(n, d)
        with pytest.warns(UserWarning, match="Duplicate name"):
            z.writestr("timestamps.npy", members["timestamps.npy"])
    with pytest.raises(ScenarioFormatError, match="appears twice"):
        load_scenario(path)


_PEAK = """
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))  # a regression fails here, not on the machine
from align2act.scenario_io import load_scenario
try:
    load_scenario(sys.argv[1])
    outcome = "loaded"
except Exception as exc:
    outcome = type(exc).__name__ + ": " + str(exc)[-160:]
print(json.dumps({"outcome": outcome, "peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def _peak(path: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", _PEAK, str(path)], cwd=REPO, capture_output=True, text=True,
                         check=False,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_zip_bomb_members_cost_no_memory(valid, tmp_path):
    """A ~1 MB file whose extra member inflates to 1 GB, and one whose `ego_states` member does: the first is
    refused by name, the second by its declared shape, both before decompression."""
    members = _members(valid)
    zeros = np.zeros(1 << 27)  # 1 GiB of float64 zeros, deflated to ~1 MB
    bomb = tmp_path / "bomb.a2a.npz"
    _write(bomb, {**members, "padding.npy": _npy(zeros)})
    assert bomb.stat().st_size < 3 << 20
    shaped = tmp_path / "shaped.a2a.npz"
    _write(shaped, {**members, "ego_states.npy": _npy(zeros.reshape(-1, 8)[:, :1].repeat(11, 1)[: 1 << 23])})
    del zeros
    base = _peak(valid)
    assert base["outcome"] == "loaded", base
    for path, expected in ((bomb, "unknown archive member 'padding.npy'"),
                           (shaped, "member 'ego_states': declared shape")):
        got = _peak(path)
        assert "ScenarioFormatError" in got["outcome"] and expected in got["outcome"], got
        grew_mb = (got["peak_kb"] - base["peak_kb"]) / 1024
        assert grew_mb < 64, f"{path.name}: peak grew by {grew_mb:.0f} MB"
