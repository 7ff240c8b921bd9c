"""The recording's channels: names, MCAP topics and the JSON Schemas of the derived ones.

One place so the recorder, the reader, replay, export and the docs agree.
"""

from __future__ import annotations

# Raw bytes carry no schema (schema id 0); the encoding tells tools not to try decoding them.
RAW_ENCODING = "application/octet-stream"

# The link's raw tap channel -> the MCAP channel's metadata (what a Foxglove user sees).
RAW_CHANNELS: dict[str, dict[str, str]] = {
    "navdata_in": {"direction": "drone->station", "transport": "udp:5554", "unit": "one datagram per message"},
    "video_in": {
        "direction": "drone->station",
        "transport": "tcp:5555",
        "unit": "TCP bytes as received (PaVE + H.264)",
    },
    "at_out": {"direction": "station->drone", "transport": "udp:5556", "unit": "one datagram per message"},
}

RAW_PREFIX = "/raw/"


def raw_topic(channel: str) -> str:
    return RAW_PREFIX + channel


def derived_topic(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def topic_name(topic: str) -> str:
    """An MCAP topic back to the recorder's name: "/raw/video_in" -> "video_in", "/marker" -> "marker"."""
    if topic.startswith(RAW_PREFIX):
        return topic[len(RAW_PREFIX):]
    return topic.lstrip("/")


_NUM = {"type": ["number", "null"]}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_TIME = {"type": "number", "description": "seconds on the station's monotonic clock"}


def _object(title: str, description: str, properties: dict, required: tuple[str, ...]) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(required),
        "additionalProperties": True,  # the station may add fields; readers ignore what they don't know
    }


DERIVED_SCHEMAS: dict[str, dict] = {
    "navdata": _object(
        "autoland.NavSample",
        "One decoded navdata demo report, SI, body frame FLU (autoland.types.NavSample).",
        {
            "t_recv_s": _TIME,
            "t_capture_s": _TIME,
            "sequence": {"type": "integer"},
            "state_flags": {"type": "integer", "description": "32-bit drone state word"},
            "ctrl_state_major": {"type": "integer"},
            "battery_pct": _NUM,
            "roll_rad": _NUM,
            "pitch_rad": _NUM,
            "yaw_rad": _NUM,
            "height_m": _NUM,
            "velocity_body_m_s": _VEC3,
        },
        ("t_capture_s", "height_m", "yaw_rad", "velocity_body_m_s"),
    ),
    "marker": _object(
        "autoland.MarkerFix",
        "One processed video frame: seen=false, or the marker fix (pose of the drone in frame G).",
        {
            "t_capture_s": _TIME,
            "seen": {"type": "boolean"},
            "frame_number": {"type": ["integer", "null"]},
            "position_g_m": {"oneOf": [_VEC3, {"type": "null"}]},
            "camera_position_g_m": {"oneOf": [_VEC3, {"type": "null"}]},
            "roll_rad": _NUM,
            "pitch_rad": _NUM,
            "yaw_rad": _NUM,
            "corners_px": {"type": ["array", "null"], "items": {"type": "array", "items": {"type": "number"}}},
            "reprojection_error_px": _NUM,
            "center_px": {"type": ["array", "null"], "items": {"type": "number"}},
            "flip_avoided": {"type": "boolean"},
        },
        ("t_capture_s", "seen"),
    ),
    "estimate": _object(
        "autoland.Estimate",
        "The landing estimator's state in frame G and its covariance.",
        {
            "t_s": _TIME,
            "position_g_m": _VEC3,
            "velocity_g_m_s": _VEC3,
            "yaw_rad": _NUM,
            "covariance": {"type": ["array", "null"], "items": {"type": "array", "items": _NUM}},
            "marker_visible": {"type": "boolean"},
            "last_fix_t_s": _NUM,
        },
        ("t_s", "position_g_m", "velocity_g_m_s"),
    ),
    "control": _object(
        "autoland.ControlOutput",
        "One autopilot step: the action, the PCMD (the drone's signs, fractions of the maxima) and the state.",
        {
            "t_s": _TIME,
            "state": {"type": "string"},
            "action": {"type": "string"},
            "command": {
                "type": "object",
                "properties": {
                    "hover": {"type": "boolean"},
                    "roll": _NUM,
                    "pitch": _NUM,
                    "gaz": _NUM,
                    "yaw": _NUM,
                },
            },
            "velocity_setpoint_g_m_s": {"oneOf": [_VEC3, {"type": "null"}]},
        },
        ("t_s", "state", "action", "command"),
    ),
    "transition": _object(
        "autoland.Transition",
        "The landing state machine entered `state` at t_s, for `reason`.",
        {
            "t_s": _TIME,
            "state": {"type": "string"},
            "from_state": {"type": ["string", "null"]},
            "reason": {"type": "string"},
        },
        ("t_s", "state", "reason"),
    ),
    "identification": _object(
        "autoland.Identification",
        "The drone identified in flight: per constant its value in use, std, configured value, estimate, reason.",
        {
            "t_s": _TIME,
            **{name: {"type": "object", "properties": {"value": _NUM, "std": _NUM, "configured": _NUM,
                                                        "identified": {"type": "boolean"}, "estimate": _NUM,
                                                        "reason": {"type": "string"}}}
               for name in ("dead_time_s", "tilt_gain_rad", "tilt_time_constant_s", "video_delay_s",
                            "velocity_gain_m_s", "velocity_time_constant_s", "flow_scale")},
        },
        ("t_s",),
    ),
    "summary": _object(
        "autoland.FlightSummary",
        "The flight's outcome, as the station saw it at the end.",
        {"t_s": _TIME, "outcome": {"type": ["string", "null"]}},
        ("t_s",),
    ),
}

GENERIC_SCHEMA = _object("autoland.Other", "A derived channel without a dedicated schema.", {}, ())


def derived_schema(name: str) -> tuple[str, dict]:
    """(schema name, JSON Schema) of derived channel `name`."""
    key = topic_name(name)
    schema = DERIVED_SCHEMAS.get(key, GENERIC_SCHEMA)
    return schema["title"], schema


KNOWN_TOPICS = frozenset([raw_topic(c) for c in RAW_CHANNELS] + [derived_topic(n) for n in DERIVED_SCHEMAS])


# -- Foxglove's well-known channels (autoland/record/foxglove_channels.py builds them) ---------------
# Protobuf, with the schemas foxglove-sdk ships; beside the raw and JSON channels above.

VIDEO_TOPIC = "/camera/bottom/video"
CALIBRATION_TOPIC = "/camera/bottom/calibration"
ANNOTATIONS_TOPIC = "/camera/bottom/annotations"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
LOG_TOPIC = "/log"
FOXGLOVE_ENCODING = "protobuf"

# topic -> schema name
FOXGLOVE_TOPICS: dict[str, str] = {
    VIDEO_TOPIC: "foxglove.CompressedVideo",
    CALIBRATION_TOPIC: "foxglove.CameraCalibration",
    ANNOTATIONS_TOPIC: "foxglove.ImageAnnotations",
    TF_TOPIC: "foxglove.FrameTransforms",
    SCENE_TOPIC: "foxglove.SceneUpdate",
    LOG_TOPIC: "foxglove.Log",
}

KNOWN_TOPICS = KNOWN_TOPICS | frozenset(FOXGLOVE_TOPICS)
