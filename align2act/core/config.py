"""The one config loader: nested dataclasses built from mappings and YAML files, checked at load.

A config is a dataclass whose fields hold the defaults and, where a value has a range, declare it:
`dt: float = setting(0.1, gt=0)`. `from_mapping(cls, data)` and `load(cls, name_or_path)`:
- check each value against the field's type: a bool only from a real bool (the string "no" is an error,
  not True), an int never from a float, a float never from a string, and finite unless the field allows
  infinity; Optional, Literal, enums (by name), tuples/lists/dicts of typed elements, nested dataclasses;
- reject unknown keys, suggesting the closest known one (also one level down: `llm.temperature` ->
  `llm.generation.temperature`);
- overlay the given keys onto the defaults (or onto a base config), so a file holds only what differs;
- raise one `ConfigError` whose text names the file, the key path (`shield.proposals.lateral_offsets`) and
  the value, on one line.

Ranges are checked whenever a config is built, in code too: each config's `__post_init__` calls
`validate(self)`. Named configs ship inside the package, as `align2act/configs/<kind>/<name>.yaml`; a
dataclass that sets `__config_dir__ = "<kind>"` may be given by such a name (or a file path) where a
mapping would go.

Stdlib and PyYAML only (imported when a file is read): `shield` and `mpc` use it too.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import math
import numbers
import re
import types
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

_NO_VALUE = object()
_PACKAGE = "align2act"  # the package whose `configs/` folder holds the named configs
_META = "config"  # key of a field's metadata that `setting` fills


class ConfigError(ValueError):
    """A config file, key or value is wrong. Its text is one line: `FILE: KEY: what is wrong, got VALUE`."""

    def __init__(self, message: str, *, key: str = "", value: Any = _NO_VALUE, source: str | None = None):
        self.message = " ".join(str(message).split())
        self.key = key
        self.value = value
        self.source = source
        super().__init__(self.message)

    def __str__(self) -> str:
        text = self.message
        if self.value is not _NO_VALUE:
            text += f", got {_show(self.value)}"
        return ": ".join([_printable(p) for p in (self.source, self.key) if p] + [text])

    def __reduce__(self):  # keyword-only arguments: rebuild from them (pickling, multiprocessing)
        return _rebuild_error, (self.message, self.key, self.value, self.source)

    def located(self, prefix: str = "", source: str | None = None) -> ConfigError:
        """The same error with the key under `prefix` and `source` as the file (unless it names one)."""
        if self.source is not None:  # raised while reading another file: its keys are relative to that one
            return self
        return ConfigError(self.message, key=_join(prefix, self.key), value=self.value, source=source)


def _rebuild_error(message, key, value, source) -> ConfigError:
    return ConfigError(message, key=key, value=value, source=source)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _printable(text: str) -> str:
    """`text` with control characters escaped (a key of "\\n" in a YAML file), so the error stays one line."""
    return text if text.isprintable() else repr(text)[1:-1]


def _join(prefix: str, key: str) -> str:
    if not prefix:
        return key
    if not key:
        return prefix
    return prefix + key if key.startswith("[") else f"{prefix}.{key}"


# ------------------------------------------------------------------------------------------ declaring


def setting(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING,
            gt: float | None = None, ge: float | None = None, lt: float | None = None, le: float | None = None,
            min_len: int | None = None, max_len: int | None = None, choices: tuple | None = None,
            allow_inf: bool = False, overlay_of: type | None = None) -> Any:
    """A dataclass field with checks: bounds (`gt`, `ge`, `lt`, `le`; on each element of a sequence),
    sequence lengths, allowed `choices`, `allow_inf` (floats are finite otherwise). `overlay_of=Cls` makes
    a `dict` field hold a checked partial `Cls` (only the keys given), to be overlaid on a `Cls` later."""
    checks = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le), ("min_len", min_len),
                                ("max_len", max_len), ("choices", choices), ("overlay_of", overlay_of))
              if v is not None}
    if allow_inf:
        checks["allow_inf"] = True
    return dataclasses.field(default=default, default_factory=default_factory, metadata={_META: checks})


def validate(config: Any) -> None:
    """Check a config's declared ranges, lengths and choices, and that its floats are finite; call it
    from `__post_init__`. Raises ConfigError naming the field."""
    for name, checks in _field_checks(type(config)):
        _check_value(getattr(config, name), checks, name)


_CHECKS_CACHE: dict[type, tuple] = {}


def _field_checks(cls: type) -> tuple:
    cached = _CHECKS_CACHE.get(cls)
    if cached is None:
        cached = tuple((f.name, f.metadata.get(_META, {})) for f in dataclasses.fields(cls))
        _CHECKS_CACHE[cls] = cached
    return cached


def _check_value(value: Any, checks: Mapping, key: str) -> None:
    if isinstance(value, (tuple, list)) and not checks.get("overlay_of"):
        lo, hi = checks.get("min_len"), checks.get("max_len")
        if lo is not None and len(value) < lo:
            raise ConfigError("must not be empty" if lo == 1 else f"must hold at least {lo} values",
                              key=key, value=value)
        if hi is not None and len(value) > hi:
            raise ConfigError(f"must hold at most {hi} values", key=key, value=value)
        for i, v in enumerate(value):
            _check_value(v, checks, f"{key}[{i}]")
        return
    choices = checks.get("choices")
    if choices is not None and not any(value == c and type(value) is type(c) for c in choices):
        raise ConfigError(f"must be one of {', '.join(map(repr, choices))}", key=key, value=value)
    if isinstance(value, float) and not math.isfinite(value) and not (checks.get("allow_inf") and
                                                                      not math.isnan(value)):
        raise ConfigError("must be a finite number", key=key, value=value)
    bounds = [(op, checks[op]) for op in ("gt", "ge", "lt", "le") if op in checks]
    if not bounds or value is None:
        return
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise ConfigError("must be a number", key=key, value=value)
    for op, bound in bounds:
        ok = {"gt": value > bound, "ge": value >= bound, "lt": value < bound, "le": value <= bound}[op]
        if not ok:
            words = {"gt": "greater than", "ge": "at least", "lt": "less than", "le": "at most"}[op]
            raise ConfigError(f"must be {words} {bound:g}", key=key, value=value)


# -------------------------------------------------------------------------------------------- building


def from_mapping(cls: type, data: Any, *, base: Any = None, source: str | None = None, prefix: str = "") -> Any:
    """A `cls` from a (partial) mapping: its keys overlay `base` (default: the dataclass defaults).

    `source` (a file name) and `prefix` (the key path of `data` in it) only name things in errors."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        hint = " (e.g. {enabled: false})" if isinstance(data, bool) and _has_field(cls, "enabled") else ""
        raise ConfigError(f"must be a mapping of {cls.__name__} keys{hint}", key=prefix, value=data, source=source)
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if not isinstance(key, str):
            raise ConfigError("keys must be strings", key=_join(prefix, _show(key)), source=source)
        if key not in fields:
            raise ConfigError(_unknown(cls, key, fields, hints, prefix), key=_join(prefix, key), source=source)
    kwargs = {}
    for key, value in data.items():
        f = fields[key]
        current = getattr(base, key) if base is not None else _default_of(f)
        kwargs[key] = _convert(hints[key], value, _join(prefix, key), source, current, f.metadata.get(_META, {}))
    try:
        config = dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)
        validate(config)  # also where a dataclass does not call it itself
        return config
    except ConfigError as exc:
        raise exc.located(prefix, source) from None
    except (TypeError, ValueError, ArithmeticError) as exc:  # a cross-field check of the dataclass itself
        raise ConfigError(f"{cls.__name__}: {exc}", key=prefix, source=source) from None


def overlay(config: Any, data: Any, *, source: str | None = None, prefix: str = "") -> Any:
    """A copy of `config` with the keys of the (partial) mapping `data` replaced."""
    return from_mapping(type(config), data, base=config, source=source, prefix=prefix)


def _has_field(cls: type, name: str) -> bool:
    return any(f.name == name for f in dataclasses.fields(cls))


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _unknown(cls: type, key: str, fields: Mapping, hints: Mapping, prefix: str) -> str:
    text = f"unknown key of {cls.__name__}"
    close = difflib.get_close_matches(key, list(fields), n=1, cutoff=0.75)
    nested = [_join(prefix, f"{name}.{key}") for name in fields
              if (c := _dataclass_in(hints[name])) and _has_field(c, key)]
    if close:
        return text + f" (did you mean {close[0]!r}?)"
    if nested:
        return text + f" (it belongs under {nested[0]!r})"
    return text + f"; known: {', '.join(sorted(fields))}"


_HINTS_CACHE: dict[type, dict] = {}


def _type_hints(cls: type) -> dict:
    hints = _HINTS_CACHE.get(cls)
    if hints is None:
        hints = typing.get_type_hints(cls)
        _HINTS_CACHE[cls] = hints
    return hints


def _dataclass_in(tp: Any) -> type | None:
    """The dataclass `tp` is, or is Optional of."""
    if get_origin(tp) in (Union, types.UnionType):
        found = [a for a in get_args(tp) if a is not type(None)]
        tp = found[0] if len(found) == 1 else None
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if tp is type(None):
        return "null"
    if tp in (list, tuple) or origin in (list, tuple):
        return "a list"
    if tp is dict or origin is dict:
        return "a mapping"
    if origin is Literal:
        return f"one of {', '.join(map(repr, get_args(tp)))}"
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return f"a mapping of {tp.__name__} keys"
    if isinstance(tp, type):
        return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(
            tp, f"a {tp.__name__}")
    return str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, key: str, source: str | None, current: Any, checks: Mapping) -> Any:
    """`value` as type `tp`, or a ConfigError naming `key`. `current` is the value it replaces (the base
    of a nested dataclass' overlay)."""
    def fail(what: str) -> ConfigError:
        return ConfigError(f"must be {what}", key=key, value=value, source=source)

    if tp is Any:
        return value
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        options = get_args(tp)
        if value is None:
            if type(None) in options:
                return None
            raise fail(" or ".join(_describe(o) for o in options))
        nullable = len(options) > len(options := [o for o in options if o is not type(None)])
        if len(options) == 1:
            try:
                return _convert(options[0], value, key, source, current, checks)
            except ConfigError as exc:
                if not (nullable and exc.key == key and exc.value is value and exc.message.startswith("must be ")):
                    raise
                raise ConfigError(exc.message + " or null", key=key, value=value, source=source) from None
        for option in options:
            try:
                return _convert(option, value, key, source, current, checks)
            except ConfigError:
                pass
        raise fail(" or ".join(_describe(o) for o in options))
    if origin is Literal:
        allowed = get_args(tp)
        if any(value == a and type(value) is type(a) for a in allowed):
            return value
        raise fail(f"one of {', '.join(map(repr, allowed))}")
    if value is None:
        raise fail(_describe(tp))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if dataclasses.is_dataclass(value) and issubclass(tp, type(value)):  # e.g. a ShieldConfig for a stage
            return tp(**{f.name: getattr(value, f.name) for f in dataclasses.fields(value) if f.init})
        if isinstance(value, str) and getattr(tp, "__config_dir__", None):
            kind = tp.__config_dir__
            try:
                path = resolve(kind, value, relative_to=source)
            except ConfigError:
                names = ", ".join(["default"] + [n for n in named_configs(kind) if n != "default"])
                raise fail(f"a mapping of {tp.__name__} keys, a YAML file path or the name of a {kind} config "
                           f"({names})") from None
            return tp() if path is None else from_mapping(tp, read_yaml(path), source=str(path))
        return from_mapping(tp, value, base=current if isinstance(current, tp) else None, source=source, prefix=key)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if isinstance(value, tp):
            return value
        if isinstance(value, str):
            for member in tp:
                if member.name.lower() == value.lower():
                    return member
        raise fail(f"one of {', '.join(m.name.lower() for m in tp)}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise fail("true or false")
    if tp is int:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            return int(value)
        raise fail("an integer")
    if tp is float:
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            try:
                return float(value)
            except OverflowError:
                raise fail("a finite number") from None
        raise fail("a number")
    if tp is str:
        if isinstance(value, str):
            return value
        raise fail("a string")
    if tp is dict or origin is dict:
        kinds = get_args(tp) or (str, Any)
        if not isinstance(value, Mapping):
            raise fail("a mapping")
        if checks.get("overlay_of"):
            part = checks["overlay_of"]
            built = from_mapping(part, value, source=source, prefix=key)  # checks the keys, types and ranges
            return {k: getattr(built, k) for k in value}
        out = {}
        for k, v in value.items():
            k = _convert(kinds[0], k, key, source, None, {})
            out[k] = _convert(kinds[1], v, _join(key, str(k)), source, None, {})
        return out
    if tp in (tuple, list) or origin in (tuple, list):
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
            raise fail("a list")
        args = get_args(tp)
        if not args:
            kinds = [Any] * len(value)
        elif origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise fail(f"a list of {len(args)} values")
            kinds = list(args)
        else:
            kinds = [args[0]] * len(value)
        items = [_convert(k, v, f"{key}[{i}]", source, None, {}) for i, (k, v) in enumerate(zip(kinds, value))]
        return tuple(items) if (tp is tuple or origin is tuple) else items
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise fail(_describe(tp))
    raise ConfigError(f"has a type the config loader does not know ({tp!r})", key=key, source=source)


# ----------------------------------------------------------------------------------------------- files


def configs_dir(kind: str):
    """The folder (an importlib.resources Traversable) of the named configs of `kind`, inside the package."""
    return resources.files(_PACKAGE).joinpath("configs", kind)


def named_configs(kind: str) -> list[str]:
    """The names of the configs of `kind` that ship with the package."""
    folder = configs_dir(kind)
    if not folder.is_dir():
        return []
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def resolve(kind: str, name_or_path: str | Path, relative_to: str | Path | None = None):
    """A config file: a path that exists (relative to the folder of the file `relative_to`, if given),
    else the named config `align2act/configs/<kind>/<name>.yaml`. None for the name "default" when no
    such file ships (the dataclass defaults are the default)."""
    text = str(name_or_path)
    path = Path(text).expanduser()
    if relative_to is not None and not path.is_absolute():
        beside = Path(str(relative_to)).parent / path
        if beside.is_file():
            return beside
    if path.is_file():
        return path
    if re.fullmatch(r"[A-Za-z0-9_\-]+", text):
        named = configs_dir(kind).joinpath(f"{text}.yaml")
        if named.is_file():
            return named
        if text == "default":
            return None
        known = ", ".join(["default"] + [n for n in named_configs(kind) if n != "default"])
        raise ConfigError(f"no {kind} config of that name (named configs: {known}; or give a YAML file path)",
                          value=text)
    raise ConfigError(f"{kind} config: no such file", value=text)


def read_yaml(path) -> dict:
    """A YAML file's top-level mapping ({} when empty). Duplicate keys are an error; `1e-3` is a float
    (YAML 1.2), not the string PyYAML reads by default."""
    import yaml

    source = str(path)
    try:
        text = path.read_text(encoding="utf-8") if hasattr(path, "read_text") else Path(path).read_text("utf-8")
    except FileNotFoundError:
        raise ConfigError("no such file", source=source) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot be read ({type(exc).__name__}: {exc})", source=source) from None
    try:
        data = yaml.load(text, Loader=_loader())  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"not valid YAML: {problem}{where}", source=source) from None
    except RecursionError:
        raise ConfigError("not valid YAML: nested too deeply", source=source) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("must hold a mapping at the top level", value=data, source=source)
    return data


def load(cls: type, spec: Any = None, *, kind: str | None = None, base: Any = None,
         relative_to: str | Path | None = None) -> Any:
    """A `cls` from `spec`: None (the defaults, or `base`), an instance, a mapping, or a file path / the name
    of a config under `align2act/configs/<kind>/` (`kind` defaults to `cls.__config_dir__`)."""
    if spec is None:
        return base if base is not None else cls()
    if isinstance(spec, cls):
        return spec
    if isinstance(spec, Mapping):
        return from_mapping(cls, spec, base=base)
    if not isinstance(spec, (str, Path)):
        raise ConfigError(f"a {cls.__name__} must be given as a mapping, a file path or a config name",
                          value=spec)
    kind = kind or getattr(cls, "__config_dir__", None) or cls.__name__
    path = resolve(kind, spec, relative_to)
    if path is None:
        return base if base is not None else cls()
    return from_mapping(cls, read_yaml(path), base=base, source=str(path))


def dotted(overrides: Mapping[str, Any]) -> dict:
    """`{"lora.rank": 8}` as `{"lora": {"rank": 8}}` (command-line `--set KEY=VALUE` with nested keys)."""
    out: dict = {}
    for key, value in overrides.items():
        *parents, last = str(key).split(".")
        node = out
        for i, part in enumerate(parents):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError("is set both as a value and as a mapping", key=".".join(parents[:i + 1]))
        node[last] = value
    return out


def yaml_value(text: str, key: str = "") -> Any:
    """One value written in YAML (`0.3`, `1e-3`, `true`, `[1, 2]`, `{rank: 8}`), read as files are."""
    import yaml

    try:
        return yaml.load(text, Loader=_loader())  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ConfigError(f"not a valid YAML value ({getattr(exc, 'problem', None) or exc})", key=key,
                          value=text) from None


_LOADER = None


def _loader():
    global _LOADER
    if _LOADER is None:
        import yaml

        class Loader(yaml.SafeLoader):
            pass

        def mapping(loader, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = loader.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:  # an unhashable key: construct_mapping says so
                    continue
                if duplicate:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}",
                                                            key_node.start_mark)
            return loader.construct_mapping(node, deep=deep)

        Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
        Loader.add_implicit_resolver(
            "tag:yaml.org,2002:float",
            re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))
        _LOADER = Loader
    return _LOADER
