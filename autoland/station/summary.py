"""The flight summary (`autoland fly --summary-json`) and the documented exit codes."""

from __future__ import annotations

import math
from collections.abc import Iterable

EXIT_LANDED = 0  # landed on the marker (or a dry run that saw navdata and video)
EXIT_ERROR = 1  # a one-line error (bad config, cannot connect, ...)
EXIT_USAGE = 2  # bad command line (click)
EXIT_PREFLIGHT = 3  # preflight refused the flight (battery, emergency, no video ...)
EXIT_LINK_LOST = 4  # navdata stopped; hover was commanded, the drone's watchdog lands it
EXIT_ABORTED = 5  # Ctrl-C: landed where it was (a second Ctrl-C: motors cut)
EXIT_TIMEOUT = 6  # the mission or a phase ran out of time; landed where it was
EXIT_OFF_MARKER = 7  # landed, but not on the marker (marker lost, low battery, inaccurate)
EXIT_TAKEOFF_FAILED = 8  # the drone did not take off
EXIT_CRASHED = 9  # the drone fell, was cut far above the floor, or went into an emergency not ordered
EXIT_LOST_CONTROL = 10  # the drone stopped obeying (landing by itself, ignoring a LAND, climbing against us)
EXIT_LIMIT = 11  # a limit of control.limits was breached (ceiling, distance, time, battery, link): landed there
EXIT_RESET_FAILED = 12  # landed, but the drone stayed in emergency after every reset (reset it before flying)

EXIT_CODE_TEXT = {
    EXIT_LANDED: "landed on the marker",
    EXIT_ERROR: "error",
    EXIT_USAGE: "usage error",
    EXIT_PREFLIGHT: "preflight refused",
    EXIT_LINK_LOST: "link lost",
    EXIT_ABORTED: "aborted",
    EXIT_TIMEOUT: "timeout",
    EXIT_OFF_MARKER: "landed off the marker",
    EXIT_TAKEOFF_FAILED: "takeoff failed",
    EXIT_CRASHED: "crashed",
    EXIT_LOST_CONTROL: "lost control",
    EXIT_LIMIT: "limit breached",
    EXIT_RESET_FAILED: "emergency reset failed",
}


def exit_code(outcome) -> int:
    """The process exit code for an autopilot Outcome (None: the run ended without one)."""
    if outcome is None:
        return EXIT_TIMEOUT
    result = outcome.result
    if result == "landed":
        return EXIT_LANDED if outcome.on_marker else EXIT_OFF_MARKER
    return {
        "dry_run": EXIT_LANDED,
        "refused": EXIT_PREFLIGHT,
        "link_lost": EXIT_LINK_LOST,
        "aborted": EXIT_ABORTED,
        "emergency": EXIT_ABORTED,
        "timeout": EXIT_TIMEOUT,
        "takeoff_failed": EXIT_TAKEOFF_FAILED,
        "marker_lost": EXIT_OFF_MARKER,
        "battery_low": EXIT_OFF_MARKER,
        "crashed": EXIT_CRASHED,
        "lost_control": EXIT_LOST_CONTROL,
        "limit": EXIT_LIMIT,
        "wrong_marker": EXIT_OFF_MARKER,
        "reset_failed": EXIT_RESET_FAILED,
    }.get(result, EXIT_ERROR)


def percentile(values: Iterable[float], q: float) -> float | None:
    """Linear-interpolated percentile (q in 0..100); None for no values."""
    data = sorted(values)
    if not data:
        return None
    position = (len(data) - 1) * q / 100.0
    low = math.floor(position)
    high = min(low + 1, len(data) - 1)
    return data[low] + (data[high] - data[low]) * (position - low)


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(float(value), digits)


def flight_summary(autopilot, *, t0_s: float, vision_hz: float | None, latencies_s: Iterable[float]) -> dict:
    """The fields README.md documents; times of `states` are seconds since `t0_s`."""
    outcome = autopilot.outcome
    latencies_ms = [1000.0 * v for v in latencies_s]
    p50, p95 = percentile(latencies_ms, 50), percentile(latencies_ms, 95)
    return {
        "landed": bool(outcome and outcome.landed),
        "on_marker": bool(outcome and outcome.on_marker),
        "final_error_m": _round(outcome.final_error_m if outcome else None, 4),
        "yaw_error_deg": _round(outcome.yaw_error_deg if outcome else None, 2),
        "duration_s": _round(outcome.duration_s if outcome else None, 3),
        "states": [
            {"state": tr.state, "t_s": round(tr.t_s - t0_s, 3), "reason": tr.reason} for tr in autopilot.transitions
        ],
        "frames_processed": int(autopilot.frames_processed),
        "vision_hz": _round(vision_hz, 2),
        "latency_ms_p50": _round(p50, 2),
        "latency_ms_p95": _round(p95, 2),
        "counters": dict(autopilot.counters),  # navdata rejected, cuts refused, non-finite demands
        "identified": _identified(autopilot),
    }


def _identified(autopilot) -> dict | None:
    """`identified`: the drone measured in flight (estimation.identification), each value with its
    std, the configured value and whether identified; None for an autopilot without an identifier."""
    identification = getattr(autopilot, "identification", None)
    return None if identification is None else identification.to_dict()


def sim_truth(touchdown) -> dict:
    """`sim_truth` of `autoland fly --sim`'s summary: the simulated world's own scoring of the last
    touchdown (a sim.world.Touchdown; None before one: every value null)."""
    if touchdown is None:
        return {"distance_m": None, "yaw_deg": None, "descent_speed_m_s": None, "cause": None}
    return {
        "distance_m": _round(touchdown.distance_to_marker_m, 4),
        "yaw_deg": _round(abs(math.degrees(touchdown.yaw_error_rad)), 2),
        "descent_speed_m_s": _round(touchdown.descent_speed_m_s, 3),
        "cause": touchdown.cause,
    }
