"""Configuration: YAML in, validated frozen dataclasses out.

`config/default.yaml` is the single source of every gain, threshold and constant. A user file is
a partial override merged onto it. Each package declares the shape of its own section as a
frozen dataclass in its `params.py`; this module only knows how to check a mapping against such
a dataclass, so a mistake is one line naming the file, the key and the value:

    config/mine.yaml: control.approach.kp: expected a number, got 'fast'

Range checks come from field metadata: `field(metadata={"min": 0, "max": 1})`, plus
`"min_exclusive": True` for strict bounds (`POSITIVE`, `NON_NEGATIVE` and `FRACTION` are the common
ones); an enumeration is a `Literal[...]` annotation. `load_config` and the whole `AutolandConfig`
live in autoland/params.py, which imports every package's section.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import yaml

from autoland.errors import AutolandError


class ConfigError(AutolandError, ValueError):
    """A config mistake; str(error) is the whole one-line message."""


# Field metadata shared by the sections: `field(metadata=POSITIVE)`.
POSITIVE: Mapping[str, Any] = MappingProxyType({"min": 0, "min_exclusive": True})
NON_NEGATIVE: Mapping[str, Any] = MappingProxyType({"min": 0})
FRACTION: Mapping[str, Any] = MappingProxyType({"min": 0, "max": 1})
PORT: Mapping[str, Any] = MappingProxyType({"min": 0, "max": 65535})  # 0 = any free port


def _default_config_path() -> Path:
    # Editable install / source checkout: the top-level config/ folder.
    source = Path(__file__).resolve().parents[1] / "config" / "default.yaml"
    if source.is_file():
        return source
    # Wheel install: hatch force-includes config/ as autoland/_config/.
    return Path(__file__).resolve().parent / "_config" / "default.yaml"


DEFAULT_CONFIG_PATH = _default_config_path()


def read_yaml_mapping(path: str | Path) -> dict:
    """Read a YAML file that must hold a mapping; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{where}: {problem}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def deep_merge(base: Mapping, override: Mapping) -> dict:
    """Merge `override` onto `base`; nested mappings merge, everything else replaces."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _type_name(tp: Any) -> str:
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check `value` against the annotation `tp`, converting lists to tuples and ints to floats."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: unexpected value {value!r}")
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if not any(value == choice and type(value) is type(choice) for choice in choices):  # true is not 1
            raise ConfigError(f"{where}: expected one of {', '.join(map(repr, choices))}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin is dict:
        key_tp, value_tp = typing.get_args(tp)
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return {_coerce(k, key_tp, where): _coerce(v, value_tp, f"{where}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return build_section(tp, value, where)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)  # NaN and infinities are refused by _check_range, which names the range
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"{where}: unsupported annotation {tp!r}")  # a bug in a params.py, not user error


def range_text(meta: Mapping) -> str:
    """The declared range of a field as an interval: "[0, 1]", "(0, 3600]", "" when it has none."""
    lo, hi = meta.get("min"), meta.get("max")
    if lo is None and hi is None:
        return ""
    left = "(" if lo is None or meta.get("min_exclusive") else "["
    right = ")" if hi is None else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def _check_range(value: Any, meta: Mapping, where: str) -> None:
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(f"{where}: expected one of {', '.join(map(repr, meta['choices']))}, got {value!r}")
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            declared = range_text(meta)
            raise ConfigError(f"{where}: must be a finite number{' in ' + declared if declared else ''}, got {v!r}")
        lo, hi = meta.get("min"), meta.get("max")
        if lo is not None:
            if meta.get("min_exclusive") and not v > lo:
                raise ConfigError(f"{where}: must be > {lo}, got {v!r}")
            if not meta.get("min_exclusive") and v < lo:
                raise ConfigError(f"{where}: must be >= {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise ConfigError(f"{where}: must be <= {hi}, got {v!r}")


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def build_section(cls: type, data: Any, where: str) -> Any:
    """Build the frozen dataclass `cls` from a mapping, refusing unknown and missing keys."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        raise ConfigError(f"{_join(where, unknown[0])}: unknown key (known: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, field in fields.items():
        key = _join(where, name)
        if name not in data:
            if field.default is not dataclasses.MISSING or field.default_factory is not dataclasses.MISSING:
                continue
            raise ConfigError(f"{key}: missing")
        value = _coerce(data[name], hints[name], key)
        _check_range(value, field.metadata, key)
        kwargs[name] = value
    instance = cls(**kwargs)
    check = getattr(instance, "validate", None)
    if check is not None:
        problem = check()  # cross-field rules: returns "key: message" or None
        if problem:
            raise ConfigError(_join(where, problem))
    return instance


def section_to_dict(section: Any) -> Any:
    """The inverse of build_section, for printing and for recording the effective config."""
    if dataclasses.is_dataclass(section):
        return {f.name: section_to_dict(getattr(section, f.name)) for f in dataclasses.fields(section)}
    if isinstance(section, tuple):
        return [section_to_dict(v) for v in section]
    if isinstance(section, dict):
        return {k: section_to_dict(v) for k, v in section.items()}
    return section
