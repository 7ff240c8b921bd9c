"""The DESCEND state's controller (the paper's eq. 28 and Figure 9), with what it latches per descent:
the precision-height stop, descending blind after an early loss, the one recovery climb of a
marker lost high, the level flight of the last centimetres, the progress watch."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from autoland.control.machine import Go
from autoland.control.params import ControlParams
from autoland.control.perception import Percept
from autoland.control.pid import Pid
from autoland.control.states import State
from autoland.control.strategy import Strategy


@dataclass(frozen=True)
class DescentCommand:
    """One descent tick: horizontal demand in G and climb (fractions of the maxima); `steer_yaw`:
    the yaw PID may run (Figure 7's reference point is valid)."""

    demand_g: np.ndarray
    climb: float
    steer_yaw: bool


@dataclass(frozen=True)
class MarkerLost:
    """The marker is lost while descending and not expected to be: the marker-lost failsafe."""


class DescentController:
    def __init__(self, control: ControlParams, strategy: Strategy):
        self.control = control
        self.phases = control.phases
        self.strategy = strategy
        self.traits = strategy.traits
        # Eq. 28; clamped at the strategy's own descent limit (the paper's output_limit for
        # slicing and pid; predictive descends faster high up).
        self.pid = Pid(dataclasses.replace(control.descent, output_limit=self.traits.descent_limit))
        self.precision_done = False  # the descent's stop at precision_height_m happened (once a flight)
        self.blind_early = False  # lost below the precision height, centred: descending blind
        self.recover_since: float | None = None  # lost high and off-centre at this time: steering back
        self.recovered = False  # one recovery per descent
        self.levelled = False  # below level_below_m in this descent: flown level to the cut
        self.progress = (0.0, math.inf)  # last time the descent sank descend_progress_m, and the height then
        self.evidence = control.evidence
        self.started = (0.0, math.inf)  # (time, height) this descent began
        self.cuts_refused = 0  # ticks the height said "cut" but the rest of the evidence did not
        self.refusal = ""  # why, the last time

    def enter(self, now_s: float, height_m: float | None) -> None:
        self.pid.reset()
        self.progress = (now_s, math.inf if height_m is None else height_m)
        self.started = self.progress
        self.levelled = False
        self.recover_since = None
        self.recovered = False

    def blind(self, p: Percept) -> bool:
        """Below blind_height_m the marker no longer fits in the image; below the precision
        height a marker lost while descending centred is taken as the same (its edge left the
        view a little early), not as a failsafe."""
        if p.below_blind_height:
            return True
        return (
            p.height_m is not None
            and p.last_fix is not None
            and (p.height_m <= self.phases.precision_height_m or self.recovered)  # a recovery may climb past it
            and p.marker_lost
            and self.blind_early
        )

    def hold_radius_m(self, height_m: float, scale: float) -> float:
        hold = self.phases.descent_hold_radius_m * scale
        if height_m <= self.phases.precision_height_m:
            hold = min(self.traits.precision_radii_cap_m[1], hold)
        return hold

    def step(self, now_s: float, p: Percept) -> DescentCommand | Go | MarkerLost:
        ph, traits, strategy = self.phases, self.traits, self.strategy
        assert p.height_m is not None and p.nav is not None, "DESCEND needs an estimate"
        height = p.height_m
        own = strategy.descend(p.situation(self.blind(p)))  # the px4 / ardupilot baselines' own descent
        if own is not None:
            cut = self.touchdown(now_s, p, ultrasound=False)
            if cut is not None:
                return cut
            if own.lost:
                return MarkerLost()
            return DescentCommand(own.demand_g, own.climb, steer_yaw=False)
        if not p.marker_lost:
            self.blind_early = False
            self.recover_since = None
        elif not self.blind_early and height <= ph.precision_height_m:
            # Lost low down: go on blind if the last fix had it centred.
            self.blind_early = self._error_m(p) <= ph.blind_early_radius_m
            if self.blind_early and traits.lost_high_recover_s > 0 and not self.recovered and (
                    height > traits.lost_high_height_m
                    or (height > ph.blind_height_m and self._error_m(p) > traits.lost_high_radius_m)):
                # Lost this high, or off-centre, the marker's edge left the view: descending
                # blind from here drifts for a second or more (the misses of docs/results.md);
                # steer back and climb to see it whole again (once: then blind as before).
                self.recover_since = now_s
                self.recovered = True
        blind = self.blind(p)
        if not blind and p.marker_lost:
            return MarkerLost()
        if self.recover_since is not None and now_s - self.recover_since > traits.lost_high_recover_s:
            self.recover_since = None  # not seen again: descend blind after all
        recovering = blind and self.recover_since is not None
        lowest = min(height, p.nav.height_m)  # the fused height lags the ultrasound near the floor
        cut = self.touchdown(now_s, p, ultrasound=True)
        if cut is not None:
            return cut
        error = self._error_m(p)
        scale = p.scale
        if not self.precision_done and height <= ph.precision_height_m:
            self.precision_done = True
            if traits.verifies_at_precision_height:
                return Go(State.CENTRE, f"precision centring at {height:.2f} m (error {error:.3f} m)")
        if error > ph.recentre_radius_m * scale and not blind:
            return Go(State.CENTRE, f"off-centre {error:.3f} m > {ph.recentre_radius_m * scale:.3f} m: re-centring")
        if height <= self.progress[1] - ph.descend_progress_m:
            self.progress = (now_s, height)
        elif now_s - self.progress[0] > ph.descend_stall_s and not blind:
            # Held between the no-descent and the re-centre radii (a draught against the hold):
            # measure and re-centre rather than wait for the mission timeout.
            return Go(State.CENTRE, f"descent stalled at {height:.2f} m for {ph.descend_stall_s:g} s "
                                    f"(error {error:.3f} m): re-centring")
        demand = strategy.hold(p.situation(blind))
        if recovering:
            # Back up towards the precision height (the wider view), easing off over its last 10 cm.
            climb = traits.lost_high_climb_command * max(0.0, min(1.0, (ph.precision_height_m - height) / 0.1))
        elif blind:
            climb = -ph.blind_descent_command
        elif error > self.hold_radius_m(height, scale):  # no descent while off-centre
            climb = -ph.vertical_brake * p.vz_m_s
        else:
            climb = self.pid.update(traits.descent_target_m, height, now_s, p.vz_m_s)
            # Slow down smoothly between the acceptance radius and the no-descent radius.
            radius, hold = ph.centre_radius_m * scale, ph.descent_hold_radius_m * scale
            if height <= ph.precision_height_m:
                cap_radius, cap_hold = traits.precision_radii_cap_m
                radius, hold = min(cap_radius, radius), min(cap_hold, hold)
            slow = 1.0 if error <= radius or hold <= radius else (hold - error) / (hold - radius)
            limit = traits.descent_limit * slow
            if height <= ph.precision_height_m:
                limit = min(limit, traits.precision_descent_command)
            climb = max(-limit, min(limit, climb))
        self.levelled = self.levelled or lowest < ph.level_below_m  # latched: the ultrasound is noisy there
        if self.levelled:
            # Level, but still trimmed: dropping a learnt trim of a few hundredths accelerates
            # the drone by cm/s within the last half second (measured).
            demand = strategy.feed_forward() if ph.level_keeps_trim else np.zeros(2)
        return DescentCommand(demand, climb, steer_yaw=p.reference_point_valid)

    def touchdown(self, now_s: float, p: Percept, ultrasound: bool) -> Go | None:
        """TOUCHDOWN when the evidence agrees: the fused height below the cut height, or (with
        `ultrasound`, as the fused height lags it near the floor) the last accepted reading below
        it and the one before no more than `confirm_margin_m` above it; and the readings of the
        last `ground_effect_window_s` inside the ground-effect zone, enough time since the descent
        began, no recent marker fix higher than the fastest descent allows."""
        e, cut_height = self.evidence, self.control.cut_height_m
        assert p.height_m is not None
        confirmed = (ultrasound and len(p.heights) >= 2 and p.heights[-1][1] < cut_height
                     and p.heights[-2][1] < cut_height + e.confirm_margin_m)
        # The fused height alone can be pulled down by one plausible-looking low reading: the
        # two newest accepted readings must agree with it too.
        fused = p.height_m < cut_height and all(h < cut_height + e.confirm_margin_m for _, h in p.heights[-2:])
        if not (fused or confirmed):
            return None
        height = min(p.height_m, p.heights[-1][1]) if confirmed else p.height_m
        refusal = self._refusal(now_s, p)
        if refusal is not None:
            self.cuts_refused += 1
            self.refusal = f"height {height:.3f} m < {cut_height:g} m but {refusal}"
            return None
        return Go(State.TOUCHDOWN, f"height {height:.3f} m < {cut_height:g} m")

    def _refusal(self, now_s: float, p: Percept) -> str | None:
        """What contradicts a touchdown now (None: nothing)."""
        e, cut_height = self.evidence, self.control.cut_height_m
        if p.heights:
            last_t = p.heights[-1][0]
            zone = [h for t, h in p.heights if t >= last_t - e.ground_effect_window_s]
            if max(zone) >= e.ground_effect_height_m:
                return f"the ultrasound read {max(zone):.2f} m within {e.ground_effect_window_s:g} s"
        t0, h0 = self.started
        needed_s = (h0 - cut_height) / e.max_descent_speed_m_s
        if math.isfinite(needed_s) and now_s - t0 < needed_s:
            return f"{now_s - t0:.2f} s since the descent began at {h0:.2f} m (at least {needed_s:.2f} s)"
        fix = p.last_fix
        if fix is not None:
            fix_height = float(fix.camera_position_g_m[2])
            lowest = fix_height - e.max_descent_speed_m_s * max(0.0, now_s - fix.t_capture_s)
            if lowest > cut_height + e.vision_margin_m:
                return f"vision saw the marker from {fix_height:.2f} m {now_s - fix.t_capture_s:.2f} s ago"
        return None

    def _error_m(self, p: Percept) -> float:
        error = p.error_m(self.blind(p))
        assert error is not None
        return error
