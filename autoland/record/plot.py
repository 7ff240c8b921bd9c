"""The paper's Figure 14 for any recorded flight, plus a top view of the path over the marker.

Left column, against time since the first message, with the landing state machine's states
shaded behind every panel: x, y, z and yaw from the IMU (dead reckoning of the drone's own
velocities, ultrasound for z, the drone's heading for yaw), from vision (marker fixes) and the
fused estimate; the real velocities (estimate) against the commanded ones (PCMD fractions on a
right-hand axis, or the controller's velocity setpoint when recorded); marker seen / unseen.
Right: the top view. Headless: a matplotlib Figure on the Agg canvas, no pyplot state.

`flight_series()` is the pure part (recording -> arrays); `plot_flight()` draws them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from autoland.record.reader import Recording

TIME_PANELS = ("x", "y", "z", "yaw", "vx", "vy", "vz", "marker")
VIDEO_GAP_S = 0.3  # no processed frame for this long: drawn as "unseen" (video stalled or lost)


def _gaps(times: np.ndarray, longer_than_s: float) -> list[tuple[float, float]]:
    return [(float(a), float(b)) for a, b in pairwise(times) if b - a > longer_than_s]


@dataclass
class FlightSeries:
    t0_s: float
    nav_t: np.ndarray = field(default_factory=lambda: np.empty(0))
    imu_position: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))  # dead reckoning in G; z ultrasound
    imu_yaw: np.ndarray = field(default_factory=lambda: np.empty(0))
    fix_t: np.ndarray = field(default_factory=lambda: np.empty(0))
    fix_position: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    fix_yaw: np.ndarray = field(default_factory=lambda: np.empty(0))
    frame_t: np.ndarray = field(default_factory=lambda: np.empty(0))
    frame_seen: np.ndarray = field(default_factory=lambda: np.empty(0))
    est_t: np.ndarray = field(default_factory=lambda: np.empty(0))
    est_position: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    est_velocity: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    est_yaw: np.ndarray = field(default_factory=lambda: np.empty(0))
    cmd_t: np.ndarray = field(default_factory=lambda: np.empty(0))
    cmd_g: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))  # PCMD fractions along x_G, y_G, z_G
    setpoint_t: np.ndarray = field(default_factory=lambda: np.empty(0))
    setpoint: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    states: list[tuple[float, float, str]] = field(default_factory=list)  # (start, end, state), relative
    video_gaps: list[tuple[float, float]] = field(default_factory=list)  # no frame processed at all
    touchdown_t: float | None = None
    marker_size_m: float = 0.13
    outcome: str | None = None
    # The touchdown's distance from the marker centre: the recorded summary's final error (the
    # autopilot's own figure, camera centre to marker) when there is one, else the estimate's
    # position at touchdown. The top view and the info box both print this one value.
    final_error_m: float | None = None
    end_xy: tuple[float, float] | None = None  # the estimate at touchdown (or at the end)

    def empty(self) -> bool:
        return not (len(self.nav_t) or len(self.est_t) or len(self.fix_t) or len(self.frame_t) or len(self.cmd_t))


def _arr(rows, n=None) -> np.ndarray:
    a = np.asarray([[np.nan if v is None else v for v in r] for r in rows], dtype=float)
    if a.size == 0:
        return np.empty((0, n or 0))
    return a


def _get(d: dict, key: str, n: int | None = None):
    value = d.get(key)
    if n is None:
        return np.nan if value is None else value
    if not isinstance(value, list) or len(value) != n:
        return [None] * n
    return value


def flight_series(recording: Recording) -> FlightSeries:
    """Everything the figure draws, from the recording's derived channels, times relative to t0."""
    times = [m.t_s for m in recording.messages]
    t0 = min(times) if times else 0.0
    config = recording.metadata_json("autoland", "config", {}) or {}
    series = FlightSeries(t0_s=t0)
    series.marker_size_m = float(config.get("marker", {}).get("size_m", 0.13)) if isinstance(config, dict) else 0.13
    guess = (config.get("control", {}) if isinstance(config, dict) else {}).get("marker_guess_m", [0.0, 0.0])

    def tkey(v: dict, log_t: float, *keys: str) -> float:
        for key in keys:
            if isinstance(v.get(key), (int, float)):
                return float(v[key]) - t0
        return log_t - t0

    nav = [(tkey(v, t, "t_capture_s"), v) for t, v in recording.values("navdata")]
    nav.sort(key=lambda p: p[0])
    if nav:
        series.nav_t = np.array([t for t, _ in nav])
        yaw = np.array([_get(v, "yaw_rad") for _, v in nav], dtype=float)
        vel_b = _arr([_get(v, "velocity_body_m_s", 3) for _, v in nav], 3)
        height = np.array([_get(v, "height_m") for _, v in nav], dtype=float)
        # Dead reckoning as before the marker is seen: the takeoff heading is +x_G and the
        # marker sits at marker_guess_m from the takeoff point (control config).
        yaw_rel = yaw - (yaw[np.isfinite(yaw)][0] if np.isfinite(yaw).any() else 0.0)
        c, s = np.cos(yaw_rel), np.sin(yaw_rel)
        vx_g = c * vel_b[:, 0] - s * vel_b[:, 1]
        vy_g = s * vel_b[:, 0] + c * vel_b[:, 1]
        dt = np.diff(series.nav_t, prepend=series.nav_t[0])
        dt = np.where((dt > 0) & (dt < 0.5), dt, 0.0)  # a navdata gap is not flight
        x = np.cumsum(np.nan_to_num(vx_g) * dt) - float(guess[0])
        y = np.cumsum(np.nan_to_num(vy_g) * dt) - float(guess[1])
        series.imu_position = np.column_stack([x, y, height])
        series.imu_yaw = yaw

    frames = [(tkey(v, t, "t_capture_s"), v) for t, v in recording.values("marker")]
    frames.sort(key=lambda p: p[0])
    if frames:
        series.frame_t = np.array([t for t, _ in frames])
        series.frame_seen = np.array([1.0 if v.get("seen") else 0.0 for _, v in frames])
        series.video_gaps = _gaps(series.frame_t, VIDEO_GAP_S)
        fixes = [(t, v) for t, v in frames if v.get("seen")]
        if fixes:
            series.fix_t = np.array([t for t, _ in fixes])
            series.fix_position = _arr([_get(v, "position_g_m", 3) for _, v in fixes], 3)
            series.fix_yaw = np.array([_get(v, "yaw_rad") for _, v in fixes], dtype=float)

    est = [(tkey(v, t, "t_s"), v) for t, v in recording.values("estimate")]
    est.sort(key=lambda p: p[0])
    if est:
        series.est_t = np.array([t for t, _ in est])
        series.est_position = _arr([_get(v, "position_g_m", 3) for _, v in est], 3)
        series.est_velocity = _arr([_get(v, "velocity_g_m_s", 3) for _, v in est], 3)
        series.est_yaw = np.array([_get(v, "yaw_rad") for _, v in est], dtype=float)

    controls = [(tkey(v, t, "t_s"), v) for t, v in recording.values("control")]
    controls.sort(key=lambda p: p[0])
    if controls:
        series.cmd_t = np.array([t for t, _ in controls])
        yaw_at = (
            np.interp(series.cmd_t, series.est_t, np.unwrap(np.nan_to_num(series.est_yaw)))
            if len(series.est_t)
            else np.zeros(len(series.cmd_t))
        )
        rows = []
        for (_, v), psi in zip(controls, yaw_at, strict=True):
            cmd = v.get("command") or {}
            if cmd.get("hover", True):
                rows.append((0.0, 0.0, 0.0))
                continue
            # PCMD in the drone's signs: pitch < 0 moves forward, roll > 0 moves right (-y_B).
            forward, left = -float(cmd.get("pitch", 0.0)), -float(cmd.get("roll", 0.0))
            rows.append(
                (
                    math.cos(psi) * forward - math.sin(psi) * left,
                    math.sin(psi) * forward + math.cos(psi) * left,
                    float(cmd.get("gaz", 0.0)),
                )
            )
        series.cmd_g = np.array(rows, dtype=float)
        with_setpoint = [
            (t, v["velocity_setpoint_g_m_s"]) for t, v in controls if isinstance(v.get("velocity_setpoint_g_m_s"), list)
        ]
        if with_setpoint:
            series.setpoint_t = np.array([t for t, _ in with_setpoint])
            series.setpoint = _arr([sp for _, sp in with_setpoint], 3)

    series.states = _state_spans(recording, t0, controls)
    series.touchdown_t = next((start for start, _, state in series.states if state.upper() == "TOUCHDOWN"), None)
    summaries = recording.values("summary")
    if summaries:
        series.outcome = summaries[-1][1].get("outcome")
    if len(series.est_t):
        at = (len(series.est_t) - 1 if series.touchdown_t is None
              else int(np.searchsorted(series.est_t, series.touchdown_t).clip(0, len(series.est_t) - 1)))
        series.end_xy = (float(series.est_position[at, 0]), float(series.est_position[at, 1]))
    recorded = summaries[-1][1].get("final_error_m") if summaries else None
    if isinstance(recorded, (int, float)) and math.isfinite(recorded):
        series.final_error_m = float(recorded)
    elif series.end_xy is not None and all(math.isfinite(v) for v in series.end_xy):
        series.final_error_m = math.hypot(*series.end_xy)
    return series


def _state_spans(recording: Recording, t0: float, controls) -> list[tuple[float, float, str]]:
    starts = sorted(
        (tkey_val - t0, str(v.get("state")))
        for tkey_val, v in ((float(v.get("t_s", t)), v) for t, v in recording.values("transition"))
        if v.get("state") is not None
    )
    if not starts and controls:  # no transitions recorded: the control channel's state changes
        last = None
        for t, v in controls:
            if v.get("state") != last:
                starts.append((t, str(v.get("state"))))
                last = v.get("state")
    if not starts:
        return []
    end = max(m.t_s for m in recording.messages) - t0
    spans = []
    for (t, state), nxt in zip(starts, starts[1:] + [(max(end, starts[-1][0]), None)], strict=True):
        spans.append((t, nxt[0], state))
    return spans


def _info_lines(recording: Recording, s: FlightSeries) -> list[str]:
    counts = recording.counts()
    lines = [f"outcome: {s.outcome or 'not recorded'}"]
    summaries = recording.values("summary")
    if summaries:
        summary = summaries[-1][1]
        if s.final_error_m is not None:
            lines.append(f"final error: {s.final_error_m * 100:.1f} cm")
        for key, unit, scale in (
            ("yaw_error_deg", "deg", 1.0),
            ("duration_s", "s", 1.0),
        ):
            if isinstance(summary.get(key), (int, float)):
                lines.append(f"{key.rsplit('_', 1)[0].replace('_', ' ')}: {summary[key] * scale:.1f} {unit}")
    state = "complete" if recording.complete else "INCOMPLETE (cut short)"
    lines.append(f"file: {state}, {recording.duration_s():.1f} s")
    for topic in sorted(counts):
        lines.append(f"  {topic:<18} {counts[topic]:>7}")
    drone = recording.metadata_json("autoland", "drone")
    if isinstance(drone, dict) and drone.get("known", True):
        described = ", ".join(f"{k}={v}" for k, v in drone.items() if not isinstance(v, (dict, list)))
        lines.append(f"drone: {described[:60]}")
    lines.extend(f"! {p[:70]}" for p in recording.problems[:3])
    return lines


# One colour per landing state (autoland/control/states.py), the same in every flight's figure:
# the normal sequence in distinct hues, the failsafes in reds and greys (matplotlib's tab20).
STATE_COLORS: dict[str, str] = {
    "IDLE": "#c7c7c7", "DRY_RUN": "#dbdb8d", "TAKEOFF": "#ff7f0e", "CLIMB": "#ffbb78", "APPROACH": "#1f77b4",
    "ACQUIRE": "#aec7e8", "CENTRE": "#2ca02c", "ALIGN": "#98df8a", "DESCEND": "#9467bd", "TOUCHDOWN": "#e377c2",
    "LANDED": "#17becf", "HOLD": "#bcbd22", "REACQUIRE": "#8c564b", "LAND_HERE": "#ff9896", "LINK_LOST": "#d62728",
    "EMERGENCY": "#f7b6d2", "LOST_CONTROL": "#c49c94", "DONE": "#7f7f7f", "EXCITE": "#c5b0d5",
}
_UNKNOWN_STATE_COLOR = "#9edae5"  # a state this version does not know (a newer recording)
TOP_VIEW_MARKER_SIDES = 2.5  # the top view spans this many marker sides around the marker (more if it landed off)


def state_color(state: str) -> str:
    return STATE_COLORS.get(state.upper(), _UNKNOWN_STATE_COLOR)


def plot_flight(recording: Recording, out_path: str | Path | None = None, *, title: str | None = None):
    """Draw the figure; save it as PNG to out_path if given. Returns the matplotlib Figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch, Rectangle

    s = flight_series(recording)
    if s.empty():
        raise ValueError(f"{recording.path}: no derived channels (navdata, marker, estimate, control) to plot")

    fig = Figure(figsize=(15, 13), dpi=90, layout="constrained")
    FigureCanvasAgg(fig)
    outer = fig.add_gridspec(1, 2, width_ratios=(2.2, 1))
    left = outer[0].subgridspec(len(TIME_PANELS), 1, height_ratios=(1, 1, 1, 1, 1, 1, 1, 0.5))
    right = outer[1].subgridspec(2, 1, height_ratios=(2.2, 1))
    axes: dict[str, Any] = {}
    for i, name in enumerate(TIME_PANELS):
        ax = fig.add_subplot(left[i], sharex=axes.get("x"))
        ax.set_label(name)
        axes[name] = ax
    top = fig.add_subplot(right[0])
    top.set_label("top")
    info = fig.add_subplot(right[1])
    info.set_label("info")
    info.axis("off")

    state_colors: dict[str, str] = {}
    for _, _, state in s.states:
        state_colors.setdefault(state, state_color(state))
    for ax in axes.values():
        for start, end, state in s.states:
            ax.axvspan(start, end, color=state_colors[state], alpha=0.12, lw=0)
        ax.grid(True, alpha=0.3)

    labels = {"x": "x_G [m]", "y": "y_G [m]", "z": "z_G [m]", "yaw": "yaw [deg]"}
    for i, name in enumerate(("x", "y", "z")):
        ax = axes[name]
        if len(s.nav_t):
            ax.plot(
                s.nav_t,
                s.imu_position[:, i],
                color="tab:gray",
                lw=1,
                label="IMU" if i < 2 else "ultrasound",
                gid=f"imu_{name}",
            )
        if len(s.est_t):
            ax.plot(s.est_t, s.est_position[:, i], color="tab:blue", lw=1.5, label="estimate", gid=f"estimate_{name}")
        if len(s.fix_t):
            ax.plot(s.fix_t, s.fix_position[:, i], ".", color="tab:red", ms=3, label="vision", gid=f"vision_{name}")
        ax.set_ylabel(labels[name])
        ax.legend(loc="upper right", fontsize=7, ncols=3)
    ax = axes["yaw"]
    if len(s.nav_t):
        ax.plot(s.nav_t, np.degrees(s.imu_yaw), color="tab:gray", lw=1, label="IMU (drone heading)", gid="imu_yaw")
    if len(s.est_t):
        ax.plot(s.est_t, np.degrees(s.est_yaw), color="tab:blue", lw=1.5, label="estimate", gid="estimate_yaw")
    if len(s.fix_t):
        ax.plot(s.fix_t, np.degrees(s.fix_yaw), ".", color="tab:red", ms=3, label="vision", gid="vision_yaw")
    ax.set_ylabel(labels["yaw"])
    ax.legend(loc="upper right", fontsize=7, ncols=3)

    for i, name in enumerate(("vx", "vy", "vz")):
        ax = axes[name]
        if len(s.est_t):
            ax.plot(
                s.est_t, s.est_velocity[:, i], color="tab:blue", lw=1.2, label="real (estimate)", gid=f"real_{name}"
            )
        if len(s.setpoint_t):
            ax.plot(s.setpoint_t, s.setpoint[:, i], color="tab:green", lw=1.2, label="setpoint", gid=f"setpoint_{name}")
        ax.set_ylabel(f"{name}_G [m/s]")
        handles, names = ax.get_legend_handles_labels()
        if len(s.cmd_t):
            command_ax = ax.twinx()
            command_ax.set_label(f"{name}_command")
            command_ax.step(
                s.cmd_t,
                s.cmd_g[:, i],
                where="post",
                color="tab:orange",
                lw=1,
                label="commanded (PCMD)",
                gid=f"command_{name}",
            )
            command_ax.set_ylim(-1.05, 1.05)
            command_ax.set_ylabel("PCMD fraction", fontsize=8)
            h2, n2 = command_ax.get_legend_handles_labels()
            handles, names = handles + h2, names + n2
        if handles:
            ax.legend(handles, names, loc="upper right", fontsize=7, ncols=3)

    ax = axes["marker"]
    if len(s.frame_t):
        ax.step(s.frame_t, s.frame_seen, where="post", color="tab:red", lw=1, gid="marker_seen")
        seen = s.frame_seen.copy()
        for start, end in s.video_gaps:  # nothing processed: not seen, whatever the last frame said
            seen[(s.frame_t >= start) & (s.frame_t < end)] = 0.0
        ax.fill_between(s.frame_t, 0, seen, step="post", color="tab:red", alpha=0.3)
        for start, end in s.video_gaps:
            ax.axvspan(
                start,
                end,
                ymin=0.0,
                ymax=1.0,
                facecolor="white",
                edgecolor="tab:red",
                hatch="///",
                lw=0,
                zorder=3,
                label="no video",
            )
    ax.set_ylim(-0.1, 1.1)
    ax.set_yticks([0, 1], ["unseen", "seen"])
    ax.set_xlabel("time since start of recording [s]")
    for name in TIME_PANELS[:-1]:
        axes[name].tick_params(labelbottom=False)

    half = s.marker_size_m / 2
    top.add_patch(
        Rectangle(
            (-half, -half),
            2 * half,
            2 * half,
            facecolor="black",
            alpha=0.8,
            label=f"marker ({s.marker_size_m * 100:.0f} cm)",
        )
    )
    if len(s.nav_t):
        top.plot(s.imu_position[:, 0], s.imu_position[:, 1], ":", color="tab:gray", lw=1, label="IMU", gid="top_imu")
    if len(s.est_t):
        top.plot(
            s.est_position[:, 0], s.est_position[:, 1], color="tab:blue", lw=1.5, label="estimate", gid="top_estimate"
        )
        if s.end_xy is not None:
            what = "end" if s.touchdown_t is None else "touchdown"
            figure = "" if s.final_error_m is None else f" ({s.final_error_m * 100:.1f} cm from centre)"
            top.plot(*s.end_xy, "x", color="tab:red", ms=10, mew=2, label=f"{what}{figure}", gid="top_end")
    if len(s.fix_t):
        top.plot(
            s.fix_position[:, 0], s.fix_position[:, 1], ".", color="tab:red", ms=3, label="vision", gid="top_vision"
        )
    # Zoomed on the marker; the whole path in an inset.
    reach = TOP_VIEW_MARKER_SIDES * s.marker_size_m
    if s.end_xy is not None and all(math.isfinite(v) for v in s.end_xy):
        reach = max(reach, 1.3 * max(abs(s.end_xy[0]), abs(s.end_xy[1])))
    top.set_xlim(-reach, reach)
    top.set_ylim(-reach, reach)
    top.set_aspect("equal", adjustable="box")
    if len(s.est_t) or len(s.nav_t):
        whole = top.inset_axes((0.68, 0.02, 0.3, 0.3))
        whole.set_label("top_whole")
        whole.add_patch(Rectangle((-half, -half), 2 * half, 2 * half, facecolor="black", alpha=0.8))
        if len(s.nav_t):
            whole.plot(s.imu_position[:, 0], s.imu_position[:, 1], ":", color="tab:gray", lw=0.8)
        if len(s.est_t):
            whole.plot(s.est_position[:, 0], s.est_position[:, 1], color="tab:blue", lw=1)
            whole.plot(*s.est_position[0, :2], "o", color="tab:green", ms=4)
        whole.set_aspect("equal", adjustable="datalim")
        whole.tick_params(labelsize=6)
        whole.set_title("whole path", fontsize=7)
    top.set_xlabel("x_G [m]")
    top.set_ylabel("y_G [m]")
    top.set_title("top view")
    top.grid(True, alpha=0.3)
    top.legend(loc="upper left", fontsize=8)

    info.text(0.0, 1.0, "\n".join(_info_lines(recording, s)), va="top", ha="left", family="monospace", fontsize=8,
              transform=info.transAxes)

    patches = [Patch(color=c, alpha=0.3, label=st) for st, c in state_colors.items()]
    if patches:
        fig.legend(handles=patches, loc="outside lower center", ncols=min(len(patches), 10), fontsize=8,
                   title="state machine (shaded behind the time panels)", title_fontsize=8)
    name = title or f"{Path(recording.path).name}" + (f" - outcome: {s.outcome}" if s.outcome else "")
    fig.suptitle(name, fontsize=11)
    if out_path is not None:
        fig.savefig(out_path, format="png")
    return fig
