"""The margins of predictive's horizontal loop on each trial's drawn drone, flown as the station
flew it after identification (and, for comparison, as the configured drone without it).

From a trial record (`autoland trials --json`): its identification block holds, per constant, the
value the station used and the simulated truth. The loop model and its margins are
control/scheduling.py's; what the prediction leaves uncovered is `residual_delay_s` (the nominal
drone's, docs/control.md) plus the difference between the true extra delay and the covered one.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable
from dataclasses import dataclass

from autoland.control.scheduling import (
    LoopMargins,
    command_scale,
    extra_loop_delay_s,
    gain_factor,
    pd_loop_margins,
)
from autoland.params import AutolandConfig

RESIDUAL_DELAY_S = 0.05  # docs/control.md, "Margins": the nominal drone's uncovered delay
CONSTANTS = ("dead_time_s", "tilt_gain_rad", "tilt_time_constant_s", "velocity_gain_m_s", "velocity_time_constant_s")


class MarginsInputError(ValueError):
    """A trial record without the identification this needs."""


@dataclass(frozen=True)
class DroneLoop:
    """One drawn drone's loop: gains, plant and uncovered delay, and its margins."""

    kp: float
    kd: float
    plant_gain_m_s: float
    velocity_time_constant_s: float
    uncovered_delay_s: float
    margins: LoopMargins


def _values(record: dict) -> tuple[dict[str, float], dict[str, float]]:
    identification = record.get("identification")
    if not isinstance(identification, dict):
        raise MarginsInputError(f"trial {record.get('index')}: no identification block")
    used: dict[str, float] = {}
    truth: dict[str, float] = {}
    for name in CONSTANTS:
        entry = identification.get(name)
        if not isinstance(entry, dict) or entry.get("truth") is None or entry.get("value") is None:
            raise MarginsInputError(f"trial {record.get('index')}: identification.{name} lacks value or truth")
        for key, into in (("value", used), ("truth", truth)):
            number = entry[key]
            if isinstance(number, bool) or not isinstance(number, int | float) or not 1e-3 <= number <= 1e3:
                raise MarginsInputError(f"trial {record.get('index')}: identification.{name}.{key} = {number!r}: "
                                        "not a number in [0.001, 1000]")
            into[name] = float(number)
    return used, truth


def drone_loop(record: dict, config: AutolandConfig, identified: bool = True,
               residual_delay_s: float = RESIDUAL_DELAY_S) -> DroneLoop:
    """The loop on the record's true drone, with the station's adaptation to what it identified
    (`identified`), or with none (the configured drone: scale 1, no extra delay, f = 1)."""
    control, adaptation = config.control, config.control.adaptation
    nominal = config.estimator.identification.nominal
    used, truth = _values(record)
    true_extra = (truth["dead_time_s"] - control.command_delay_s
                  + truth["tilt_time_constant_s"] - nominal.tilt_time_constant_s)
    nominal_delay_s = control.command_delay_s + nominal.tilt_time_constant_s
    if identified and adaptation.enabled:
        scale = command_scale(nominal.tilt_gain_rad, used["tilt_gain_rad"], adaptation.command_scale_range)
        covered = extra_loop_delay_s(used["dead_time_s"], used["tilt_time_constant_s"], control.command_delay_s,
                                     nominal.tilt_time_constant_s, adaptation.max_extra_delay_s)
        f = gain_factor(covered, nominal_delay_s, adaptation.min_gain_factor, adaptation.schedule_gains)
    else:
        scale, covered, f = 1.0, 0.0, 1.0
    p = control.predictive
    kp, kd = p.kp * f * f, p.kd * f
    plant_gain = truth["velocity_gain_m_s"] * truth["tilt_gain_rad"] * scale  # small-angle K sin(tilt)
    uncovered = residual_delay_s + abs(true_extra - covered)
    tau_v = truth["velocity_time_constant_s"]
    return DroneLoop(kp, kd, plant_gain, tau_v, uncovered, pd_loop_margins(kp, kd, plant_gain, tau_v, uncovered))


@dataclass(frozen=True)
class MarginsSummary:
    drones: int
    unstable: int
    phase_margin_deg: tuple[float, float, float]  # worst, 5th percentile, median (stable ones)
    gain_margin_db: tuple[float, float, float]
    crossover_rad_s: tuple[float, float]  # lowest, highest


def _percentile(sorted_values: list[float], fraction: float) -> float:
    return sorted_values[min(len(sorted_values) - 1, int(math.floor(fraction * len(sorted_values))))]


def summarise(loops: Iterable[DroneLoop]) -> MarginsSummary:
    loops = list(loops)
    if not loops:
        raise MarginsInputError("no trial records")
    stable = [loop.margins for loop in loops if loop.margins.stable]
    if not stable:
        return MarginsSummary(len(loops), len(loops), (math.nan,) * 3, (math.nan,) * 3, (math.nan, math.nan))
    phase = sorted(m.phase_margin_deg for m in stable)
    gain = sorted(m.gain_margin_db for m in stable)
    crossover = [m.crossover_rad_s for m in stable]
    return MarginsSummary(
        drones=len(loops),
        unstable=len(loops) - len(stable),
        phase_margin_deg=(phase[0], _percentile(phase, 0.05), statistics.median(phase)),
        gain_margin_db=(gain[0], _percentile(gain, 0.05), statistics.median(gain)),
        crossover_rad_s=(min(crossover), max(crossover)),
    )
