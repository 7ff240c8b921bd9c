"""The whole config: one frozen dataclass per section, each declared by the package it tunes, and
`load_config`, which builds it from config/default.yaml and what the user gives."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autoland.ardrone.params import LinkParams
from autoland.config import DEFAULT_CONFIG_PATH, ConfigError, build_section, deep_merge, read_yaml_mapping
from autoland.control.params import ControlParams
from autoland.estimation.params import EstimatorParams
from autoland.record.params import RecordParams
from autoland.sim.params import SimParams
from autoland.sim.server_params import ServerParams
from autoland.station.params import StationParams
from autoland.trials.params import TrialsParams
from autoland.vision.params import CameraParams, MarkerParams, VisionParams


@dataclass(frozen=True)
class AutolandConfig:
    camera: CameraParams
    marker: MarkerParams
    vision: VisionParams
    estimator: EstimatorParams
    control: ControlParams
    sim: SimParams
    link: LinkParams
    server: ServerParams
    record: RecordParams
    station: StationParams
    trials: TrialsParams


def load_config(
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    base: Mapping[str, Any] | None = None,
    base_name: str = "base config",
) -> AutolandConfig:
    """The effective config: default.yaml, then `base`, then the user file `path`, then `overrides`
    (CLI flags).

    `base` is a whole config written by another version, such as the one a recording holds
    (`Recording.config()`): its keys this version no longer knows are left out. `base_name` names
    it in errors when no user file is given."""
    merged = read_yaml_mapping(DEFAULT_CONFIG_PATH)
    source = str(DEFAULT_CONFIG_PATH)
    if base:
        merged = deep_merge(merged, _known_only(merged, base))
        source = base_name
    if path is not None:
        merged = deep_merge(merged, read_yaml_mapping(path))
        source = str(path)
    if overrides:
        merged = deep_merge(merged, overrides)
    try:
        config: AutolandConfig = build_section(AutolandConfig, merged, "")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return config


def _known_only(defaults: Mapping[str, Any], other: Mapping[str, Any]) -> dict[str, Any]:
    """`other` without the keys `defaults` does not have, at every depth."""
    out: dict[str, Any] = {}
    for key, value in other.items():
        if key in defaults:
            if isinstance(value, Mapping) and isinstance(defaults[key], Mapping):
                out[key] = _known_only(defaults[key], value)
            else:
                out[key] = value
    return out
