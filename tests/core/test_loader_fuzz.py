"""Fuzz: mutated real files (byte flips, truncation, header and structure mutation) through the scenario
loader and the ScenarioNet reader give a clear error (a ValueError or OSError, which the CLI prints as one
line) or a valid Scenario; never another exception, and never a large allocation (tracemalloc peak)."""

import io
import json
import pickle
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from align2act.importers.safe_pickle import safe_loads
from align2act.scenario import Scenario
from align2act.scenario_io import load_scenario, save_scenario
from align2act.scenarios.registry import get_scenario

SHARED = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data").resolve()
PICKLES = sorted(SHARED.glob("scenarionet*/**/*.pkl"))
PEAK_LIMIT = 256 << 20  # far above a valid file's needs (a few MB), far below what a bomb asks for

_SETTINGS = settings(max_examples=30, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _check(load, path: Path) -> None:
    tracemalloc.start()
    try:
        try:
            result = load(path)
        except (ValueError, OSError) as exc:  # the CLI's expected failures: one line, exit 2
            assert str(exc), type(exc)
            assert str(path) in str(exc) or path.name in str(exc), f"error does not name the file: {exc}"
        else:
            results = result if isinstance(result, list) else [result]
            assert all(isinstance(r, Scenario) for r in results)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < PEAK_LIMIT, f"peak {peak / 2 ** 20:.0f} MB"


def _flip(data: bytes, draw) -> bytes:
    buf = bytearray(data)
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(buf) - 1))
        buf[i] = draw(st.integers(0, 255))
    return bytes(buf)


def _truncate(data: bytes, draw) -> bytes:
    return data[: draw(st.integers(0, len(data) - 1))]


_JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers(-10 ** 12, 10 ** 12) |
                            st.floats(allow_nan=True) | st.text(max_size=8),
                            lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                                        max_size=3), max_leaves=6)


def _mutate_tree(obj, draw, depth: int = 0):
    """Replace, delete or retype one node somewhere in a JSON-like / ScenarioNet dict tree."""
    if isinstance(obj, dict) and obj and depth < 6:
        key = draw(st.sampled_from(sorted(obj, key=str)))
        action = draw(st.sampled_from(["descend", "descend", "delete", "replace"]))
        out = dict(obj)
        if action == "delete":
            del out[key]
        elif action == "replace":
            out[key] = draw(_JSON_VALUES)
        else:
            out[key] = _mutate_tree(obj[key], draw, depth + 1)
        return out
    if isinstance(obj, list) and obj and depth < 6:
        i = draw(st.integers(0, len(obj) - 1))
        out = list(obj)
        out[i] = _mutate_tree(obj[i], draw, depth + 1)
        return out
    if isinstance(obj, np.ndarray) and obj.size:
        choice = draw(st.sampled_from(["nan", "huge", "reshape", "dtype"]))
        arr = np.array(obj, copy=True)
        if choice == "nan" and arr.dtype.kind == "f":
            arr.reshape(-1)[draw(st.integers(0, arr.size - 1))] = np.nan
        elif choice == "huge" and arr.dtype.kind == "f":
            arr.reshape(-1)[draw(st.integers(0, arr.size - 1))] = 1e300
        elif choice == "reshape":
            arr = arr.reshape(-1)
        else:
            arr = arr.astype(str)
        return arr
    return draw(_JSON_VALUES)


# ------------------------------------------------------------------------------------------- .a2a.npz


@pytest.fixture(scope="module")
def valid_npz(tmp_path_factory) -> bytes:
    path = save_scenario(get_scenario("builtin/starting_left_turn/0"), tmp_path_factory.mktemp("fz") / "s")
    return path.read_bytes()


def _rewrite_header(data: bytes, draw) -> bytes:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        members = {n: z.read(n) for n in z.namelist()}
    header = json.loads(np.load(io.BytesIO(members["header.npy"])).tobytes())
    header = _mutate_tree(header, draw)
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
    members["header.npy"] = buf.getvalue()
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for n, d in members.items():
            z.writestr(n, d)
    return out.getvalue()


@_SETTINGS
@given(data=st.data(), how=st.sampled_from(["flip", "truncate", "header"]))
def test_scenario_loader_fuzz(valid_npz, tmp_path, data, how):
    mutated = {"flip": _flip, "truncate": _truncate, "header": _rewrite_header}[how](valid_npz, data.draw)
    path = tmp_path / "fuzz.a2a.npz"
    path.write_bytes(mutated)
    _check(load_scenario, path)


# -------------------------------------------------------------------------------------- ScenarioNet


@pytest.fixture(scope="module")
def pickles():
    if not PICKLES:
        pytest.skip(f"no ScenarioNet files under {SHARED}")
    return [(p.name, p.read_bytes()) for p in PICKLES]


def _load_scenarionet(path):
    from align2act.importers import load_scenarionet

    return load_scenarionet(path)


@_SETTINGS
@given(data=st.data(), how=st.sampled_from(["flip", "truncate", "structure"]))
def test_scenarionet_reader_fuzz(pickles, tmp_path, data, how):
    name, raw = data.draw(st.sampled_from(pickles))
    if how == "structure":
        tree = safe_loads(raw)
        mutated = pickle.dumps(_mutate_tree(tree, data.draw), protocol=4)
    else:
        mutated = {"flip": _flip, "truncate": _truncate}[how](raw, data.draw)
    path = tmp_path / name
    path.write_bytes(mutated)
    _check(_load_scenarionet, path)
