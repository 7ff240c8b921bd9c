"""The search space of `autoland tune`: config keys with ranges or choices, and the objective's weights.

A space file (YAML):

    parameters:
      control.predictive.kp: {low: 0.5, high: 2.0}             # uniform
      control.approach.ki: {low: 0.0001, high: 0.01, log: true} # log-uniform
      control.slicing.measure_fixes: {low: 3, high: 10, int: true}
      control.touchdown: {choices: [cut, land]}
    objective:              # optional; these are the defaults
      success: 1.0          # per unit of success rate (0..1)
      error_m: 5.0          # subtracted per metre of mean final error
      time_s: 0.005         # subtracted per second of mean landing time

The score of a candidate is `success x rate - error_m x mean error - time_s x mean time`: with the
defaults one landing in 20 more on the marker (0.05) outweighs 1 cm of mean error (0.05), which
outweighs 10 s of landing time. Pure: parses mappings, raises SpaceError with the file, the field
and the value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from autoland.errors import AutolandError


class SpaceError(AutolandError):
    """A space file that cannot be searched."""


@dataclass(frozen=True)
class Parameter:
    key: str  # dotted config key, e.g. control.predictive.kp
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] | None = None


@dataclass(frozen=True)
class ObjectiveWeights:
    success: float = 1.0
    error_m: float = 5.0
    time_s: float = 0.005

    def score(self, success_rate: float, mean_error_m: float, mean_time_s: float) -> float:
        return self.success * success_rate - self.error_m * mean_error_m - self.time_s * mean_time_s


@dataclass(frozen=True)
class SearchSpace:
    parameters: tuple[Parameter, ...]
    weights: ObjectiveWeights


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpaceError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def parse_parameter(key: Any, spec: Any, where: str) -> Parameter:
    if not isinstance(key, str) or not key or any(not part.isidentifier() for part in key.split(".")):
        raise SpaceError(f"{where}: expected a dotted config key such as control.predictive.kp, got {key!r}")
    where = f"{where}.{key}"
    if not isinstance(spec, Mapping):
        raise SpaceError(f"{where}: expected a mapping with low/high or choices, got {spec!r}")
    unknown = set(spec) - {"low", "high", "log", "int", "choices"}
    if unknown:
        raise SpaceError(f"{where}.{sorted(unknown, key=str)[0]}: unknown field")
    if "choices" in spec:
        if set(spec) != {"choices"}:
            raise SpaceError(f"{where}: choices excludes low, high, log and int")
        choices = spec["choices"]
        if not isinstance(choices, list) or len(choices) < 2:
            raise SpaceError(f"{where}.choices: expected a list of at least two values, got {choices!r}")
        return Parameter(key, choices=tuple(choices))
    if "low" not in spec or "high" not in spec:
        raise SpaceError(f"{where}: expected both low and high (or choices)")
    low, high = _number(spec["low"], f"{where}.low"), _number(spec["high"], f"{where}.high")
    log, integer = spec.get("log", False), spec.get("int", False)
    for name, flag in (("log", log), ("int", integer)):
        if not isinstance(flag, bool):
            raise SpaceError(f"{where}.{name}: expected true or false, got {flag!r}")
    if not low < high:
        raise SpaceError(f"{where}: low must be below high, got [{low:g}, {high:g}]")
    if log and low <= 0:
        raise SpaceError(f"{where}.low: a log range must start above 0, got {low:g}")
    if integer and (low != int(low) or high != int(high)):
        raise SpaceError(f"{where}: an int range needs whole bounds, got [{low:g}, {high:g}]")
    return Parameter(key, low=low, high=high, log=log, integer=integer)


def parse_space(document: Any, source: str) -> SearchSpace:
    if not isinstance(document, Mapping):
        raise SpaceError(f"{source}: expected a mapping with `parameters`, got {type(document).__name__}")
    unknown = set(document) - {"parameters", "objective"}
    if unknown:
        raise SpaceError(f"{source}: {sorted(unknown, key=str)[0]}: unknown field")
    parameters = document.get("parameters")
    if not isinstance(parameters, Mapping) or not parameters:
        raise SpaceError(f"{source}: parameters: expected a mapping of at least one config key")
    parsed = tuple(parse_parameter(key, spec, f"{source}: parameters") for key, spec in parameters.items())
    objective = document.get("objective") or {}
    if not isinstance(objective, Mapping):
        raise SpaceError(f"{source}: objective: expected a mapping of weights, got {objective!r}")
    fields = {"success", "error_m", "time_s"}
    for name, value in objective.items():
        if name not in fields:
            raise SpaceError(f"{source}: objective.{name}: unknown field (known: {', '.join(sorted(fields))})")
        if _number(value, f"{source}: objective.{name}") < 0:
            raise SpaceError(f"{source}: objective.{name}: must be >= 0, got {value!r}")
    return SearchSpace(parsed, ObjectiveWeights(**{k: float(v) for k, v in objective.items()}))


def load_space(path: str | Path) -> SearchSpace:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise SpaceError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SpaceError(f"{path}: not YAML: {str(exc).splitlines()[0]}") from None
    return parse_space(document, str(path))


def overlay(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys -> the nested mapping a config overlay (and load_config's overrides) takes."""
    nested: dict[str, Any] = {}
    for key, value in values.items():
        node = nested
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested
