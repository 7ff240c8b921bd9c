"""The real-time ground station: the Autopilot flying a drone over an ArDroneLink (or anything
with its interface: the simulated drone's link, the recorder's ReplayDrone).

Threads:
- the link's own (AT sender, navdata, video receive and decode);
- vision: detect + pose on the newest decoded frame (latest frame wins, older ones are dropped);
- actions: the link's blocking calls (takeoff, land, emergency, reset) so the loop never waits;
- the control loop, in the caller's thread: drain navdata and vision results into the autopilot,
  step it, send the PCMD. With `station.control_trigger: frame` (default) it steps as soon as a
  vision result is ready, and at the latest `station.control_period_s` after its last step (so a
  lost marker or a stalled video still gets commands at the paper's rate); with `period` it steps
  at the paper's fixed 41 ms, and a result waits up to one period for its tick.

The autopilot is only ever touched from the control loop, so it needs no lock. Navdata and
vision results are logged when the loop hands them to the autopilot, so a replay can re-deliver
them at the same instants. The latency from a frame's arrival (its last PaVE byte) to the
command computed with it being sent is measured for every processed frame.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from autoland.ardrone.drone_link import DroneLink, VideoFrame
from autoland.ardrone.navdata import Navdata
from autoland.control.autopilot import Autopilot
from autoland.control.operator import OperatorCommand
from autoland.control.outcome import Outcome
from autoland.control.states import State
from autoland.record.messages import (
    control_message,
    estimate_message,
    marker_message,
    navdata_message,
    summary_message,
    transition_message,
)
from autoland.station.core import StationCore, VisionResult, perform
from autoland.station.keys import KEYS_HINT, PAUSED_HINT
from autoland.station.status import format_status
from autoland.station.summary import flight_summary
from autoland.types import FlightAction, NavSample, PilotCommand
from autoland.vision.pipeline import VisionPipeline

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

log = logging.getLogger(__name__)

# Where the drone searches for the marker: another id seen here, and never ours, is the wrong marker.
SEARCHING = frozenset({State.CLIMB, State.APPROACH, State.ACQUIRE, State.HOLD, State.REACQUIRE})


def wrong_marker_message(marker_id: int, other_ids_seen: dict[int, int], own_detections: int,
                         frames_needed: int) -> str | None:
    """Why to stop searching (None: keep on): the configured marker never seen, other ids of its
    dictionary in `frames_needed` frames or more (0: never stop)."""
    frames = max(other_ids_seen.values(), default=0)
    if frames_needed <= 0 or own_detections > 0 or frames < frames_needed:
        return None
    ids = ", ".join(str(i) for i in sorted(other_ids_seen, key=lambda i: -other_ids_seen[i]))
    return (f"marker {marker_id} not in view, but marker {ids} is: landing here "
            f"(check --marker-id / marker.id)")

# A received sample waiting for its hand-over: (sample, t_recv_s, sequence, ctrl_state_minor).
_NavEntry = tuple[NavSample, float, int, "int | None"]


@dataclass
class RealtimeResult:
    summary: dict
    outcome: Outcome | None  # the autopilot's (None if stopped before an outcome)
    latencies_s: list[float] = field(default_factory=list)
    action_errors: list[str] = field(default_factory=list)
    frames_dropped: int = 0  # decoded frames vision never looked at (a newer one arrived first)


class RealtimeStation:
    def __init__(self, config: AutolandConfig, link: DroneLink, *, autopilot=None, strategy: str | None = None,
                 recorder=None, status=None, clock=None, dry_run: bool = False):
        self.config = config
        self.link = link
        if autopilot is None:
            autopilot = Autopilot(config, strategy, dry_run=dry_run)
        self.autopilot = autopilot
        self.recorder = recorder
        self.status = status
        self.dry_run = dry_run
        self.clock = clock or link.clock
        self.core = StationCore(config, autopilot, VisionPipeline(config))
        self._nav_in: collections.deque[_NavEntry] = collections.deque(maxlen=512)  # bounded: ~2.5 s at 200 Hz
        self._nav_lock = threading.Lock()  # the hand-over vs the loop's end: every sample is logged once
        self._handing_over = True  # False once the loop has ended: samples are then logged on arrival
        self._vision_out: collections.deque[VisionResult] = collections.deque(maxlen=64)
        self._vision_ready = threading.Event()  # set by vision: wakes an event-driven control loop
        self._frame_cond = threading.Condition()
        self._latest_frame: VideoFrame | None = None
        self._frames_dropped = 0
        self._vision_times: collections.deque = collections.deque(maxlen=61)
        self._actions: collections.deque = collections.deque(maxlen=8)
        self._action_cond = threading.Condition()
        self._action_errors: list[str] = []
        self._aborts = 0
        self._aborts_seen = 0
        self._stop = threading.Event()
        self._latencies: list[float] = []
        self._subscribed = False
        self._failures = 0
        self._recording_error: str | None = None  # the recorder's failure, once seen
        # Field operation: the operator's keys (station/keys.py) and the wrong-marker watch.
        self._operator_in: collections.deque[OperatorCommand] = collections.deque(maxlen=64)
        self.keys_on = False  # the keys are read (fly on a terminal): their hint is in the status
        self._wrong_marker: str | None = None
        self._t0 = 0.0  # the run's start (operator event times in the summary are relative to it)

    @property
    def vision(self) -> VisionPipeline:
        """The vision pipeline the core runs (replaceable before run(), e.g. by a timing wrapper)."""
        return self.core.vision

    @vision.setter
    def vision(self, vision: VisionPipeline) -> None:
        self.core.vision = vision

    # ------------------------------------------------------------------ thread-safe controls

    def request_abort(self) -> None:
        """Ctrl-C: the control loop lands on the next tick; a second request cuts the motors."""
        self._aborts += 1  # an int increment from a signal handler: read by the loop only

    def stop(self) -> None:
        self._stop.set()

    def operator_command(self, command: OperatorCommand) -> None:
        """An operator key, from any thread: taken by the control loop on its next tick."""
        self._operator_in.append(command)

    def _take_operator_commands(self, now: float) -> None:
        while self._operator_in:
            command = self._operator_in.popleft()
            note = self.autopilot.operator_command(command, now)
            if self.status is not None:
                self.status.message(f"key {command.value}: {note}")

    def _watch_markers(self, now: float, state) -> None:
        """The configured marker never seen but another id of its dictionary is: say so, land."""
        if self._wrong_marker is not None or state not in SEARCHING:
            return
        detector = getattr(self.core.vision, "detector", None)
        seen = getattr(detector, "other_ids_seen", None)
        if not seen:
            return
        message = wrong_marker_message(self.config.marker.id, dict(seen), getattr(detector, "detections", 0),
                                       self.config.station.wrong_marker_frames)
        if message is None:
            return
        self._wrong_marker = message
        if self.status is not None:
            self.status.message(message)
        self.autopilot.operator.request_land("wrong_marker", message)

    def field_summary(self) -> dict:
        """What the flight summary adds for field operation: the verdict's reason, the limit
        breached, the operator's commands, the other marker ids seen."""
        autopilot = self.autopilot
        outcome = autopilot.outcome
        breach = getattr(getattr(autopilot, "limits", None), "breach", None)
        operator = getattr(autopilot, "operator", None)
        detector = getattr(self.core.vision, "detector", None)
        others = dict(getattr(detector, "other_ids_seen", {}) or {})
        failsafes = getattr(autopilot, "failsafes", None)
        return {
            "result": None if outcome is None else outcome.result,
            "result_reason": None if outcome is None else (getattr(failsafes, "reason", "") or outcome.reason),
            "limit": None if breach is None else {"name": breach.limit, "reason": breach.reason},
            "operator": [] if operator is None else [
                {"t_s": round(e.t_s - self._t0, 3), "command": e.command, "note": e.note} for e in operator.events],
            "other_marker_ids": {str(k): int(v) for k, v in sorted(others.items())},
        }

    # ------------------------------------------------------------------ link callbacks

    def _on_navdata(self, navdata: Navdata, t_recv_s: float) -> None:
        sample = self.core.navdata_in(navdata, t_recv_s)
        if sample is None:
            return
        demo = navdata.demo
        entry = (sample, t_recv_s, navdata.sequence, demo.ctrl_state_minor if demo is not None else None)
        with self._nav_lock:
            if self._handing_over:
                self._nav_in.append(entry)
                return
        self._log_navdata(t_recv_s, entry)  # after the flight: no autopilot to hand it to

    def _on_frame(self, frame: VideoFrame) -> None:
        with self._frame_cond:
            if self._latest_frame is not None:
                self._frames_dropped += 1  # vision was busy: the newer frame wins
            self._latest_frame = frame
            self._frame_cond.notify()

    # ------------------------------------------------------------------ worker threads

    def _vision_loop(self) -> None:
        while not self._stop.is_set():
            with self._frame_cond:
                while self._latest_frame is None and not self._stop.is_set():
                    self._frame_cond.wait(0.1)
                frame, self._latest_frame = self._latest_frame, None
            if frame is None:
                continue
            try:
                result = self.core.process_frame(frame.gray, frame.t_recv_s, frame.frame_number)
            except Exception:  # noqa: BLE001 - one bad frame must not end the flight
                log.exception("vision failed on frame %s", frame.frame_number)
                result = VisionResult(self.core.capture_time(frame.t_recv_s), None, frame.t_recv_s, frame.frame_number)
            self._vision_out.append(result)
            self._vision_times.append(self.clock())
            self._vision_ready.set()

    def _action_loop(self) -> None:
        while not self._stop.is_set():
            with self._action_cond:
                while not self._actions and not self._stop.is_set():
                    self._action_cond.wait(0.1)
                if not self._actions:
                    continue
                action = self._actions.popleft()
            if self.dry_run and action is FlightAction.TAKEOFF:
                self._action_errors.append("takeoff refused: dry run")
                continue
            try:
                perform(self.link, action)
            except Exception as exc:  # noqa: BLE001 - the autopilot sees the drone's state anyway
                self._action_errors.append(f"{action.value}: {exc}")
                log.warning("%s failed: %s", action.value, exc)

    def _dispatch(self, action: FlightAction) -> None:
        if action in (FlightAction.EMERGENCY, FlightAction.LAND):
            # A cut or a landing must not wait behind a blocking takeoff (the link holds the takeoff
            # bit until the drone flies, up to link.takeoff_timeout_s): what is queued is dropped,
            # and the command goes out from its own thread now, clearing the takeoff bit.
            with self._action_cond:
                self._actions.clear()
            threading.Thread(target=self._perform_now, args=(action,), daemon=True).start()
            return
        with self._action_cond:
            self._actions.append(action)
            self._action_cond.notify()

    def _perform_now(self, action: FlightAction) -> None:
        try:
            perform(self.link, action)
        except Exception as exc:  # noqa: BLE001
            self._action_errors.append(f"{action.value}: {exc}")

    # ------------------------------------------------------------------ the loop

    def vision_hz(self) -> float | None:
        times = list(self._vision_times)
        if len(times) < 2 or times[-1] <= times[0]:
            return None
        return (len(times) - 1) / (times[-1] - times[0])

    def _subscribe(self) -> None:
        if self._subscribed:
            return
        self._subscribed = True
        self.link.on_navdata(self._on_navdata)
        self.link.on_frame(self._on_frame)
        if self.recorder is not None:
            self.link.add_raw_tap(self.recorder.raw)

    def run(self, max_s: float | None = None, dry_run_s: float | None = None) -> RealtimeResult:
        """Fly until the autopilot finishes (or `max_s`, a backstop behind its own timeouts)."""
        config = self.config
        if max_s is None:
            max_s = config.control.phases.mission_timeout_s + config.station.run_margin_s
        if self.dry_run and dry_run_s is None:
            dry_run_s = config.station.dry_run_s
        self._subscribe()
        workers = [threading.Thread(target=self._vision_loop, name="station-vision", daemon=True),
                   threading.Thread(target=self._action_loop, name="station-actions", daemon=True)]
        for worker in workers:
            worker.start()
        period = config.station.control_period_s
        on_frame = config.station.control_trigger == "frame"
        t0 = self._t0 = self.clock()
        next_tick = t0
        seen_transitions = 0
        landing_backstop = False
        try:
            while not self._stop.is_set():
                now = self.clock()
                new_abort = self._aborts > self._aborts_seen
                if on_frame and not new_abort and now < next_tick:
                    self._vision_ready.clear()  # before looking, so a result appended now still wakes us
                    if not self._vision_out:
                        self._wait_for_vision(next_tick - now)
                        continue
                if new_abort:
                    for _ in range(self._aborts - self._aborts_seen):
                        self.autopilot.request_abort(now)
                    self._aborts_seen = self._aborts
                dry_run_over = self.dry_run and dry_run_s is not None and now - t0 >= dry_run_s
                if dry_run_over and not self.autopilot.finished and self._aborts_seen == 0:
                    self.autopilot.request_abort(now)  # a dry run ends like an abort before takeoff
                    self._aborts_seen = self._aborts = 1
                self._take_operator_commands(now)
                arrivals = self._hand_over(now)
                next_tick = now + period if on_frame else next_tick + period
                try:
                    out = self.core.step(now)
                    self._failures = 0
                except Exception as exc:  # noqa: BLE001 - a bug must not leave a stale command flying
                    self._failures += 1
                    log.exception("autopilot step failed")
                    if self._failures == 1:
                        self._action_errors.append(f"autopilot failed: {exc!r}: hovering")
                    if self._failures * period > 1.0:
                        self._action_errors.append("autopilot kept failing: landing")
                        self._dispatch(FlightAction.LAND)
                        break
                    self.link.set_pilot(PilotCommand.hovering())
                    next_tick = now + period  # retry at the paper's rate, not on every frame
                    self._sleep_until(next_tick)
                    continue
                if out.action is not FlightAction.NONE:
                    self._dispatch(out.action)
                try:
                    self.link.set_pilot(out.command)
                except Exception as exc:  # noqa: BLE001 - the sender is gone: the drone's watchdog lands it
                    self._action_errors.append(f"pcmd: {exc}")
                sent = self.clock()
                self._latencies.extend(sent - t for t in arrivals)
                self._record(now, out, seen_transitions)
                self._watch_markers(now, out.state)
                self._watch_recorder()
                seen_transitions = len(self.autopilot.transitions)
                self._show(now, out)
                if self.autopilot.finished:
                    break
                if now - t0 > max_s and not landing_backstop:
                    landing_backstop = True  # the autopilot's own timeouts should have ended it
                    self._action_errors.append(f"station backstop after {max_s:g} s: landing")
                    self.autopilot.request_abort(now)
                if now - t0 > max_s + 30.0:
                    break
                if not on_frame:
                    if next_tick - self.clock() < -period:  # fell behind (a stall): do not burst to catch up
                        next_tick = self.clock()
                    self._sleep_until(next_tick)
        finally:
            self._stop.set()
            with self._nav_lock:
                self._handing_over = False
                leftovers = list(self._nav_in)  # received after the last step: logged, never handed over
                self._nav_in.clear()
            for entry in leftovers:
                self._log_navdata(self.clock(), entry)
            for worker in workers:
                worker.join(timeout=2.0)
            if self.status is not None:
                self.status.close()
        summary = flight_summary(self.autopilot, t0_s=t0, vision_hz=self.vision_hz(), latencies_s=self._latencies)
        summary.update(self.field_summary())
        if self.recorder is not None:
            outcome = self.autopilot.outcome
            result = outcome.result if outcome else None
            self.recorder.derived("summary", self.clock(), summary_message(self.clock(), result, **summary))
        return RealtimeResult(summary=summary, outcome=self.autopilot.outcome, latencies_s=list(self._latencies),
                              action_errors=list(self._action_errors), frames_dropped=self._frames_dropped)

    def _wait_for_vision(self, timeout_s: float) -> None:
        # Short slices so a Ctrl-C (an int the signal handler bumps) is seen within ~10 ms.
        self._vision_ready.wait(min(timeout_s, 0.01))

    def _sleep_until(self, t_s: float) -> None:
        delay = t_s - self.clock()
        if delay > 0:
            time.sleep(delay)

    def _hand_over(self, now: float) -> list[float]:
        """What arrived since the last tick to the autopilot (navdata, then vision results),
        logged at the hand-over instant (what a replay re-delivers); the frames' arrival times."""
        entries = []
        while self._nav_in:
            entries.append(self._nav_in.popleft())
        results = []
        while self._vision_out:
            results.append(self._vision_out.popleft())
        self.core.hand_over((entry[0] for entry in entries), results)
        for entry in entries:
            self._log_navdata(now, entry)
        if self.recorder is not None:
            for result in results:
                self.recorder.derived("marker", now, marker_message(result.t_capture_s, result.fix,
                                                                    frame_number=result.frame_number))
        return [result.t_recv_s for result in results]

    def _log_navdata(self, t_s: float, entry: _NavEntry) -> None:
        if self.recorder is None:
            return
        sample, t_recv_s, sequence, ctrl_state_minor = entry
        self.recorder.derived("navdata", t_s, navdata_message(sample, t_recv_s=t_recv_s, sequence=sequence,
                                                              ctrl_state_minor=ctrl_state_minor))

    def _record(self, now: float, out, seen_transitions: int) -> None:
        new = self.autopilot.transitions[seen_transitions:]
        if self.status is not None:
            for tr in new:
                self.status.message(f"{tr.state}: {tr.reason}")
        if self.recorder is None:
            return
        estimate = self.autopilot.estimate
        if estimate is not None:
            self.recorder.derived("estimate", now, estimate_message(now, estimate))
        self.recorder.derived("control", now, control_message(now, out, height_m=out.height_m, error_m=out.error_m,
                                                              marker_seen=out.marker_seen))
        for tr in new:
            self.recorder.derived("transition", tr.t_s, transition_message(tr.t_s, tr.state, tr.reason))

    def _watch_recorder(self) -> None:
        """A recorder that stopped (disk full ...) is shown at once; the flight goes on."""
        if self.recorder is None or self._recording_error is not None:
            return
        error = getattr(self.recorder, "error", None)
        if error is None:
            return
        self._recording_error = error
        if self.status is not None:
            self.status.message(f"warning: recording failed: {error} (the flight goes on)")

    def _show(self, now: float, out) -> None:
        if self.status is None:
            return
        sample = self.core.latest_received()
        recent = self._latencies[-30:]
        latency_ms = 1000.0 * sum(recent) / len(recent) if recent else None
        text = format_status(out.state, out.height_m, out.marker_seen, out.error_m,
                             None if sample is None else sample.battery_pct, self.vision_hz(), latency_ms)
        if self._recording_error is not None:
            text += "  REC FAILED"
        operator = getattr(self.autopilot, "operator", None)
        if operator is not None and operator.paused:
            text = f"{PAUSED_HINT}  {text}"
        elif self.keys_on:
            text += f"  {KEYS_HINT}"
        self.status.update(now, out.state, text)
