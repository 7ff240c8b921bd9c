"""Preflight: what would stop a flight, read from a connected link (`autoland check`, and
`autoland fly` before takeoff)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2

from autoland.ardrone.drone_link import DroneLink
from autoland.ardrone.states import CtrlState, DroneState, ctrl_state_of, is_emergency
from autoland.errors import AutolandError
from autoland.vision.camera import CameraModel

if TYPE_CHECKING:
    from autoland.params import AutolandConfig


@dataclass
class PreflightReport:
    problems: list[str] = field(default_factory=list)  # each one refuses the flight
    notes: list[str] = field(default_factory=list)  # worth knowing, not blocking
    battery_pct: float | None = None
    ctrl_state: str | None = None
    emergency: bool = False
    navdata_hz: float | None = None
    video_fps: float | None = None
    frame_size: tuple[int, int] | None = None

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        def num(value, fmt):
            return "--" if value is None else format(value, fmt)

        out = [
            f"battery     {num(self.battery_pct, '.0f')} %",
            f"state       {self.ctrl_state or '--'}{' (EMERGENCY)' if self.emergency else ''}",
            f"navdata     {num(self.navdata_hz, '.1f')} Hz",
            f"video       {num(self.video_fps, '.1f')} fps"
            + (f", {self.frame_size[0]}x{self.frame_size[1]}" if self.frame_size else ""),
        ]
        out += [f"note: {n}" for n in self.notes]
        out += [f"PROBLEM: {p}" for p in self.problems]
        out.append("ready to fly" if self.ok else "not ready: the flight would be refused")
        return out


# The control states a flight may start from: on the ground, or holding itself in the air.
_STARTABLE = frozenset({CtrlState.LANDED, CtrlState.FLYING, CtrlState.HOVERING})


def run_preflight(link: DroneLink, config: AutolandConfig, *, select_camera: bool = True) -> PreflightReport:
    """Navdata, video from the bottom camera, battery, emergency, ctrl state; never raises for a
    drone-side problem (those become `problems`)."""
    report = PreflightReport()
    station = config.station
    latest = link.latest_navdata()
    if latest is None:
        report.problems.append("no navdata from the drone")
        return report
    navdata, _ = latest
    demo = navdata.demo
    state = navdata.state
    report.emergency = is_emergency(int(state))
    if demo is None:
        report.problems.append("navdata carries no demo report (still in bootstrap)")
    else:
        report.battery_pct = float(demo.battery_pct)
        ctrl = ctrl_state_of(demo.ctrl_state_major)
        report.ctrl_state = ctrl.label if ctrl is not CtrlState.UNKNOWN else f"major {demo.ctrl_state_major}"
        if demo.battery_pct < station.preflight_min_battery_pct:
            report.problems.append(f"battery {demo.battery_pct} % below the "
                                   f"{station.preflight_min_battery_pct:g} % preflight minimum")
        if ctrl not in _STARTABLE:
            report.problems.append(f"drone is {report.ctrl_state}: neither landed nor hovering")
        elif ctrl is not CtrlState.LANDED:
            report.notes.append("the drone is already flying: the landing starts from where it is")
    if report.emergency:
        report.problems.append("drone in emergency (motors cut); reset it first (autoland check --reset-emergency)")
    if state & DroneState.BATTERY_LOW:
        report.problems.append("the drone reports BATTERY_LOW")
    for bit, text in ((DroneState.MOTORS_PROBLEM, "motors problem"), (DroneState.ULTRASOUND_DEAF, "ultrasound deaf"),
                      (DroneState.ANGLES_OUT_OF_RANGE, "angles out of range"), (DroneState.CUTOUT, "cutout")):
        if state & bit:
            report.problems.append(f"the drone reports {text}")
    health = link.health
    report.navdata_hz = None if not health.navdata_interval_s else 1.0 / health.navdata_interval_s
    if select_camera:
        try:
            link.select_camera("bottom")
        except Exception as exc:  # noqa: BLE001 - a drone that does not acknowledge is a problem, not a crash
            report.problems.append(f"cannot select the bottom camera: {exc}")
    try:
        first = link.wait_frame(station.preflight_video_timeout_s)
        # A second frame tells the rate (and that the stream keeps coming).
        link.wait_frame(station.preflight_video_timeout_s, after_t_recv_s=first.t_recv_s)
        report.frame_size = (int(first.gray.shape[1]), int(first.gray.shape[0]))
        report.video_fps = link.health.video_fps
        expected = (config.camera.width_px, config.camera.height_px)
        if report.frame_size != expected:
            report.notes.append(f"frames are {report.frame_size[0]}x{report.frame_size[1]}, the calibration is "
                                f"{expected[0]}x{expected[1]}: intrinsics are scaled")
    except Exception as exc:  # noqa: BLE001
        report.problems.append(f"no video: {exc}")
    return report


# --------------------------------------------------------------------------- before connecting
# The settings and paths a flight needs, checked before the drone is contacted: a mistake is one
# line here, never a traceback after the takeoff.


def settings_problems(config: AutolandConfig) -> list[str]:
    """The camera calibration, each problem one line naming the key (the marker's dictionary and
    id are checked when the config loads, autoland/vision/params.py)."""
    problems = []
    camera = config.camera
    try:
        CameraModel.from_params(camera)
    except (AutolandError, OSError, ValueError, cv2.error) as exc:
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        problems.append(f"camera.calibration_file {camera.calibration_file}: {text}")
    return problems


def output_problems(summary_json: str | None, record_dir: str | None) -> list[str]:
    """Where the flight writes, before it flies: the summary's folder exists and is writable, the
    recording folder can be created and written (None: not written)."""
    problems = []
    if summary_json is not None:
        path = Path(summary_json)
        folder = path.parent if str(path.parent) else Path(".")
        if path.is_dir():
            problems.append(f"--summary-json {summary_json}: is a folder")
        elif not folder.is_dir():
            problems.append(f"--summary-json {summary_json}: no folder {folder}")
        elif not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
            problems.append(f"--summary-json {summary_json}: not writable")
    if record_dir is not None:
        folder = Path(record_dir)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            problems.append(f"recording folder {record_dir}: cannot create: {exc.strerror or exc}")
        else:
            if not os.access(folder, os.W_OK):
                problems.append(f"recording folder {record_dir}: not writable")
    return problems


# --------------------------------------------------------------------------- the link's rates

_RATE_FRAMES = 5  # frames waited for when the first two could not tell the video's rate


def check_link_rates(link: DroneLink, config: AutolandConfig, report: PreflightReport) -> None:
    """The navdata rate and the video frame rate the first frames could not tell, measured on a
    few more; a rate still unknown, or below control.limits' link quality, refuses the flight
    (the limit would land it right after the takeoff)."""
    if report.emergency or report.battery_pct is None:
        return  # refused already, or no navdata at all
    timeout_s = config.station.preflight_video_timeout_s
    if report.frame_size is not None and report.video_fps is None:
        try:
            frame = link.wait_frame(timeout_s)
            for _ in range(_RATE_FRAMES):
                frame = link.wait_frame(timeout_s, after_t_recv_s=frame.t_recv_s)
        except Exception as exc:  # noqa: BLE001 - a stream that stops is a problem, not a crash
            report.problems.append(f"video stopped after its first frames: {exc}")
        report.video_fps = link.health.video_fps
    if report.navdata_hz is None:
        interval = link.health.navdata_interval_s
        report.navdata_hz = 1.0 / interval if interval else None
    limits = config.control.limits
    for what, rate, minimum, unit in (("navdata", report.navdata_hz, limits.min_navdata_hz, "Hz"),
                                      ("video", report.video_fps, limits.min_video_fps, "fps")):
        if what == "video" and report.frame_size is None:
            continue  # no video at all: run_preflight said so
        if rate is None:
            report.problems.append(f"{what} rate unknown: the link is not delivering it steadily")
        elif limits.enabled and minimum > 0 and rate < minimum:
            report.problems.append(f"{what} {rate:.1f} {unit} below control.limits.min_{what}_"
                                   f"{'hz' if unit == 'Hz' else 'fps'} {minimum:g} {unit}")
