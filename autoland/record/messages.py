"""Derived-channel messages from the station's typed values (schemas in autoland.record.schemas).

The station calls e.g. `recorder.derived("marker", t, marker_message(t_capture_s, fix))`. Builders
read attributes by name, so a type growing a field does not break recording.

Values are rounded to 7 significant digits (float32 precision, what the drone itself sends; a
third of the bytes of repr()), covariances to 6; times (`*_s` on the monotonic clock) are kept whole.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _round(value: float, digits: int = 7) -> float | None:
    if not math.isfinite(value):
        return None
    return float(f"{value:.{digits}g}")


def _vec(value: Any, digits: int = 7) -> list[float | None] | None:
    if value is None:
        return None
    return [_round(float(v), digits) for v in np.asarray(value, dtype=float).ravel()]


def _num(value: Any) -> float | None:
    if value is None:
        return None
    return _round(float(value))


def _time(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def navdata_message(sample, *, t_recv_s: float | None = None, sequence: int | None = None,
                    ctrl_state_minor: int | None = None) -> dict:
    """A NavSample (frame B, SI) plus what the packet said that the sample leaves out."""
    return {
        "t_recv_s": t_recv_s,
        "t_capture_s": sample.t_capture_s,
        "sequence": sequence,
        "state_flags": int(sample.state_flags),
        "ctrl_state_major": int(sample.ctrl_state_major),
        "ctrl_state_minor": ctrl_state_minor,
        "battery_pct": _num(sample.battery_pct),
        "roll_rad": _num(sample.roll_rad),
        "pitch_rad": _num(sample.pitch_rad),
        "yaw_rad": _num(sample.yaw_rad),
        "height_m": _num(sample.height_m),
        "velocity_body_m_s": _vec(sample.velocity_body_m_s),
    }


def marker_message(t_capture_s: float, fix, *, frame_number: int | None = None) -> dict:
    """One processed frame: `fix` is a MarkerFix or None (marker unseen)."""
    if fix is None:
        return {"t_capture_s": t_capture_s, "seen": False, "frame_number": frame_number}
    return {
        "t_capture_s": fix.t_capture_s,
        "seen": True,
        "frame_number": frame_number,
        "position_g_m": _vec(fix.position_g_m),
        "camera_position_g_m": _vec(fix.camera_position_g_m),
        "roll_rad": _num(fix.roll_rad),
        "pitch_rad": _num(fix.pitch_rad),
        "yaw_rad": _num(fix.yaw_rad),
        "corners_px": [_vec(corner) for corner in np.asarray(fix.corners_px, dtype=float).reshape(-1, 2)],
        "reprojection_error_px": _num(fix.reprojection_error_px),
        "center_px": _vec(fix.center_px),
        "flip_avoided": bool(getattr(fix, "flip_avoided", False)),
    }


def estimate_message(t_s: float, estimate) -> dict:
    """The estimator's Estimate (position/velocity in G, yaw, covariance ...)."""
    covariance = getattr(estimate, "covariance", None)
    message = {
        "t_s": t_s,
        "position_g_m": _vec(estimate.position_g_m),
        "velocity_g_m_s": _vec(estimate.velocity_g_m_s),
        "yaw_rad": _num(getattr(estimate, "yaw_rad", None)),
        "covariance": None if covariance is None else [_vec(row, 6) for row in np.asarray(covariance, dtype=float)],
        "marker_visible": bool(getattr(estimate, "marker_visible", False)),
        "last_fix_t_s": _time(getattr(estimate, "last_fix_t_s", None)),
        "vision_locked": bool(getattr(estimate, "vision_locked", False)),
        "frame_resets": int(getattr(estimate, "frame_resets", 0)),
    }
    return message


def command_dict(command) -> dict:
    return {
        "hover": bool(command.hover),
        # Exact: the replay compares these with what was sent.
        "roll": float(command.roll),
        "pitch": float(command.pitch),
        "gaz": float(command.gaz),
        "yaw": float(command.yaw),
    }


def control_message(t_s: float, output, **extra: Any) -> dict:
    """One Autopilot step's ControlOutput (action, PilotCommand, state) and optional extras
    such as velocity_setpoint_g_m_s."""
    action = output.action
    message = {
        "t_s": t_s,
        "state": str(output.state),
        "action": getattr(action, "value", str(action)),
        "command": command_dict(output.command),
    }
    setpoint = getattr(output, "velocity_setpoint_g_m_s", None)
    if setpoint is not None:
        message["velocity_setpoint_g_m_s"] = _vec(setpoint)
    message.update({k: _num(v) if isinstance(v, float) and not k.endswith("_s") else v for k, v in extra.items()})
    return message


def transition_message(t_s: float, state: str, reason: str, from_state: str | None = None) -> dict:
    return {"t_s": t_s, "state": str(state), "from_state": from_state, "reason": str(reason)}


def summary_message(t_s: float, outcome: str | None, **values: Any) -> dict:
    return {"t_s": t_s, "outcome": outcome, **values}


def identification_message(t_s: float, identification) -> dict:
    """The drone as identified at t_s: each value with its std, the configured one and whether
    identified (an estimation.identification.Identification, read through its `to_dict`)."""
    return {"t_s": _time(t_s), **identification.to_dict()}
