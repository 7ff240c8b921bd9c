"""The station's records as Foxglove's well-known messages (protobuf, from foxglove-sdk's schemas).

`FoxgloveChannels` turns what the recorder is given (the link's raw video bytes and the derived
JSON messages of autoland.record.messages) into the channels Foxglove draws without any plugin:

- /camera/bottom/video, foxglove.CompressedVideo: /raw/video_in PaVE-split, one H.264 access unit
  (Annex B) per message;
- /camera/bottom/calibration, foxglove.CameraCalibration: the camera model, with the first frame and
  every keyframe;
- /camera/bottom/annotations, foxglove.ImageAnnotations: /marker's outline, id, Figure 7's reference
  point and valid region;
- /tf, foxglove.FrameTransforms: /estimate (with /navdata's roll and pitch) as ground -> body ->
  bottom_camera; /marker's fix as ground -> vision_body;
- /scene, foxglove.SceneUpdate: the marker square, the drone's body, its path, the touchdown;
- /log, foxglove.Log: /transition, /summary and the station's messages.

Frames of reference (docs/architecture.md): `ground` is G (marker centre, z up), `body` is B (FLU)
as the estimator has it, `bottom_camera` is C (OpenCV's), `vision_body` is B as the last marker
fix alone puts it. Every message's timestamp is the station's monotonic clock, like the recording's
log times; a video frame and its annotations share one timestamp: the frame's capture time
(arrival - estimator.video_delay_s), which is the fix's t_capture_s.

Keyframes: every IDR access unit is sent with its SPS and PPS in front (taken from the stream when
the drone sent them earlier), which is what Foxglove needs to start decoding there; frames before the
stream's first keyframe cannot be decoded by anyone and are left out (`counters.skipped_before_keyframe`).

Pure: time comes with every input; no thread, socket or clock. Never raises on its inputs: a message
it cannot use is counted in `counters.bad_inputs`.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove import messages as fg

from autoland.ardrone._annexb import NAL_IDR, NAL_PPS, NAL_SPS, nal_units
from autoland.ardrone.pave import FRAME_TYPE_IDR, PaveFrame, PaveSplitter
from autoland.frames import ground_from_body
from autoland.record.schemas import (
    ANNOTATIONS_TOPIC,
    CALIBRATION_TOPIC,
    LOG_TOPIC,
    SCENE_TOPIC,
    TF_TOPIC,
    VIDEO_TOPIC,
    topic_name,
)

GROUND_FRAME = "ground"  # G
BODY_FRAME = "body"  # B, from the estimate
CAMERA_FRAME = "bottom_camera"  # C
VISION_BODY_FRAME = "vision_body"  # B, from the last marker fix

# The message class of each schema: encode() and get_schema() come from foxglove-sdk.
_CLASSES: dict[str, Any] = {
    "foxglove.CompressedVideo": fg.CompressedVideo,
    "foxglove.CameraCalibration": fg.CameraCalibration,
    "foxglove.ImageAnnotations": fg.ImageAnnotations,
    "foxglove.FrameTransforms": fg.FrameTransforms,
    "foxglove.SceneUpdate": fg.SceneUpdate,
    "foxglove.Log": fg.Log,
}

# Drawing choices (chosen, for legibility; none feeds back into the flight).
_DRONE_BODY_M = (0.45, 0.45, 0.10)  # about the AR.Drone 2.0 with its outdoor hull, 45 cm across
_PATH_STEP_M = 0.02  # a path point every 2 cm of travel ...
_PATH_MAX_POINTS = 4000  # ... at most this many (older ones thinned out by half)
_SCENE_PERIOD_S = 0.1  # the scene at most 10 times a second (the path is resent whole each time)
_VIDEO_STAMPS_KEPT = 256  # frame number -> timestamp, for the annotations (~8 s at 30 fps)
_WARNING_STATES = frozenset({"HOLD", "REACQUIRE", "LAND_HERE"})
_ERROR_STATES = frozenset({"LINK_LOST", "EMERGENCY"})
_TOUCHDOWN_STATES = frozenset({"TOUCHDOWN", "LANDED"})


@dataclass(frozen=True, slots=True)
class FoxgloveMessage:
    """One encoded message: MCAP topic, schema name, log time (ns, station clock), protobuf bytes."""

    topic: str
    schema: str
    log_time_ns: int
    data: bytes


def foxglove_schema(schema_name: str):
    """foxglove-sdk's Schema (name, encoding "protobuf", FileDescriptorSet bytes) of a schema name."""
    return _CLASSES[schema_name].get_schema()


@dataclass(frozen=True)
class CameraView:
    """What the channels need of the bottom camera (autoland.vision.camera.CameraModel's numbers)."""

    width_px: int
    height_px: int
    camera_matrix: tuple[float, ...]  # K, 9 values row-major
    distortion: tuple[float, ...]  # OpenCV order
    body_from_camera: tuple[float, ...]  # R_BC, 9 values row-major
    camera_offset_body_m: tuple[float, float, float]

    @classmethod
    def from_model(cls, model) -> CameraView:
        """From a CameraModel (or anything with its attribute names)."""
        offset = np.asarray(model.camera_offset_body_m, dtype=float).ravel()
        return cls(
            width_px=int(model.width_px),
            height_px=int(model.height_px),
            camera_matrix=tuple(float(v) for v in np.asarray(model.camera_matrix, dtype=float).ravel()),
            distortion=tuple(float(v) for v in np.asarray(model.distortion, dtype=float).ravel()),
            body_from_camera=tuple(float(v) for v in np.asarray(model.body_from_camera, dtype=float).ravel()),
            camera_offset_body_m=(float(offset[0]), float(offset[1]), float(offset[2])),
        )

    def scaled_to(self, width_px: int, height_px: int) -> CameraView:
        """The same camera delivered at another size (as CameraModel.scaled_to)."""
        if (width_px, height_px) == (self.width_px, self.height_px) or width_px <= 0 or height_px <= 0:
            return self
        sx, sy = width_px / self.width_px, height_px / self.height_px
        k = list(self.camera_matrix)
        k[0] *= sx
        k[2] = (k[2] + 0.5) * sx - 0.5
        k[4] *= sy
        k[5] = (k[5] + 0.5) * sy - 0.5
        return CameraView(width_px, height_px, tuple(k), self.distortion, self.body_from_camera,
                          self.camera_offset_body_m)


@dataclass(frozen=True)
class FlightView:
    """The flight's fixed facts the channels draw: camera, marker, Figure 7's region, the video delay."""

    camera: CameraView
    marker_id: int
    marker_size_m: float
    valid_region_fraction: tuple[float, float]  # control.phases.valid_region_fraction
    video_delay_s: float  # estimator.video_delay_s: a frame's capture time is its arrival minus this
    max_payload_bytes: int = 1 << 20  # link.max_payload_bytes, the PaVE splitter's bound


@dataclass
class FoxgloveCounters:
    video_frames: int = 0
    keyframes: int = 0
    skipped_before_keyframe: int = 0
    parameter_sets_added: int = 0  # keyframes sent with the SPS/PPS remembered from earlier in the stream
    annotations: int = 0
    transforms: int = 0
    scenes: int = 0
    logs: int = 0
    bad_inputs: int = 0
    first_bad_input: str = ""


_MAX_NS = (1 << 32) * 1_000_000_000 - 1  # a Foxglove timestamp's seconds are a u32 (and MCAP's log times fit)


def _ns(t_s: float) -> int:
    """Nanoseconds of a time in seconds, within what a timestamp can carry (non-finite: 0)."""
    if not math.isfinite(t_s):
        return 0
    return min(_MAX_NS, max(0, int(round(t_s * 1e9))))


def _stamp_ns(t_ns: int):
    t_ns = min(_MAX_NS, max(0, t_ns))
    return fg.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _stamp(t_s: float):
    return _stamp_ns(_ns(t_s))


def quaternion_from_rotation(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method: stable for every angle)."""
    r = np.asarray(rotation, dtype=float)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    return x / norm, y / norm, z / norm, w / norm


def _quat(rotation: np.ndarray):
    x, y, z, w = quaternion_from_rotation(rotation)
    return fg.Quaternion(x=x, y=y, z=z, w=w)


def _finite_number(value: Any, default: float = 0.0) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return default
    return number if math.isfinite(number) else default


def _vector(value: Any) -> tuple[float, float, float] | None:
    """A finite 3-vector from a JSON list, or None."""
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) != 3:
        return None
    try:
        x, y, z = (float(v) for v in value)
    except (TypeError, ValueError):
        return None
    return (x, y, z) if all(math.isfinite(v) for v in (x, y, z)) else None


def _color(r: float, g: float, b: float, a: float = 1.0):
    return fg.Color(r=r, g=g, b=b, a=a)


_GREEN, _ORANGE, _GREY, _BLACK = _color(0.1, 0.9, 0.2), _color(1.0, 0.55, 0.0), _color(0.7, 0.7, 0.7, 0.8), \
    _color(0.0, 0.0, 0.0)
_IDENTITY_POSE = fg.Pose(position=fg.Vector3(x=0, y=0, z=0), orientation=fg.Quaternion(x=0, y=0, z=0, w=1))


class FoxgloveChannels:
    """Turns recorder inputs into FoxgloveMessages. `raw()` and `derived()` have the recorder's signatures."""

    def __init__(self, view: FlightView) -> None:
        self.view = view
        self.camera = view.camera
        self.counters = FoxgloveCounters()
        self._splitter = PaveSplitter(max_payload_bytes=view.max_payload_bytes)
        self._seen_keyframe = False
        self._sps: bytes | None = None
        self._pps: bytes | None = None
        self._calibration_sent = False
        self._video_stamps: OrderedDict[int, int] = OrderedDict()  # PaVE frame number -> timestamp (ns)
        self._roll_pitch = (0.0, 0.0)  # the newest navdata attitude (frame B)
        self._path: list[tuple[float, float, float]] = []
        self._last_scene_t_s = -math.inf
        self._last_position: tuple[float, float, float] | None = None
        self._touchdown: tuple[float, float, float] | None = None  # (x, y, t_s) of the estimate at touchdown
        r_bc = np.asarray(view.camera.body_from_camera, dtype=float).reshape(3, 3)
        offset = view.camera.camera_offset_body_m
        self._body_to_camera = dict(parent_frame_id=BODY_FRAME, child_frame_id=CAMERA_FRAME,
                                    translation=fg.Vector3(x=offset[0], y=offset[1], z=offset[2]), rotation=_quat(r_bc))

    # -- inputs -----------------------------------------------------------------------------

    def raw(self, channel: str, t_s: float, data: bytes) -> list[FoxgloveMessage]:
        """A raw tap: only the video bytes make messages (navdata and AT go on as raw channels)."""
        if channel != "video_in":
            return []
        out: list[FoxgloveMessage] = []
        for frame in self._splitter.feed(bytes(data)):
            out.extend(self._video_frame(t_s, frame))
        return out

    def derived(self, topic: str, t_s: float, message: Mapping) -> list[FoxgloveMessage]:
        """A derived JSON message (autoland.record.messages): the well-known messages it makes."""
        name = topic_name(topic)
        handler = self._HANDLERS.get(name)
        if handler is None or not isinstance(message, Mapping):
            return []
        try:
            return handler(self, t_s, message)
        except (TypeError, ValueError, KeyError, IndexError, OverflowError) as exc:  # one odd message, not the view
            self._bad(f"{name} at t={t_s:.3f} s: {type(exc).__name__}: {exc}")
            return []

    def log(self, t_s: float, text: str, *, level: str = "info", source: str = "station") -> list[FoxgloveMessage]:
        """A line of the station's own (preflight, warnings) on /log."""
        levels = {"info": fg.LogLevel.Info, "warning": fg.LogLevel.Warning, "error": fg.LogLevel.Error}
        return [self._log(t_s, str(text), levels.get(level, fg.LogLevel.Info), source)]

    # -- video ------------------------------------------------------------------------------

    def _video_frame(self, t_recv_s: float, frame: PaveFrame) -> list[FoxgloveMessage]:
        payload = frame.payload
        if not payload or frame.is_advertisement:
            return []
        units = nal_units(payload)
        types = {nal_type for _, _, nal_type in units}
        for start, end, nal_type in units:
            if nal_type == NAL_SPS:
                self._sps = payload[start:end]
            elif nal_type == NAL_PPS:
                self._pps = payload[start:end]
        keyframe = NAL_IDR in types or (frame.frame_type == FRAME_TYPE_IDR and bool(units))
        if keyframe:
            prefix = b""
            if NAL_SPS not in types and self._sps is not None:
                prefix += self._sps
            if NAL_PPS not in types and self._pps is not None:
                prefix += self._pps
            if prefix:
                payload = prefix + payload
                self.counters.parameter_sets_added += 1
            self._seen_keyframe = True
            self.counters.keyframes += 1
        elif not self._seen_keyframe:
            self.counters.skipped_before_keyframe += 1
            return []
        t_ns = _ns(t_recv_s)
        stamp_ns = _ns(t_recv_s - self.view.video_delay_s)
        self._video_stamps[int(frame.frame_number)] = stamp_ns
        self._video_stamps.move_to_end(int(frame.frame_number))
        while len(self._video_stamps) > _VIDEO_STAMPS_KEPT:
            self._video_stamps.popitem(last=False)
        out = []
        if keyframe or not self._calibration_sent:
            out.append(self._calibration(t_ns, stamp_ns, frame.display_width, frame.display_height))
        video = fg.CompressedVideo(timestamp=_stamp_ns(stamp_ns), frame_id=CAMERA_FRAME, data=payload, format="h264")
        out.append(FoxgloveMessage(VIDEO_TOPIC, "foxglove.CompressedVideo", t_ns, video.encode()))
        self.counters.video_frames += 1
        return out

    def _calibration(self, t_ns: int, stamp_ns: int, width: int, height: int) -> FoxgloveMessage:
        self.camera = self.view.camera.scaled_to(int(width), int(height))
        self._calibration_sent = True
        camera = self.camera
        k = list(camera.camera_matrix)
        distortion = list(camera.distortion)
        model = "plumb_bob" if len(distortion) <= 5 else "rational_polynomial"
        projection = [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0]
        calibration = fg.CameraCalibration(
            timestamp=_stamp_ns(stamp_ns), frame_id=CAMERA_FRAME, width=camera.width_px, height=camera.height_px,
            distortion_model=model, D=distortion, K=k, R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], P=projection,
        )
        return FoxgloveMessage(CALIBRATION_TOPIC, "foxglove.CameraCalibration", t_ns, calibration.encode())

    # -- derived channels -------------------------------------------------------------------

    def _navdata(self, t_s: float, message: Mapping) -> list[FoxgloveMessage]:
        self._roll_pitch = (_finite_number(message.get("roll_rad")), _finite_number(message.get("pitch_rad")))
        return []

    def _marker(self, t_s: float, message: Mapping) -> list[FoxgloveMessage]:
        frame_number = message.get("frame_number")
        stamp_ns = self._video_stamps.get(frame_number) if isinstance(frame_number, int) else None
        if stamp_ns is None:
            stamp_ns = _ns(_finite_number(message.get("t_capture_s"), t_s))
        stamp = _stamp_ns(stamp_ns)
        t_ns = _ns(t_s)
        points = [self._valid_region(stamp)]
        circles, texts = [], []
        out = []
        corners = message.get("corners_px") if message.get("seen") else None
        if corners:
            corner_values = [(float(u), float(v)) for u, v in corners]
            points.append(fg.PointsAnnotation(timestamp=stamp, type=fg.PointsAnnotationType.LineLoop,
                                              points=[fg.Point2(x=u, y=v) for u, v in corner_values],
                                              outline_color=_GREEN, thickness=2.0))
            first_u, first_v = corner_values[0]  # OpenCV's first corner: the marker's top left
            texts.append(fg.TextAnnotation(timestamp=stamp, position=fg.Point2(x=first_u + 4, y=first_v - 6),
                                           text=f"id {self.view.marker_id}", font_size=14.0, text_color=_GREEN,
                                           background_color=_color(0, 0, 0, 0.5)))
            center = message.get("center_px")
            if center:
                inside = self._in_valid_region(float(center[0]), float(center[1]))
                circles.append(fg.CircleAnnotation(timestamp=stamp, position=fg.Point2(x=float(center[0]),
                                                                                        y=float(center[1])),
                                                   diameter=10.0, thickness=2.0, outline_color=_GREEN if inside
                                                   else _ORANGE, fill_color=_color(0, 0, 0, 0)))
            position = _vector(message.get("position_g_m"))
            if position is not None:
                rotation = ground_from_body(_finite_number(message.get("roll_rad")),
                                            _finite_number(message.get("pitch_rad")),
                                            _finite_number(message.get("yaw_rad")))
                transform = fg.FrameTransform(timestamp=stamp, parent_frame_id=GROUND_FRAME,
                                              child_frame_id=VISION_BODY_FRAME,
                                              translation=fg.Vector3(x=position[0], y=position[1], z=position[2]),
                                              rotation=_quat(rotation))
                out.append(FoxgloveMessage(TF_TOPIC, "foxglove.FrameTransforms", t_ns,
                                           fg.FrameTransforms(transforms=[transform]).encode()))
                self.counters.transforms += 1
        annotations = fg.ImageAnnotations(timestamp=stamp, circles=circles, points=points, texts=texts)
        out.insert(0, FoxgloveMessage(ANNOTATIONS_TOPIC, "foxglove.ImageAnnotations", t_ns, annotations.encode()))
        self.counters.annotations += 1
        return out

    def _valid_region(self, stamp):
        """Figure 7's valid region: the central part of the image the reference point must be in to turn."""
        width, height = self.camera.width_px, self.camera.height_px
        fx, fy = self.view.valid_region_fraction
        half_w, half_h = fx * width / 2, fy * height / 2
        cx, cy = width / 2, height / 2
        corners = [(cx - half_w, cy - half_h), (cx + half_w, cy - half_h), (cx + half_w, cy + half_h),
                   (cx - half_w, cy + half_h)]
        return fg.PointsAnnotation(timestamp=stamp, type=fg.PointsAnnotationType.LineLoop,
                                   points=[fg.Point2(x=x, y=y) for x, y in corners], outline_color=_GREY,
                                   thickness=1.0)

    def _in_valid_region(self, u: float, v: float) -> bool:
        """The same rule as the autopilot's (autoland.control.perception)."""
        width, height = self.camera.width_px, self.camera.height_px
        fx, fy = self.view.valid_region_fraction
        return abs(u - width / 2) <= fx * width / 2 and abs(v - height / 2) <= fy * height / 2

    def _estimate(self, t_s: float, message: Mapping) -> list[FoxgloveMessage]:
        position = _vector(message.get("position_g_m"))
        if position is None:
            return []
        yaw = _finite_number(message.get("yaw_rad"))
        roll, pitch = self._roll_pitch
        stamp_s = _finite_number(message.get("t_s"), t_s)
        stamp = _stamp(stamp_s)
        t_ns = _ns(t_s)
        ground_to_body = fg.FrameTransform(timestamp=stamp, parent_frame_id=GROUND_FRAME, child_frame_id=BODY_FRAME,
                                           translation=fg.Vector3(x=position[0], y=position[1], z=position[2]),
                                           rotation=_quat(ground_from_body(roll, pitch, yaw)))
        body_to_camera = fg.FrameTransform(timestamp=stamp, **self._body_to_camera)
        out = [FoxgloveMessage(TF_TOPIC, "foxglove.FrameTransforms", t_ns,
                               fg.FrameTransforms(transforms=[ground_to_body, body_to_camera]).encode())]
        self.counters.transforms += 1
        self._extend_path(position)
        if stamp_s - self._last_scene_t_s >= _SCENE_PERIOD_S:
            self._last_scene_t_s = stamp_s
            out.append(self._scene(t_ns, stamp))
        return out

    def _extend_path(self, position: tuple[float, float, float]) -> None:
        self._last_position = position
        if self._path and math.dist(self._path[-1], position) < _PATH_STEP_M:
            return
        self._path.append(position)
        if len(self._path) > _PATH_MAX_POINTS:
            self._path = self._path[::2]

    def _scene(self, t_ns: int, stamp) -> FoxgloveMessage:
        size = self.view.marker_size_m
        marker = fg.SceneEntity(
            timestamp=stamp, frame_id=GROUND_FRAME, id="marker", frame_locked=True,
            cubes=[
                # The white paper around the black square (the ArUco quiet zone), then the square itself.
                fg.CubePrimitive(pose=fg.Pose(position=fg.Vector3(x=0, y=0, z=0.0005),
                                              orientation=fg.Quaternion(x=0, y=0, z=0, w=1)),
                                 size=fg.Vector3(x=size * 1.5, y=size * 1.5, z=0.001), color=_color(1, 1, 1)),
                fg.CubePrimitive(pose=fg.Pose(position=fg.Vector3(x=0, y=0, z=0.0015),
                                              orientation=fg.Quaternion(x=0, y=0, z=0, w=1)),
                                 size=fg.Vector3(x=size, y=size, z=0.001), color=_BLACK),
            ],
            arrows=[fg.ArrowPrimitive(pose=fg.Pose(position=fg.Vector3(x=0, y=0, z=0.002),
                                                   orientation=fg.Quaternion(x=0, y=0, z=0, w=1)),
                                      shaft_length=size * 0.6, shaft_diameter=0.005, head_length=size * 0.2,
                                      head_diameter=0.015, color=_color(1, 0.2, 0.2))],  # +x_G
            texts=[fg.TextPrimitive(pose=fg.Pose(position=fg.Vector3(x=0, y=-size, z=0.01),
                                                 orientation=fg.Quaternion(x=0, y=0, z=0, w=1)),
                                    billboard=True, font_size=14.0, scale_invariant=True, color=_color(1, 1, 1),
                                    text=f"marker {self.view.marker_id}")],
        )
        bx, by, bz = _DRONE_BODY_M
        drone = fg.SceneEntity(
            timestamp=stamp, frame_id=BODY_FRAME, id="drone", frame_locked=True,
            cubes=[fg.CubePrimitive(pose=_IDENTITY_POSE, size=fg.Vector3(x=bx, y=by, z=bz),
                                    color=_color(0.2, 0.5, 1.0, 0.5))],
            arrows=[fg.ArrowPrimitive(pose=_IDENTITY_POSE, shaft_length=bx * 0.5, shaft_diameter=0.02,
                                      head_length=0.08, head_diameter=0.05, color=_color(1, 0.8, 0))],  # the nose
        )
        path = fg.SceneEntity(
            timestamp=stamp, frame_id=GROUND_FRAME, id="path", frame_locked=True,
            lines=[fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, pose=_IDENTITY_POSE, thickness=0.01,
                                    points=[fg.Point3(x=x, y=y, z=z) for x, y, z in self._path],
                                    color=_color(0.2, 0.9, 1.0))],
        )
        entities = [marker, drone, path]
        if self._touchdown is not None:
            x, y, _ = self._touchdown
            distance_cm = 100.0 * math.hypot(x, y)
            entities.append(fg.SceneEntity(
                timestamp=stamp, frame_id=GROUND_FRAME, id="touchdown", frame_locked=True,
                cylinders=[fg.CylinderPrimitive(pose=fg.Pose(position=fg.Vector3(x=x, y=y, z=0.004),
                                                             orientation=fg.Quaternion(x=0, y=0, z=0, w=1)),
                                                size=fg.Vector3(x=0.03, y=0.03, z=0.004), bottom_scale=1.0,
                                                top_scale=1.0, color=_color(1, 0.1, 0.1))],
                texts=[fg.TextPrimitive(pose=fg.Pose(position=fg.Vector3(x=x, y=y, z=0.05),
                                                     orientation=fg.Quaternion(x=0, y=0, z=0, w=1)),
                                        billboard=True, font_size=14.0, scale_invariant=True,
                                        color=_color(1, 0.3, 0.3),
                                        text=f"touchdown {distance_cm:.1f} cm from the centre (estimate)")],
            ))
        self.counters.scenes += 1
        return FoxgloveMessage(SCENE_TOPIC, "foxglove.SceneUpdate", t_ns,
                               fg.SceneUpdate(entities=entities).encode())

    def _transition(self, t_s: float, message: Mapping) -> list[FoxgloveMessage]:
        state = str(message.get("state", ""))
        reason = str(message.get("reason", ""))
        stamp_s = _finite_number(message.get("t_s"), t_s)
        level = fg.LogLevel.Error if state in _ERROR_STATES else (
            fg.LogLevel.Warning if state in _WARNING_STATES else fg.LogLevel.Info)
        out = [self._log(stamp_s, f"{state}: {reason}", level, "autopilot")]
        if state in _TOUCHDOWN_STATES and self._touchdown is None and self._last_position is not None:
            x, y, _ = self._last_position
            self._touchdown = (x, y, stamp_s)
            out.append(self._scene(_ns(t_s), _stamp(stamp_s)))
        return out

    def _summary(self, t_s: float, message: Mapping) -> list[FoxgloveMessage]:
        outcome = message.get("outcome")
        error = message.get("final_error_m")
        text = f"result: {outcome}" + ("" if not isinstance(error, (int, float)) else f", final error "
                                        f"{100 * float(error):.1f} cm")
        return [self._log(_finite_number(message.get("t_s"), t_s), text, fg.LogLevel.Info, "station")]

    def _log(self, t_s: float, text: str, level, source: str) -> FoxgloveMessage:
        self.counters.logs += 1
        entry = fg.Log(timestamp=_stamp(t_s), level=level, message=text, name=source)
        return FoxgloveMessage(LOG_TOPIC, "foxglove.Log", _ns(t_s), entry.encode())

    def _bad(self, text: str) -> None:
        self.counters.bad_inputs += 1
        if not self.counters.first_bad_input:
            self.counters.first_bad_input = text

    _HANDLERS = {
        "navdata": _navdata,
        "marker": _marker,
        "estimate": _estimate,
        "transition": _transition,
        "summary": _summary,
    }
