"""The replay runtime: a recorded flight re-run through the station's own code.

`replay_recording(recording, config)` feeds a `ReplayDrone` (autoland.record.replay_link) through
vision, estimation and the autopilot (the same NavSample conversion, VisionPipeline and Autopilot
the real-time station uses), hands their inputs over and steps the autopilot at the recorded
instants, and reports how the result differs from what was recorded.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from autoland.ardrone.drone_link import VideoFrame
from autoland.ardrone.navdata import Navdata
from autoland.control.autopilot import Autopilot
from autoland.errors import AutolandError
from autoland.frames import wrap_angle
from autoland.params import load_config
from autoland.record.commands import CommandComparison
from autoland.record.reader import Recording
from autoland.record.replay_link import ReplayCounters, ReplayDrone
from autoland.station.core import StationCore, VisionResult, perform
from autoland.types import NavSample
from autoland.vision.pipeline import VisionPipeline


class ReplayError(AutolandError, ValueError):
    """The recording cannot be replayed (nothing in it to replay); one line."""


# -- the replay itself ---------------------------------------------------------------------


@dataclass
class TrackDiff:
    compared: int = 0
    max_m: float = 0.0
    rms_m: float = 0.0
    max_yaw_rad: float = 0.0

    def add_all(self, diffs: list[float], yaw_diffs: list[float]) -> None:
        self.compared = len(diffs)
        if diffs:
            self.max_m = float(max(diffs))
            self.rms_m = float(math.sqrt(sum(d * d for d in diffs) / len(diffs)))
        if yaw_diffs:
            self.max_yaw_rad = float(max(yaw_diffs))


@dataclass
class ReplayReport:
    path: str
    complete: bool
    problems: list[str]
    duration_s: float
    counters: ReplayCounters
    nav_samples: int = 0  # accepted datagrams with a demo report (bootstrap packets have none)
    frames_processed: int = 0
    fixes: int = 0
    recorded_frames: int = 0
    recorded_fixes: int = 0
    fix_diff: TrackDiff = field(default_factory=TrackDiff)
    estimate_diff: TrackDiff = field(default_factory=TrackDiff)
    height_diff: TrackDiff = field(default_factory=TrackDiff)  # /control height_m, when recorded
    control_steps: int = 0
    recorded_states: list[str] = field(default_factory=list)
    replayed_states: list[str] = field(default_factory=list)
    # Steps whose state differs from the recorded step's (a transition a step early or late).
    control_state_mismatches: int = 0
    commands: CommandComparison = field(default_factory=CommandComparison)
    replayed_estimates: list[tuple[float, np.ndarray]] = field(default_factory=list)
    replayed_fixes: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (t_capture, position)
    wall_s: float = 0.0
    outcome: str | None = None

    @property
    def same_states(self) -> bool:
        return self.recorded_states == self.replayed_states

    def lines(self) -> list[str]:
        c = self.counters
        state = "complete" if self.complete else "INCOMPLETE (cut short: replayed what could be read)"
        out = [f"{self.path}: {state}, {self.duration_s:.2f} s replayed in {self.wall_s:.2f} s"]
        out += [f"  problem: {p}" for p in self.problems]
        out.append(
            f"navdata: {c.navdata_datagrams} datagrams, {c.navdata_accepted} accepted, "
            f"{c.navdata_checksum_failures} bad checksum, "
            f"{c.navdata_malformed} malformed, {c.navdata_stale} stale, {c.navdata_lost} lost in sequence; "
            f"{self.nav_samples} demo reports"
        )
        out.append(
            f"video: {c.video_bytes} bytes in {c.video_chunks} reads, {c.pave_frames} PaVE frames, "
            f"{c.frames_decoded} decoded, {c.decode_errors} decode errors, "
            f"{c.skipped_before_idr} skipped before the first IDR, {c.pave_resyncs} resyncs"
        )
        out.append(
            f"vision: {self.frames_processed} frames processed (recorded {self.recorded_frames}), marker seen in "
            f"{self.fixes} (recorded {self.recorded_fixes})"
            + (f"; fixes differ by max {self.fix_diff.max_m * 100:.2f} cm, "
               f"rms {self.fix_diff.rms_m * 100:.2f} cm over {self.fix_diff.compared}"
               if self.fix_diff.compared else "")
        )
        if self.estimate_diff.compared:
            d = self.estimate_diff
            out.append(f"estimate: {d.compared} compared, position differs by max {d.max_m * 100:.2f} cm, "
                       f"rms {d.rms_m * 100:.2f} cm; "
                       f"yaw by max {math.degrees(d.max_yaw_rad):.2f} deg")
        elif self.height_diff.compared:
            d = self.height_diff
            out.append(f"estimate: no /estimate recorded; control height differs by max {d.max_m * 100:.2f} cm, "
                       f"rms {d.rms_m * 100:.2f} cm over {d.compared} steps")
        else:
            out.append("estimate: nothing recorded to compare with")
        if self.recorded_states or self.replayed_states:
            verdict = "same state sequence" if self.same_states else "state sequence DIFFERS"
            steps = ""
            if self.control_steps:
                steps = f" ({self.control_state_mismatches} of {self.control_steps} steps in another state)"
            out.append(f"states: {verdict}{steps}: recorded {' > '.join(self.recorded_states) or '-'}")
            if not self.same_states:
                out.append(f"        replayed {' > '.join(self.replayed_states) or '-'}")
        cc = self.commands
        if cc.recorded_datagrams:
            out.append(
                f"commands: {cc.pilot_compared} PCMDs compared with the {cc.recorded_datagrams} recorded AT datagrams, "
                f"{cc.fraction_within(0.01) * 100:.1f} % within 0.01, max difference {cc.max_value_diff:.4f}, "
                f"{cc.hover_mismatches} hover/move mismatches, {cc.pilot_unmatched} unmatched; "
                f"takeoff/land {'agree' if cc.actions_agree else 'DIFFER'} "
                f"(recorded {[a for _, a in cc.recorded_actions]}, replayed {[a for _, a in cc.replayed_actions]})"
            )
        if self.outcome:
            out.append(f"outcome: {self.outcome}")
        return out


def _position(value) -> np.ndarray | None:
    if not isinstance(value, list) or len(value) != 3 or any(v is None for v in value):
        return None
    return np.asarray(value, dtype=float)


def replay_recording(recording: Recording, config=None, *, realtime: bool = False, speed: float = 1.0,
                     drone_factory: Callable[..., ReplayDrone] | None = None) -> ReplayReport:
    """Re-run vision, estimation and the autopilot over `recording`'s raw channels with `config`
    (default: the recorded one) and compare with what was recorded."""
    recorded_config = load_config(base=recording.config(), base_name=f"{recording.path} (recorded config)")
    if config is None:
        config = recorded_config
    if not recording.topic("navdata_in") and not recording.topic("video_in"):
        raise ReplayError(f"{recording.path}: no raw navdata or video to replay "
                          f"({len(recording.messages)} messages in other channels)")

    drone = (drone_factory or ReplayDrone)(recording, params=config.link, realtime=False, speed=speed)
    autopilot = Autopilot(config)
    estimator = autopilot.estimator
    core = StationCore(config, autopilot, VisionPipeline(config))

    # What the original station did, and when.
    recorded_markers = recording.values("marker")
    # A frame's key: its PaVE frame number where every marker message has a distinct one (the
    # real-time station records it), else its capture time as the configured video delay dates it
    # (a station that applied an identified video delay in flight dated its frames otherwise).
    frame_numbers = [v.get("frame_number") for _, v in recorded_markers]
    by_frame_number = (bool(frame_numbers) and all(isinstance(n, int) for n in frame_numbers)
                       and len(set(frame_numbers)) == len(frame_numbers))
    marker_at: dict[float, float] = {}  # frame key -> when the fix reached the autopilot
    recorded_fix: dict[float, np.ndarray] = {}
    for t_log, v in recorded_markers:
        if by_frame_number:
            key = float(v["frame_number"])
        elif isinstance(v.get("t_capture_s"), (int, float)):
            key = round(float(v["t_capture_s"]), 6)
        else:
            continue
        marker_at[key] = t_log
        position = _position(v.get("position_g_m"))
        if v.get("seen") and position is not None:
            recorded_fix[key] = position
    process_all_frames = not marker_at
    recorded_video_delay_s = recorded_config.estimator.video_delay_s
    recorded_navdata_delay_s = recorded_config.estimator.navdata_delay_s
    # When each navdata sample reached the autopilot (a threaded station takes a lock first).
    navdata_at = {round(float(v["t_capture_s"]), 6): t_log for t_log, v in recording.values("navdata")
                  if isinstance(v.get("t_capture_s"), (int, float))}
    controls = [(float(v.get("t_s", t)), v) for t, v in recording.values("control")]
    controls.sort(key=lambda p: p[0])
    recorded_estimates = sorted(((float(v.get("t_s", t)), v) for t, v in recording.values("estimate")),
                                key=lambda p: p[0])

    report = ReplayReport(
        path=str(recording.path),
        complete=recording.complete,
        problems=list(recording.problems),
        duration_s=recording.duration_s(),
        counters=drone.counters,
        recorded_frames=len(recorded_markers),
        recorded_fixes=sum(1 for _, v in recorded_markers if v.get("seen")),
        recorded_states=[str(v.get("state"))
                         for _, v in sorted(recording.values("transition"), key=lambda p: p[1].get("t_s", p[0]))],
    )

    delivered_navdata = False  # an estimate is compared only once the autopilot has had navdata
    # Inputs wait here until the time the original station delivered them: (due, order, input).
    pending: list[tuple[float, int, NavSample | VisionResult]] = []
    order = iter(range(1 << 62))
    fix_diffs: list[float] = []

    def deliver_inputs(until_s: float) -> None:
        nonlocal delivered_navdata
        while pending and pending[0][0] <= until_s:
            _, _, item = pending.pop(0)
            if isinstance(item, NavSample):
                delivered_navdata = True
                core.hand_over(samples=(item,))
            else:
                core.hand_over(results=(item,))

    def on_navdata(navdata: Navdata, t_recv_s: float) -> None:
        sample = core.navdata_in(navdata, t_recv_s)
        if sample is not None:
            report.nav_samples += 1
            due = navdata_at.get(round(t_recv_s - recorded_navdata_delay_s, 6), t_recv_s)
            bisect.insort(pending, (max(due, t_recv_s), next(order), sample))

    def on_frame(frame: VideoFrame) -> None:
        key = float(frame.frame_number) if by_frame_number else round(frame.t_recv_s - recorded_video_delay_s, 6)
        if not process_all_frames and key not in marker_at:
            return  # the original station never processed this frame (it was behind)
        deliver_inputs(frame.t_recv_s)
        result = core.process_frame(frame.gray, frame.t_recv_s)
        report.frames_processed += 1
        if result.fix is not None:
            report.fixes += 1
            position = np.asarray(result.fix.position_g_m, dtype=float)
            report.replayed_fixes.append((result.t_capture_s, position))
            if key in recorded_fix:
                fix_diffs.append(float(np.linalg.norm(position - recorded_fix[key])))
        due = marker_at.get(key, frame.t_recv_s)
        bisect.insort(pending, (max(due, frame.t_recv_s), next(order), result))

    drone.on_navdata(on_navdata)
    drone.on_frame(on_frame)

    # The instants at which the original stepped its autopilot and recorded its estimate.
    ticks: list[tuple[str, float, dict | None]]
    if controls:
        ticks = [("control", t, v) for t, v in controls]
    else:
        period = config.station.control_period_s
        n = int((drone.end_t_s - drone.start_t_s) / period) + 1
        ticks = [("control", drone.start_t_s + i * period, None) for i in range(n)]
    ticks += [("estimate", t, v) for t, v in recorded_estimates]
    ticks.sort(key=lambda item: (item[1], item[0] != "estimate"))

    est_diffs: list[float] = []
    yaw_diffs: list[float] = []
    height_diffs: list[float] = []
    wall0 = time.monotonic()

    for kind, t, recorded in ticks:
        if realtime:
            delay = (t - drone.start_t_s) / speed - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
        drone.advance_to(t)
        deliver_inputs(t)
        if kind == "estimate":
            if not delivered_navdata or recorded is None:
                continue
            estimate = estimator.estimate(t)
            position = _position(recorded.get("position_g_m"))
            if position is not None:
                est_diffs.append(float(np.linalg.norm(np.asarray(estimate.position_g_m, dtype=float) - position)))
            if isinstance(recorded.get("yaw_rad"), (int, float)):
                yaw_diffs.append(abs(wrap_angle(float(estimate.yaw_rad) - float(recorded["yaw_rad"]))))
            report.replayed_estimates.append((t, np.asarray(estimate.position_g_m, dtype=float).copy()))
            continue
        if autopilot.finished:
            continue
        out = core.step(t)
        report.control_steps += 1
        perform(drone, out.action)
        drone.set_pilot(out.command)
        if recorded is not None:
            if str(recorded.get("state")) != out.state:
                report.control_state_mismatches += 1
            if isinstance(recorded.get("height_m"), (int, float)) and out.height_m is not None:
                height_diffs.append(abs(float(out.height_m) - float(recorded["height_m"])))
    drone.advance_to(math.inf)
    deliver_inputs(math.inf)

    report.replayed_states = [tr.state for tr in autopilot.transitions]
    report.fix_diff.add_all(fix_diffs, [])
    report.estimate_diff.add_all(est_diffs, yaw_diffs)
    report.height_diff.add_all(height_diffs, [])
    report.commands = drone.compare_commands()
    report.wall_s = time.monotonic() - wall0
    report.outcome = autopilot.outcome.result if autopilot.outcome else None
    return report
