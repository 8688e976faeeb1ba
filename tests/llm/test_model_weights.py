"""Model folders load only from safetensors; a truncated, weight-less or pickled folder is a ValueError
naming the file (never torch.load of a pickle)."""

import json
import os
import shutil
from pathlib import Path

import pytest

from align2act.llm.default import EMBEDDED_DIR
from align2act.llm.model import check_model_folder, load_model


@pytest.fixture()
def folder(tmp_path) -> Path:
    if not (EMBEDDED_DIR / "model.safetensors").is_file():
        pytest.skip("this build ships no embedded model")
    dst = tmp_path / "model"
    shutil.copytree(EMBEDDED_DIR, dst)
    return dst


def test_the_embedded_model_passes(folder):
    assert check_model_folder(folder) == folder
    model, tok = load_model(folder)
    assert model.num_parameters() > 0 and len(tok) > 0


def test_truncated_weights_are_named(folder):
    w = folder / "model.safetensors"
    os.truncate(w, w.stat().st_size // 2)
    with pytest.raises(ValueError,
                       match=r"model\.safetensors: truncated: its tensors need \d+ bytes, the file has \d+"):
        load_model(folder)


def test_garbage_header_is_named(folder):
    (folder / "model.safetensors").write_bytes((10 ** 12).to_bytes(8, "little") + b"{}")
    with pytest.raises(ValueError, match=r"model\.safetensors: not a readable safetensors file"):
        load_model(folder)


def test_weightless_folder(folder):
    (folder / "model.safetensors").unlink()
    with pytest.raises(ValueError, match=r"no model\.safetensors weights$"):
        load_model(folder)


def test_pickled_weights_are_refused_not_loaded(folder, tmp_path):
    # A pickle that would create a file if torch.load ran it: it must never be unpickled.
    marker = tmp_path / "pwned"
    (folder / "model.safetensors").unlink()
    payload = (b"\x80\x02cbuiltins\nexec\nX" + len(f"open({str(marker)!r}, 'w')".encode()).to_bytes(4, "little")
               + f"open({str(marker)!r}, 'w')".encode() + b"\x85R.")
    (folder / "pytorch_model.bin").write_bytes(payload)
    with pytest.raises(ValueError, match=r"pytorch_model\.bin is refused: pickled weights can run code"):
        load_model(folder)
    assert not marker.exists()


def test_index_listing_a_missing_shard(folder):
    (folder / "model.safetensors").rename(folder / "model-00001-of-00002.safetensors")
    (folder / "model.safetensors.index.json").write_text(json.dumps({"weight_map": {
        "a": "model-00001-of-00002.safetensors", "b": "model-00002-of-00002.safetensors"}}))
    with pytest.raises(ValueError, match=r"model-00002-of-00002\.safetensors: missing"):
        load_model(folder)


@pytest.mark.parametrize("text, message", [(None, "no config.json"), ("{not json", "config.json: not readable JSON"),
                                           ("[1, 2]", "config.json: expected a JSON object")])
def test_config_problems(folder, text, message):
    if text is None:
        (folder / "config.json").unlink()
    else:
        (folder / "config.json").write_text(text)
    with pytest.raises(ValueError, match=message):
        load_model(folder)


def test_adapter_must_be_safetensors(folder, tmp_path):
    adapter = tmp_path / "adapter"
    adapter.mkdir()
    (adapter / "adapter_model.bin").write_bytes(b"\x80\x02N.")
    with pytest.raises(ValueError, match=r"has no adapter_model\.safetensors \(adapter_model\.bin is refused"):
        load_model(folder, adapter=adapter)
