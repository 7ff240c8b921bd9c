"""A fit's result as a `sim:` overlay (YAML, loadable by `--config`), a Markdown and a JSON report,
and a PNG per fitted loop (measured against the model)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autoland.sim.fit.dynamics import Estimate
from autoland.sim.fit.identify import FitResult


@dataclass(frozen=True)
class OverlayKey:
    """Where a fitted constant goes in the config, and how."""

    path: tuple[str, ...]  # under `sim:`
    estimates: tuple[str, ...]  # the fitted constants it is made of (the mean of those identified)
    minus_link_delay: bool = False  # the fitted dead time is the link's delay and the firmware's


# Fitted constant -> config key of the simulated drone (autoland/sim/flight_model.py; docs/simulator.md).
OVERLAY_KEYS: tuple[OverlayKey, ...] = (
    OverlayKey(("dynamics", "tilt_gain_rad_per_unit"), ("tilt_gain_rad",)),
    OverlayKey(("dynamics", "tilt_time_constant_s"), ("tilt_time_constant_s",)),
    OverlayKey(("dynamics", "command_dead_time_s"), ("dead_time_s",), minus_link_delay=True),
    OverlayKey(("dynamics", "velocity_per_sin_tilt_m_s"), ("velocity_per_sin_tilt_m_s",)),
    OverlayKey(("dynamics", "velocity_time_constant_s"), ("velocity_time_constant_s",)),
    OverlayKey(("dynamics", "climb_rate_per_gaz_m_s"), ("climb_rate_m_s",)),
    OverlayKey(("dynamics", "vertical_time_constant_s"), ("vertical_time_constant_s",)),
    OverlayKey(("flight", "altitude_hold_gain_1_s"), ("altitude_hold_gain_1_s",)),
    OverlayKey(("control_yaw_rad_s",), ("yaw_rate_rad_s",)),  # the yaw rate per unit is control:control_yaw
    OverlayKey(("dynamics", "yaw_rate_time_constant_s"), ("yaw_rate_time_constant_s",)),
    OverlayKey(("dynamics", "hover_brake_time_constant_s"), ("hover_brake_time_constant_s",)),
    OverlayKey(("sensors", "flow_scale"), ("flow_scale_x", "flow_scale_y")),
    OverlayKey(("sensors", "flow_noise_m_s"), ("flow_noise_x_m_s", "flow_noise_y_m_s")),
    OverlayKey(("sensors", "height_noise_m"), ("height_noise_m",)),
    OverlayKey(("sensors", "height_lag_s"), ("height_lag_s",)),
    OverlayKey(("sensors", "yaw_drift_offset_rad_s"), ("yaw_drift_rad_s",)),
)


def _significant(value: float, digits: int = 4) -> float:
    return float(f"{value:.{digits}g}")


def overlay(result: FitResult) -> tuple[dict[str, Any], dict[tuple[str, ...], str]]:
    """({"sim": {...}}, a comment per key path): the identified constants only."""
    identified = result.identified()
    tree: dict[str, Any] = {}
    comments: dict[tuple[str, ...], str] = {}
    for key in OVERLAY_KEYS:
        parts = [identified[name] for name in key.estimates if name in identified]
        if not parts:
            continue
        value = sum(p.value for p in parts) / len(parts)
        std = math.sqrt(sum(p.std ** 2 for p in parts)) / len(parts)
        names = " and ".join(p.name for p in parts)
        comment = f"fitted: {_significant(value)} +- {_significant(std, 2)} ({names})"
        if key.minus_link_delay:
            comment += f" less the link's {result.link_delay_s:g} s (scenario.command_delay_s)"
            value = value - result.link_delay_s
            if value < 0.0:
                comment += ": below it, 0"
                value = 0.0
        node = tree
        for part in key.path[:-1]:
            node = node.setdefault(part, {})
        node[key.path[-1]] = _significant(value)
        comments[key.path] = comment
    return {"sim": tree}, comments


def overlay_yaml(result: FitResult) -> str:
    tree, comments = overlay(result)
    lines = [
        f"# sim: constants fitted by `autoland sim fit` from {result.source}",
        "# Load with `autoland sim --config FILE` or `autoland fly --config FILE`; only the identified",
        "# constants are here (the report says which were left out and why).",
    ]

    def emit(node: dict[str, Any], path: tuple[str, ...], indent: int) -> None:
        for name, value in node.items():
            here = (*path, name)
            if isinstance(value, dict):
                lines.append(" " * indent + f"{name}:")
                emit(value, here, indent + 2)
            else:
                comment = comments.get(here[1:], "")
                lines.append(" " * indent + f"{name}: {value!r}" + (f"  # {comment}" if comment else ""))

    if tree["sim"]:
        emit(tree, (), 0)
    else:
        lines.append("sim: {}  # nothing identified")
    return "\n".join(lines) + "\n"


def _finite(value: float | None) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return float(value)


def _estimate_json(e: Estimate) -> dict[str, Any]:
    return {"name": e.name, "value": _finite(e.value), "std": _finite(e.std), "identified": e.identified,
            "note": e.note}


def report_json(result: FitResult) -> str:
    tree, _ = overlay(result)
    body = {
        "source": result.source,
        "notes": result.notes,
        "axes": [
            {
                "axis": a.axis,
                "identified": a.identified,
                "reason": a.reason,
                "active_s": _finite(a.active_s),
                "variance_explained": _finite(a.variance_explained),
                "rms_residual": _finite(a.rms_residual),
                "rms_do_nothing": _finite(a.rms_do_nothing),
                "unit": a.unit,
                "estimates": [_estimate_json(e) for e in a.estimates],
            }
            for a in result.axes
        ],
        "overlay": tree,
        "left_out": left_out(result),
    }
    return json.dumps(body, indent=2) + "\n"


def left_out(result: FitResult) -> list[str]:
    """One line per constant the overlay leaves out, and why."""
    lines = []
    for axis in result.axes:
        if not axis.identified and not axis.estimates:
            lines.append(f"{axis.axis}: {axis.reason}")
            continue
        for e in axis.estimates:
            if not (e.identified and axis.identified):
                why = axis.reason if not axis.identified else (e.note or "not a simulator constant")
                lines.append(f"{axis.axis}: {e.name}: {why}")
    return lines


def _format(value: float | None, digits: int = 4) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value:.{digits}g}"


def report_markdown(result: FitResult, plots: dict[str, str] | None = None) -> str:
    lines = [f"# Flight-model fit: {result.source}", ""]
    lines += [f"- {note}" for note in result.notes]
    if result.notes:
        lines.append("")
    lines += [
        "Per loop, the model's fit against a do-nothing model (the measurement held at the start of each",
        "stretch): variance explained = 1 − SSR(model) / SSR(do nothing).",
        "",
        "| loop | fitted | data | variance explained | rms residual | rms do-nothing | unit |",
        "|---|---|---|---|---|---|---|",
    ]
    for a in result.axes:
        explained = "–" if a.variance_explained is None else f"{100 * a.variance_explained:.1f} %"
        lines.append(
            f"| {a.axis} | {'yes' if a.identified else 'no'} | {a.reason} ({a.active_s:.1f} s) | {explained} | "
            f"{_format(a.rms_residual)} | {_format(a.rms_do_nothing)} | {a.unit} |"
        )
    lines += ["", "## Constants", "", "| loop | constant | value | 1σ | identified | note |",
              "|---|---|---|---|---|---|"]
    for a in result.axes:
        for e in a.estimates:
            lines.append(f"| {a.axis} | `{e.name}` | {_format(e.value)} | {_format(e.std, 2)} | "
                         f"{'yes' if e.identified and a.identified else 'no'} | {e.note} |")
    tree, _ = overlay(result)
    lines += ["", "## Overlay", "", "```yaml", overlay_yaml(result).rstrip(), "```", ""]
    missing = left_out(result)
    if missing:
        lines += ["## Left out of the overlay", ""] + [f"- {line}" for line in missing] + [""]
    if plots:
        lines += ["## Plots", ""] + [f"![{axis}]({name})" for axis, name in plots.items()] + [""]
    return "\n".join(lines)


def write_plots(result: FitResult, out_dir: Path) -> dict[str, str]:
    """One PNG per loop with a fitted series: {axis: file name}."""
    # matplotlib is heavy: imported only when plots are written.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: dict[str, str] = {}
    for a in result.axes:
        if a.t_s is None or a.measured is None or a.fitted is None:
            continue
        name = "fit_" + a.axis.replace(" ", "_") + ".png"
        fig, ax = plt.subplots(figsize=(10, 3.2), dpi=100)
        ax.plot(a.t_s, a.measured, lw=0.8, color="0.4", label="measured")
        ax.plot(a.t_s, a.fitted, lw=1.0, color="tab:red", label="model")
        explained = "" if a.variance_explained is None else f", {100 * a.variance_explained:.1f} % explained"
        ax.set_title(f"{a.axis}{explained}", fontsize=10)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(a.unit)
        ax.legend(loc="upper right", fontsize=8)
        finite = np.isfinite(a.fitted)
        if finite.any():
            inside = a.t_s[finite]
            ax.set_xlim(float(inside[0]), float(inside[-1]))
        fig.tight_layout()
        fig.savefig(out_dir / name)
        plt.close(fig)
        written[a.axis] = name
    return written


def write_report(result: FitResult, out_dir: str | Path, *, plots: bool = True) -> dict[str, Path]:
    """sim_fit.yaml, fit_report.md, fit_report.json and the plots in out_dir: {what: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plot_files = write_plots(result, out) if plots else {}
    files = {"overlay": out / "sim_fit.yaml", "markdown": out / "fit_report.md", "json": out / "fit_report.json"}
    files["overlay"].write_text(overlay_yaml(result), encoding="utf-8")
    files["markdown"].write_text(report_markdown(result, plot_files), encoding="utf-8")
    files["json"].write_text(report_json(result), encoding="utf-8")
    for axis, name in plot_files.items():
        files[f"plot {axis}"] = out / name
    return files
