"""The restricted unpickler bounds what it allocates: tiny hostile pickles that would take gigabytes are
refused with a clear error, and the process's peak memory stays small (measured in a subprocess)."""

import collections
import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from align2act.importers.safe_pickle import (
    PickleTooLargeError,
    UnsafePickleError,
    check_opcodes,
    safe_load,
    safe_loads,
)

REPO = Path(__file__).resolve().parents[2]

# Each would allocate >= 2 GB through the plain C unpickler with this allow-list.
HOSTILE = {
    "bytearray": b"\x80\x04cbuiltins\nbytearray\nJ\xff\xff\xff\x7f\x85R.",  # bytearray(2**31 - 1): 41 bytes
    "bytes": b"\x80\x04cbuiltins\nbytes\nJ\xff\xff\xff\x7f\x85R.",
    "set_of_range": b"\x80\x04cbuiltins\nset\ncbuiltins\nrange\nJ\x00\x00\x00\x04\x85R\x85R.",  # 2**26 ints
    "memo_index": b"\x80\x02Nr\x00\x00\x00\x10.",  # LONG_BINPUT 2**28: the C memo table grows to 2**29 slots
    "memo_index_text": b"(Np268435456\n.",  # protocol 0 PUT
    "ndarray_shape": (b"\x80\x04cnumpy\nndarray\n(J\x00\x00\x00\x40J\x00\x00\x00\x01tcnumpy\ndtype\n"
                      b"(X\x02\x00\x00\x00f8"
                      b"tR\x86R."),  # ndarray((2**30, 2**24), float64)
    "reconstruct_shape": (b"\x80\x04cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nJ\x00\x00\x00\x40\x85"
                          b"X\x01\x00\x00\x00b\x87R."),  # _reconstruct(ndarray, (2**30,), 'b')
    "reconstructor": (b"\x80\x02ccopyreg\n_reconstructor\ncbuiltins\nbytearray\ncbuiltins\nbytearray\n"
                      b"J\xff\xff\xff\x7f\x87R."),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_pickles_are_refused(name):
    with pytest.raises(PickleTooLargeError, match="refused"):
        safe_loads(HOSTILE[name], f"<{name}>")


def test_errors_name_the_file(tmp_path):
    path = tmp_path / "bomb.pkl"
    path.write_bytes(HOSTILE["bytearray"])
    with pytest.raises(PickleTooLargeError, match=r"bomb\.pkl: bytearray\(2147483647\) asks for 2147483647 bytes"):
        safe_load(path)


def test_still_refuses_unsafe_globals_first():
    with pytest.raises(UnsafePickleError, match="os.system"):
        safe_loads(b"\x80\x04cos\nsystem\nX\x04\x00\x00\x00true\x85R.")


@pytest.mark.parametrize("data, why", [
    (b"\x80\x04N", "no STOP"), (b"\x80\x04\xffN.", "unknown opcode"), (b"\x80\x04X\xff\xff\x00\x00ab.", "truncated"),
    (b"\x80\x02T\xff\xff\xff\xffab.", "negative length"),
])
def test_malformed_opcodes_are_pickle_errors(data, why):
    with pytest.raises(pickle.UnpicklingError):
        check_opcodes(data)


@pytest.mark.parametrize("proto", [3, 4])
def test_plain_data_still_round_trips(proto):
    obj = {"a": np.arange(5.0), "b": [1, 2, (3, 4)], "c": {1, 2}, "d": frozenset([3]), "e": bytearray(b"xy"),
           "g": range(4), "h": collections.OrderedDict(a=1), "i": collections.defaultdict(int, {1: 2}),
           "j": np.float32(2.5), "k": np.zeros((2, 3), np.int16).T, "m": 10 ** 30, "s": np.array(["ab", "c"]),
           "t": np.zeros(0), "u": slice(1, 2), "big": np.ones(300_000)}
    back = safe_loads(pickle.dumps(obj, proto))
    assert repr({k: v for k, v in back.items() if k != "big"}) == repr({k: v for k, v in obj.items() if k != "big"})
    assert back["i"].default_factory is int
    np.testing.assert_array_equal(back["big"], obj["big"])


def test_real_scenarionet_files_load(shared_dir):
    files = sorted((shared_dir / "data").glob("scenarionet*/**/*.pkl"))
    assert files
    for f in files:
        data = safe_load(f)
        assert isinstance(data, dict) and "tracks" in data, f


_PEAK = """
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))  # a regression fails here, not on the machine
from align2act.importers.safe_pickle import safe_loads
data = bytes.fromhex(sys.argv[1])
try:
    safe_loads(data)
    outcome = "loaded"
except Exception as exc:
    outcome = type(exc).__name__
print(json.dumps({"outcome": outcome, "peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def _peak(data: bytes) -> dict:
    out = subprocess.run([sys.executable, "-c", _PEAK, data.hex()], cwd=REPO, capture_output=True, text=True,
                         check=False,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_peak_memory_stays_small():
    base = _peak(pickle.dumps({"a": 1}, 4))
    assert base["outcome"] == "loaded"
    for name in ("bytearray", "set_of_range", "memo_index", "reconstruct_shape"):
        got = _peak(HOSTILE[name])
        assert got["outcome"] == "PickleTooLargeError", (name, got)
        grew_mb = (got["peak_kb"] - base["peak_kb"]) / 1024
        assert grew_mb < 64, f"{name}: peak grew by {grew_mb:.0f} MB"
