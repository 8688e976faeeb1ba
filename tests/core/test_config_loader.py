"""The one config loader (align2act.core.config): types, ranges, unknown keys, overlays, files, names.

The fuzz tests at the end throw random mappings and random YAML at every config of the project: each must
give a valid config or one ConfigError, never another exception.
"""

import dataclasses
import enum
import math
import pickle
from dataclasses import dataclass, field
from typing import Literal

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mpc
import shield
from align2act.core.config import (
    ConfigError,
    dotted,
    from_mapping,
    load,
    named_configs,
    overlay,
    read_yaml,
    resolve,
    setting,
    validate,
    yaml_value,
)
from align2act.llm.config import GenerationConfig, LoraSettings, TrainConfig
from align2act.llm.prompt import PromptConfig
from align2act.pipeline.config import PipelineConfig


class Colour(enum.Enum):
    RED = 1
    GREEN = 2


@dataclass(frozen=True)
class Inner:
    gain: float = setting(1.0, gt=0)
    on: bool = True


@dataclass
class Outer:
    __config_dir__ = "testkind"

    dt: float = setting(0.1, gt=0, le=1)
    steps: int = setting(8, ge=1)
    name: str = "x"
    label: str | None = None
    offsets: tuple[float, ...] = setting((0.0,), min_len=1)
    pair: tuple[int, int] = (1, 2)
    tags: list[str] = field(default_factory=list)
    weights: dict[str, float] = field(default_factory=dict)
    mode: Literal["a", "b"] = "a"
    colour: Colour = Colour.RED
    limit: float = setting(math.inf, gt=0, allow_inf=True)
    inner: Inner = field(default_factory=Inner)
    maybe: Inner | None = None
    partial: dict = setting(default_factory=dict, overlay_of=Inner)

    def __post_init__(self) -> None:
        validate(self)
        if self.name == "bad":
            raise ConfigError("may not be 'bad'", key="name", value=self.name)


def _err(cls, data, **kw) -> str:
    with pytest.raises(ConfigError) as info:
        from_mapping(cls, data, **kw)
    text = str(info.value)
    assert "\n" not in text
    return text


def test_values_are_converted_and_overlaid_on_the_defaults():
    c = from_mapping(Outer, {"dt": 1, "offsets": [1, -2.5], "pair": [3, 4], "inner": {"gain": 2}, "mode": "b",
                             "colour": "green", "weights": {"a": 1}, "maybe": {}, "partial": {"gain": 3}})
    assert c.dt == 1.0 and isinstance(c.dt, float) and c.offsets == (1.0, -2.5) and c.pair == (3, 4)
    assert c.inner == Inner(gain=2.0) and c.mode == "b" and c.colour is Colour.GREEN and c.weights == {"a": 1.0}
    assert c.maybe == Inner() and c.partial == {"gain": 3.0} and c.steps == 8 and c.limit == math.inf
    base = from_mapping(Outer, {"inner": {"gain": 5, "on": False}})
    again = overlay(base, {"inner": {"on": True}})  # nested keys overlay the base, not the class defaults
    assert again.inner == Inner(gain=5.0, on=True)
    assert from_mapping(Outer, {"label": None}).label is None


@pytest.mark.parametrize("data, words", [
    ({"inner": {"on": "no"}}, ["inner.on", "true or false", "'no'"]),
    ({"inner": {"on": 1}}, ["inner.on", "true or false", "1"]),
    ({"steps": 2.0}, ["steps", "an integer", "2.0"]),
    ({"steps": True}, ["steps", "an integer", "True"]),
    ({"dt": "0.1"}, ["dt", "a number", "'0.1'"]),
    ({"dt": 0}, ["dt", "greater than 0", "0.0"]),
    ({"dt": 2}, ["dt", "at most 1", "2.0"]),
    ({"dt": math.nan}, ["dt", "finite", "nan"]),
    ({"dt": 10 ** 400}, ["dt", "finite"]),
    ({"offsets": []}, ["offsets", "must not be empty", "()"]),
    ({"offsets": [0.0, math.inf]}, ["offsets[1]", "finite", "inf"]),
    ({"offsets": "1 2"}, ["offsets", "a list"]),
    ({"pair": [1]}, ["pair", "2 values"]),
    ({"tags": [1]}, ["tags[0]", "a string"]),
    ({"weights": {"a": "x"}}, ["weights.a", "a number"]),
    ({"mode": "c"}, ["mode", "one of 'a', 'b'"]),
    ({"colour": "blue"}, ["colour", "one of red, green"]),
    ({"inner": True}, ["inner", "a mapping of Inner keys"]),
    ({"inner": {"gian": 1}}, ["inner.gian", "did you mean 'gain'"]),
    ({"gain": 1}, ["gain", "belongs under 'inner.gain'"]),
    ({"partial": {"gain": -1}}, ["partial.gain", "greater than 0"]),
    ({"partial": {"nope": 1}}, ["partial.nope", "unknown key"]),
    ({"name": "bad"}, ["name", "may not be 'bad'"]),  # a check of __post_init__, located
    ({"name": None}, ["name", "a string", "None"]),
    ({3: 1}, ["keys must be strings"]),
])
def test_each_wrong_value_is_one_error_naming_key_and_value(data, words):
    text = _err(Outer, data, source="f.yaml")
    assert text.startswith("f.yaml: ")
    for w in words:
        assert w in text, text


def test_a_top_level_that_is_not_a_mapping_and_the_prefix_of_nested_files():
    assert "a mapping of Outer keys" in _err(Outer, [1, 2])
    assert _err(Inner, {"gain": 0}, prefix="stage.inner").startswith("stage.inner.gain: must be greater")


def test_ranges_are_checked_when_built_in_code_too():
    with pytest.raises(ConfigError, match="dt: must be greater than 0"):
        Outer(dt=0.0)
    with pytest.raises(ValueError, match="proposals.lateral_offsets|lateral_offsets: must not be empty"):
        shield.ShieldConfig(proposals=dataclasses.replace(shield.ShieldConfig().proposals, lateral_offsets=()))


def test_yaml_files_names_and_paths(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("dt: 1e-2\ninner:\n  gain: 2.0e+1\n")  # YAML 1.2 floats, which PyYAML reads as strings
    c = load(Outer, f)
    assert c.dt == 0.01 and c.inner.gain == 20.0
    f.write_text("dt: 0.2\ndt: 0.3\n")
    with pytest.raises(ConfigError, match="duplicate key 'dt'"):
        load(Outer, f)
    f.write_text("dt: [1,\n")
    with pytest.raises(ConfigError, match=r"c.yaml: not valid YAML: .* line"):
        load(Outer, f)
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping at the top level"):
        read_yaml(f)
    f.write_text("")
    assert load(Outer, f) == Outer()
    f.write_text("dt: .inf\n")
    assert str(pytest.raises(ConfigError, load, Outer, f).value) == f"{f}: dt: must be a finite number, got inf"
    with pytest.raises(ConfigError, match="no such file"):
        load(Outer, tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="no testkind config of that name"):
        load(Outer, "nosuchname")
    assert load(Outer, "default") == Outer()  # "default" without a file: the dataclass defaults
    assert load(Outer, None) == Outer() and load(Outer, {"steps": 3}).steps == 3


def test_named_configs_ship_in_the_package():
    assert set(named_configs("pipeline")) >= {"default", "no_llm", "llm_only", "no_mpc"}
    assert "casadi" in named_configs("mpc") and "embedded_cpu" in named_configs("train")
    assert resolve("pipeline", "no_llm").name == "no_llm.yaml"


def test_every_shipped_file_holds_only_what_differs_from_the_defaults():
    """Two sources of truth no more: a key a named config sets to the default value is a leftover."""
    classes = {"pipeline": PipelineConfig, "mpc": mpc.MPCConfig, "train": TrainConfig}

    def repeated(cls, data, where):
        default = cls()
        for key, value in data.items():
            current = getattr(default, key)
            if dataclasses.is_dataclass(current) and isinstance(value, dict):
                yield from repeated(type(current), value, f"{where}{key}.")
            elif from_mapping(cls, {key: value}) == default:
                yield where + key

    for kind, cls in classes.items():
        for name in named_configs(kind):
            data = read_yaml(resolve(kind, name))
            assert not list(repeated(cls, data, "")), (kind, name)
            load(cls, name)


def test_errors_pickle_and_helpers():
    e = ConfigError("must be x", key="a.b", value=3, source="f.yaml")
    assert str(pickle.loads(pickle.dumps(e))) == "f.yaml: a.b: must be x, got 3"
    assert dotted({"lora.rank": 8, "lr": 1.0}) == {"lora": {"rank": 8}, "lr": 1.0}
    with pytest.raises(ConfigError, match="both as a value and as a mapping"):
        dotted({"lora": 1, "lora.rank": 8})
    assert yaml_value("1e-3") == 0.001 and yaml_value("{rank: 8}") == {"rank": 8}


# ------------------------------------------------------------------------------------------------ fuzz

PROJECT_CONFIGS = [shield.ShieldConfig, mpc.MPCConfig, PipelineConfig, PromptConfig, GenerationConfig,
                   LoraSettings, TrainConfig]

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 30, 10 ** 30), st.floats(),
                     st.text(max_size=8), st.sampled_from(["no", "false", "true", "1", "osqp", "fatrop", "all"]))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                       max_leaves=12)


def _keys_of(cls, depth=0):
    """Every key path of a config with its default, so the fuzzer hits real keys (not only unknown ones)."""
    out = []
    default = cls()
    for f in dataclasses.fields(cls):
        value = getattr(default, f.name)
        out.append(([f.name], value))
        if depth < 2 and dataclasses.is_dataclass(value):
            out += [([f.name] + sub, v) for sub, v in _keys_of(type(value), depth + 1)]
    return out


def _near(default):
    """Values like the default (often valid), its type's edge cases, and type swaps."""
    if isinstance(default, bool):
        return st.one_of(st.booleans(), st.sampled_from(["no", "false", 0, 1]))
    if isinstance(default, int):
        return st.one_of(st.integers(-3, 5000), st.sampled_from([2.0, "3", None]))
    if isinstance(default, float):
        return st.one_of(st.floats(-20, 200), st.sampled_from([0.0, -1.0, math.inf, math.nan, "abc", 1]))
    if isinstance(default, str):
        return st.sampled_from([default, "", "osqp", "fatrop", "short", "ego", "all", 3])
    if isinstance(default, tuple):
        element = _near(default[0]) if default else _scalars
        return st.one_of(st.lists(element, max_size=4), st.just(list(default)))
    return _values


@st.composite
def _mappings(draw, cls):
    data: dict = {}
    keys = _keys_of(cls) + [(["unknown_key"], None)]
    for _ in range(draw(st.integers(0, 4))):
        path, default = draw(st.sampled_from(keys))
        if dataclasses.is_dataclass(default):
            continue  # its keys are drawn on their own
        node = data
        for part in path[:-1]:
            node = node.setdefault(part, {}) if isinstance(node.get(part, {}), dict) else {}
        node[path[-1]] = draw(_near(default) if draw(st.integers(0, 3)) else _values)
    return data


def _valid_or_config_error(cls, build):
    try:
        config = build()
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    assert isinstance(config, cls)
    validate(config)


@pytest.mark.parametrize("cls", PROJECT_CONFIGS, ids=lambda c: c.__name__)
@settings(suppress_health_check=[HealthCheck.too_slow], max_examples=80)
@given(data=st.data())
def test_fuzz_mappings_give_a_config_or_one_config_error(cls, data):
    mapping = data.draw(_mappings(cls))
    _valid_or_config_error(cls, lambda: from_mapping(cls, mapping, source="fuzz.yaml"))


def test_a_key_with_a_control_character_is_named_on_one_line():
    # found by the fuzz test above: a YAML key "\n" under a nested section
    with pytest.raises(ConfigError) as err:
        from_mapping(TrainConfig, {"model_config": {"\n": None}}, source="fuzz.yaml")
    assert "\n" not in str(err.value) and "model_config.\\n" in str(err.value)


@pytest.mark.parametrize("cls", [shield.ShieldConfig, PipelineConfig, TrainConfig], ids=lambda c: c.__name__)
@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture], max_examples=60)
@given(data=st.data())
def test_fuzz_yaml_text_gives_a_config_or_one_config_error(cls, data, tmp_path):
    mapping = data.draw(_mappings(cls))
    text = yaml.safe_dump(mapping, allow_unicode=True) if data.draw(st.booleans()) else \
        data.draw(st.text(alphabet=st.sampled_from(list("ab:-[]{}&*!|>'\"#,. \n0123456789e")), max_size=60))
    f = tmp_path / "fuzz.yaml"
    f.write_text(text, encoding="utf-8")
    _valid_or_config_error(cls, lambda: load(cls, f))
