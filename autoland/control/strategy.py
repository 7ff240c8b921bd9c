"""The interface of a landing strategy: how the drone is moved over the marker once vision has it.

A strategy sees a `Situation` (perception.py) and returns a `Horizontal` demand in frame G. What
the state machine needs to know about it is data, its `StrategyTraits`; what it does is six
methods. Pure: the time comes in the situation.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from autoland.control.params import ControlParams, PidGains, StrategyName
from autoland.control.perception import Situation


@dataclass(frozen=True)
class StrategyTraits:
    """What the state machine and the descent read of a strategy."""

    yaw_gains: PidGains  # eq. 27
    approach_limit: float  # the approach PIDs' x, y output limit
    descent_target_m: float  # height setpoint of the descent PID (eq. 28)
    descent_limit: float  # the descent's gaz clamp
    precision_descent_command: float  # the clamp between the precision and the blind heights
    yaw_tolerance_to_descend_rad: float  # CENTRE goes to ALIGN first beyond this yaw error
    halts_on_acquire: bool = True  # ACQUIRE waits for stillness before CENTRE
    concurrent_align: bool = False  # CENTRE also runs the yaw PID while Figure 7 allows it
    # At the precision height, CENTRE is entered to measure (and correct) even if the
    # estimate says centred: the halt's averaged measurement is what the paper trusts.
    verifies_at_precision_height: bool = False
    # DESCEND's (full-speed, no-descent) radii below the precision height are at most these.
    precision_radii_cap_m: tuple[float, float] = (math.inf, math.inf)
    # DESCEND: a marker lost above this height (or above the blind height farther off than the
    # radius) is steered back to while climbing to the precision height at the climb command,
    # for up to this long (0 s: descend blind, the phases' rule).
    lost_high_height_m: float = 0.0
    lost_high_radius_m: float = 0.0
    lost_high_recover_s: float = 0.0
    lost_high_climb_command: float = 0.0
    # The situation carries the estimator's prediction for now + this (None: no prediction).
    prediction_horizon_s: float | None = None
    # Flown on the identified drone (control.adaptation): False for the firmware baselines.
    adapts_to_drone: bool = True

    @classmethod
    def defaults(cls, control: ControlParams, **changes: Any) -> StrategyTraits:
        """The phases' and the paper's values, with `changes`."""
        traits = cls(
            yaw_gains=control.yaw,
            approach_limit=control.approach.output_limit,
            descent_target_m=control.descent_target_m,
            descent_limit=control.descent.output_limit,
            precision_descent_command=control.phases.precision_descent_command,
            yaw_tolerance_to_descend_rad=control.phases.align_tolerance_rad,
        )
        return dataclasses.replace(traits, **changes)


@dataclass(frozen=True)
class Horizontal:
    """Flag 0 hover, or a demand in frame G (fractions of the maximum tilt)."""

    hover: bool
    demand_g: np.ndarray = field(default_factory=lambda: np.zeros(2))
    centred: bool = False  # inside the acceptance radius, still: the strategy's part is done
    note: str = ""

    @classmethod
    def halt(cls, centred: bool = False, note: str = "") -> Horizontal:
        return cls(hover=True, centred=centred, note=note)


@dataclass(frozen=True)
class Descent:
    """A strategy's own DESCEND step (the px4 / ardupilot baselines fly their firmware's descent):
    horizontal demand in frame G and climb, fractions of the maxima, no yaw; or `lost`: the
    target is lost, the autopilot's marker-lost failsafe takes over."""

    demand_g: np.ndarray
    climb: float
    lost: bool = False
    note: str = ""


class Strategy:
    """A landing strategy. Subclasses set `name` and pass their traits to __init__."""

    name: ClassVar[StrategyName]

    def __init__(self, control: ControlParams, **traits: Any):
        self.control = control
        self.phases = control.phases
        self.traits = StrategyTraits.defaults(control, **traits)
        self._still_since: float | None = None

    def reset(self, now_s: float) -> None:
        """Called on entering CENTRE (and ALIGN, DESCEND): forget slots."""

    def on_acquire(self, now_s: float) -> None:
        """Called when the marker is (re)acquired: forget what was learnt about the last one."""

    def centre(self, s: Situation) -> Horizontal:
        raise NotImplementedError

    def hold(self, s: Situation) -> np.ndarray:
        """Horizontal demand while aligning or descending (flag 1: the drone's hover is off)."""
        raise NotImplementedError

    def descend(self, s: Situation) -> Descent | None:
        """The strategy's own descent (the baselines); None: the autopilot's (Figures 8-9)."""
        return None

    def adapt(self, extra_delay_s: float, velocity_model: tuple[float, float] | None,
              nominal_delay_s: float = 0.0) -> None:
        """The identified drone: `extra_delay_s` more (or less) delay than the nominal loop delay
        `nominal_delay_s` (configured command delay plus nominal tilt lag); the command -> velocity
        model (m/s per unit demand, tau_v s) in the strategy's own demand units (commands are
        scaled to the nominal tilt gain)."""

    def feed_forward(self) -> np.ndarray:
        """The learnt part of the hold (frame G) that holds the drone still against a draught, a
        tilt trim error or a residual bias: kept when the last centimetres are flown level."""
        return np.zeros(2)

    def _still_tracker(self, s: Situation, corrected: bool = False) -> bool:
        """True once the drone's speed has stayed under the still threshold for the dwell."""
        if (s.flow_speed_m_s if corrected else s.nav_speed_m_s) < self.phases.still_speed_m_s:
            if self._still_since is None:
                self._still_since = s.now_s
            return s.now_s - self._still_since >= self.phases.still_dwell_s
        self._still_since = None
        return False
