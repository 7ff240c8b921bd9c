"""Derived-channel messages built from the station's real types match their JSON Schemas."""

from __future__ import annotations

import json

import numpy as np

from autoland.control.autopilot import ControlOutput
from autoland.record.messages import (
    control_message,
    estimate_message,
    marker_message,
    navdata_message,
    summary_message,
    transition_message,
)
from autoland.record.recorder import encode_json
from autoland.record.schemas import DERIVED_SCHEMAS
from autoland.types import FlightAction, MarkerFix, NavSample, PilotCommand

T = 2365.941066097  # a monotonic time with ns digits: must survive exactly


def _check(name: str, message: dict) -> dict:
    decoded = json.loads(encode_json(message))
    schema = DERIVED_SCHEMAS[name]
    assert set(schema["required"]) <= set(decoded), (name, decoded)
    for key, spec in schema["properties"].items():
        if key in decoded and decoded[key] is not None and "type" in spec:
            kinds = spec["type"] if isinstance(spec["type"], list) else [spec["type"]]
            python = {"number": (int, float), "integer": (int,), "string": (str,), "boolean": (bool,), "array": (list,),
                      "object": (dict,), "null": (type(None),)}
            assert isinstance(decoded[key], tuple(t for k in kinds for t in python[k])), (name, key)
    return decoded


def test_navdata_marker_estimate_control_transition_summary():
    sample = NavSample(T - 0.04, 0x0F8000D1, 3, 87.0, 0.0123456789, -0.02, 1.2345678901, 1.3, (0.1234567891, -0.2, 0.0))
    nav = _check("navdata", navdata_message(sample, t_recv_s=T, sequence=42, ctrl_state_minor=1))
    assert nav["t_recv_s"] == T and nav["t_capture_s"] == T - 0.04
    assert nav["yaw_rad"] == 1.234568 and nav["velocity_body_m_s"] == [0.1234568, -0.2, 0.0]

    fix = MarkerFix(T - 0.1, np.array([0.1, -0.2, 1.25]), np.array([0.1, -0.2, 1.2]), 0.01, -0.02, 0.5,
                    np.array([[300.5, 200.25], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]]), 0.3, (320.0, 220.0))
    seen = _check("marker", marker_message(fix.t_capture_s, fix, frame_number=7))
    assert seen["seen"] and seen["t_capture_s"] == T - 0.1 and seen["corners_px"][0] == [300.5, 200.25]
    unseen = _check("marker", marker_message(T, None))
    assert unseen == {"t_capture_s": T, "seen": False, "frame_number": None}

    class Estimate:  # the estimator's fields, by name
        position_g_m = np.array([0.1, 0.2, float("nan")])
        velocity_g_m_s = np.zeros(3)
        yaw_rad = 0.5
        covariance = np.eye(6) * 1.23456789e-4
        marker_visible = True
        last_fix_t_s = T - 0.2
        vision_locked = True
        frame_resets = 1

    est = _check("estimate", estimate_message(T, Estimate()))
    assert est["position_g_m"] == [0.1, 0.2, None] and est["last_fix_t_s"] == T - 0.2
    assert est["covariance"][0][0] == 1.23457e-4 and len(est["covariance"]) == 6

    command = PilotCommand(False, 0.1, -0.123456789012, 0.0, 0.0)
    out = ControlOutput(FlightAction.TAKEOFF, command, "TAKEOFF", height_m=0.3333333333)
    control = _check("control", control_message(T, out, height_m=out.height_m, error_m=None))
    assert control["action"] == "takeoff" and control["state"] == "TAKEOFF"
    assert control["command"]["pitch"] == -0.123456789012  # exact: replay compares it with the AT datagram
    assert control["height_m"] == 0.3333333

    assert _check("transition", transition_message(T, "CLIMB", "flying at 0.96 m"))["reason"] == "flying at 0.96 m"
    assert _check("summary", summary_message(T, "landed", final_error_m=0.02))["final_error_m"] == 0.02
