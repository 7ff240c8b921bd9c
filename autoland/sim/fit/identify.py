"""Every fit the data allow, in order: the tilt first (the hover fit uses its lag), the drag (the
hover fit uses K and tau_v), then the vertical and yaw loops, the own hover, and the sensors."""

from __future__ import annotations

from dataclasses import dataclass, field

from autoland.sim.fit import dynamics, sensors
from autoland.sim.fit.data import FlightData
from autoland.sim.fit.dynamics import Assumptions, AxisFit
from autoland.sim.fit.signals import CommandGrid, motion_grid, overlap
from autoland.sim.flight_model import FlightModel
from autoland.sim.params import SimParams


@dataclass
class FitResult:
    source: str
    link_delay_s: float = 0.0  # the configured link's command delay (scenario.command_delay_s)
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
    """The configured model's values (autoland.sim.flight_model): the fits' starting points and what
    they hold fixed."""
    model = FlightModel.from_sim_params(sim)
    return Assumptions(
        tilt_gain_rad=model.tilt_gain_rad_per_unit,
        tilt_limit_rad=model.tilt_limit_rad,
        tilt_time_constant_s=model.tilt_time_constant_s,
        dead_time_s=sim.scenario.command_delay_s + model.command_dead_time_s,
        link_delay_s=sim.scenario.command_delay_s,
        velocity_per_sin_tilt_m_s=model.velocity_per_sin_tilt_m_s,
        velocity_time_constant_s=model.velocity_time_constant_s,
        climb_rate_m_s=model.climb_rate_per_gaz_m_s,
        vertical_time_constant_s=model.vertical_time_constant_s,
        altitude_hold_gain_1_s=model.altitude_hold_gain_1_s,
        yaw_rate_rad_s=model.yaw_rate_per_unit_rad_s,
        yaw_rate_time_constant_s=model.yaw_rate_time_constant_s,
        hover_brake_gain=model.hover_brake_gain,
        flow_scale=model.flow_scale,
    )


def _value(fit: AxisFit | None, name: str, default: float) -> float:
    if fit is None or not fit.identified:
        return default
    estimate = fit.estimate(name)
    return estimate.value if estimate is not None and estimate.identified else default


def _mean_identified(fits: list[AxisFit], names: tuple[str, ...], default: float) -> float:
    values = [e.value for f in fits if f.identified for e in f.estimates if e.name in names and e.identified]
    return sum(values) / len(values) if values else default


def identify(data: FlightData, assumed: Assumptions) -> FitResult:
    """Every fit the data allow: the sensors (they give the flow's scale), the drag, the tilt, the
    vertical and yaw loops, then the own hover (it uses the tilt's lag, the drag and the flow scale)."""
    result = FitResult(data.source, link_delay_s=assumed.link_delay_s)
    sensor_fits: list[AxisFit] = []
    if data.navdata is not None and data.pose is not None:
        sensor_fits.append(sensors.fit_altitude(data.navdata, data.pose))
        sensor_fits.extend(sensors.fit_flow(data.navdata, data.pose))
        sensor_fits.append(sensors.fit_yaw_drift(data.navdata, data.pose))
    elif data.navdata is not None:
        result.notes.append("navdata without a pose: the sensors (ultrasound, optical flow) cannot be fitted")
    flow_scale = _mean_identified(sensor_fits, ("flow_scale_x", "flow_scale_y"), assumed.flow_scale)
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
            _through_flow_scale(horizontal, assumed.flow_scale)
        if data.commands is not None:
            grid = CommandGrid(data.commands, motion.t_s)
            tilt = dynamics.fit_tilt(grid, motion, assumed)
            dead_time = tilt.estimate("dead_time_s")
            known = dead_time.value if tilt.identified and dead_time is not None and dead_time.identified else None
            result.axes += [tilt, horizontal, dynamics.fit_vertical(grid, motion, assumed, known),
                            dynamics.fit_yaw(grid, motion, assumed, known)]
            result.axes.append(dynamics.fit_hover(
                grid, motion, assumed,
                tilt_time_constant_s=_value(tilt, "tilt_time_constant_s", assumed.tilt_time_constant_s),
                velocity_per_sin_tilt_m_s=_value(horizontal, "velocity_per_sin_tilt_m_s",
                                                 assumed.velocity_per_sin_tilt_m_s),
                velocity_time_constant_s=_value(horizontal, "velocity_time_constant_s",
                                                assumed.velocity_time_constant_s),
                dead_time_s=_value(tilt, "dead_time_s", assumed.dead_time_s),
                flow_scale=flow_scale,
            ))
        else:
            result.axes.append(horizontal)
    result.axes += sensor_fits
    return result


def _through_flow_scale(horizontal: AxisFit, flow_scale: float) -> None:
    """Velocities from the optical flow alone read `flow_scale` of the truth: K fitted on them is
    K times the scale; divide by the configured scale (the data cannot tell it)."""
    for index, estimate in enumerate(horizontal.estimates):
        if estimate.name == "velocity_per_sin_tilt_m_s":
            horizontal.estimates[index] = dynamics.Estimate(
                estimate.name, estimate.value / flow_scale, estimate.std / flow_scale, estimate.identified,
                f"from the optical flow, divided by the configured flow scale {flow_scale:g}",
            )
