"""Every float key of the config is finite and inside a range its schema declares."""

from __future__ import annotations

import dataclasses
import math
import types
import typing

import pytest

from autoland.config import DEFAULT_CONFIG_PATH, ConfigError, build_section, deep_merge, read_yaml_mapping
from autoland.control.params import ControlParams
from autoland.params import AutolandConfig, load_config

HOSTILE_YAML = (".inf", "-.inf", ".nan", "1.0e+308")


def _dataclass_of(tp: typing.Any) -> typing.Any:
    if dataclasses.is_dataclass(tp):
        return tp
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)]
        return inner[0] if inner else None
    return None


def _is_float(tp: typing.Any) -> bool:
    return tp is float or (typing.get_origin(tp) is tuple and float in typing.get_args(tp))


def float_fields(cls: type, data: dict, path: tuple[str, ...] = ()):
    """(key path, field, default value) of every float or tuple-of-float field reachable in `data`."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if f.name not in data:
            continue
        value = data[f.name]
        nested = _dataclass_of(tp)
        if nested is not None and isinstance(value, dict):
            yield from float_fields(nested, value, (*path, f.name))
        elif typing.get_origin(tp) is dict and dataclasses.is_dataclass(typing.get_args(tp)[1]):
            for name, item in value.items():
                yield from float_fields(typing.get_args(tp)[1], item, (*path, f.name, name))
        elif _is_float(tp):
            yield (*path, f.name), f, value


DEFAULTS = read_yaml_mapping(DEFAULT_CONFIG_PATH)
FLOAT_FIELDS = list(float_fields(AutolandConfig, DEFAULTS))


def _override(path: tuple[str, ...], value) -> dict:
    mapping: dict = {path[-1]: value}
    for key in reversed(path[:-1]):
        mapping = {key: mapping}
    return mapping


def _build(merged: dict):
    return build_section(AutolandConfig, merged, "")


def test_the_walk_finds_every_section():
    keys = {".".join(path) for path, _, _ in FLOAT_FIELDS}
    assert len(keys) > 250
    for key in ("control.predictive.kp", "camera.fx_px", "link.land_timeout_s", "trials.profiles.default.noise_scale"):
        assert key in keys


def test_the_defaults_build():
    _build(DEFAULTS)


@pytest.mark.parametrize("path, field, default", FLOAT_FIELDS, ids=[".".join(p) for p, _, _ in FLOAT_FIELDS])
def test_every_float_field_declares_a_finite_range_holding_its_default(path, field, default):
    lo, hi = field.metadata.get("min"), field.metadata.get("max")
    assert lo is not None and hi is not None, f"{'.'.join(path)}: no declared range"
    assert math.isfinite(lo) and math.isfinite(hi) and lo < hi
    for value in default if isinstance(default, list) else [default]:
        assert lo <= value <= hi


@pytest.mark.parametrize("path, field, default", FLOAT_FIELDS, ids=[".".join(p) for p, _, _ in FLOAT_FIELDS])
def test_every_float_field_refuses_non_finite_and_huge_values(path, field, default):
    key = ".".join(path)
    for bad in (math.inf, -math.inf, math.nan, 1e308, -1e308):
        value = [bad, *default[1:]] if isinstance(default, list) else bad
        with pytest.raises(ConfigError) as info:
            _build(deep_merge(DEFAULTS, _override(path, value)))
        message = str(info.value)
        assert "\n" not in message
        assert message.startswith(key), message
        if not math.isfinite(bad):
            shown = "nan" if math.isnan(bad) else repr(bad)
            assert message.endswith(f"got {shown}"), message
            assert "finite" in message and ("[" in message or "(" in message), message
        else:
            assert repr(bad) in message, message


@pytest.mark.parametrize("text", HOSTILE_YAML)
def test_yaml_infinities_in_a_user_file_are_refused_in_one_line(tmp_path, text):
    user = tmp_path / "mine.yaml"
    user.write_text(f"control:\n  predictive:\n    kp: {text}\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(user)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{user}: control.predictive.kp: "), message
    if text == "1.0e+308":
        assert message.endswith("must be <= 1000, got 1e+308"), message
    else:
        assert "must be a finite number in (0, 1000]" in message, message


def test_an_infinite_timeout_is_refused_with_its_range(tmp_path):
    user = tmp_path / "mine.yaml"
    user.write_text("control:\n  failsafe:\n    link_lost_timeout_s: .inf\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"control\.failsafe\.link_lost_timeout_s: must be a finite number "
                       r"in \(0, 3600\], got inf$"):
        load_config(user)


def test_an_infinite_element_of_a_list_is_refused():
    with pytest.raises(ConfigError, match=r"^marker_guess_m: must be a finite number in \[-100, 100\], got inf$"):
        build_section(ControlParams, {**DEFAULTS["control"], "marker_guess_m": [math.inf, 0.0]}, "")
