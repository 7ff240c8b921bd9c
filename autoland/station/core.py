"""The hand-over every runtime shares: what reaches the autopilot, in which order, with which times.

`StationCore` is pure (no threads, no clock, no sockets): the real-time station, the lock-step
runtime and the replay runtime decide *when* things happen and call it; it decides *what*:

- navdata: a parsed packet becomes a NavSample (station.inputs), remembered as a vision hint;
- video: a frame's capture time is its receive time minus the video delay (the one place it is
  computed): the configured one until the autopilot has identified the drone's (control.adaptation);
  vision gets the attitude of the newest navdata received before the frame itself, and the fix
  carries the frame's receive time;
- the hand-over: navdata before vision results, then `step`;
- the action table: which DroneLink call performs an autopilot action.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from operator import methodcaller
from typing import TYPE_CHECKING, Any

import numpy as np

from autoland.ardrone.drone_link import DroneLink
from autoland.ardrone.navdata import Navdata
from autoland.station.inputs import nav_sample_from_navdata
from autoland.types import FlightAction, MarkerFix, NavSample

if TYPE_CHECKING:
    from autoland.params import AutolandConfig
    from autoland.vision.pipeline import VisionPipeline

_HINT_CANDIDATES = 64  # received samples kept for vision's hint: ~4 s of demo navdata

# The DroneLink call that performs each autopilot action.
ACTION_CALLS: dict[FlightAction, Callable[[DroneLink], None]] = {
    FlightAction.TAKEOFF: methodcaller("takeoff"),
    FlightAction.LAND: methodcaller("land"),
    FlightAction.EMERGENCY: methodcaller("emergency"),
    FlightAction.RESET_EMERGENCY: methodcaller("reset_emergency"),
}


def perform(link: DroneLink, action: FlightAction) -> None:
    """The link call for `action` (nothing for FlightAction.NONE)."""
    call = ACTION_CALLS.get(action)
    if call is not None:
        call(link)


@dataclass(frozen=True)
class VisionResult:
    """One processed frame, waiting for its hand-over."""

    t_capture_s: float
    fix: MarkerFix | None  # None: the marker was not (reliably) seen
    t_recv_s: float
    frame_number: int | None = None


class StationCore:
    """See the module docstring. `navdata_in` may run on another thread than the rest (the
    real-time station's link thread): the hint candidates are a bounded deque, read by copy."""

    def __init__(self, config: AutolandConfig, autopilot: Any, vision: VisionPipeline) -> None:
        self.autopilot = autopilot
        self.vision = vision
        self.navdata_delay_s = config.estimator.navdata_delay_s
        self.video_delay_s = config.estimator.video_delay_s
        self._received: deque[NavSample] = deque(maxlen=_HINT_CANDIDATES)
        # Called with (now_s, Identification) after every step that refitted the drone (the recorder's
        # /identification channel, the status line); the runtime or the CLI adds them.
        self.identification_listeners: list[Callable[[float, Any], None]] = []
        self._identification_updates = 0

    # -- inputs -------------------------------------------------------------------------------

    def navdata_in(self, navdata: Navdata, t_recv_s: float) -> NavSample | None:
        """The NavSample of a packet received at t_recv_s (None: no demo report, or not finite)."""
        sample = nav_sample_from_navdata(navdata, t_recv_s, self.navdata_delay_s)
        if sample is not None:
            self._received.append(sample)
        return sample

    def latest_received(self) -> NavSample | None:
        received = self._received
        return received[-1] if received else None

    def capture_time(self, t_recv_s: float) -> float:
        """When the camera took a frame that arrived at t_recv_s."""
        return t_recv_s - self.video_delay_s

    def attitude_hint(self, t_frame_recv_s: float) -> tuple[float, float] | None:
        """(roll, pitch) of the newest navdata received before the frame itself: what a replay
        of the recording hands vision too, whichever thread got to run first."""
        for sample in reversed(list(self._received)):  # list(): one atomic copy
            if sample.t_recv_s <= t_frame_recv_s:
                return sample.roll_rad, sample.pitch_rad
        return None

    def process_frame(self, gray: np.ndarray, t_recv_s: float, frame_number: int | None = None) -> VisionResult:
        """Vision on one frame received at t_recv_s."""
        t_capture = self.capture_time(t_recv_s)
        fix = self.vision.process(gray, t_capture, self.attitude_hint(t_recv_s))
        if fix is not None:
            fix = dataclasses.replace(fix, t_recv_s=t_recv_s)
        return VisionResult(t_capture, fix, t_recv_s, frame_number)

    # -- the hand-over ------------------------------------------------------------------------

    def hand_over(self, samples: Iterable[NavSample] = (), results: Iterable[VisionResult] = ()) -> None:
        """Navdata first, then vision results, each in the order given."""
        for sample in samples:
            self.autopilot.on_navdata(sample)
        for result in results:
            self.autopilot.on_frame(result.t_capture_s, result.fix)

    def step(self, now_s: float) -> Any:
        """The autopilot's output for `now_s` (its command and action)."""
        out = self.autopilot.step(now_s)
        identifier = getattr(self.autopilot, "identifier", None)
        if identifier is not None and identifier.updates != self._identification_updates:
            self._identification_updates = identifier.updates
            for listener in self.identification_listeners:
                listener(now_s, identifier.result)
            identified_delay = getattr(self.autopilot, "video_delay_s", None)
            if identified_delay is not None:
                self.video_delay_s = identified_delay  # frames from now on dated by the identified delay
        return out
