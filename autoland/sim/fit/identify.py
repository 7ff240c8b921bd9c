"""Every fit the data allow, in order: the tilt first (the hover fit uses its lag), the drag (the
hover fit uses K and tau_v), then the vertical and yaw loops, the own hover, and the sensors."""

from __future__ import annotations

from dataclasses import dataclass, field

from autoland.sim.fit import dynamics, sensors
from autoland.sim.fit.data import FlightData
from autoland.sim.fit.dynamics import Assumptions, AxisFit
from autoland.sim.fit.signals import SETTLE_S, CommandGrid, motion_grid, overlap
from autoland.sim.params import SimParams


@dataclass
class FitResult:
    source: str
    axes: list[AxisFit] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def axis(self, name: str) -> AxisFit | None:
        return next((a for a in self.axes if a.axis == name), None)

    def identified(self) -> dict[str, dynamics.Estimate]:
        """Every identified constant by name (the first axis to identify it wins)."""
        out: dict[str, dynamics.Estimate] = {}
        for axis in self.axes:
            for estimate in axis.estimates:
                if estimate.identified and axis.identified:
                    out.setdefault(estimate.name, estimate)
        return out


def assumptions_from(sim: SimParams) -> Assumptions:
    """The configured model's values: the fits' starting points and what they hold fixed."""
    d = sim.dynamics
    return Assumptions(
        tilt_gain_rad=sim.euler_angle_max_rad,
        tilt_limit_rad=sim.euler_angle_max_rad,
        tilt_time_constant_s=d.tilt_time_constant_s,
        dead_time_s=sim.scenario.command_delay_s,
        velocity_per_sin_tilt_m_s=d.velocity_per_sin_tilt_m_s,
        velocity_time_constant_s=d.velocity_time_constant_s,
        climb_rate_m_s=sim.control_vz_max_m_s,
        vertical_time_constant_s=d.vertical_time_constant_s,
        yaw_rate_rad_s=sim.control_yaw_rad_s,
        yaw_rate_time_constant_s=d.yaw_rate_time_constant_s,
        hover_brake_gain=d.hover_brake_gain,
    )


def _value(fit: AxisFit | None, name: str, default: float) -> float:
    if fit is None or not fit.identified:
        return default
    estimate = fit.estimate(name)
    return estimate.value if estimate is not None and estimate.identified else default


def identify(data: FlightData, assumed: Assumptions) -> FitResult:
    result = FitResult(data.source)
    motion_source = data.pose if data.pose is not None else data.navdata
    if motion_source is not None and len(motion_source.t_s) > 2:
        if data.commands is not None:
            start, end = overlap(data)
        else:
            start, end = float(motion_source.t_s[0]), float(motion_source.t_s[-1])
            result.notes.append("no commands: only the drag (K, tau_v) and the sensors can be fitted")
        motion = motion_grid(data, start, end)
        horizontal = dynamics.fit_horizontal(motion, assumed)
        if data.pose is None:
            velocity = horizontal.estimate("velocity_per_sin_tilt_m_s")
            if velocity is not None:
                velocity_note = "from optical flow: K times the flow's scale (no pose to tell them apart)"
                horizontal.estimates[horizontal.estimates.index(velocity)] = dynamics.Estimate(
                    velocity.name, velocity.value, velocity.std, velocity.identified, velocity_note)
        if data.commands is not None and end - start > 2 * SETTLE_S:
            grid = CommandGrid(data.commands, motion.t_s)
            tilt = dynamics.fit_tilt(grid, motion, assumed)
            result.axes.append(tilt)
            result.axes.append(horizontal)
            result.axes.append(dynamics.fit_vertical(grid, motion, assumed))
            result.axes.append(dynamics.fit_yaw(grid, motion, assumed))
            result.axes.append(dynamics.fit_hover(
                grid, motion, assumed,
                tilt_time_constant_s=_value(tilt, "tilt_time_constant_s", assumed.tilt_time_constant_s),
                velocity_per_sin_tilt_m_s=_value(horizontal, "velocity_per_sin_tilt_m_s",
                                                 assumed.velocity_per_sin_tilt_m_s),
                velocity_time_constant_s=_value(horizontal, "velocity_time_constant_s",
                                                assumed.velocity_time_constant_s),
                dead_time_s=_value(tilt, "dead_time_s", assumed.dead_time_s),
            ))
        else:
            result.axes.append(horizontal)
    if data.navdata is not None and data.pose is not None:
        result.axes.append(sensors.fit_altitude(data.navdata, data.pose))
        result.axes.extend(sensors.fit_flow(data.navdata, data.pose))
        result.axes.append(sensors.fit_yaw_drift(data.navdata, data.pose))
    elif data.navdata is not None:
        result.notes.append("navdata without a pose: the sensors (ultrasound, optical flow) cannot be fitted")
    return result
